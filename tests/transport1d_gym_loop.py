"""The transport PDE's oracle: PDE Control Gym's ``TransportPDE1D`` env.step loop, its
TunedReward1D and its examples' backstepping control, transcribed plainly (float32 storage, one
upwind substep at a time). Tests and benchmarks compare the exact batched map against it."""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np

from pdejepa.problems.transport1d.solver import DEFAULT_CONFIG, TransportConfig, gym_beta, normalize_action, tuned_reward


def backstepping_control_reference(kernel: np.ndarray, u: np.ndarray) -> float:
    """The examples' ``solveControl``: sum_i kernel[i] u[i] over len(u) = nx terms, times 1e-2.

    With the notebook's 101-point kernel only its first 100 entries are used.
    """
    res = 0
    for i in range(len(u)):
        res += kernel[i] * u[i]
    return res * 1e-2



class ReferenceEpisode(NamedTuple):
    u: np.ndarray  # (nt, nx) float32 history, rows past a truncation stay zero
    actions: np.ndarray  # (K,) the boundary values U_k actually applied (after normalisation)
    rewards: np.ndarray  # (K,) float64
    terminated: bool
    truncated: bool
    time_index: int


def gym_reference_episode(
    u0: np.ndarray,
    policy: np.ndarray | Callable[[np.ndarray], float],
    cfg: TransportConfig = DEFAULT_CONFIG,
    normalize: bool = False,
    dtype=np.float32,
) -> ReferenceEpisode:
    """One episode of the Gym's loop: reset to ``u0``, then ``step`` until terminate/truncate.

    ``policy`` is a sequence of actions (one per control step, at least ``cfg.n_steps``) or a
    callable ``obs -> action`` (e.g. backstepping). ``dtype=np.float64`` runs the same loop
    without the Gym's float32 storage (used to separate its rounding from our map).
    """
    nx, dx, dt = cfg.nx, cfg.dx, cfg.dt
    beta = gym_beta(cfg)
    if dtype != np.float32:
        beta = beta.astype(dtype)
    u = np.zeros((cfg.nt, nx), dtype=dtype)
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
        while i < cfg.n_substeps and time_index < cfg.nt - 1:
            time_index += 1
            u[time_index][-1] = control
            u[time_index][0 : nx - 1] = u[time_index - 1][0 : nx - 1] + dt * (
                (u[time_index - 1][1:nx] - u[time_index - 1][0 : nx - 1]) / dx
                + (u[time_index - 1][0] * beta)[0 : nx - 1]
            )
            i += 1
        terminate = time_index >= cfg.nt - 1
        truncate = bool(np.linalg.norm(u[time_index], 2) >= cfg.max_state_value)
        applied.append(float(u[time_index][-1]))
        rewards.append(tuned_reward(u, time_index, terminate, truncate, cfg))
        k += 1
    return ReferenceEpisode(u, np.array(applied), np.array(rewards), terminate, truncate, time_index)
