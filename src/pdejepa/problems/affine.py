"""Powers of an affine map: what makes a linear, time-invariant simulator step exact and cheap.

A loop that applies x -> M x + E r (r held fixed) n times is one affine map x -> M^n x +
(sum_{k<n} M^k E) r. Both the cavity's 2000 Jacobi pressure sweeps and the transport PDE's 1000
upwind substeps per action are such loops.
"""

from __future__ import annotations

import numpy as np


def affine_power(m: np.ndarray, e: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(M^n, sum_{k<n} M^k E) by binary powering: composing f_a after f_b gives (A_a A_b, A_a B_b +
    B_a), and powers of one map commute, so the order is immaterial. ``e`` is (d,) or (d, m)."""
    if n < 0:  # (a negative n never reaches 0 by shifting: the loop would not end)
        raise ValueError(f"an affine map's power must be >= 0, got {n}")
    acc_m, acc_e = np.eye(m.shape[0]), np.zeros_like(e, dtype=np.result_type(m, e))
    pow_m, pow_e = m, e
    while n:
        if n & 1:
            acc_m, acc_e = pow_m @ acc_m, pow_m @ acc_e + pow_e
        n >>= 1
        if n:
            pow_m, pow_e = pow_m @ pow_m, pow_m @ pow_e + pow_e
    return acc_m, acc_e


def fixed_point(m: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The state x* = M x* + E that the map holds under a unit input: (I - M)^{-1} E."""
    return np.linalg.solve(np.eye(m.shape[0]) - m, e)
