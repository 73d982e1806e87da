"""The cavity's plant: the exact solver, the Gym's seeded initial conditions, its targets and reward."""

from __future__ import annotations

import numpy as np
import torch

from pdejepa import metrics
from pdejepa.envs.initial_conditions import gym_initial_conditions
from pdejepa.envs.ns2d import DEFAULT_CONFIG, NSConfig, NSState, require_finite_frames, solver
from pdejepa.envs.targets import Target, load_target
from pdejepa.problems.ns2d import NS2D
from pdejepa.problems.plant import Plant


SimulatorConfig = NSConfig


class CavityPlant(Plant):
    problem = NS2D

    def __init__(self, config: NSConfig = DEFAULT_CONFIG) -> None:
        self.config = config
        self.sim = solver(config)

    def start(self, seeds, frames=None) -> NSState:
        """The Gym's seeded (u0, v0, p0) constants, or ``frames`` with zero pressure."""
        if frames is None:
            frames, pressure = gym_initial_conditions(seeds)
        else:
            pressure = np.zeros(frames.shape[:-1])
        return self.sim.initial_state(torch.from_numpy(np.array(frames, dtype=np.float64)),
                                      torch.from_numpy(np.array(pressure, dtype=np.float64)))

    def step(self, state: NSState, actions, k):
        return self.sim.step(state, torch.from_numpy(actions))

    def frames(self, state: NSState) -> np.ndarray:
        return state.fields.numpy()

    def check_frames(self, frames, first_step):
        require_finite_frames(frames, first_step=first_step)

    def target(self, spec: str) -> Target:
        return load_target(spec)

    def native_returns(self, frames, target, actions):
        return metrics.native_reward(frames, target.fields, actions)

    def numerics(self):
        from pdejepa.data import numerics

        return numerics.fingerprint(self.config)

    def draw_chunk(self, cfg, chunk, lay):
        from pdejepa.data import plan

        return plan.draw_chunk(cfg, chunk, lay, self.config)

    def simulate_chunk(self, plan):
        from pdejepa.data import simulate

        local_parent = np.where(plan.parent >= 0, plan.parent - plan.start, -1)
        return simulate.branching_rollout(plan.fields0, plan.actions, local_parent, plan.branch_step,
                                          self.config), plan.actions


def make_plant() -> CavityPlant:
    return CavityPlant()
