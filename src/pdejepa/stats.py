"""The statistics a report prints: Student's t intervals and paired comparisons (scipy.stats).

With ten episodes a normal-approximation interval (1.96 SE) is about 13% too narrow; these use
the t distribution with n - 1 degrees of freedom. A paired comparison of two controllers on the
same seeds gives the mean difference with its t interval, the paired t test's two-sided p-value
and the win counts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats


def t_half_widths(rows, level: float = 0.95) -> np.ndarray:
    """Per column of ``rows`` (episodes x ...): the half-width of the Student's t interval of the
    mean over episodes (zeros for a single episode)."""
    rows = np.asarray(rows, dtype=np.float64)
    n = rows.shape[0]
    if n < 2:
        return np.zeros(rows.shape[1:])
    return stats.t.ppf(0.5 + level / 2, n - 1) * rows.std(axis=0, ddof=1) / np.sqrt(n)


def t_interval(x, level: float = 0.95) -> tuple[float, float | None]:
    """Mean and the half-width of its Student's t confidence interval (None for fewer than two
    values, or for non-finite ones)."""
    x = np.asarray(x, dtype=np.float64).ravel()
    if x.size == 0:
        raise ValueError("an interval needs at least one value")
    mean = float(x.mean())
    if x.size < 2 or not np.isfinite(x).all():
        return mean, None
    return mean, float(t_half_widths(x[:, None], level)[0])


@dataclass(frozen=True)
class Paired:
    """A - B on matched episodes."""

    n: int
    mean: float
    ci95: float | None
    p_value: float | None
    a_wins: int
    b_wins: int
    ties: int


def paired(a, b, higher_is_better: bool) -> Paired:
    """Paired difference of per-episode values ``a`` and ``b`` (same seeds, same order)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or a.size == 0:
        raise ValueError(f"paired values must be two equal-length 1D sequences, got {a.shape} and {b.shape}")
    d = a - b
    mean, ci = t_interval(d)
    p = None
    if d.size >= 2 and np.isfinite(d).all():
        p = 1.0 if not d.any() else float(stats.ttest_rel(a, b).pvalue)
        p = None if np.isnan(p) else p  # every difference equal and non-zero: no variance, no p-value
    better = d if higher_is_better else -d
    return Paired(int(d.size), mean, ci, p, int((better > 0).sum()), int((better < 0).sum()), int((better == 0).sum()))
