"""The cavity's benchmark objective: the Gym's reward and kinetic energy (one definition, used by
the plant, the gymnasium env, the KE observable and the privileged baselines).

``kinetic_energy`` and ``frame_reward`` use only operators and ``.sum(axis=...)``, so they work
unchanged on torch tensors (the planner's observable, the privileged baselines' cost).
"""

from __future__ import annotations

import numpy as np

LAMBDA_A = 0.1  # the Gym's action-penalty weight
A_REF = 2.0  # the Gym's reference action


def kinetic_energy(fields: np.ndarray) -> np.ndarray:
    """k(U) = sum(u^2 + v^2) / (2 * ny * nx), over the last three axes."""
    ny, nx = fields.shape[-3], fields.shape[-2]
    return (fields ** 2).sum(axis=(-3, -2, -1)) / (2 * ny * nx)


def frame_reward(frame: np.ndarray, target_frame: np.ndarray, action,
                 lambda_a: float = LAMBDA_A, a_ref: float = A_REF):
    """The Gym's reward of one step, scored on the frame it produced (..., ny, nx, 2):
    r = -||U - U*||^2 / (2 ny nx) - (lambda_a / 2) (a - a_ref)^2."""
    ny, nx = frame.shape[-3], frame.shape[-2]
    sq = ((frame - target_frame) ** 2).sum(axis=(-3, -2, -1))
    return -sq / (2 * ny * nx) - lambda_a / 2 * (action - a_ref) ** 2


def step_rewards(fields: np.ndarray, target: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """The reward of each step k of an episode: action k scored on frame k+1 vs target frame k+1."""
    return frame_reward(fields[..., 1:, :, :, :], target[..., 1:, :, :, :], actions)


def native_reward(fields: np.ndarray, target: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """The Gym's episode return: step rewards summed over the episode."""
    return step_rewards(fields, target, actions).sum(axis=-1)
