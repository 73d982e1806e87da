"""PDE Control Gym's 1D transport PDE (``TransportPDE1D``), exact and batched.

The plant, as the issue writes it: ``u_t = u_x + beta(x) u(0, t)`` on [0, 1], Dirichlet
boundary control ``u(1, t) = U(t)``. What the Gym's code computes (transcribed from
``pde_control_gym/src/environments1d/hyperbolic.py``, ``base_env_1d.py``,
``rewards/tuned_reward_1d.py`` and ``examples/transportPDE/HyperbolicPDEExample.ipynb`` at
lukebhan/PDEControlGym cd267eb) is, per substep ``t -> t+1`` of ``dt = 1e-4``::

    u[t+1][-1]  = U                                          (the held, stored action)
    u[t+1][:-1] = u[t][:-1] + dt * ((u[t][1:] - u[t][:-1]) / dx + (u[t][0] * beta)[:-1])

on nx = int(round(X/dx)) = 100 nodes stored as float32 (the history ``u`` is a float32
(nt, nx) array, nt = int(round(T/dt)+1) = 50001). One ``step(U)`` runs
int(round(control_sample_rate/dt)) = 1000 substeps with U held (stopping at t = nt-1), so an
episode is 50 actions. The observation is the full row ``u[t]`` (100 values, the last of which
is U itself).

Places where the code differs from the equations (kept, since the benchmark is the code):

* Three grids. The dynamics use dx = 0.01 between 100 nodes, so node 0 (u(0, t)) and node 99
  (the controlled end) are 0.99 apart, not 1. ``beta`` is sampled by the examples on
  ``linspace(0, 1, nx)`` (spacing 1/99), not at j*0.01. The notebook's backstepping kernel
  samples beta on ``linspace(dx, X, nx+1)`` (101 points, spacing 0.0099) while the script
  ``transport1Dbackstepping.py`` uses ``linspace(dx, X, nx)``; the notebook's 243.06 is the
  former (the default here, ``kernel_grid="notebook"``).
* The recirculation term uses the *old* u[t][0] (explicit), and node 98 sees the previous
  substep's boundary value: the first substep of episode uses the initial u[0][-1] = c.
* ``TunedReward1D.reward`` is called as ``reward(u, t, terminate, truncate, u[t][-1])``
  without its ``control_sample_rate`` argument, so its default 0.01 applies and the shaping
  term is ``||u[t-100]|| - ||u[t]||``: the norm drop over the *last 100 substeps (0.01 s)* of
  the control step, not over the step. At the end (t = 50000, ``terminate``) and if
  ``||u[t]|| < 20`` it returns ``300 - sum(|u[:, -1]|)/1000 - ||u[t]||``, where the sum runs
  over the whole float32 history column, i.e. ``|c| + 1000 * sum_k |U_k|``. If the norm is
  >= 20 at the end it falls through to the shaping term (or to a zero truncation penalty).
  Truncation (``||u[t]|| >= 1e10``, checked once per control step) returns
  ``-1e3 * (50000 - t)`` (the reward's nt is int(round(T/dt)) = 50000, one less than the
  env's). Norms are ``np.linalg.norm`` of float32 rows (float32 arithmetic in the Gym).
* ``normalize=True`` maps an action a to ``(a + 1) * 20 - 20`` (= 20a up to rounding); the
  backstepping example uses ``normalize=False`` (raw U). No clipping happens either way.
* ``reset`` ignores its seed and calls ``np.ones(nx) * np.random.uniform(1, 10)`` on NumPy's
  global generator; the notebook never seeds it, so its 50-episode average is one unseeded
  draw. ``gym_initial_states(seeds)`` gives what the example draws after ``np.random.seed(s)``.

The fast path: the substep is affine, ``u' = M u + e U`` (M is (nx, nx), e = unit vector at
the last node), so a control step with U held is exactly ``u -> A u + b U`` with
``A = M^1000`` and ``b = sum_k M^k e``, computed once in float64 (binary powering). The Gym
rounds every one of the 50,000 substeps to float32; our map does not, so it agrees with the
Gym's float32 loop to float32 rounding accumulated over the episode (measured in the tests
and ``docs/transport1d.md``) and with a float64 run of the same loop to ~1e-12. The action is
rounded to float32 before it is applied (``round_action=True``), as the Gym stores it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable, Iterable, NamedTuple

import numpy as np
import torch

from pdejepa.problems.affine import affine_power, fixed_point
from pdejepa.problems.env_action import check_episodes, step_actions
from pdejepa.problems.gym1d_config import Gym1DConfig

Array = np.ndarray | torch.Tensor


@dataclass(frozen=True)
class TransportConfig(Gym1DConfig):
    """The Gym's hyperbolic example parameters (HyperbolicPDEExample.ipynb)."""

    T: float = 5.0
    dt: float = 1e-4
    X: float = 1.0
    dx: float = 1e-2
    control_sample_rate: float = 0.1
    beta_amplitude: float = 5.0
    gamma: float = 7.35
    # Which version of the Gym's env (its base_env_1d changed twice) and which kernel grid:
    #   "head"    (cd267eb, and 8843152 on): nx = X/dx = 100, nt = T/dt + 1 = 50001.
    #   "2025-01" (6d0d449 .. 8843152): nx = X/dx + 1 = 101 (x_j = j dx), nt = 50001; the
    #             notebook's 50-episode 243.06 was printed then (c45f8a3).
    #   "2024-01" (db5ac64 .. 6d0d449): nx = 100, nt = T/dt = 50000, so the last control step
    #             has 999 substeps; the notebook's table (u0 = 1: 289.84, u0 = 10: 198.38) and
    #             its PPO/SAC averages come from then (db5ac64).
    gym_version: str = "head"
    # Backstepping kernel grid: "notebook" = beta on linspace(dx, X, X/dx + 1) (the notebook
    # since c45f8a3 and HEAD's scripts), "script" = linspace(dx, X, X/dx) (the notebook before
    # c45f8a3). None: the grid the notebook used with that gym_version.
    kernel_grid: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.gym_version not in ("head", "2025-01", "2024-01"):
            raise ValueError(f"gym_version must be 'head', '2025-01' or '2024-01', not {self.gym_version!r}")
        if self.kernel_grid is None:
            object.__setattr__(self, "kernel_grid", "script" if self.gym_version == "2024-01" else "notebook")
        if self.kernel_grid not in ("notebook", "script"):
            raise ValueError(f"kernel_grid must be 'notebook' or 'script', not {self.kernel_grid!r}")
        if self.dt / self.dx > 1:
            raise ValueError(f"upwind CFL dt/dx = {self.dt / self.dx} > 1")

    @property
    def nx(self) -> int:
        return int(round(self.X / self.dx)) + (1 if self.gym_version == "2025-01" else 0)

    @property
    def nt(self) -> int:
        """Rows of the Gym's history array (time indices 0..nt-1)."""
        return int(round(self.T / self.dt)) + (0 if self.gym_version == "2024-01" else 1)

    @property
    def n_steps(self) -> int:
        return math.ceil((self.nt - 1) / self.n_substeps)

    def step_substeps(self, k: int) -> int:
        """Substeps of control step k (the Gym stops at time index nt - 1)."""
        return min(self.n_substeps, self.nt - 1 - self.check_step(k) * self.n_substeps)


