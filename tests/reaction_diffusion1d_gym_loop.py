"""The reaction-diffusion PDE's oracle: PDE Control Gym's ``ReactionDiffusionPDE1D`` env.step loop,
its TunedReward1D and its examples' ``solveControl``, transcribed plainly (float32 storage, one
explicit substep at a time). Tests and benchmarks compare the exact batched map against it."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from pdejepa.problems.reaction_diffusion1d.solver import (
    DEFAULT_CONFIG,
    ReactionDiffusionConfig,
    gym_beta,
)
from pdejepa.problems.transport1d.solver import normalize_action, tuned_reward


def backstepping_control_reference(kernel: np.ndarray, u: np.ndarray, dx: float = DEFAULT_CONFIG.dx) -> float:
    """The examples' ``solveControl``: ``sum(kernel[-1][0:len(u)-1]*u[0:len(u)-1])*dx``."""
    return sum(kernel[-1][0:len(u) - 1] * u[0:len(u) - 1]) * dx


class ReferenceEpisode(NamedTuple):
    u: np.ndarray  # (nt, nx) float32 history, rows past a truncation stay zero
    actions: np.ndarray  # (K,) the boundary values U_k actually stored (after normalisation)
    rewards: np.ndarray  # (K,) float64
    terminated: bool
    truncated: bool
    time_index: int


def gym_reference_episode(
    u0: np.ndarray,
    policy: np.ndarray | Callable[[np.ndarray], float],
    cfg: ReactionDiffusionConfig = DEFAULT_CONFIG,
    normalize: bool = False,
    dtype=np.float32,
) -> ReferenceEpisode:
    """One episode of the Gym's loop: reset to ``u0``, then ``step`` until terminate/truncate.

    ``policy`` is a sequence of actions (one per control step, at least ``cfg.n_steps``) or a
    callable ``obs -> action`` (e.g. backstepping). ``dtype=np.float64`` runs the same loop
    without the Gym's float32 storage and arithmetic (to separate its rounding from our map).
    """
    Nx, dx, dt = cfg.nx - 1, cfg.dx, cfg.dt  # the Gym's nx: its rows have Nx + 1 nodes
    sample_rate = int(round(cfg.control_sample_rate / dt))  # noqa: RUF046 (the Gym's words)
    F = dt / (dx**2)
    beta = gym_beta(cfg).astype(dtype)
    u = np.zeros((cfg.nt, Nx + 1), dtype=dtype)
    u[0] = u0
    time_index = 0
    applied, rewards = [], []
    terminate = truncate = False
    k = 0
    while not terminate and not truncate:
        obs = u[time_index]
        action = policy(obs) if callable(policy) else policy[k]
        control = normalize_action(action, cfg) if normalize else action
        i = 0
        while i < sample_rate and time_index < cfg.nt - 1:
            time_index += 1
            u[time_index][1:Nx] = u[time_index - 1][1:Nx] + \
                F * (u[time_index - 1][0:Nx - 1] - 2 * u[time_index - 1][1:Nx] + u[time_index - 1][2:Nx + 1]) \
                + dt * beta[1:Nx] * u[time_index - 1][1:Nx]
            u[time_index][0] = 0
            u[time_index][-1] = control
            i += 1
        terminate = time_index >= cfg.nt - 1
        truncate = bool(np.linalg.norm(u[time_index], 2) >= cfg.max_state_value)
        applied.append(float(u[time_index][-1]))
        rewards.append(tuned_reward(u, time_index, terminate, truncate, cfg))
        k += 1
    return ReferenceEpisode(u, np.array(applied), np.array(rewards), terminate, truncate, time_index)
