"""PDE Control Gym's 1D transport PDE with recirculation (``TransportPDE1D``), boundary control.

One native step of the pipeline is one control step of the Gym (0.1 s, 1,000 substeps folded
into one exact affine map), so an episode is 50 steps. The pipeline's action is the raw
boundary value U in [-20, 20], as the Gym's backstepping example applies it; the gymnasium env
exposes the normalised a = U / 20 by default, as its RL examples do (docs/transport1d.md).
"""

import numpy as np

from pdejepa.problem import OptimalSpec, Problem, Quickstart, QuickstartRow, RLEnv, lazy
from pdejepa.problems.transport1d.points import POINTS, TRUE_MODEL_HORIZON, TRUE_MODEL_POINT


def l2_norm(states):
    """||u||_2 over the nodes (the norm the Gym's reward shapes with): (..., nx, 1) -> (...)."""
    return ((states ** 2).sum(axis=(-2, -1))) ** 0.5


def log_l2_norm(states):
    """log(1 + ||u||_2): the norm on the scale the encoder reads states (symlog), so that a
    linear probe's errors are relative ones and the norms near the terminal bonus's ||u|| < 20
    are not read with the absolute errors of the large ones (as a planning cost it did not
    stabilise: docs/transport_control.md)."""
    norm = l2_norm(states)
    return norm.log1p() if hasattr(norm, "log1p") else np.log1p(norm)  # torch, else NumPy


def recirculation(states):
    """u(0, t), the value the non-local term beta(x) u(0, t) feeds back everywhere."""
    return states[..., 0, 0]


def spatial_mean(states):
    """The mean of u over the nodes (the integral of u over [0, 1], by the nodes' mean)."""
    return states[..., 0].mean(axis=-1)


OBSERVABLES = {"l2": l2_norm, "log-l2": log_l2_norm, "u0": recirculation, "mean": spatial_mean}

# The corpus's action families (docs/problems.md): open-loop signals, and feedback around the
# backstepping law, which keeps the unstable plant's states in the range closed loops visit.
FAMILIES = (
    "piecewise_constant", "ramp", "noise_burst", "feedback_gain", "stabilise_destabilise", "drift", "random_gain",
)

# The corpus presets (DataConfig settings): mostly feedback around backstepping (the states
# closed loops visit), with open-loop signals that let the unstable plant grow.
_CORPUS = dict(family_weights={"piecewise_constant": 1.0, "ramp": 1.0, "noise_burst": 1.5, "feedback_gain": 1.5,
                               "stabilise_destabilise": 1.5, "drift": 2.0, "random_gain": 1.5},
               init_weights={"gym": 0.6, "profile": 0.4})
CORPUS = {
    "paper": dict(n_trajectories=10_000, n_val=800, **_CORPUS),  # 9,200 train windows-rich trajectories
    "small": dict(n_trajectories=1000, n_val=80, **_CORPUS),
    "tiny": dict(n_trajectories=14, n_val=2, branch_fraction=0.5, branches_per_parent=2, chunk_size=6, **_CORPUS),
}


# The Gym's task (stabilise u -> 0 from u0 = c) on 50 seeded episodes, beside the Gym notebook's
# 50-episode rewards (its HyperbolicPDEExample; its PPO and SAC are its own runs).
QUICKSTART = Quickstart(
    seeds="0-49", target="zero", checkpoint="transport-branch-cpu",
    rows=(QuickstartRow("backstepping", "backstepping (full model)", reference=(243.06,)),
          QuickstartRow("constant-0", "zero action"),
          QuickstartRow("stabilise-field", "JEPA decoded-profile MPPI"),
          QuickstartRow("stabilise-latent", "JEPA latent MPPI (zero goal)"),
          QuickstartRow("ppo", "PPO (stable-baselines3)", "transport-ppo", reference=(189.98,)),
          QuickstartRow("sac", "SAC (stable-baselines3)", "transport-sac", reference=(179.90,))),
    columns=(("native_reward", "reward", ".3f"), ("final_l2", "final ||u||", ".4f")),
    reference_name="Gym notebook",
    note="Gym notebook: PDE Control Gym's HyperbolicPDEExample (50 episodes; its PPO and SAC are its own runs)",
)


TRANSPORT1D = Problem(
    name="transport1d",
    summary="1D transport PDE u_t = u_x + beta(x) u(0, t), Dirichlet control at x = 1 (the Gym's TransportPDE1D)",
    state_shape=(100, 1), channels=("u",),
    dt=0.1, n_steps=50,
    # The corpus acts every control step; one latent step of the model is two (the stride study,
    # docs/transport_control.md: on the tuning seeds stride 2 stabilised 4 of 10, 1 two, 3 and 5 none).
    hold=1, stride=2,
    action_low=-20.0, action_high=20.0, a_ref=0.0,
    # The encoder reads sign(u) log(1 + |u|): the states the task ends in (|u| ~ 0.01-1) and those
    # an unstable open loop reaches (|u| ~ 100s) differ by decades, and divided by one scale the
    # small ones all encoded within noise of the zero state (docs/transport_control.md).
    field_scale=1.0, field_transform="symlog", patch=5,
    targets=("zero",),  # the Gym's: stabilise u to 0
    target_forms="track:K (a seeded moving profile)",
    regulation_target="zero",
    goal_family="track:",
    plant=lazy(f"{__name__}.plant"),
    families=FAMILIES,
    init_kinds=("gym", "profile"),  # u0 = c ~ U(1, 10) as the Gym draws it; c plus a few random cosines
    observables=OBSERVABLES,
    tracked="l2", tracked_label="L2 norm ||u||", action_label="boundary value U(1, t)",
    corpus=CORPUS,
    points=POINTS,
    baselines=("backstepping", "constant-0", "replay", "true-mppi", "optimal"),
    controllers=lazy(f"{__name__}.controllers", "CONTROLLERS"),
    true_model_point=TRUE_MODEL_POINT, true_model_horizon=TRUE_MODEL_HORIZON,
    optimal=OptimalSpec(iterations=1000, lr=0.5, keep_best=True),
    rl=RLEnv("pdejepa/Transport1D-v0", "pdejepa.problems.transport1d.gym_env:Transport1DEnv", timesteps=1_000_000),
    quickstart=QUICKSTART,
    reproduce=lazy(f"{__name__}.reproduce", "SECTIONS"),
    # the cpu model on 20 tokens of 5 nodes (symlog inputs and latent stride 2, the problem's),
    # windows long enough for the 10-step boundary-to-x=0 delay (horizon 8 latent steps = 16
    # control steps), the transport paper corpus; 5,000 steps (~21 min on 2 cores)
    train_presets={
        "transport-cpu": dict(base="cpu", steps=4_000, continuation_steps=1_000),
        # the same two stages on states /10 without the final LayerNorm (which hides a state's
        # amplitude), then the branch stage over 10 latent steps: half the branches open loop,
        # noise up to 0.4 of the box, a quarter at first plans, the field readout fitted on them
        "transport-branch-cpu": dict(
            base="cpu", steps=4_000, continuation_steps=1_000, attention="math",
            model=dict(final_norm=False, field_transform="linear", field_scale=10.0),
            branch=dict(steps=16_000, horizon=10, batch_size=256, open_loop=0.5, sigma_min=0.025, sigma_max=0.4,
                        early=0.25, pool=60_000, pool_steps=8_000, readout_branches=20_000)),
    },
)
PROBLEM = TRANSPORT1D  # what the registry (pdejepa.problem.PACKAGES) reads
