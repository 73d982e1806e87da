"""The controller interface of closed-loop evaluation, and the open-loop baselines.

A controller sees only its measurement of the current field (optionally corrupted, with a
pixel mask when pixels are missing) and returns one action per episode, held for ``stride``
native steps by the runner. Baselines that need the true simulator state (true-model MPPI,
optimal control) subclass :class:`PrivilegedController`: the runner hands them the state
through ``observe_state`` explicitly, so privilege is visible in the type.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from pdejepa.envs.ns2d import NSState
from pdejepa.envs.targets import ACTION_HIGH, ACTION_LOW, Target


class Controller(ABC):
    """Acts every ``stride`` native steps on a batch of episodes."""

    name: str = "controller"
    stride: int = 2

    def reset(self, target: Target, n_episodes: int) -> None:
        """Start ``n_episodes`` episodes that track ``target``."""
        self.target, self.n_episodes = target, n_episodes

    @abstractmethod
    def act(self, measurement: np.ndarray, t: int, mask: np.ndarray | None = None) -> np.ndarray:
        """Actions (B,) in [0, 4] from the measured fields (B, ny, nx, 2) at native frame ``t``;
        ``mask`` (B, ny, nx), 1 = observed, when pixels are missing."""


class PrivilegedController(Controller):
    """A baseline that also sees the true simulator state (never a learned controller)."""

    @abstractmethod
    def observe_state(self, state: NSState, t: int) -> None:
        """The true state (velocity and pressure) at native frame ``t``, before ``act``."""


class ConstantController(Controller):
    def __init__(self, value: float) -> None:
        if not ACTION_LOW <= value <= ACTION_HIGH:
            raise ValueError(f"constant action must be in [{ACTION_LOW}, {ACTION_HIGH}], got {value}")
        self.value = value
        self.name = f"constant-{value:g}"

    def act(self, measurement, t, mask=None):
        return np.full(self.n_episodes, self.value)


class ReplayController(Controller):
    """The oracle: the target's own generating schedule, one action per native step."""

    name = "replay"
    stride = 1

    def act(self, measurement, t, mask=None):
        return np.full(self.n_episodes, self.target.actions[t])
