"""The reaction-diffusion PDE's operating points, as :class:`pdejepa.plan.operating_point.OperatingPoint` settings.

The Gym's stabilisation u -> 0 through the encoded zero state, the L2-norm probe or the decoded
profile, with the reward's control cost (the sum of |U|: ``effort``), and tracking of a moving
profile (``track:K``): the transport PDE's costs on this PDE's observables (``field:20`` is
``rd-l2:0.1`` on exact states: sum u^2 / 201). The planner settings below are a start: those the
results use are ``pdejepa tune``'s, beside the committed model (checkpoints/rd-cpu/tuned).
Horizons count the world model's latent steps (one held action, 20 ms, each): 5 is 0.1 s, about
four time constants of the slowest decaying mode (22 ms, docs/reaction_diffusion1d.md).
"""

H = 5  # latent steps
_STABILISE = {"temperature": 3.0, "fixed": True, "sigma": 1.0, "horizon": H, "samples": 256}
_TRACK = {"temperature": 1.0, "sigma": 1.0, "horizon": H, "samples": 256}
POINTS: dict[str, dict] = {
    "stabilise-latent": {**_STABILISE, "cost": "latent:1 + effort:0.05", "temperature": 1.0},
    "stabilise-l2": {**_STABILISE, "cost": "rd-l2:0.1 + effort:1", "setpoint": 0.0},
    "stabilise-field": {**_STABILISE, "cost": "field:20 + effort:1"},
    # the spatial mean held at 1 (an unstable equilibrium: U* = equilibrium_action(1.0) = -0.192,
    # ||u*|| = 18.7), the transport's regulation point on this PDE's mean
    "mean-regulate": {"cost": "rd-mean:1 + smooth:0.01", "temperature": 1.0, "fixed": True, "setpoint": 1.0,
                      "sigma": 1.0, "horizon": H, "samples": 256},
    "track-latent": {**_TRACK, "cost": "latent:1 + effort:0.05"},
    "track-field": {**_TRACK, "cost": "field:1 + effort:0.05"},
}
# True-model MPPI plans the l2 point's cost on the exact plant over 10 held values (0.2 s).
TRUE_MODEL_POINT, TRUE_MODEL_HORIZON = "stabilise-l2", 10
