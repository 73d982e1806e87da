"""The action of a one-input gymnasium env: one finite number, clipped to its Box (as
gymnasium's own wrappers clip), with a clear error for anything that is not one number."""

from __future__ import annotations

import numpy as np


def one_action(action, low: float, high: float, what: str) -> tuple[float, float]:
    """(the number given, that number clipped to [low, high]); ValueError naming ``what``
    (e.g. "lid speed") for another shape or a NaN or infinite value."""
    a = np.asarray(action, dtype=np.float64).reshape(-1)
    if a.size != 1:
        raise ValueError(f"the action is one {what}, got shape {np.shape(action)}")
    if not np.isfinite(a).all():
        raise ValueError(f"the action must be finite, got {a[0]}")
    return float(a[0]), float(np.clip(a[0], low, high))
