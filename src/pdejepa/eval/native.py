"""Held actions as native-step schedules, for the privileged baselines (true-model MPPI and
optimal control), which plan on the benchmark's own objective :func:`pdejepa.metrics.frame_reward`."""

from __future__ import annotations

import torch


def hold(actions: torch.Tensor, stride: int, n_steps: int) -> torch.Tensor:
    """Native actions (..., n_steps) from held actions (..., n_control), each repeated ``stride`` times."""
    return actions.repeat_interleave(stride, dim=-1)[..., :n_steps]