DEFAULT_CONFIG = TransportConfig()
# The envs the notebook's printed numbers came from (see gym_version).
CONFIG_2025_01 = TransportConfig(gym_version="2025-01")  # 50-episode backstepping 243.06
CONFIG_2024_01 = TransportConfig(gym_version="2024-01")  # u0 = 1: 289.84, u0 = 10: 198.38


# --------------------------------------------------------------------------------------------
# The Gym's functions, as its examples write them


def solve_beta(x: np.ndarray, gamma: float, amplitude: float = 5.0) -> np.ndarray:
    """The examples' ``solveBetaFunction``: float32 ``5 cos(gamma acos x)`` point by point."""
    beta = np.zeros(len(x), dtype=np.float32)
    for idx, val in enumerate(x):
        beta[idx] = amplitude * math.cos(gamma * math.acos(val))
    return beta


def gym_beta(cfg: TransportConfig = DEFAULT_CONFIG) -> np.ndarray:
    """beta as the env gets it (``getBetaFunction(nx)``): on ``linspace(0, 1, nx)``, float32."""
    return solve_beta(np.linspace(0, 1, cfg.nx), cfg.gamma, cfg.beta_amplitude)


def normalize_action(a, cfg: TransportConfig = DEFAULT_CONFIG):
    """The Gym's ``normalize=True`` map ``(a + 1) * max - max`` (dtype as NumPy gives it)."""
    return (a + 1) * cfg.max_control_value - cfg.max_control_value


