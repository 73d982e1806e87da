"""The open-loop baselines every problem has: a constant action, the target's replay, and a
recording's playback (the interface: :mod:`pdejepa.controller`)."""

from __future__ import annotations

import numpy as np

from pdejepa.controller import Controller, PrivilegedController
from pdejepa.problem import Problem

__all__ = ["ConstantController", "Controller", "PrivilegedController", "RecordedController", "ReplayController"]


class ConstantController(Controller):
    def __init__(self, value: float, problem: Problem) -> None:
        if not problem.action_low <= value <= problem.action_high:
            raise ValueError(f"constant action must be in [{problem.action_low:g}, {problem.action_high:g}] "
                             f"for {problem.name}, got {value!r}")
        self.value, self.problem, self.stride = value, problem, problem.hold
        short = f"{value:g}"
        self.name = f"constant-{short if float(short) == value else repr(value)}"  # the value it plays, exactly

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
