"""Physical observables of velocity fields: what a probe reads out and an observable cost tracks.

Each observable maps fields (..., ny, nx, 2) to (...) and works unchanged on NumPy arrays
and torch tensors (only operators and ``.sum``/``.mean`` with ``axis``). Adding one is a
function and a registry line.
"""

from __future__ import annotations

from typing import Callable

from pdejepa.metrics import kinetic_energy  # the evaluation metric itself: k(U), the paper's eq. (ke)

Observable = Callable[[object], object]


def enstrophy(fields, spacing: float = 0.05):
    """Mean of omega^2 / 2 over interior cells, omega = dv/dx - du/dy by central differences
    (``spacing`` is the grid step, 1/(n-1) on the unit square)."""
    u, v = fields[..., 0], fields[..., 1]
    dv_dx = (v[..., 1:-1, 2:] - v[..., 1:-1, :-2]) / (2 * spacing)
    du_dy = (u[..., 2:, 1:-1] - u[..., :-2, 1:-1]) / (2 * spacing)
    return ((dv_dx - du_dy) ** 2).mean(axis=(-2, -1)) / 2


def upper_mean_u(fields):
    """Mean horizontal velocity over the upper half of the cavity (rows ny//2.., the lid side)."""
    ny = fields.shape[-3]
    return fields[..., ny // 2:, :, 0].mean(axis=(-2, -1))


def centre_u(fields):
    """Horizontal velocity at the cavity's centre point (row ny//2, column nx//2)."""
    return fields[..., fields.shape[-3] // 2, fields.shape[-2] // 2, 0]


def centre_v(fields):
    """Vertical velocity at the cavity's centre point."""
    return fields[..., fields.shape[-3] // 2, fields.shape[-2] // 2, 1]


OBSERVABLES: dict[str, Observable] = {
    "ke": kinetic_energy,
    "enstrophy": enstrophy,
    "upper-u": upper_mean_u,  # a region's mean
    "centre-u": centre_u,  # a velocity at a point
    "centre-v": centre_v,
}


def get(name: str) -> Observable:
    try:
        return OBSERVABLES[name]
    except KeyError:
        raise ValueError(f"unknown observable {name!r}; known: {sorted(OBSERVABLES)}") from None
