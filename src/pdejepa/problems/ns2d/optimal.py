"""Optimal control: projected-gradient optimisation of the whole held-action schedule through
the differentiable simulator. The bound no controller with the same action hold can beat, used
as the reference every result's regret is measured to."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from pdejepa.problems.ns2d.solver import NSState, rollout
from pdejepa.problems.target import Target
from pdejepa.problems.controller import PrivilegedController
from pdejepa.problems.controller import hold
from pdejepa.problems.ns2d.reward import frame_reward
from pdejepa.problems.ns2d import NS2D


@dataclass(frozen=True)
class OptimalConfig:
    """Adam on the held actions, projected onto [0, 4] after every step, cosine-decayed lr."""

    iterations: int = 100
    lr: float = 0.1
    init: float = 2.5
    stride: int = NS2D.hold

    def __post_init__(self) -> None:
        # zero iterations would return the initial schedule labelled "optimal"
        if self.iterations < 1 or self.stride < 1:
            raise ValueError(f"the optimiser needs iterations >= 1 and stride >= 1, got {self}")
        if not (math.isfinite(self.lr) and self.lr > 0 and NS2D.action_low <= self.init <= NS2D.action_high):
            raise ValueError(f"the optimiser needs a finite lr > 0 and init in [{NS2D.action_low}, {NS2D.action_high}], got {self}")


def optimise_schedule(fields0: torch.Tensor, pressure0: torch.Tensor, target: Target,
                      config: OptimalConfig = OptimalConfig()) -> tuple[np.ndarray, np.ndarray]:
    """(held actions (B, n_control), native reward (B,)) maximising each episode's native
    reward from its true initial state (fields (B, ny, nx, 2), pressure (B, ny, nx)), float64."""
    n_steps = target.actions.shape[0]
    n_control = math.ceil(n_steps / config.stride)
    fields0, pressure0 = fields0.double().detach(), pressure0.double().detach()
    target_fields = torch.from_numpy(np.array(target.fields[1:]))
    a = torch.full((fields0.shape[0], n_control), config.init, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([a], lr=config.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, config.iterations)

    def rewards(held):
        native = hold(held, config.stride, n_steps)
        frames = rollout(fields0, native, pressure0)[:, 1:]
        return frame_reward(frames, target_fields, native).sum(dim=-1)

    for _ in range(config.iterations):
        opt.zero_grad()
        (-rewards(a).sum()).backward()
        opt.step()
        sched.step()
        with torch.no_grad():
            a.clamp_(NS2D.action_low, NS2D.action_high)
    with torch.no_grad():
        return a.detach().numpy().copy(), rewards(a).numpy()


class OptimalController(PrivilegedController):
    """Replays the optimised schedule computed from the true initial state at t = 0 (the
    simulator is deterministic, so open loop is closed loop)."""

    name = "optimal"
    problem = NS2D  # the cavity's baseline: it differentiates through the cavity's solver

    def __init__(self, config: OptimalConfig = OptimalConfig()) -> None:
        self.config = config
        self.stride = config.stride

    def observe_state(self, state: NSState, t: int) -> None:
        if t == 0:
            self.schedule, _ = optimise_schedule(
                state.fields, state.p, self.target, self.config)

    def act(self, measurement, t, mask=None):
        return self.schedule[:, t // self.stride]