def gym_initial_state(seed: int, cfg: TransportConfig = DEFAULT_CONFIG) -> np.ndarray:
    """The state the example's reset stores after ``np.random.seed(seed)``: float32 (nx,).

    Uses a private ``RandomState(seed)`` (the legacy global generator is one), so the global
    generator is left alone; the tests check it equals the global-seed path.
    """
    c = np.random.RandomState(seed).uniform(cfg.c_low, cfg.c_high)
    return (np.ones(cfg.nx) * c).astype(np.float32)


def gym_initial_states(seeds: Iterable[int], cfg: TransportConfig = DEFAULT_CONFIG) -> np.ndarray:
    """Stack of :func:`gym_initial_state`, (B, nx) float32."""
    return np.stack([gym_initial_state(int(s), cfg) for s in seeds])


def backstepping_kernel(cfg: TransportConfig = DEFAULT_CONFIG) -> np.ndarray:
    """The examples' ``solveKernelFunction(beta)`` on the notebook's (or script's) grid.

    kappa[i] = sum_{j<i} kappa[i-j] beta[j] dx - beta[i] (the j = 0 term reads the not yet
    written kappa[i] = 0), a rectangle rule for q(x) = -beta(x) + int_0^x beta(x-y) q(y) dy;
    returned flipped, float64, length nx+1 (notebook) or nx (script).
    """
    n = int(round(cfg.X / cfg.dx)) + (1 if cfg.kernel_grid == "notebook" else 0)
    theta = solve_beta(np.linspace(cfg.dx, cfg.X, n), cfg.gamma, cfg.beta_amplitude)
    kappa = np.zeros(len(theta))
    for i in range(0, len(theta)):
        kernel_integral = 0
        for j in range(0, i):
            kernel_integral += (kappa[i - j] * theta[j]) * cfg.dx
        kappa[i] = kernel_integral - theta[i]
    return np.flip(kappa)


@functools.lru_cache(maxsize=4)
def backstepping_gain(cfg: TransportConfig = DEFAULT_CONFIG) -> np.ndarray:
    """K (nx,) float64 with U = K . u, the same feedback as the examples' ``solveControl``."""
    k = np.ascontiguousarray(backstepping_kernel(cfg)[: cfg.nx] * 1e-2)
    k.setflags(write=False)
    return k


# --------------------------------------------------------------------------------------------
# The Gym's reward, as coded


def tuned_reward(u, t, terminate, truncate, cfg: TransportConfig) -> float:
    """TunedReward1D(int(round(T/dt)), -1e3, 3e2).reward(u, t, terminate, truncate) as coded."""
    if terminate and np.linalg.norm(u[t]) < cfg.terminal_norm_limit:
        return float(cfg.terminate_reward - np.sum(abs(u[:, -1])) / 1000 - np.linalg.norm(u[t]))
    if truncate:
        return float(cfg.truncate_penalty * (cfg.reward_nt - t))
    return float(np.linalg.norm(u[t - cfg.reward_window]) - np.linalg.norm(u[t]))


# --------------------------------------------------------------------------------------------
# The exact affine step map and the batched simulator


def substep_map(cfg: TransportConfig = DEFAULT_CONFIG) -> tuple[np.ndarray, np.ndarray]:
    """(M, e), float64: one Gym substep is ``u' = M u + e U``."""
    nx, r = cfg.nx, cfg.dt / cfg.dx
    beta = gym_beta(cfg).astype(np.float64)
    m = np.zeros((nx, nx))
    idx = np.arange(nx - 1)
    m[idx, idx] = 1 - r
    m[idx, idx + 1] = r
    m[idx, 0] += cfg.dt * beta[: nx - 1]
    e = np.zeros(nx)
    e[-1] = 1.0
    return m, e


