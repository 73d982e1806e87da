"""The evaluation metrics every result in pdejepa is reported in (one definition, used everywhere).

Fields are (..., T, *state) arrays of frames, ``ndim`` state axes (the cavity's velocity frames
(..., T, ny, nx, 2): 3, the default; the transport PDE's (..., T, nx, 1): 2); actions (..., T-1)
per native step. Each problem's native reward and observables live in its own package.
"""

from __future__ import annotations

import numpy as np

def field_rmse(fields: np.ndarray, target: np.ndarray, ndim: int = 3) -> np.ndarray:
    """Per-frame RMSE over the values of a state (the cavity's ny*nx*2)."""
    return np.sqrt(np.mean(np.square(fields - target), axis=tuple(range(-ndim, 0))))


def late_mean(per_frame: np.ndarray) -> np.ndarray:
    """Mean over the last quarter of the episode (frames 150..199 of 200)."""
    n = per_frame.shape[-1]
    return per_frame[..., n - n // 4:].mean(axis=-1)


def late_field_rmse(fields: np.ndarray, target: np.ndarray, ndim: int = 3) -> np.ndarray:
    return late_mean(field_rmse(fields, target, ndim))


def final_field_rmse(fields: np.ndarray, target: np.ndarray, ndim: int = 3) -> np.ndarray:
    last = (Ellipsis, -1) + (slice(None),) * ndim
    return field_rmse(fields[last], target[last], ndim)


def late_observable_rmse(observable, fields: np.ndarray, target: np.ndarray) -> np.ndarray:
    """RMSE between the achieved and the target's ``observable`` over the last quarter."""
    err = np.square(observable(fields) - observable(target))
    return np.sqrt(late_mean(err))


def action_total_variation(actions: np.ndarray) -> np.ndarray:
    return np.abs(np.diff(actions, axis=-1)).sum(axis=-1)


def mean_ci95(x: np.ndarray) -> tuple[float, float]:
    """Mean and the half-width of its 95% normal-approximation confidence interval (1.96 SE)."""
    x = np.asarray(x, dtype=np.float64)
    if x.size < 2:
        return float(x.mean()), float("nan")
    return float(x.mean()), float(1.96 * x.std(ddof=1) / np.sqrt(x.size))
