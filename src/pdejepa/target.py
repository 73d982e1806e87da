"""What a goal is, for every problem: a target trajectory and the seeded-family helpers.

A :class:`Target` is the actions that generate it and the frames they produce; a problem's plant
makes its named targets. A seeded family of unseen goals (the cavity's ``random:K``, the
transport PDE's ``track:K``) names member K as ``PREFIX K``, drawn from K alone.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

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
