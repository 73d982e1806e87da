"""PDE Control Gym's 1D reaction-diffusion PDE (``ReactionDiffusionPDE1D``), boundary control.

One native step of the pipeline is one control step of the Gym (1 ms, 100 substeps folded into
one exact affine map), so an episode is 1,000 steps; backstepping acts every step, as the Gym's
example does, and the corpus, constant and planned actions are held 20 steps (``hold``: the
measurement in docs/reaction_diffusion1d.md). The pipeline's action is the raw boundary value U
in [-20, 20], as the Gym's backstepping example applies it; the gymnasium env exposes the
normalised a = U / 20 by default, as its RL examples do.
"""

from pdejepa.problem import OptimalSpec, Problem, Quickstart, QuickstartRow, RLEnv, lazy
from pdejepa.problems.reaction_diffusion1d.points import (
    POINTS,
    TRUE_MODEL_HORIZON,
    TRUE_MODEL_POINT,
)
from pdejepa.problems.transport1d import CORPUS as TRANSPORT_CORPUS
from pdejepa.problems.transport1d import FAMILIES, l2_norm, log_l2_norm, spatial_mean

DX = 5e-3  # the Gym example's grid spacing (the solver's ReactionDiffusionConfig.dx; the solver is not imported here)


def boundary_flux(states):
    """u_x(0, t) by the Gym's one-sided difference (its ``sensing_loc="opposite"`` Neumann sensing)."""
    return (states[..., 1, 0] - states[..., 0, 0]) / DX


# Observable names are one namespace across problems (pdejepa.plan.observables): the transport
# PDE's norms under this PDE's names.
OBSERVABLES = {"rd-l2": l2_norm, "rd-log-l2": log_l2_norm, "rd-mean": spatial_mean, "rd-flux0": boundary_flux}

# The transport PDE's corpus mixture (its families act through feedback around backstepping, with
# exploration noise: problems/reaction_diffusion1d/corpus.py); 1,001 frames of 201 nodes are 0.8 MB a
# trajectory (0.6 MB in the file), so the presets hold a fifth of the transport's, in chunks of 128.
_CORPUS = {key: TRANSPORT_CORPUS["paper"][key] for key in ("family_weights", "init_weights")}
CORPUS = {
    "paper": dict(n_trajectories=2000, n_val=160, chunk_size=128, **_CORPUS),  # ~1.2 GB (small: 118 MB in 2.3 s)
    "small": dict(n_trajectories=200, n_val=16, chunk_size=128, **_CORPUS),
    "tiny": dict(n_trajectories=14, n_val=2, branch_fraction=0.5, branches_per_parent=2, chunk_size=6, **_CORPUS),
}


# The Gym's task (stabilise u -> 0 from u0 = c) on 50 seeded episodes with the committed models,
# beside the Gym notebook's 50-episode rewards (its ParabolicPDEExample: one unseeded draw; its
# PPO and SAC are its own policies; ours train its scripts' 1e5 steps).
QUICKSTART = Quickstart(
    seeds="0-49", target="zero", checkpoint="rd-cpu",
    rows=(QuickstartRow("backstepping", "backstepping (full model)", reference=(298.98,)),
          QuickstartRow("constant-0", "zero action"),
          QuickstartRow("stabilise-latent", "JEPA latent MPPI (zero goal)"),
          QuickstartRow("stabilise-field", "JEPA decoded-profile MPPI"),
          QuickstartRow("ppo", "PPO (stable-baselines3)", "rd-ppo", reference=(293.19,)),
          QuickstartRow("sac", "SAC (stable-baselines3)", "rd-sac", reference=(233.11,))),
    columns=(("native_reward", "reward", ".3f"), ("final_rd-l2", "final ||u||", ".4f")),
    reference_name="Gym notebook",
    note="Gym notebook: PDE Control Gym's ParabolicPDEExample (50 unseeded episodes; its PPO and SAC are its "
         "own runs; ours train its scripts' 1e5 steps)",
)


REACTION_DIFFUSION1D = Problem(
    name="reaction_diffusion1d",
    summary="1D reaction-diffusion PDE u_t = u_xx + lambda(x) u, Dirichlet control at x = 1 "
            "(the Gym's ReactionDiffusionPDE1D)",
    state_shape=(201, 1), channels=("u",),
    dt=1e-3, n_steps=1000,
    # Backstepping decided every h ms earns at least its every-millisecond reward up to h = 50 and
    # less from 60 ms; at 20 ms a step moves the closed-loop state by 17% (0.9% at 1 ms: a model
    # step near the identity) and an episode is 50 decisions, as the transport PDE's, whose corpus
    # families are drawn in decisions (docs/reaction_diffusion1d.md). One latent step is one.
    hold=20, stride=20,
    action_low=-20.0, action_high=20.0, a_ref=0.0,
    # The states span decades (|u| ~ 1e-3 at the end of a stabilised episode, 10 at its start):
    # sign(u) log(1 + |u|), as the transport PDE's. 201 nodes are 67 patches of 3.
    field_scale=1.0, field_transform="symlog", patch=3,
    targets=("zero",),  # the Gym's: stabilise u to 0
    target_forms="track:K (a seeded moving profile)",
    regulation_target="zero",
    goal_family="track:",
    plant=lazy(f"{__name__}.plant"),
    families=FAMILIES,
    init_kinds=("gym", "profile"),  # u0 = c ~ U(1, 10) as the Gym draws it; c plus a few random cosines
    observables=OBSERVABLES,
    tracked="rd-l2", tracked_label="L2 norm ||u||", action_label="boundary value U(1, t)",
    corpus=CORPUS,
    points=POINTS,
    baselines=("backstepping", "constant-0", "replay", "true-mppi", "optimal"),
    quickstart=QUICKSTART,
    reproduce=lazy(f"{__name__}.reproduce", "SECTIONS"),
    controllers=lazy(f"{__name__}.controllers", "CONTROLLERS"),
    # 256 candidates x 200 native steps x 201 nodes in float64 are 82 MB an episode
    true_model_point=TRUE_MODEL_POINT, true_model_horizon=TRUE_MODEL_HORIZON, true_model_chunk=4,
    optimal=OptimalSpec(iterations=300, lr=0.5, keep_best=True),
    # the Gym's RL agents act every 1-ms step; its reactionDiffusion1Dppo.py and ...sac.py train 1e5 steps
    rl=RLEnv("pdejepa/ReactionDiffusion1D-v0", f"{__name__}.gym_env:ReactionDiffusion1DEnv", timesteps=100_000,
             env_step_hold=1),
    # the cpu model on 67 tokens of 3 nodes (0.75 s a step here at horizon 6: the transport's 20
    # tokens take 0.25 s), windows of 6 latent steps (0.12 s, past the points' horizon), 2,500 steps
    train_presets={"rd-cpu": dict(base="cpu", steps=2_000, continuation_steps=500, horizon=6, warmup_steps=300)},
)
PROBLEM = REACTION_DIFFUSION1D  # what the registry (pdejepa.problem.PACKAGES) reads
