"""PDE Control Gym's 2D Navier-Stokes lid-driven cavity, batched and differentiable.

The scheme is the Gym's, operation for operation: central differences and the 5-point
Laplacian on interior cells, an explicit predictor, Dirichlet walls with the lid speed on
the top row, 2000 Jacobi pressure sweeps with Neumann copies, and a pressure-gradient
corrector. The only change is how the 2000 sweeps are evaluated: they form one fixed affine
map ``p <- M p + N rhs`` of the warm-start pressure and the interior right-hand side, which
we precompute exactly (binary powering of the one-sweep map, float64) and apply as two
matrix products. The result agrees with the plain loop to about 1e-13 per step.

Every function here works on NumPy arrays (fast for one environment) and on torch tensors
(batched, CPU or CUDA, autograd through actions and initial fields); the backend is chosen
by the type of the input. Arrays are indexed ``[..., row, col]``: row 0 is the bottom wall
(y = 0), row -1 the lid (y = 1), col is the x index.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from pdejepa.problems.affine import affine_power
from pdejepa.problems.env_action import check_positive, check_real

Array = np.ndarray | torch.Tensor


@dataclass(frozen=True)
class NSConfig:
    """The Gym's published configuration of the lid-driven cavity."""

    nx: int = 21
    ny: int = 21
    dx: float = 0.05
    dy: float = 0.05
    dt: float = 1e-3
    n_frames: int = 200  # T = 0.2: frames 0..199, 199 native steps
    viscosity: float = 0.1
    density: float = 1.0
    pressure_iters: int = 2000
    stable_factor: float = 0.5

    def __post_init__(self) -> None:
        check_positive(self, ("dx", "dy", "dt", "viscosity", "density", "stable_factor"), "the cavity")
        max_dt = 0.5 * min(self.dx, self.dy) ** 2 / self.viscosity
        if self.dt > self.stable_factor * max_dt:
            raise ValueError(
                f"dt={self.dt} exceeds the Gym's stability limit "
                f"{self.stable_factor}*0.5*min(dx,dy)^2/nu = {self.stable_factor * max_dt:g}"
            )
        if self.nx < 3 or self.ny < 3 or self.n_frames < 2 or self.pressure_iters < 1:
            raise ValueError(f"degenerate configuration: {self}")

    @property
    def n_steps(self) -> int:
        return self.n_frames - 1

    @property
    def field_shape(self) -> tuple[int, int, int]:
        return (self.ny, self.nx, 2)


DEFAULT_CONFIG = NSConfig()


class NSState(NamedTuple):
    """Velocity components and the pressure the next solve warm-starts from, each (..., ny, nx)."""

    u: Array
    v: Array
    p: Array

    @property
    def fields(self) -> Array:
        """The observation: velocity stacked as (..., ny, nx, 2)."""
        if isinstance(self.u, torch.Tensor):
            return torch.stack((self.u, self.v), dim=-1)
        return np.stack((self.u, self.v), axis=-1)


def _jacobi_sweep(p: np.ndarray, rhs_interior: np.ndarray, cfg: NSConfig) -> np.ndarray:
    """One of the Gym's pressure sweeps, vectorised over leading axes (used to build the map)."""
    q = p.copy()
    q[..., 1:-1, 1:-1] = 0.25 * (
        p[..., 1:-1, 0:-2] + p[..., 0:-2, 1:-1] + p[..., 1:-1, 2:] + p[..., 2:, 1:-1]
        - cfg.dx * cfg.dy * rhs_interior
    )
    q[..., :, -1] = q[..., :, -2]
    q[..., 0, :] = q[..., 1, :]
    q[..., :, 0] = q[..., :, 1]
    q[..., -1, :] = q[..., -2, :]
    return q


@functools.lru_cache(maxsize=4)
def pressure_map(cfg: NSConfig = DEFAULT_CONFIG) -> tuple[np.ndarray, np.ndarray]:
    """(M, N) with ``p_after = M @ p_before + N @ rhs_interior`` for ``cfg.pressure_iters`` sweeps.

    M is (ny*nx, ny*nx), N is (ny*nx, (ny-2)*(nx-2)); both float64 and read-only.
    """
    n, m = cfg.ny * cfg.nx, (cfg.ny - 2) * (cfg.nx - 2)
    eye_p = np.eye(n).reshape(n, cfg.ny, cfg.nx)
    eye_r = np.eye(m).reshape(m, cfg.ny - 2, cfg.nx - 2)
    one_m = _jacobi_sweep(eye_p, np.zeros((1, cfg.ny - 2, cfg.nx - 2)), cfg).reshape(n, n).T
    one_n = _jacobi_sweep(np.zeros((m, cfg.ny, cfg.nx)), eye_r, cfg).reshape(m, n).T

    acc_m, acc_n = affine_power(one_m, one_n, cfg.pressure_iters)  # the sweeps' affine map, powered
    acc_m.setflags(write=False)
    acc_n.setflags(write=False)
    return acc_m, acc_n


