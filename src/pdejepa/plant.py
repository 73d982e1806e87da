"""The simulator side of a problem: what evaluation, data generation and ``simulate`` run.

A plant steps a batch of episodes exactly, in float64, one native step at a time; its state is
its own (the cavity's carries the pressure warm start), and only :meth:`frames` leaves it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from pdejepa.problem import Problem


class Plant(ABC):
    problem: Problem
    config: object  # the simulator's config dataclass (stored beside every corpus), of type
    # ``SimulatorConfig``, which the plant's module names for the corpus reader

    @abstractmethod
    def start(self, seeds, frames: np.ndarray | None = None):
        """The state of episodes ``seeds`` at frame 0: the benchmark's seeded draw, or the given
        ``frames`` (B, *state_shape) (with the problem's neutral hidden state, e.g. zero pressure)."""

    @abstractmethod
    def step(self, state, actions: np.ndarray, k: int):
        """The state after native step ``k`` under ``actions`` (B,) float64 (already checked)."""

    @abstractmethod
    def frames(self, state) -> np.ndarray:
        """The observable frames (B, *state_shape) float64 of ``state``."""

    @abstractmethod
    def check_frames(self, frames: np.ndarray, first_step: int) -> None:
        """Raise a ValueError naming the step when frames (B, n, *state_shape) blew up."""

    @abstractmethod
    def target(self, spec: str):
        """A :class:`pdejepa.problems.ns2d.targets.Target` by name (or file) of this problem's goals."""

    @abstractmethod
    def native_returns(self, frames: np.ndarray, target, actions: np.ndarray) -> np.ndarray:
        """The benchmark's episode return (B,) of frames (B, T+1, ...) under actions (B, T)."""

    # ------------------------------------------------------------------ true-model MPPI
    def take(self, state, episodes: slice):
        """The state of some of the batch's episodes."""
        return type(state)(*(x[episodes] for x in state)) if isinstance(state, tuple) else state[episodes]

    def candidate_rollout(self, state, candidates, t: int, stride: int, dtype):
        """Frames (B, N, stride * H, *state_shape) after every native step of each candidate action
        sequence (B, N, H), each value held ``stride`` native steps, from ``state`` at native step ``t``."""
        raise NotImplementedError(f"{self.problem.name}'s plant rolls out no candidates")

    def native_cost(self, target, t: int, stride: int, horizon: int):
        """The planner's cost (frames, actions) -> (B, N): minus the native reward of the held native
        steps after native step ``t`` (for a problem whose true-model MPPI plans its reward)."""
        raise NotImplementedError(f"{self.problem.name}'s plant has no native cost of candidates")

    # ------------------------------------------------------------------ the optimal schedule
    def schedule_returns(self, state, target):
        """A differentiable map from held actions (B, n_control) float64 to the episodes' native
        returns (B,) from the true initial ``state``: what :mod:`pdejepa.eval.optimal` ascends."""
        raise NotImplementedError(f"{self.problem.name}'s plant has no differentiable return")

    def start_schedule(self, state, target) -> tuple[np.ndarray, np.ndarray]:
        """(held actions (B, n_control), their returns (B,)): where the optimiser starts when the
        problem's ``OptimalSpec`` has no constant ``init``."""
        raise NotImplementedError(f"{self.problem.name}'s plant has no start schedule")

    # ------------------------------------------------------------------ the corpus
    @abstractmethod
    def numerics(self) -> dict:
        """What must be equal for two processes to simulate a corpus bit for bit (data/numerics.py)."""

    @abstractmethod
    def draw_chunk(self, cfg, chunk: int, lay):
        """Chunk ``chunk``'s :class:`pdejepa.data.plan.ChunkPlan` (no simulation), from the
        random stream (cfg.seed, chunk) alone."""

    @abstractmethod
    def simulate_chunk(self, plan) -> tuple[np.ndarray, np.ndarray]:
        """(frames (n, T+1, *state_shape) float32, executed actions (n, T)) of a chunk's plan,
        each branch sharing its parent's first ``branch_step`` frames bit for bit."""
