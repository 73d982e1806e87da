"""What the Gym's 1D boundary-controlled plants share (the transport and reaction-diffusion
PDEs): states (B, nx) in float64 stepped by the problem's exact solver, frames (B, nx, 1), the
seeded initial draw, and the Gym's truncation on the state's norm."""

from __future__ import annotations

from types import ModuleType
from typing import ClassVar

import numpy as np

from pdejepa.plant import Plant


class Gym1DPlant(Plant):
    """A plant over ``solver_module`` (the problem's solver module: ``solver(config)``,
    ``gym_initial_states``, ``DEFAULT_CONFIG``); ``label`` names the PDE in errors."""

    solver_module: ClassVar[ModuleType]
    label: ClassVar[str]

    def __init__(self, config=None) -> None:
        config = config or self.solver_module.DEFAULT_CONFIG
        p = self.problem
        if (config.nx, 1) != p.state_shape or config.n_steps != p.n_steps:
            raise ValueError(f"the {self.label} problem is {p.state_shape} over {p.n_steps} steps; "
                             f"{config} gives ({config.nx}, 1) over {config.n_steps}")
        self.config = config
        self.sim = self.solver_module.solver(config)

    def start(self, seeds, frames=None) -> np.ndarray:
        """u0 = c with c drawn as the Gym's example draws it after np.random.seed(s), or ``frames``."""
        if frames is None:
            return self.solver_module.gym_initial_states(seeds, self.config)
        return np.array(frames, dtype=np.float64)[..., 0]

    def step(self, state, actions, k):
        return self.sim.step(state, actions, k)

    def frames(self, state) -> np.ndarray:
        return np.asarray(state)[..., None]

    def check_frames(self, frames, first_step):
        norms = np.linalg.norm(frames.reshape(frames.shape[0], frames.shape[1], -1), axis=-1)
        bad = ~(norms < self.config.max_state_value)
        if bad.any():
            step = first_step + int(np.argmax(bad.any(axis=0)))
            raise ValueError(f"the {self.label} state's norm reached {self.config.max_state_value:g} after "
                             f"step {step}, where the Gym truncates the episode")
