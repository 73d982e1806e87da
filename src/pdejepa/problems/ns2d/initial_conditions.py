"""Initial conditions drawn as PDE Control Gym's examples do."""

from __future__ import annotations

import numpy as np

from pdejepa.problems.ns2d.solver import DEFAULT_CONFIG, NSConfig


def gym_initial_condition(seed: int, cfg: NSConfig = DEFAULT_CONFIG) -> tuple[np.ndarray, float]:
    """(fields (ny, nx, 2), pressure constant) for a seed: the Gym's ``np.random.seed(s)`` then
    three ``uniform(-5, 5)`` draws (u0, v0, p0) as spatially constant fields, boundary cells
    included. Uses a private RandomState, so NumPy's global state is untouched."""
    u0, v0, p0 = np.random.RandomState(seed).uniform(-5, 5, 3)
    f = np.empty(cfg.field_shape)
    f[..., 0], f[..., 1] = u0, v0
    return f, float(p0)


def gym_initial_conditions(seeds, cfg: NSConfig = DEFAULT_CONFIG) -> tuple[np.ndarray, np.ndarray]:
    """Batched: fields (B, ny, nx, 2) and pressure fields (B, ny, nx) for a list of seeds."""
    draws = [gym_initial_condition(int(s), cfg) for s in seeds]
    fields = np.stack([d[0] for d in draws])
    pressure = np.stack([np.full((cfg.ny, cfg.nx), d[1]) for d in draws])
    return fields, pressure