class NavierStokes2D:
    """Steps the Gym's scheme on a batch of states; the low-level API behind envs and rollouts.

    ``step(state, action)`` takes an :class:`NSState` with arrays (..., ny, nx) and an action
    array (...,) of lid speeds, and returns the next state. NumPy in, NumPy out; torch in,
    torch out (on the input's device and dtype, differentiable).
    """

    def __init__(self, config: NSConfig = DEFAULT_CONFIG) -> None:
        self.config = config
        m, n = pressure_map(config)
        self._np_mats = (np.ascontiguousarray(m.T), np.ascontiguousarray(n.T))
        self._torch_mats: dict[tuple[torch.dtype, torch.device], tuple[torch.Tensor, ...]] = {}
        lid = np.zeros((config.ny, config.nx))
        lid[-1, 1:-1] = 1.0
        self._lid = lid

    def _mats(self, x: Array):
        if not isinstance(x, torch.Tensor):
            return self._np_mats + (self._lid,)
        key = (x.dtype, x.device)
        if key not in self._torch_mats:
            self._torch_mats[key] = tuple(
                torch.as_tensor(a, dtype=x.dtype, device=x.device)
                for a in self._np_mats + (self._lid,)
            )
        return self._torch_mats[key]

    def initial_state(self, fields: Array, pressure: Array | None = None) -> NSState:
        """State from fields (..., ny, nx, 2); pressure defaults to zero (a constant offset is inert)."""
        u, v = fields[..., 0], fields[..., 1]
        if pressure is None:
            pressure = u * 0 if isinstance(u, torch.Tensor) else np.zeros_like(u)
        return NSState(u, v, pressure)

    def step(self, state: NSState, action: Array) -> NSState:
        c = self.config
        dx, dy, dt, nu, rho = c.dx, c.dy, c.dt, c.viscosity, c.density
        mt, nt, lid = self._mats(state.u)
        u, v, p = state
        a = action[..., None, None]

        def ddx(f):
            return (f[..., 1:-1, 2:] - f[..., 1:-1, 0:-2]) / (2 * dx)

        def ddy(f):
            return (f[..., 2:, 1:-1] - f[..., 0:-2, 1:-1]) / (2 * dy)

        def lap(f):
            return (
                f[..., 1:-1, 0:-2] + f[..., 0:-2, 1:-1] - 4 * f[..., 1:-1, 1:-1]
                + f[..., 1:-1, 2:] + f[..., 2:, 1:-1]
            ) / (dx * dy)

        ui, vi = u[..., 1:-1, 1:-1], v[..., 1:-1, 1:-1]
        u_star = _walls(ui + dt * (-ui * ddx(u) - vi * ddy(u) + nu * lap(u)), lid, a)
        v_star = _walls(vi + dt * (-ui * ddx(v) - vi * ddy(v) + nu * lap(v)), lid, None)

        rhs = rho / dt * (ddx(u_star) + ddy(v_star))
        batch = p.shape[:-2]
        p = (p.reshape(*batch, -1) @ mt + rhs.reshape(*batch, -1) @ nt).reshape(p.shape)

        u_new = _walls(u_star[..., 1:-1, 1:-1] - dt / rho * ddx(p), lid, a)
        v_new = _walls(v_star[..., 1:-1, 1:-1] - dt / rho * ddy(p), lid, None)
        return NSState(u_new, v_new, p)


def _walls(interior: Array, lid: Array, a: Array | None) -> Array:
    """Pad interior values with the Gym's walls: zero everywhere, lid speed on the top row's
    interior (the left and right walls reset the two top corners to zero)."""
    if isinstance(interior, torch.Tensor):
        full = torch.nn.functional.pad(interior, (1, 1, 1, 1))
    else:  # np.pad costs more than the rest of a one-env step; this is the same array
        full = np.zeros(interior.shape[:-2] + (interior.shape[-2] + 2, interior.shape[-1] + 2))
        full[..., 1:-1, 1:-1] = interior
    return full if a is None else full + lid * a


@functools.lru_cache(maxsize=4)
def solver(config: NSConfig = DEFAULT_CONFIG) -> NavierStokes2D:
    """The shared solver for a configuration (its pressure map is built once per process)."""
    return NavierStokes2D(config)


BLOWUP_SPEED = 1e6  # |velocity| beyond this (10^5 x the Gym's lid-speed range) means the scheme blew up


