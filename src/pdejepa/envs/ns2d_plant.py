"""The cavity's plant: the exact solver, the Gym's seeded initial conditions, its targets and reward."""

from __future__ import annotations

import numpy as np
import torch

from pdejepa import metrics
from pdejepa.envs.initial_conditions import gym_initial_conditions
from pdejepa.envs.ns2d import DEFAULT_CONFIG, NSConfig, NSState, require_finite_frames, solver
from pdejepa.envs.targets import Target, load_target, target_from_actions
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
        """linear, A, B, C, random:K, a .npy schedule, or ``constant:X`` (the field held at lid speed X)."""
        if spec.startswith("constant:"):
            try:
                value = float(spec.split(":", 1)[1])
            except ValueError:
                raise ValueError(f"bad target {spec!r}: constant:X needs a lid speed X in [0, 4], e.g. constant:2.5") \
                    from None
            return target_from_actions(np.full(self.config.n_steps, value), name=spec, cfg=self.config)
        return load_target(spec, self.config)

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
