"""The controller interface of closed-loop evaluation (every problem's controllers implement it).

A controller acts on one problem (``problem``). It sees only its measurement of the current
state (optionally corrupted, with a mask when points are missing) and returns one action per
episode, held for ``stride`` native steps by the runner. Baselines that need the true simulator
state (true-model MPPI, optimal control) subclass :class:`PrivilegedController`: the runner hands
them the state through ``observe_state`` explicitly, so privilege is visible in the type.
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod

import numpy as np
import torch

from pdejepa.problem import Problem
from pdejepa.target import Target


class Controller(ABC):
    """Acts every ``stride`` native steps on a batch of episodes of ``problem``."""

    name: str = "controller"
    problem: Problem
    stride: int
    n_episodes: int | None = None  # set by reset

    def __init_subclass__(cls, **kwargs) -> None:
        """Every controller's ``act`` refuses to run before ``reset`` (an API caller's slip) with a
        message, rather than failing on an attribute that reset sets."""
        super().__init_subclass__(**kwargs)
        act = cls.__dict__.get("act")
        if act is None or getattr(act, "__isabstractmethod__", False):
            return

        @functools.wraps(act)
        def act_after_reset(self, measurement, t, mask=None):
            if self.n_episodes is None:
                raise RuntimeError(f"{type(self).__name__}: call reset(target, n_episodes) before act()")
            return act(self, measurement, t, mask)

        cls.act = act_after_reset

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


def hold(actions: torch.Tensor, stride: int, n_steps: int) -> torch.Tensor:
    """Native actions (..., n_steps) from held actions (..., n_control), each repeated ``stride`` times."""
    return actions.repeat_interleave(stride, dim=-1)[..., :n_steps]
