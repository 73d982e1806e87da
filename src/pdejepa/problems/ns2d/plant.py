"""The cavity's plant: the exact solver, the Gym's seeded initial conditions, its targets and reward."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import torch

from pdejepa.problems.ns2d.initial_conditions import gym_initial_conditions
from pdejepa.controller import hold
from pdejepa.problems.ns2d.reward import frame_reward
from pdejepa.problems.ns2d.solver import (DEFAULT_CONFIG, NSConfig, NSState, pressure_map, require_finite_frames,
                                         rollout, solver)
from pdejepa.problems.ns2d.targets import Target, load_target, target_from_actions
from pdejepa.problems.ns2d import NS2D
from pdejepa.plant import Plant
from pdejepa.problems.ns2d import reward as ns2d_reward


SimulatorConfig = NSConfig


@dataclass(frozen=True)
class NativeRewardCost:
    """Minus the native reward of predicted native frames against the target frames (S, ny, nx, 2)
    at the same times; ``valid`` (S,) zeroes the steps past the episode end."""

    target_frames: torch.Tensor
    valid: torch.Tensor
    stride: int

    def __call__(self, frames: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        native = hold(actions.to(frames.dtype), self.stride, frames.shape[2])
        r = frame_reward(frames, self.target_frames.to(frames.dtype), native)  # (B, N, S)
        return -(r * self.valid.to(r.dtype)).sum(dim=-1)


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
        return ns2d_reward.native_reward(frames, target.fields, actions)

    def candidate_rollout(self, state: NSState, candidates, t, stride, dtype):
        b, n, h = candidates.shape
        s = NSState(*(x.to(dtype)[:, None].expand(b, n, *x.shape[1:]) for x in state))
        native = hold(candidates.to(dtype), stride, stride * h)
        frames = []
        for k in range(native.shape[-1]):
            s = self.sim.step(s, native[..., k])
            frames.append(s.fields)
        return torch.stack(frames, dim=2)

    def native_cost(self, target: Target, t, stride, horizon):
        target_fields = torch.from_numpy(np.array(target.fields))
        steps = t + 1 + torch.arange(stride * horizon)
        n_frames = target_fields.shape[0]
        return NativeRewardCost(target_fields[steps.clamp(max=n_frames - 1)], steps < n_frames, stride)

    def schedule_returns(self, state: NSState, target: Target):
        """The Gym's episode reward of held lid speeds through the differentiable solver."""
        fields0, pressure0 = state.fields.double().detach(), state.p.double().detach()
        target_fields = torch.from_numpy(np.array(target.fields[1:]))
        n_steps = target.actions.shape[0]

        def returns(held: torch.Tensor) -> torch.Tensor:
            native = hold(held, self.problem.hold, n_steps)
            frames = rollout(fields0, native, pressure0, config=self.config)[:, 1:]
            return frame_reward(frames, target_fields, native).sum(dim=-1)

        return returns

    def numerics(self):
        """The pressure map's SHA-256 (binary powers of a 441x441 matrix built with NumPy
        products, whose last bits depend on the BLAS build, the CPU's kernel and the BLAS
        threads, as they acted), the NumPy and torch versions, and torch's intra-op thread count
        (its float64 products of one- or two-row batches depend on it; call it under the threads
        the simulation runs with)."""
        h = hashlib.sha256()
        for a in pressure_map(self.config):
            h.update(np.ascontiguousarray(a).tobytes())
        return {"pressure_map_sha256": h.hexdigest(), "numpy": np.__version__, "torch": torch.__version__,
                "torch_threads": torch.get_num_threads()}

    def draw_chunk(self, cfg, chunk, lay):
        from pdejepa.problems.ns2d import corpus

        return corpus.draw_chunk(cfg, chunk, lay, self.config)

    def simulate_chunk(self, plan):
        from pdejepa.problems.ns2d import simulate

        local_parent = np.where(plan.parent >= 0, plan.parent - plan.start, -1)
        return simulate.branching_rollout(plan.fields0, plan.actions, local_parent, plan.branch_step,
                                          self.config), plan.actions


def make_plant() -> CavityPlant:
    return CavityPlant()
