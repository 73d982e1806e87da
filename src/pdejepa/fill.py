"""Filling a measurement's hidden points from its observed ones, before a controller reads it.

A missing-point sensor (:class:`pdejepa.corruption.Sensor`) zeroes the hidden points and says
which they are. The encoder can read that mask, but a field with a quarter of its points zeroed
is far from anything it was trained to summarise; a smooth field's hidden points are close to
what their observed neighbours say. ``harmonic_fill`` gives each hidden point the discrete
harmonic interpolation of the observed ones: the average of its grid neighbours, every hidden
point at once (the graph Laplacian of the grid solved with the observed points held). On a 1D
grid that is linear interpolation between the nearest observed nodes, and the nearest observed
value beyond the last one (``np.interp``). It uses nothing but the measurement and its mask.
"""

from __future__ import annotations

import functools

import numpy as np


@functools.lru_cache(maxsize=8)
def grid_laplacian(grid: tuple[int, ...]) -> np.ndarray:
    """The graph Laplacian (n, n) of a grid's points (n = prod(grid)), each point linked to its
    neighbours along every axis (no wrap-around): degree on the diagonal, -1 per link."""
    n = int(np.prod(grid))
    index = np.arange(n).reshape(grid)
    lap = np.zeros((n, n))
    for axis, size in enumerate(grid):
        a = np.take(index, range(size - 1), axis=axis).ravel()
        b = np.take(index, range(1, size), axis=axis).ravel()
        lap[a, b] = lap[b, a] = -1.0
    lap[np.diag_indices(n)] = -lap.sum(axis=1)
    return lap


def harmonic_fill(fields: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``fields`` (B, *grid, C) with the points where ``mask`` (B, *grid) is 0 replaced by the
    harmonic interpolation of those where it is 1, channel by channel; observed points unchanged.
    Every episode needs at least one observed point."""
    fields, mask = np.asarray(fields, dtype=np.float64), np.asarray(mask)
    if fields.ndim < 3 or mask.shape != fields.shape[:-1]:
        raise ValueError(f"need fields (B, *grid, C) and a mask (B, *grid); got {fields.shape} and {mask.shape}")
    grid, channels = fields.shape[1:-1], fields.shape[-1]
    lap = grid_laplacian(tuple(grid))
    out = fields.copy()
    for b in range(fields.shape[0]):
        hidden = mask[b].reshape(-1) == 0
        if not hidden.any():
            continue
        if hidden.all():
            raise ValueError(f"episode {b} of the batch has no observed point to fill from")
        flat = out[b].reshape(-1, channels)  # a view: writes land in ``out``
        flat[hidden] = np.linalg.solve(lap[np.ix_(hidden, hidden)], -lap[np.ix_(hidden, ~hidden)] @ flat[~hidden])
    return out
