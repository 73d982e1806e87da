"""The transport PDE's optimal open-loop schedule: Adam on the 50 boundary values through the
exact differentiable step map, maximising each episode's Gym reward from its true u0.

The reward jumps at the terminal norm limit (the bonus 300 - sum|U| - ||u_T|| needs ||u_T|| <
20), so the search starts inside it, from backstepping's own closed-loop schedule, and keeps
each episode's best schedule seen (never worse than that start). The plant is deterministic
and known, so no controller can beat the true optimum from that u0; this one is a lower bound
on it, as good as the optimiser. A privileged baseline: it reads the true initial state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from pdejepa.problems.transport1d import solver as tp
from pdejepa.problems.controller import PrivilegedController
from pdejepa.problems.transport1d import TRANSPORT1D


@dataclass(frozen=True)
class TransportOptimalConfig:
    """Adam on the boundary values, clamped to [-20, 20] after every step, cosine-decayed lr."""

    iterations: int = 1000  # chosen on seeds 100..104: 100 / 300 / 1000 iterations at lr 0.2 gained
    lr: float = 0.5  # 3.3 / 5.4 / 11.8 reward over backstepping's schedule, lr 0.5 at 1000 12.9

    def __post_init__(self) -> None:
        if self.iterations < 1 or not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"the optimiser needs iterations >= 1 and a finite lr > 0, got {self}")


def optimise_schedule(u0: np.ndarray, config: TransportOptimalConfig = TransportOptimalConfig(),
                      cfg: tp.TransportConfig = tp.DEFAULT_CONFIG) -> tuple[np.ndarray, np.ndarray]:
    """(actions (B, 50), Gym reward (B,)) of the best schedule found for each u0 (B, nx)."""
    start = tp.rollout(np.asarray(u0, dtype=np.float64), tp.backstepping_policy(cfg), cfg)
    a = torch.tensor(start.actions, dtype=torch.float64, requires_grad=True)
    best, best_reward = start.actions.copy(), start.returns.copy()
    u = torch.as_tensor(np.asarray(u0, dtype=np.float64))
    opt = torch.optim.Adam([a], lr=config.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, config.iterations)
    def keep_better(returns: torch.Tensor) -> None:
        got = returns.detach().numpy()
        better = got > best_reward
        best[better], best_reward[better] = a.detach().numpy()[better], got[better]

    for _ in range(config.iterations):
        opt.zero_grad()
        returns = tp.rollout(u, a, cfg).returns
        keep_better(returns)
        (-returns.sum()).backward()
        opt.step()
        sched.step()
        with torch.no_grad():
            a.clamp_(TRANSPORT1D.action_low, TRANSPORT1D.action_high)
    with torch.no_grad():
        keep_better(tp.rollout(u, a, cfg).returns)
    return best, best_reward


class TransportOptimal(PrivilegedController):
    """Plays the optimised schedule of each episode's true u0 (found at its first step)."""

    name = "optimal"
    problem = TRANSPORT1D
    stride = TRANSPORT1D.hold

    def __init__(self, config: TransportOptimalConfig = TransportOptimalConfig()) -> None:
        self.config = config

    def observe_state(self, state, t):
        self.state = state

    def act(self, measurement, t, mask=None):
        if t == 0:  # in act, so that the evaluation's planning time counts the optimisation
            self.schedule, self.expected = optimise_schedule(self.state, self.config)
        return self.schedule[:, t]
