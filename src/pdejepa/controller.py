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


def check_target(target: Target, problem: Problem) -> None:
    """Refuse a target of another problem (its frames of another shape, or over more steps than an
    episode has; fewer is a shortened episode) or one that is no target (not one frame more than
    actions, a non-finite value): stepped past its episode the plant would fail deep inside, or
    never return, and a NaN goal plans NaN actions."""
    frames, steps = target.fields.shape[1:], target.actions.shape[0]
    if frames != problem.state_shape or steps > problem.n_steps:
        raise ValueError(f"target {target.name!r} is not a {problem.name} goal: its frames are {frames} over {steps} "
                         f"steps, {problem.name}'s {problem.state_shape} over at most {problem.n_steps}")
    if target.actions.ndim != 1 or target.fields.shape[0] != steps + 1 or steps < 1:
        raise ValueError(f"target {target.name!r} holds {target.fields.shape[0]} frames for {steps} actions: a target "
                         "is T >= 1 actions (T,) and the T + 1 frames (T+1, *state_shape) they reach")
    if not (np.isfinite(target.fields).all() and np.isfinite(target.actions).all()):
        raise ValueError(f"target {target.name!r} holds non-finite frames or actions")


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
            steps = self.target.actions.shape[0]
            if isinstance(t, (bool, np.bool_)) or not isinstance(t, (int, np.integer)) or not 0 <= t < steps:
                raise ValueError(f"{type(self).__name__}.act: t is the native step, an integer in 0..{steps - 1}, "
                                 f"got {t!r}")
            if isinstance(measurement, torch.Tensor):  # (one of a caller's autograd graph: read its values)
                measurement = measurement.detach().cpu().numpy()
            measurement = np.asarray(measurement)
            want = (self.n_episodes, *self.problem.state_shape)
            if measurement.shape != want or measurement.dtype.kind not in "iuf":
                raise ValueError(f"{type(self).__name__}.act: the measurement must be real numbers of shape "
                                 f"(n_episodes, *state_shape) = {want} (reset's {self.n_episodes} episodes), got "
                                 f"{measurement.dtype} of shape {measurement.shape}")
            if mask is not None and np.shape(mask) != want[:-1]:
                raise ValueError(f"{type(self).__name__}.act: the mask must be (n_episodes, *grid) = {want[:-1]}, "
                                 f"got {np.shape(mask)}")
            return act(self, measurement, t, mask)

        cls.act = act_after_reset

    def reset(self, target: Target, n_episodes: int) -> None:
        """Start ``n_episodes`` episodes that track ``target``."""
        check_target(target, self.problem)
        if isinstance(n_episodes, bool) or not isinstance(n_episodes, (int, np.integer)) or n_episodes < 1:
            raise ValueError(f"n_episodes must be an integer >= 1, got {n_episodes!r}")
        self.target, self.n_episodes = target, int(n_episodes)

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