@functools.lru_cache(maxsize=16)
def affine_map(cfg: TransportConfig = DEFAULT_CONFIG, n_substeps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(A, b), float64, read-only: ``n_substeps`` (default: a control step) substeps with U
    held are ``u -> A u + b U``, A = M^n, b = sum_{k<n} M^k e."""
    m, e = substep_map(cfg)
    a, b = affine_power(m, e, cfg.n_substeps if n_substeps is None else n_substeps)
    out = tuple(np.ascontiguousarray(x) for x in (a, b))
    for x in out:
        x.setflags(write=False)
    return out


def step_maps(cfg: TransportConfig = DEFAULT_CONFIG) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, b, A_r, b_r) for a full control step: the state at its end is ``A u + b U``, the
    state ``reward_window`` substeps earlier (the row the shaping reward reads) ``A_r u + b_r U``."""
    return affine_map(cfg) + affine_map(cfg, cfg.n_substeps - cfg.reward_window)


def steady_state(cfg: TransportConfig = DEFAULT_CONFIG) -> np.ndarray:
    """The state held by a unit boundary value, u* = (I - M)^{-1} e (nx,): the scheme's
    equilibrium, u*(U) = U u*, the discrete u_ss(x) = U [1 + int_x^1 beta / (1 - int_0^1 beta)].
    Open loop it is unstable; holding it takes feedback."""
    return fixed_point(*substep_map(cfg))


def equilibrium_action(mean: float, cfg: TransportConfig = DEFAULT_CONFIG) -> float:
    """The boundary value U whose equilibrium has spatial mean ``mean`` (the nodes' mean)."""
    return float(mean / steady_state(cfg).mean())


def open_loop_rates(cfg: TransportConfig = DEFAULT_CONFIG) -> np.ndarray:
    """Continuous-time rates log(mu)/control_sample_rate (s^-1) of the eigenvalues mu of A,
    sorted by decreasing real part."""
    mu = np.linalg.eigvals(affine_map(cfg)[0]).astype(complex)
    mu = mu[mu != 0]  # M's last row is zero: A has a zero eigenvalue (the boundary node)
    lam = np.log(mu) / cfg.control_sample_rate
    return lam[np.argsort(-lam.real)]


def _round_f32(x: Array) -> Array:
    if isinstance(x, torch.Tensor):
        return x.to(torch.float32).to(x.dtype)  # differentiable (identity gradient)
    return np.asarray(x, dtype=np.float32).astype(np.float64)


class Transport1D:
    """Batched exact simulator: ``step(u, U)`` with u (..., nx) and U (...,).

    NumPy in (float64 out) or torch in (its dtype and device, differentiable; use float64).
    ``round_action`` rounds U to float32 as the Gym's storage does.
    """

    def __init__(self, config: TransportConfig = DEFAULT_CONFIG, round_action: bool = True) -> None:
        self.config = config
        self.round_action = round_action
        self._np: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._torch: dict[tuple[int, torch.dtype, torch.device], tuple[torch.Tensor, ...]] = {}

    def _mats(self, x: Array, n: int):
        if n not in self._np:
            a, b = affine_map(self.config, n)
            self._np[n] = (np.ascontiguousarray(a.T), b)  # row-vector form u @ A.T
        if not isinstance(x, torch.Tensor):
            return self._np[n]
        key = (n, x.dtype, x.device)
        if key not in self._torch:
            self._torch[key] = tuple(torch.tensor(m, dtype=x.dtype, device=x.device) for m in self._np[n])
        return self._torch[key]

    def prepare(self, u: Array, action: Array) -> tuple[Array, Array]:
        """(u, U) as the step uses them: float64 NumPy or torch on u's device, U rounded."""
        if isinstance(u, torch.Tensor):
            action = torch.as_tensor(action, dtype=u.dtype, device=u.device)
        else:
            u, action = np.asarray(u, dtype=np.float64), np.asarray(action, dtype=np.float64)
        if self.round_action:
            action = _round_f32(action)
        return u, action

    def substeps(self, u: Array, action: Array, n: int) -> Array:
        """The state after ``n`` substeps with the boundary held at U."""
        u, action = self.prepare(u, action)
        at, b = self._mats(u, n)
        return u @ at + action[..., None] * b

    def step(self, u: Array, action: Array, k: int = 0) -> Array:
        """The state after control step ``k`` (1000 substeps; fewer if the Gym's episode ends)."""
        return self.substeps(u, action, self.config.step_substeps(k))

    def step_with_window(self, u: Array, action: Array, k: int = 0) -> tuple[Array, Array]:
        """(state ``reward_window`` substeps before the end of step k, state at its end)."""
        n = self.config.step_substeps(k)
        return self.substeps(u, action, n - self.config.reward_window), self.substeps(u, action, n)


@functools.lru_cache(maxsize=4)
def solver(config: TransportConfig = DEFAULT_CONFIG) -> Transport1D:
    return Transport1D(config)


def _norm(x: Array) -> Array:
    return torch.linalg.vector_norm(x, dim=-1) if isinstance(x, torch.Tensor) else np.linalg.norm(x, axis=-1)


class Episodes(NamedTuple):
    states: Array  # (B, K+1, nx): u0 and the state after each control step
    actions: Array  # (B, K) applied U (float32-rounded when the solver rounds)
    rewards: Array  # (B, K) TunedReward1D per step, zero after a truncation
    returns: Array  # (B,)
    truncated: Array  # (B,) bool
    n_steps: Array  # (B,) steps taken (the Gym stops at truncation)


def rollout(
    u0: Array,
    policy: Array | Callable[[Array], Array],
    cfg: TransportConfig = DEFAULT_CONFIG,
    normalize: bool = False,
) -> Episodes:
    """Batched episodes with the Gym's reward. ``policy``: actions (B, K) with K >= n_steps, or
    a callable ``states (B, nx) -> actions (B,)`` (e.g. :func:`backstepping_policy`).

    Steps after a truncation are still simulated but masked out of rewards. NumPy or torch.
    """
    sim = solver(cfg)
    is_t = isinstance(u0, torch.Tensor)
    lib = torch if is_t else np
    u = check_episodes(u0, policy, cfg.n_steps)
    states, acts = [u], []
    for k in range(cfg.n_steps):
        a = step_actions(policy, u, k)
        if normalize:
            a = normalize_action(a, cfg)
        _, a = sim.prepare(u, a)
        u = sim.step(u, a, k)
        states.append(u)
        acts.append(a)
    states, actions = lib.stack(states, 1), lib.stack(acts, 1)
    rewards, truncated, steps = step_rewards(states, actions, cfg)
    return Episodes(states, actions, rewards, rewards.sum(1), truncated, steps)


def step_rewards(states: Array, actions: Array, cfg: TransportConfig = DEFAULT_CONFIG) -> tuple[Array, Array, Array]:
    """TunedReward1D of every control step of episodes ``states`` (B, K+1, nx) under applied
    boundary values ``actions`` (B, K) (float32-rounded, as the Gym stores them): (rewards (B,
    K), zero after a truncation; truncated (B,) bool; steps taken (B,)). The shaping term reads
    the state ``reward_window`` substeps before each step's end, recomputed exactly from the
    step's start and its action."""
    sim = solver(cfg)
    is_t = isinstance(states, torch.Tensor)
    lib = torch if is_t else np
    batch, K = actions.shape
    c_abs = lib.abs(sim.prepare(states[:, 0], states[:, 0, -1])[1])  # the history's row 0 enters the boundary sum
    alive = torch.ones(batch, dtype=torch.bool, device=states.device) if is_t else np.ones(batch, dtype=bool)
    truncated = lib.zeros_like(alive)
    steps = torch.zeros(batch, dtype=torch.int64, device=states.device) if is_t else np.zeros(batch, dtype=np.int64)
    rews = []
    for k in range(K):
        a, u = actions[:, k], states[:, k + 1]
        u_win = sim.substeps(states[:, k], a, cfg.step_substeps(k) - cfg.reward_window)
        n = _norm(u)
        trunc_now = n >= cfg.max_state_value
        shaping = _norm(u_win) - n
        if k == K - 1:  # terminate
            boundary_sum = c_abs + sum(cfg.step_substeps(j) * lib.abs(actions[:, j]) for j in range(K))
            final = cfg.terminate_reward - boundary_sum / 1000 - n
            ok = n < cfg.terminal_norm_limit
            r = lib.where(ok, final, lib.where(trunc_now, final * 0, shaping))
        else:
            penalty = cfg.truncate_penalty * (cfg.reward_nt - (k + 1) * cfg.n_substeps) + 0 * n  # t = 1000(k+1)
            r = lib.where(trunc_now, penalty, shaping)
        rews.append(lib.where(alive, r, r * 0))
        steps = steps + alive
        truncated = truncated | (alive & trunc_now)
        alive = alive & ~trunc_now
    return lib.stack(rews, 1), truncated, steps


def backstepping_policy(cfg: TransportConfig = DEFAULT_CONFIG) -> Callable[[Array], Array]:
    """Batched backstepping feedback U = K . u (the examples' kernel and rectangle rule)."""
    k = backstepping_gain(cfg)

    def policy(u: Array) -> Array:
        if isinstance(u, torch.Tensor):
            return u @ torch.tensor(k, dtype=u.dtype, device=u.device)
        return np.asarray(u) @ k

    return policy
