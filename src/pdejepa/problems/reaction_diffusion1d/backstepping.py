"""The reaction-diffusion PDE's backstepping baseline, as the Gym's example computes it: the kernel
k(x, y) of ``solveKernelFunction`` (finite differences of the kernel PDE from k(x, x) =
-1/2 int_0^x lambda) and ``solveControl``'s law U = dx * sum_{j<200} k(1, y_j) u_j, applied every
1-ms control step (the Gym's example acts every ``step``).

A full-state feedback law, so an ordinary controller: it reads the measured state (the clean one
unless the evaluation corrupts it) and nothing else.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator

import numpy as np
import torch

from pdejepa.problems.reaction_diffusion1d import REACTION_DIFFUSION1D
from pdejepa.problems.reaction_diffusion1d.solver import (
    DEFAULT_CONFIG,
    Array,
    ReactionDiffusionConfig,
    modal_map,
    norm_rewards,
    solver,
)
from pdejepa.problems.transport1d import backstepping as transport_backstepping
from pdejepa.problems.transport1d.solver import solve_beta


def backstepping_kernel(cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> np.ndarray:
    """The examples' ``solveKernelFunction(beta)`` on the notebook's (or script's) grid, line for
    line (its float32 beta meets float64 k as NumPy promotes them): the (n, n) float64 kernel."""
    n = round(cfg.X / cfg.dx) + (1 if cfg.kernel_grid == "script" else 0)
    a = solve_beta(np.linspace(cfg.dx, cfg.X, n), cfg.gamma, cfg.beta_amplitude)
    dx = cfg.dx
    k = np.zeros((len(a), len(a)))
    k[1][1] = -(a[1] + a[0]) * dx / 4
    for i in range(1, len(a) - 1):
        k[i + 1][0] = 0
        k[i + 1][i + 1] = k[i][i] - dx / 4.0 * (a[i - 1] + a[i])
        k[i + 1][i] = k[i][i] - dx / 2 * a[i]
        for j in range(1, i):
            k[i + 1][j] = -k[i - 1][j] + k[i][j + 1] + k[i][j - 1] + a[j] * (dx**2) * (k[i][j + 1] + k[i][j - 1]) / 2
    return k


@functools.lru_cache(maxsize=4)
def backstepping_gain(cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> np.ndarray:
    """K (nx,) float64 with U = K . u: ``solveControl`` is ``sum(kernel[-1][:nx-1] * u[:nx-1]) * dx``
    (the boundary node, U itself, is left out: K's last entry is 0)."""
    k = np.zeros(cfg.nx)
    k[:-1] = backstepping_kernel(cfg)[-1][: cfg.nx - 1] * cfg.dx
    k.setflags(write=False)
    return k


def backstepping_policy(cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> Callable[[Array], Array]:
    """Batched backstepping feedback U = K . u on states (..., nx): NumPy, or torch in their dtype and device."""
    k = backstepping_gain(cfg)
    return lambda u: u @ (torch.as_tensor(k, dtype=u.dtype, device=u.device) if isinstance(u, torch.Tensor) else k)


def _feedback_steps(u: np.ndarray, gains: np.ndarray, offsets: np.ndarray, hold: int, cfg: ReactionDiffusionConfig,
                    src: np.ndarray, copy: np.ndarray) -> Iterator[np.ndarray]:
    """[z, U] (B, r+1) after each step of :func:`feedback_rollout`, stepped on the slow modes."""
    mm, k_bs, box = modal_map(cfg), backstepping_gain(cfg), REACTION_DIFFUSION1D.action_high
    sim, r = solver(cfg), mm.drive.shape[0]
    feedback = mm.nodes @ k_bs  # K . u on [z, U]
    x = np.empty((len(u), r + 1))
    for j in range(gains.shape[1]):
        if j % hold == 0:
            fb = u @ k_bs if j == 0 else x @ feedback
            _, a = sim.prepare(u, np.clip(gains[:, j] * fb + offsets[:, j], -box, box))
            a = np.where(copy[:, j], a[src], a)
        z = u @ mm.project if j == 0 else x @ mm.carry
        z += a[:, None] * mm.drive
        x = np.empty_like(x)
        x[:, :r], x[:, r] = np.where(copy[:, j, None], z[src], z), a
        yield x


def feedback_rollout(u0: np.ndarray, gains: np.ndarray, offsets: np.ndarray, hold: int = 1,
                     cfg: ReactionDiffusionConfig = DEFAULT_CONFIG, parent: np.ndarray | None = None,
                     shared: np.ndarray | None = None, dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
    """(states (B, K+1, nx) in ``dtype``, applied boundary values (B, K), float32-rounded as the Gym
    stores them) of U_k = clip(g_k (K . u_k) + o_k, -20, 20) from ``u0`` (B, nx), decided every
    ``hold`` steps from ``gains`` and ``offsets`` (B, K) and held in between: backstepping (g = 1),
    open loop (g = 0) and everything the corpus mixes.

    Stepped on the slow modes (:func:`solver.modal_map`: the exact map's episodes to 1e-12), the
    states made from them at the end. Trajectory i copies row ``parent[i]``'s actions and states
    for its first ``shared[i]`` steps, bit for bit (the rows of one product need not round
    alike): the corpus's branches."""
    u = np.asarray(u0, dtype=np.float64)
    n, steps = gains.shape
    src = np.arange(n) if parent is None else parent
    copy = np.zeros((n, steps), bool) if shared is None else shared[:, None] >= np.arange(1, steps + 1)
    nodes = modal_map(cfg).nodes
    modes = np.empty((n, steps, nodes.shape[0]))
    for j, x in enumerate(_feedback_steps(u, gains, offsets, hold, cfg, src, copy)):
        modes[:, j] = x
    states = np.empty((n, steps + 1, cfg.nx), dtype)
    states[:, 0] = u
    for i in range(n):  # one trajectory at a time: bounded temporaries
        states[i, 1:] = modes[i] @ nodes
    for i in np.flatnonzero(copy[:, 0]):  # a branch's shared frames are its parent's
        states[i, : shared[i] + 1] = states[src[i], : shared[i] + 1]
    return states, modes[..., -1]


def feedback_returns(u0: np.ndarray, gains: np.ndarray, offsets: np.ndarray, hold: int = 1,
                     cfg: ReactionDiffusionConfig = DEFAULT_CONFIG) -> tuple[np.ndarray, np.ndarray]:
    """(applied boundary values (B, K), the Gym's episode returns (B,)) of :func:`feedback_rollout`
    without its states: the reward reads only their norms, and [z, U] @ nodes has the norm
    sqrt(|z|^2 + U^2 |layer|^2) (the slow modes are orthonormal, the layer orthogonal to them)."""
    u = np.asarray(u0, dtype=np.float64)
    n, steps = gains.shape
    mm = modal_map(cfg)
    weights = np.append(np.ones(len(mm.drive)), mm.nodes[-1] @ mm.nodes[-1])
    norms, actions = np.empty((n, steps + 1)), np.empty((n, steps))
    norms[:, 0] = np.linalg.norm(u, axis=-1)
    for j, x in enumerate(_feedback_steps(u, gains, offsets, hold, cfg, np.arange(n), np.zeros((n, steps), bool))):
        norms[:, j + 1], actions[:, j] = np.sqrt(x**2 @ weights), x[:, -1]
    return actions, norm_rewards(norms, u[:, -1], actions, cfg)[0].sum(1)


class BacksteppingController(transport_backstepping.BacksteppingController):
    """U = K . u on the measured state, clipped to the box (the transport PDE's controller, with
    this PDE's gain), every native step: the Gym's example acts every 1 ms, not every hold."""

    problem = REACTION_DIFFUSION1D
    stride = 1

    def __init__(self, config: ReactionDiffusionConfig = DEFAULT_CONFIG) -> None:
        self.gain = backstepping_gain(config)
