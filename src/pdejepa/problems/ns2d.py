"""PDE Control Gym's 2D Navier-Stokes lid-driven cavity (the paper's problem)."""

from pdejepa.problems import Problem

# The corpus's eight action families (docs/data.md says why these eight).
FAMILIES = (
    "constant", "ramp", "piecewise_constant", "bang_bang",
    "smooth_random", "pulses", "periodic", "random_walk",
)

NS2D = Problem(
    name="ns2d",
    summary="2D Navier-Stokes lid-driven cavity (the Gym's NavierStokes2D, 21x21 grid, Re = 10)",
    state_shape=(21, 21, 2), channels=("u", "v"),
    dt=1e-3, n_steps=199,  # T = 0.2: frames 0..199
    hold=2, stride=2,  # the paper's controller acts every 2 native steps; one latent step is 2 steps
    action_low=0.0, action_high=4.0, a_ref=2.0,  # the lid speed; the Gym's reward centres it on 2
    field_scale=2.5, patch=3,
    default_target="linear",
    plant="pdejepa.envs.ns2d_plant",
    families=FAMILIES,
    init_kinds=("zero", "random_constant", "near_target"),
)
