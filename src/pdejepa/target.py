"""What a goal is, for every problem: a target trajectory and the seeded-family helpers.

A :class:`Target` is the actions that generate it and the frames they produce; a problem's plant
makes its named targets. A seeded family of unseen goals (the cavity's ``random:K``, the
transport PDE's ``track:K``) names member K as ``PREFIX K``, drawn from K alone.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import torch

MEMBER_K_MAX = 2**31 - 1  # K in 0..MEMBER_K_MAX for every seeded family
HELD_OUT_K = 100  # members K < HELD_OUT_K may be used for tuning; K >= HELD_OUT_K are held out for reporting
_MEMBER_RE = re.compile(r"[0-9]+")

Pulses = tuple[float, list[tuple[float, float, float]]]  # (baseline a0, [(c_k, mu_k, sigma_k), ...])


@dataclass(frozen=True)
class Target:
    """A target: its generating actions (T,) and its frames (T+1, *state_shape)."""

    name: str
    actions: np.ndarray
    fields: np.ndarray
    initial_lid: float | None = None  # the cavity's: the lid speed its quiescent start holds


def window_means(frames: torch.Tensor, width: int) -> torch.Tensor:
    """Row f of ``frames`` (T+1, ...) replaced by the mean of rows f - width + 1 .. f (from row 0
    at the start): the goal of an action held ``width`` native steps that ends at frame f. A cost
    that reads one predicted frame per held action scores the whole window with it: the sum of
    its squared errors to the window's frames is ``width`` x its squared error to their mean, plus
    a constant of the target's alone."""
    if width < 1:
        raise ValueError(f"a hold window is >= 1 native step, got {width}")
    sums = torch.cat((torch.zeros_like(frames[:1], dtype=torch.float64), frames.double().cumsum(dim=0)))
    hi = torch.arange(1, frames.shape[0] + 1, device=frames.device)
    lo = (hi - width).clamp(min=0)
    counts = (hi - lo).to(torch.float64).reshape(-1, *([1] * (frames.dim() - 1)))
    return ((sums[hi] - sums[lo]) / counts).to(frames.dtype)


def pulse_signal(params: Pulses, t: np.ndarray) -> np.ndarray:
    """a(t) = a0 + sum_k c_k exp(-((t - mu_k) / sigma_k)^2 / 2) for ``params`` = (a0, [(c_k,
    mu_k, sigma_k), ...]). Unclipped."""
    a0, pulses = params
    t = np.asarray(t, dtype=np.float64)
    return a0 + sum(c * np.exp(-0.5 * ((t - mu) / s) ** 2) for c, mu, s in pulses)


def member_index(spec: str, prefix: str, form: str) -> int | None:
    """K for a spec ``PREFIX K`` (a seeded family's member); None for a spec without the prefix;
    a ValueError naming ``form`` for a malformed one (no K, not digits, K > 2**31-1)."""
    if not spec.startswith(prefix):
        return None
    text = spec[len(prefix):]
    if not _MEMBER_RE.fullmatch(text) or int(text) > MEMBER_K_MAX:
        raise ValueError(f"bad target {spec!r}: expected {form}")
    return int(text)
