"""A plain transcription of PDE Control Gym's NavierStokes2D loop (one env, NumPy, 2000 sweeps).

It is the independent reference the fast solver is tested and benchmarked against; nothing
else should call it. Written to follow the Gym's code line by line, not to be fast. Its arrays
may carry leading axes, several envs side by side (``...`` before the Gym's indices): every
operation is elementwise, so each env's values are bit for bit those it has alone.
"""

from __future__ import annotations

import numpy as np

from pdejepa.problems.ns2d.solver import DEFAULT_CONFIG, NSConfig


def _central_x(f, dx):
    d = np.zeros_like(f)
    d[..., 1:-1, 1:-1] = (f[..., 1:-1, 2:] - f[..., 1:-1, 0:-2]) / (2 * dx)
    return d


def _central_y(f, dy):
    d = np.zeros_like(f)
    d[..., 1:-1, 1:-1] = (f[..., 2:, 1:-1] - f[..., 0:-2, 1:-1]) / (2 * dy)
    return d


def _laplace(f, dx, dy):
    d = np.zeros_like(f)
    d[..., 1:-1, 1:-1] = (
        f[..., 1:-1, 0:-2] + f[..., 0:-2, 1:-1] - 4 * f[..., 1:-1, 1:-1] + f[..., 1:-1, 2:] + f[..., 2:, 1:-1]
    ) / (dx * dy)
    return d


def _boundary(u, v, action):
    """``action``: a number, or one per env (shape of the leading axes)."""
    u[..., 0, :], v[..., 0, :] = 0.0, 0.0  # bottom
    u[..., -1, :], v[..., -1, :] = np.asarray(action)[..., None], 0.0  # top (the lid)
    u[..., :, 0], v[..., :, 0] = 0.0, 0.0  # left
    u[..., :, -1], v[..., :, -1] = 0.0, 0.0  # right
    return u, v


def _pressure(u, v, p, cfg):
    rhs = cfg.density / cfg.dt * (_central_x(u, cfg.dx) + _central_y(v, cfg.dy))
    for _ in range(cfg.pressure_iters):
        q = p.copy()
        q[..., 1:-1, 1:-1] = 0.25 * (
            p[..., 1:-1, 0:-2] + p[..., 0:-2, 1:-1] + p[..., 1:-1, 2:] + p[..., 2:, 1:-1]
            - cfg.dx * cfg.dy * rhs[..., 1:-1, 1:-1]
        )
        q[..., :, -1] = q[..., :, -2]
        q[..., 0, :] = q[..., 1, :]
        q[..., :, 0] = q[..., :, 1]
        q[..., -1, :] = q[..., -2, :]
        p = q
    return p


def reference_step(u, v, p, action, cfg: NSConfig = DEFAULT_CONFIG):
    """One native step of the Gym's scheme: returns (u, v, p) (``action``: see ``_boundary``)."""
    dx, dy, dt, nu, rho = cfg.dx, cfg.dy, cfg.dt, cfg.viscosity, cfg.density
    u_pred = u + dt * (-u * _central_x(u, dx) - v * _central_y(u, dy) + nu * _laplace(u, dx, dy))
    v_pred = v + dt * (-u * _central_x(v, dx) - v * _central_y(v, dy) + nu * _laplace(v, dx, dy))
    u_pred, v_pred = _boundary(u_pred, v_pred, action)
    p = _pressure(u_pred, v_pred, p, cfg)
    u_next = u_pred - dt / rho * _central_x(p, dx)
    v_next = v_pred - dt / rho * _central_y(p, dy)
    u_next, v_next = _boundary(u_next, v_next, action)
    return u_next, v_next, p


def reference_rollout(fields0, actions, p0=None, cfg: NSConfig = DEFAULT_CONFIG):
    """fields0 (..., ny, nx, 2), actions (..., T), p0 (..., ny, nx) -> fields (..., T+1, ny, nx, 2),
    float64; the leading axes (if any) are envs side by side."""
    u, v = np.array(fields0[..., 0], dtype=np.float64), np.array(fields0[..., 1], dtype=np.float64)
    p = np.zeros_like(u) if p0 is None else np.array(p0, dtype=np.float64)
    actions = np.asarray(actions, dtype=np.float64)
    out = [np.stack([u, v], -1)]
    for t in range(actions.shape[-1]):
        u, v, p = reference_step(u, v, p, actions[..., t], cfg)
        out.append(np.stack([u, v], -1))
    return np.stack(out, axis=-4)
