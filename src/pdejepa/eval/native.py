"""The Gym's native reward on torch tensors, differentiable: the cost of the privileged
baselines (true-model MPPI and optimal control), which plan on the benchmark's own objective.
It mirrors :func:`pdejepa.metrics.frame_reward`, the NumPy definition results are reported in."""

from __future__ import annotations

import torch

from pdejepa.metrics import A_REF, LAMBDA_A


def frame_rewards(frames: torch.Tensor, target_frames: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """r = -||U - U*||^2 / (2 ny nx) - (lambda_a / 2) (a - a_ref)^2 per frame: (..., ny, nx, 2) -> (...)."""
    ny, nx = frames.shape[-3], frames.shape[-2]
    sq = (frames - target_frames).square().sum(dim=(-3, -2, -1))
    return -sq / (2 * ny * nx) - LAMBDA_A / 2 * (actions - A_REF).square()


def hold(actions: torch.Tensor, stride: int, n_steps: int) -> torch.Tensor:
    """Native actions (..., n_steps) from held actions (..., n_control), each repeated ``stride`` times."""
    return actions.repeat_interleave(stride, dim=-1)[..., :n_steps]
