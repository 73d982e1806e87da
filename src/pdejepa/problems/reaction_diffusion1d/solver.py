"""PDE Control Gym's 1D reaction-diffusion PDE (``ReactionDiffusionPDE1D``), exact and batched.

The Gym's docs write ``u_t = u_xx + lambda(x) u(0, t)`` with ``u(0, t) = 0`` (so that term would
vanish); its code computes a *local* reaction, ``u_t = u_xx + lambda(x) u(x, t)``, with Dirichlet
control ``u(1, t) = U``. Transcribed from ``pde_control_gym/src/environments1d/parabolic.py``,
``base_env_1d.py``, ``rewards/tuned_reward_1d.py`` and ``examples/reactionDiffusionPDE/``
(``ParabolicPDEExample.ipynb``, ``reactionDiffusion1DBackstepping.py``) at lukebhan/PDEControlGym
cd267eb. Per substep ``t -> t+1`` of ``dt = 1e-5``, with ``F = dt / dx**2`` (= 0.4) and the Gym's
``Nx = int(round(X/dx)) = 200``::

    u[t+1][1:Nx] = u[t][1:Nx] + F*(u[t][0:Nx-1] - 2*u[t][1:Nx] + u[t][2:Nx+1]) + dt*beta[1:Nx]*u[t][1:Nx]
    u[t+1][0]    = 0
    u[t+1][-1]   = U                                         (the held, stored action)

on Nx + 1 = 201 nodes (``nx`` here: the state's length) in a float32 history (nt, 201), nt =
int(round(T/dt)+1) = 100001; its arithmetic is float32 too (float32 rows and beta). One
``step(U)`` runs int(round(control_sample_rate/dt)) = 100 substeps (1 ms) with U held, so an
episode is 1,000 actions. The observation is the full row (its first value is 0 after the first
substep, its last U).

Where the code differs from the equations (kept: the benchmark is the code):

* The reaction term is lambda_j u_j (local), not lambda(x) u(0, t). beta is sampled by the
  examples' ``getBetaFunction`` as float32 ``50 cos(8 arccos x)`` on ``linspace(0, 1, 201)``.
* The first substep reads the initial u[0][0] = c (the draw is constant on all 201 nodes) and
  u[0][-1] = c; afterwards node 0 is 0 and node 200 the previous substep's U.
* The backstepping kernel's grid: the notebook samples beta on ``linspace(dx, X, 200)`` (spacing
  0.995/199), the script ``reactionDiffusion1DBackstepping.py`` on ``linspace(dx, X, 201)``; both
  run the kernel's finite differences with spacing dx and ``solveControl`` uses the first 200
  entries of its last row. The notebook's is the default (``kernel_grid="notebook"``): it printed
  the reference numbers. ``reactionDiffusion1DtestAlgorithm.py`` uses gamma = 7.35 (a mismatched
  plant) and is not followed.
* ``TunedReward1D.reward`` is called without ``control_sample_rate``, so its default 0.01 gives a
  window of int(1/0.01) = 100 substeps: here exactly one control step, so the shaping term is
  ``||u_k|| - ||u_{k+1}||`` (a telescoping sum). At the end (t = nt-1) and if ``||u|| < 20`` it
  returns ``300 - sum(|u[:, -1]|)/1000 - ||u||`` over the whole history column, i.e.
  ``|c| + 100 * sum_k |U_k|``; if the norm is >= 20 then it falls through to the shaping term.
  Truncation (``||u|| >= 1e10``, checked once per step) returns ``-1e3 * (100000 - t)``.
* ``normalize=True`` maps a to ``(a + 1) * 20 - 20``; the backstepping example uses raw U. No
  clipping. ``reset`` ignores its seed and draws ``np.random.uniform(1, 10)`` from NumPy's global
  generator; ``gym_initial_states(seeds)`` is what it draws after ``np.random.seed(s)``.

The fast path: the substep is affine, ``u' = M u + e U``; M and e are read off the Gym's update
applied to basis vectors (float64), and a control step is ``u -> A u + b U``, A = M^100,
b = sum_k M^k e. The Gym rounds every one of the 100,000 substeps to float32; this map does not
(docs/reaction_diffusion1d.md has the measured gaps). U is rounded to float32 before it is
applied (``round_action=True``), as the Gym stores it. Whole episodes of held feedback run on the
map's 61 slow modes (:func:`modal_map`), at a third of its arithmetic or less.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from pdejepa.problems.affine import affine_power, fixed_point
from pdejepa.problems.env_action import check_episodes, step_actions
from pdejepa.problems.gym1d_config import Gym1DConfig
from pdejepa.problems.transport1d import solver as tp
from pdejepa.problems.transport1d.solver import Episodes

# ``tp`` holds the Gym's 1D helpers this PDE shares with the transport PDE: its beta, seeded draw,
# reward and normalisation, the float32 rounding and the norms.
Array = np.ndarray | torch.Tensor


@dataclass(frozen=True)
class ReactionDiffusionConfig(Gym1DConfig):
    """The Gym's reaction-diffusion example parameters (ParabolicPDEExample.ipynb and its scripts)."""

    T: float = 1.0
    dt: float = 1e-5
    X: float = 1.0
    dx: float = 5e-3
    control_sample_rate: float = 1e-3
    beta_amplitude: float = 50.0
    gamma: float = 8.0
    # Backstepping kernel grid: "notebook" = beta on linspace(dx, X, X/dx) (ParabolicPDEExample.ipynb),
    # "script" = linspace(dx, X, X/dx + 1) (reactionDiffusion1DBackstepping.py).
    kernel_grid: str = "notebook"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.kernel_grid not in ("notebook", "script"):
            raise ValueError(f"kernel_grid must be 'notebook' or 'script', not {self.kernel_grid!r}")
        if self.dt / self.dx**2 > 0.5:
            raise ValueError(f"explicit diffusion needs dt/dx^2 <= 1/2, got {self.dt / self.dx**2}")
        if (self.nt - 1) % self.n_substeps or self.reward_window != self.n_substeps:
            raise ValueError("the episode must be whole control steps and the reward's window one step, as the "
                             f"Gym's example has them (nt - 1 = {self.nt - 1}, {self.n_substeps} substeps a step, "
                             f"window {self.reward_window})")

    @property
    def nx(self) -> int:
        """Nodes of the state: the Gym's nx + 1 (its history has nx + 1 columns)."""
        return round(self.X / self.dx) + 1

    @property
    def nt(self) -> int:
        """Rows of the Gym's history array (time indices 0..nt-1)."""
        return round(self.T / self.dt) + 1

    @property
    def n_steps(self) -> int:
        return (self.nt - 1) // self.n_substeps

    def step_substeps(self, k: int) -> int:
        """Substeps of control step k (the transport's env asks): all of them, the episode being whole steps."""
        self.check_step(k)
        return self.n_substeps


