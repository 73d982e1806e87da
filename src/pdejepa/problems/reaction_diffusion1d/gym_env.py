"""``pdejepa/ReactionDiffusion1D-v0``: PDE Control Gym's 1D reaction-diffusion PDE as a gymnasium env.

The transport PDE's env (:class:`pdejepa.problems.transport1d.gym_env.Transport1DEnv`) is the Gym's
1D boundary-control env in general: its reset, input checks, normalisation and TunedReward1D
bookkeeping apply as they are; this one steps the reaction-diffusion map instead (one 1-ms control
step = 100 Gym substeps per ``step``), ending the 1 s episode after 1,000 steps and truncating at
``||u|| >= 1e10``.
"""

from __future__ import annotations

from pdejepa.problems.reaction_diffusion1d import solver as rd
from pdejepa.problems.reaction_diffusion1d.solver import (
    DEFAULT_CONFIG,
    ReactionDiffusionConfig,
)
from pdejepa.problems.transport1d.gym_env import Transport1DEnv


class ReactionDiffusion1DEnv(Transport1DEnv):
    """Boundary control of u_t = u_xx + lambda(x) u, u(0, t) = 0, u(1, t) = U (PDE Control Gym's
    ``ReactionDiffusionPDE1D`` with full sensing and Dirichlet control, as its example configures it).

    Observation: the state u(x) on the Gym's 201 nodes, float32 ``Box(-1e10, 1e10, (201,))``.
    Action: by default (``normalize=True``) the Gym's normalised a in ``Box(-1, 1, (1,))``, U = 20 a;
    with ``normalize=False`` the raw boundary value U in ``Box(-20, 20, (1,))``. An action outside
    the box is clipped and flagged in ``info["action_clipped"]``; a NaN or infinite one, or one of
    the wrong size, raises ``ValueError``. ``reset(seed=s)`` gives ``rd.gym_initial_state(s)`` (the
    example's state after ``np.random.seed(s)``) without touching NumPy's global generator.
    """

    def __init__(self, normalize: bool = True, config: ReactionDiffusionConfig = DEFAULT_CONFIG) -> None:
        super().__init__(normalize, config)
        self._sim = rd.solver(config)
