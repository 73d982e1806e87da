"""True-model MPPI: the same planner with the exact simulator as its model and the native
reward as its cost, started from the true state. What a perfect world model would reach
with this planner."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from pdejepa.problems.ns2d.solver import NSState, solver
from pdejepa.problems.controller import PrivilegedController
from pdejepa.problems.controller import hold
from pdejepa.problems.ns2d.reward import frame_reward
from pdejepa.plan.mppi import MPPIConfig, initial_plan, solve
from pdejepa.problems.ns2d import NS2D


def simulator_rollout(state: NSState, stride: int, dtype: torch.dtype):
    """Rollout callable for MPPI: candidates (B, N, H) held ``stride`` native steps each from
    ``state`` (B, ...) -> frames (B, N, stride * H, ny, nx, 2)."""
    sim = solver()

    def run(candidates: torch.Tensor) -> torch.Tensor:
        b, n, h = candidates.shape
        s = NSState(*(x.to(dtype)[:, None].expand(b, n, *x.shape[1:]) for x in state))
        native = hold(candidates.to(dtype), stride, stride * h)
        frames = []
        for k in range(native.shape[-1]):
            s = sim.step(s, native[..., k])
            frames.append(s.fields)
        return torch.stack(frames, dim=2)

    return run


@dataclass(frozen=True)
class NativeRewardCost:
    """Minus the native reward of the predicted native frames against the target frames
    (S, ny, nx, 2) at the same times; ``valid`` (S,) zeroes the steps past the episode end."""

    target_frames: torch.Tensor
    valid: torch.Tensor
    stride: int

    def __call__(self, frames: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        native = hold(actions.to(frames.dtype), self.stride, frames.shape[2])
        r = frame_reward(frames, self.target_frames.to(frames.dtype), native)  # (B, N, S)
        return -(r * self.valid.to(r.dtype)).sum(dim=-1)


class TrueModelMPPI(PrivilegedController):
    """MPPI planning on the exact simulator; episodes are planned in chunks of ``chunk`` to
    bound memory (512 candidates x 10 frames each)."""

    name = "true-mppi"
    problem = NS2D  # the cavity's baseline: it plans on the cavity's solver

    def __init__(self, config: MPPIConfig = MPPIConfig(), seed: int = 0, stride: int = NS2D.hold,
                 dtype: torch.dtype = torch.float32, chunk: int = 10) -> None:
        self.config, self.seed, self.stride, self.dtype, self.chunk = config.within(NS2D), seed, stride, dtype, chunk

    def reset(self, target, n_episodes):
        super().reset(target, n_episodes)
        self.generator = torch.Generator().manual_seed(self.seed)
        self.plan = initial_plan(n_episodes, self.config, dtype=torch.float32)
        self.target_fields = torch.from_numpy(np.array(target.fields))

    def observe_state(self, state: NSState, t: int) -> None:
        self.state = state

    def act(self, measurement, t, mask=None):
        n_frames = self.target_fields.shape[0]
        steps = t + 1 + torch.arange(self.stride * self.config.horizon)
        cost = NativeRewardCost(self.target_fields[steps.clamp(max=n_frames - 1)], steps < n_frames, self.stride)
        actions = []
        for lo in range(0, self.n_episodes, self.chunk):
            sl = slice(lo, lo + self.chunk)
            chunk_state = NSState(*(x[sl] for x in self.state))
            result = solve(simulator_rollout(chunk_state, self.stride, self.dtype), cost, self.plan[sl],
                           self.config, self.generator)
            self.plan[sl] = result.warm_start
            actions.append(result.action)
        return torch.cat(actions).double().numpy()