def require_finite_frames(frames: Array, first_step: int = 1) -> None:
    """Raise a ValueError naming the first native step whose state has blown up (a velocity
    that is not finite or exceeds ``BLOWUP_SPEED``); ``frames`` (B, S, ...) are the states after
    steps first_step .. first_step + S - 1. The explicit scheme diverges for lid speeds or
    initial fields far outside the Gym's range, through huge values (whose squared errors
    overflow the reward) to NaN, never back, so checking the frames once after a rollout is
    enough."""
    if isinstance(frames, torch.Tensor):
        ok = (frames.detach().abs() <= BLOWUP_SPEED).flatten(2).all(dim=2).all(dim=0).cpu().numpy()
    else:
        ok = (np.abs(frames) <= BLOWUP_SPEED).reshape(frames.shape[0], frames.shape[1], -1).all(axis=(0, 2))
    if not ok.all():
        step = first_step + int(np.argmin(ok))
        raise ValueError(f"the simulated state blew up after native step {step} (a velocity above "
                         f"{BLOWUP_SPEED:g} or not finite): the lid speed or the initial field is far "
                         "outside the range the Gym's explicit scheme is stable for")


def _check_finite(name: str, x: Array) -> None:
    finite = torch.isfinite(x).all().item() if isinstance(x, torch.Tensor) else np.isfinite(x).all()
    if not finite:
        raise ValueError(f"{name} contains NaN or infinite values")


def _as_tensor(x) -> torch.Tensor:
    # copies NumPy input: targets are read-only arrays, which torch cannot wrap safely
    check_real(x, "the simulator's inputs")
    return x if isinstance(x, torch.Tensor) else torch.from_numpy(np.array(x, dtype=np.float64))


def rollout(
    initial_fields: Array,
    actions: Array,
    initial_pressure: Array | None = None,
    *,
    dtype: torch.dtype = torch.float64,
    device: str | torch.device | None = None,
    config: NSConfig = DEFAULT_CONFIG,
    return_pressure: bool = False,
):
    """Simulate a batch of episodes.

    initial_fields: (B, ny, nx, 2) velocity (u, v); actions: (B, T) lid speed per native step;
    initial_pressure: (B, ny, nx) warm start of the first pressure solve (default zero).
    Returns fields (B, T+1, ny, nx, 2), frame 0 being the initial fields (and the final
    pressure if ``return_pressure``). NumPy inputs give float64 NumPy (computed in ``dtype``
    with torch on ``device``, default CPU); torch inputs give a torch tensor on their device,
    differentiable with respect to the actions and the initial fields.
    Actions are not clipped here: any finite lid speed is accepted, but a state that blows up
    (:data:`BLOWUP_SPEED`) raises a ValueError naming the step.
    """
    torch_in = isinstance(initial_fields, torch.Tensor) or isinstance(actions, torch.Tensor)
    fields0, acts = _as_tensor(initial_fields), _as_tensor(actions)
    if fields0.ndim != 4 or tuple(fields0.shape[1:]) != config.field_shape:
        raise ValueError(f"initial_fields must be (B, {config.ny}, {config.nx}, 2), got {tuple(fields0.shape)}")
    if acts.ndim != 2 or acts.shape[0] != fields0.shape[0]:
        raise ValueError(f"actions must be (B, T) with B={fields0.shape[0]}, got {tuple(acts.shape)}")
    if fields0.shape[0] == 0:
        raise ValueError("rollout of an empty batch: initial_fields must hold at least one episode")
    _check_finite("initial_fields", fields0)
    _check_finite("actions", acts)
    if torch_in:
        device = fields0.device if isinstance(initial_fields, torch.Tensor) else acts.device
        dtype = fields0.dtype if fields0.is_floating_point() else dtype
    fields0 = fields0.to(device=device, dtype=dtype)
    acts = acts.to(device=fields0.device, dtype=dtype)
    pressure = None
    if initial_pressure is not None:
        pressure = _as_tensor(initial_pressure).to(device=fields0.device, dtype=dtype)
        if tuple(pressure.shape) != (fields0.shape[0], config.ny, config.nx):
            raise ValueError(f"initial_pressure must be (B, {config.ny}, {config.nx}), got {tuple(pressure.shape)}")
        _check_finite("initial_pressure", pressure)

    sim = solver(config)
    state = sim.initial_state(fields0, pressure)
    frames = [fields0]
    with torch.set_grad_enabled(torch_in and torch.is_grad_enabled()):
        for k in range(acts.shape[1]):
            state = sim.step(state, acts[:, k])
            frames.append(state.fields)
        out = torch.stack(frames, dim=1)
    require_finite_frames(out[:, 1:])
    if not torch_in:
        out = out.detach().cpu().to(torch.float64).numpy()
        final_p = state.p.detach().cpu().to(torch.float64).numpy()
    else:
        final_p = state.p
    return (out, final_p) if return_pressure else out
