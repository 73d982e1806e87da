"""The transport PDE's operating points, as :class:`pdejepa.plan.operating_point.OperatingPoint` settings.

The Gym's stabilisation u -> 0 through the encoded zero state, the L2-norm probe or the decoded
profile, with the reward's own control cost (the sum of |U|: ``effort``); regulation of the
spatial mean to a setpoint; and tracking of a moving profile (``track:K``). Weights were chosen
on seeds 100+ (docs/transport_control.md). 256 candidates, half the paper's: true-model MPPI
scores the same with them as with 512. Horizons count the world model's latent steps (two
control steps each): 5 is 1 s, the boundary-to-x = 0 delay.
"""

H = 5  # latent steps
POINTS: dict[str, dict] = {
    "stabilise-latent": dict(cost="latent:1 + effort:0.05", temperature=1.0, fixed=True, sigma=1.0, horizon=H,
                             samples=256),
    "stabilise-l2": dict(cost="l2:0.1 + effort:1", temperature=3.0, fixed=True, setpoint=0.0, sigma=1.0,
                         horizon=H, samples=256),
    # the decoded profile's squared error to zero: field:10 is l2:0.1 on exact states (sum u^2 / nx),
    # and a linear readout of u is exact at u = 0, where a linear probe of the norm |u| is not
    "stabilise-field": dict(cost="field:10 + effort:1", temperature=3.0, fixed=True, sigma=1.0, horizon=H,
                            samples=256),
    "mean-regulate": dict(cost="mean:1 + smooth:0.01", temperature=1.0, fixed=True, setpoint=2.0, sigma=1.0,
                          horizon=H, samples=256),
    # a moving profile (track:K): the encoded target frames, or the decoded profile's error
    "track-latent": dict(cost="latent:1 + effort:0.05", temperature=1.0, sigma=1.0, horizon=H, samples=256),
    "track-field": dict(cost="field:1 + effort:0.05", temperature=1.0, sigma=1.0, horizon=H, samples=256),
}
# True-model MPPI plans the l2 point's cost on the exact plant over its own 18 control steps
# (chosen on seeds 100..109 from 8 to 40): the latent points' horizons count latent steps.
TRUE_MODEL_POINT, TRUE_MODEL_HORIZON = "stabilise-l2", 18
