"""The controller interface of closed-loop evaluation, and the open-loop baselines.

A controller acts on one problem (``problem``). It sees only its measurement of the current
state (optionally corrupted, with a mask when points are missing) and returns one action per
episode, held for ``stride`` native steps by the runner. Baselines that need the true simulator state (true-model MPPI,
optimal control) subclass :class:`PrivilegedController`: the runner hands them the state
through ``observe_state`` explicitly, so privilege is visible in the type.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from pdejepa.envs.targets import Target
from pdejepa.problems import Problem


class Controller(ABC):
    """Acts every ``stride`` native steps on a batch of episodes of ``problem``."""

    name: str = "controller"
    problem: Problem
    stride: int

    def reset(self, target: Target, n_episodes: int) -> None:
        """Start ``n_episodes`` episodes that track ``target``."""
        self.target, self.n_episodes = target, n_episodes

    @abstractmethod
    def act(self, measurement: np.ndarray, t: int, mask: np.ndarray | None = None) -> np.ndarray:
        """Actions (B,) in the problem's box from the measured frames (B, *grid, C) at native
        frame ``t``; ``mask`` (B, *grid), 1 = observed, when points are missing."""


class PrivilegedController(Controller):
    """A baseline that also sees the true simulator state (never a learned controller)."""

    @abstractmethod
    def observe_state(self, state, t: int) -> None:
        """The plant's true state (the cavity's: velocity and pressure) at native frame ``t``, before ``act``."""


class ConstantController(Controller):
    def __init__(self, value: float, problem: Problem) -> None:
        if not problem.action_low <= value <= problem.action_high:
            raise ValueError(f"constant action must be in [{problem.action_low:g}, {problem.action_high:g}] "
                             f"for {problem.name}, got {value}")
        self.value, self.problem, self.stride = value, problem, problem.hold
        self.name = f"constant-{value:g}"

    def act(self, measurement, t, mask=None):
        return np.full(self.n_episodes, self.value)


class ReplayController(Controller):
    """The oracle: the target's own generating schedule, one action per native step."""

    name = "replay"
    stride = 1

    def __init__(self, problem: Problem) -> None:
        self.problem = problem

    def act(self, measurement, t, mask=None):
        return np.full(self.n_episodes, self.target.actions[t])


class RecordedController(Controller):
    """Plays back recorded actions (B, T), one per native step: re-simulates the episodes of a
    results.json through the plant (its fields are not stored, only its actions)."""

    name = "recorded"
    stride = 1

    def __init__(self, actions: np.ndarray, problem: Problem) -> None:
        self.actions, self.problem = np.asarray(actions, dtype=np.float64), problem

    def act(self, measurement, t, mask=None):
        return self.actions[:, t]