DEFAULT_CONFIG = ReactionDiffusionConfig()


# --------------------------------------------------------------------------------------------
# The Gym's functions, as its examples write them (the transport PDE's, on this PDE's grid)


def gym_beta(cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> np.ndarray:
    """beta as the env gets it (``getBetaFunction(nx)``): ``50 cos(8 arccos x)`` on ``linspace(0, 1, 201)``, float32."""
    return tp.gym_beta(cfg)


def gym_initial_state(seed: int, cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> np.ndarray:
    """The state the example's reset stores after ``np.random.seed(seed)``: float32 (nx,), u = c."""
    return tp.gym_initial_state(seed, cfg)


def gym_initial_states(seeds: Iterable[int], cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> np.ndarray:
    """Stack of :func:`gym_initial_state`, (B, nx) float32."""
    return tp.gym_initial_states(seeds, cfg)


# --------------------------------------------------------------------------------------------
# The exact affine step map and the batched simulator


def gym_substep(u: np.ndarray, control, beta: np.ndarray, cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> np.ndarray:
    """One substep of the Gym's ``step`` loop on the last axis of ``u`` (..., nx), as it writes it."""
    n, dt = cfg.nx - 1, cfg.dt
    f = dt / (cfg.dx**2)
    out = np.empty_like(u)
    out[..., 1:n] = u[..., 1:n] + f * (u[..., 0:n - 1] - 2 * u[..., 1:n] + u[..., 2:n + 1]) + dt * beta[1:n] * u[..., 1:n]
    out[..., 0] = 0
    out[..., -1] = control
    return out


def substep_map(cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> tuple[np.ndarray, np.ndarray]:
    """(M, e), float64: one Gym substep is ``u' = M u + e U``, read off :func:`gym_substep` on the
    basis vectors (column j of M is the substep of the j-th unit state under U = 0)."""
    beta = gym_beta(cfg).astype(np.float64)
    m = gym_substep(np.eye(cfg.nx), 0.0, beta, cfg).T
    e = gym_substep(np.zeros(cfg.nx), 1.0, beta, cfg)
    return m, e


@functools.lru_cache(maxsize=4)
def affine_map(cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> tuple[np.ndarray, np.ndarray]:
    """(A, b), float64, read-only: a control step's substeps with U held are ``u -> A u + b U``,
    A = M^n, b = sum_{k<n} M^k e (n = 100)."""
    m, e = substep_map(cfg)
    out = tuple(np.ascontiguousarray(x) for x in affine_power(m, e, cfg.n_substeps))
    for x in out:
        x.setflags(write=False)
    return out


class ModalMap(NamedTuple):
    """A control step on the slow eigenmodes of the interior. After a step the state is
    ``[z, U] @ nodes``: z (r,) the slow modes' amplitudes, U the step's boundary value."""

    nodes: np.ndarray  # (r + 1, nx): the r slow eigenvectors of M's interior block (zero at both ends),
    # then what U leaves besides them: the boundary node and its fast boundary layer (orthogonal to them)
    project: np.ndarray  # (nx, r): z after a step from any state u is u @ project + U * drive
    drive: np.ndarray  # (r,)
    carry: np.ndarray  # (r + 1, r): z after a step from [z, U_prev] @ nodes is [z, U_prev] @ carry + U * drive


@functools.lru_cache(maxsize=4)
def modal_map(cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> ModalMap:
    """:func:`affine_map` on the modes that outlive a step, for whole episodes at a fraction of
    its cost. The interior block S of M (the Gym's explicit update, symmetric for any beta) has
    eigenvalues mu in (-0.6, 1]; a step multiplies mode j by mu_j^99 or less, so the 138 of 199
    modes with |mu_j|^99 < 1e-18 carry nothing of the state across a step, only a fixed profile
    of the step's own U (the boundary layer of its last substeps). What is dropped of A is at
    float64 rounding (4e-15 of its largest entry): r = 61 numbers and U hold the state exactly."""
    m, _ = substep_map(cfg)
    a, b = affine_map(cfg)
    mu, q = np.linalg.eigh(m[1:-1, 1:-1])
    slow = q[:, np.abs(mu) ** (cfg.n_substeps - 1) >= 1e-18]
    basis = np.zeros((cfg.nx, slow.shape[1]))
    basis[1:-1] = slow
    project, drive = a.T @ basis, b @ basis
    nodes = np.vstack([basis.T, b - basis @ drive])
    out = tuple(np.ascontiguousarray(x) for x in (nodes, project, drive, nodes @ project))
    for x in out:
        x.setflags(write=False)
    return ModalMap(*out)


def steady_state(cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> np.ndarray:
    """The state held by a unit boundary value, u* = (I - M)^{-1} e (nx,): the scheme's discrete
    u'' + lambda u = 0 with u(0) = 0, u(1) = 1; u*(U) = U u*. Open loop it is unstable (the
    0.85 s^-1 mode grows about it): holding it takes feedback."""
    return fixed_point(*substep_map(cfg))


def equilibrium_action(mean: float, cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> float:
    """The boundary value U whose equilibrium has spatial mean ``mean`` (the nodes' mean)."""
    return float(mean / steady_state(cfg).mean())


def open_loop_rates(cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> np.ndarray:
    """Continuous-time rates log(mu)/control_sample_rate (s^-1) of the nonzero eigenvalues mu of
    A, sorted by decreasing real part (M's first and last rows are zero: two zero eigenvalues)."""
    mu = np.linalg.eigvals(affine_map(cfg)[0]).astype(complex)
    lam = np.log(mu[np.abs(mu) > 1e-300]) / cfg.control_sample_rate
    return lam[np.argsort(-lam.real)]


class ReactionDiffusion1D:
    """Batched exact simulator: ``step(u, U)`` with u (..., nx) and U (...,).

    NumPy in (float64 out) or torch in (its dtype and device, differentiable; use float64).
    ``round_action`` rounds U to float32 as the Gym's storage does.
    """

    def __init__(self, config: ReactionDiffusionConfig = DEFAULT_CONFIG, round_action: bool = True) -> None:
        self.config = config
        self.round_action = round_action
        a, b = affine_map(config)
        self._np = (np.ascontiguousarray(a.T), b)  # row-vector form u @ A.T
        self._torch: dict[tuple[torch.dtype, torch.device], tuple[torch.Tensor, torch.Tensor]] = {}

    def _mats(self, x: Array):
        if not isinstance(x, torch.Tensor):
            return self._np
        key = (x.dtype, x.device)
        if key not in self._torch:
            self._torch[key] = tuple(torch.tensor(m, dtype=x.dtype, device=x.device) for m in self._np)
        return self._torch[key]

    def prepare(self, u: Array, action: Array) -> tuple[Array, Array]:
        """(u, U) as the step uses them: float64 NumPy or torch on u's device, U rounded."""
        if isinstance(u, torch.Tensor):
            action = torch.as_tensor(action, dtype=u.dtype, device=u.device)
        else:
            u, action = np.asarray(u, dtype=np.float64), np.asarray(action, dtype=np.float64)
        if self.round_action:
            action = tp._round_f32(action)
        return u, action

    def step(self, u: Array, action: Array, k: int = 0) -> Array:
        """The state after one control step (100 substeps) with the boundary held at U (every step
        of the episode is whole: ``k`` is the Plant interface's, checked to lie in it)."""
        self.config.check_step(k)
        u, action = self.prepare(u, action)
        at, b = self._mats(u)
        return u @ at + action[..., None] * b

    def step_with_window(self, u: Array, action: Array, k: int = 0) -> tuple[Array, Array]:
        """(the row the shaping reward reads: the step's start, the window being one step; the state
        at the step's end)."""
        return self.prepare(u, action)[0], self.step(u, action, k)


@functools.lru_cache(maxsize=4)
def solver(config: ReactionDiffusionConfig = DEFAULT_CONFIG) -> ReactionDiffusion1D:
    return ReactionDiffusion1D(config)


def rollout(
    u0: Array,
    policy: Array | Callable[[Array], Array],
    cfg: ReactionDiffusionConfig = DEFAULT_CONFIG,
    normalize: bool = False,
) -> Episodes:
    """Batched episodes with the Gym's reward. ``policy``: actions (B, K) with K >= n_steps, or
    a callable ``states (B, nx) -> actions (B,)`` (e.g. ``backstepping.backstepping_policy()``).

    Steps after a truncation are still simulated but masked out of rewards. NumPy or torch.
    """
    sim = solver(cfg)
    lib = torch if isinstance(u0, torch.Tensor) else np
    u = check_episodes(u0, policy, cfg.n_steps)
    states, acts = [u], []
    for k in range(cfg.n_steps):
        a = step_actions(policy, u, k)
        u, a = sim.prepare(u, tp.normalize_action(a, cfg) if normalize else a)
        u = sim.step(u, a, k)
        states.append(u)
        acts.append(a)
    states, actions = lib.stack(states, 1), lib.stack(acts, 1)
    rewards, truncated, steps = step_rewards(states, actions, cfg)
    return Episodes(states, actions, rewards, rewards.sum(1), truncated, steps)


def step_rewards(states: Array, actions: Array, cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> tuple[Array, Array, Array]:
    """TunedReward1D of every control step of episodes ``states`` (B, K+1, nx) under applied
    boundary values ``actions`` (B, K) (float32-rounded, as the Gym stores them), all steps at
    once: (rewards (B, K), zero after a truncation; truncated (B,) bool; steps taken (B,))."""
    norms = tp._norm(states) if isinstance(states, torch.Tensor) else np.sqrt(np.einsum("...i,...i->...", states, states))
    return norm_rewards(norms, states[:, 0, -1], actions, cfg)


def norm_rewards(norms: Array, c: Array, actions: Array, cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> tuple[Array, Array, Array]:
    """:func:`step_rewards` from what TunedReward1D reads of the states: their norms (B, K+1), the
    first state's boundary value c (B,) and the actions. The shaping row is the step's start (the
    window is one step), so the shaping reward is ``||u_k|| - ||u_{k+1}||``."""
    is_t = isinstance(norms, torch.Tensor)
    lib = torch if is_t else np
    after = norms[:, 1:]
    trunc = after >= cfg.max_state_value
    k = actions.shape[1]
    steps = torch.arange(k, dtype=norms.dtype, device=norms.device) if is_t else np.arange(k)
    penalty = cfg.truncate_penalty * (cfg.reward_nt - (steps + 1) * cfg.n_substeps)
    r = lib.where(trunc, penalty, norms[:, :-1] - after)
    # the history's column -1 sums to |c| (row 0, float32 as stored) plus each step's rows of |U_k|
    boundary_sum = lib.abs(tp._round_f32(c)) + cfg.n_substeps * lib.abs(actions).sum(1)
    final = cfg.terminate_reward - boundary_sum / 1000 - after[:, -1]
    r = lib.where((steps == k - 1) & (after < cfg.terminal_norm_limit), final[:, None], r)
    alive = (trunc.cumsum(1) - (trunc.long() if is_t else trunc)) == 0  # no truncation before the step
    return lib.where(alive, r, 0 * r), trunc.any(1), alive.sum(1)
