"""PDE Control Gym's 2D Navier-Stokes lid-driven cavity (the paper's problem), and its observables.

Each observable maps fields (..., ny, nx, 2) to (...) and works unchanged on NumPy arrays and
torch tensors (only operators and ``.sum``/``.mean`` with ``axis``). Adding one is a function
and a line in ``OBSERVABLES``.
"""

from pdejepa.problems.ns2d.points import POINTS
from pdejepa.problems.ns2d.reward import LAMBDA_A, kinetic_energy  # k(U), the paper's eq. (ke): the metric itself
from pdejepa.problem import OptimalSpec, Problem, Quickstart, QuickstartRow, RLEnv, lazy

# The corpus's eight action families (docs/data.md says why these eight).
FAMILIES = (
    "constant", "ramp", "piecewise_constant", "bang_bang",
    "smooth_random", "pulses", "periodic", "random_walk",
)

def enstrophy(fields, spacing: float = 0.05):
    """Mean of omega^2 / 2 over interior cells, omega = dv/dx - du/dy by central differences
    (``spacing`` is the grid step, 1/(n-1) on the unit square)."""
    u, v = fields[..., 0], fields[..., 1]
    dv_dx = (v[..., 1:-1, 2:] - v[..., 1:-1, :-2]) / (2 * spacing)
    du_dy = (u[..., 2:, 1:-1] - u[..., :-2, 1:-1]) / (2 * spacing)
    return ((dv_dx - du_dy) ** 2).mean(axis=(-2, -1)) / 2


def upper_mean_u(fields):
    """Mean horizontal velocity over the upper half of the cavity (rows ny//2.., the lid side)."""
    ny = fields.shape[-3]
    return fields[..., ny // 2:, :, 0].mean(axis=(-2, -1))


def centre_u(fields):
    """Horizontal velocity at the cavity's centre point (row ny//2, column nx//2)."""
    return fields[..., fields.shape[-3] // 2, fields.shape[-2] // 2, 0]


def centre_v(fields):
    """Vertical velocity at the cavity's centre point."""
    return fields[..., fields.shape[-3] // 2, fields.shape[-2] // 2, 1]


OBSERVABLES = {
    "ke": kinetic_energy,
    "enstrophy": enstrophy,
    "upper-u": upper_mean_u,  # a region's mean
    "centre-u": centre_u,  # a velocity at a point
    "centre-v": centre_v,
}

# The corpus presets (DataConfig settings): the paper's mix of initial conditions, the named
# targets excluded from the training schedules.
_CORPUS = dict(init_weights={"zero": 0.2, "random_constant": 0.5, "near_target": 0.3},
               exclusion_targets=("linear", "A", "B", "C"))
CORPUS = {
    # the paper's corpus: 6,930 trajectories, 6,306 train / 624 validation
    "paper": dict(n_trajectories=6930, n_val=624, **_CORPUS),
    # the same mix at about 1/7 of the size, for CPU work
    "small": dict(n_trajectories=1000, n_val=80, **_CORPUS),
    # a handful, several chunks and branch groups, for tests (about a second to generate)
    "tiny": dict(n_trajectories=14, n_val=2, branch_fraction=0.5, branches_per_parent=2, chunk_size=6, **_CORPUS),
}


# The paper's table of clean linear-reference results (ten matched episodes): reward, its 95% CI,
# late field RMSE.
QUICKSTART = Quickstart(
    seeds="0-9", target="linear", checkpoint="cpu",
    rows=(QuickstartRow("replay", "target replay (oracle)", reference=(-18.192, 1.367, 0.00390)),
          QuickstartRow("constant-2.5", "constant 2.5", reference=(-10.877, 1.410, 0.05441)),
          QuickstartRow("latent-tracking", "latent-L2 MPPI (1, 0)", reference=(-22.011, 1.371, 0.02057)),
          QuickstartRow("ke-tracking", "KE-probe MPPI (100, 0.05)", reference=(-21.228, 2.005, 0.01109))),
    columns=(("native_reward", "reward", ".3f"), ("late_field_rmse", "late RMSE", ".5f")),
    reference_name="paper", reference_ci=True,
    solver="icem",  # as good or better than the paper's sampler here at a quarter of its time: docs/planning.md
)


NS2D = Problem(
    name="ns2d",
    summary="2D Navier-Stokes lid-driven cavity (the Gym's NavierStokes2D, 21x21 grid, Re = 10)",
    state_shape=(21, 21, 2), channels=("u", "v"),
    dt=1e-3, n_steps=199,  # T = 0.2: frames 0..199
    hold=2, stride=2,  # the paper's controller acts every 2 native steps; one latent step is 2 steps
    action_low=0.0, action_high=4.0, a_ref=2.0,  # the lid speed; the Gym's reward centres it on 2
    field_scale=2.5, patch=3,
    targets=("linear", "A", "B", "C"),
    target_forms="random:K (the unseen pulse family), constant:X (the state the lid holds at X) or a .npy "
                 "schedule of 199 lid speeds",
    goal_family="random:",
    regulation_target="constant:2.5",  # the field the lid holds at 2.5 (the paper's k* = 0.232)
    plant=lazy(f"{__name__}.plant"),
    families=FAMILIES,
    init_kinds=("zero", "random_constant", "near_target"),
    observables=OBSERVABLES,
    tracked="ke", tracked_label="kinetic energy", action_label="lid speed a",
    skip_frames=10,  # as the paper's figure: the initial transient is off scale
    corpus=CORPUS,
    tracked_key="kinetic_energy",  # the name results have always given it
    points=POINTS,
    baselines=("constant-2.5", "constant-2.0", "replay", "true-mppi", "optimal"),
    optimal=OptimalSpec(iterations=100, lr=0.1, init=2.5),
    reward_action_weight=LAMBDA_A,
    true_model_dtype="float32", true_model_chunk=10,  # 512 candidates x 10 frames per episode: chunks bound memory
    rl=RLEnv("pdejepa/NavierStokes2D-v0", "pdejepa.problems.ns2d.gym_env:NavierStokes2DEnv", timesteps=200_000,
             env_step_hold=1, rescale=True, initials=("gym-seeded", "zero")),  # the Gym's agents act every step
    quickstart=QUICKSTART,
    reproduce=lazy(f"{__name__}.reproduce", "SECTIONS"),
    schedule_audit=lazy(f"{__name__}.audit"),
)
PROBLEM = NS2D  # what the registry (pdejepa.problem.PACKAGES) reads
