"""Gauss-Newton refinement of a plan through the frozen world model, inside the action box.

A plan has H actions, so the whole second-order model of its cost fits in an H x H matrix. Each
iteration linearises the rollout about the plan (the Jacobian of every predicted latent by every
action, :meth:`pdejepa.model.WorldModel.plan_linearisation`), scores the linearised rollout at a
stencil of 1 + 2H + H(H-1)/2 plans about it in one call of the cost (no further rollout: the
stencil's latents are the plan's plus the Jacobian times the offsets), reads the gradient and the
Hessian off that stencil by central differences, exact where the cost is quadratic in the latents
(the field, latent and observable goals), and takes the damped Newton step (Levenberg-Marquardt)
to the model's minimum in the box. The rollout then scores the step: a step that does not lower
an episode's cost is undone and its damping raised, one that does lowers it, so refining never
returns a plan the cost scores worse than the one it was given. A few iterations reach the
minimum that many gradient steps approach (docs/planning.md measures both).
"""

from __future__ import annotations

import functools
import itertools
from typing import Callable

import torch

# actions (B, H), jacobian -> (predictions (B, ...), d predictions / d actions (B, ..., H) or None)
Linearised = Callable[..., tuple[torch.Tensor, torch.Tensor | None]]
Cost = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
DAMPING = 1e-3  # the first step's damping, as a fraction of the Hessian's mean diagonal
DAMPING_DOWN, DAMPING_UP = 4.0, 8.0  # after a step that lowers the cost, and after one that does not


@functools.lru_cache(maxsize=None)
def stencil(h: int) -> tuple[torch.Tensor, list[tuple[int, int]]]:
    """The unit offsets (1 + 2H + H(H-1)/2, H): zero, +-e_j (j = 0..H-1), then e_j + e_k for
    each pair j < k (the pairs, in that order); built once per horizon (read, never written)."""
    eye = torch.eye(h)
    pairs = list(itertools.combinations(range(h), 2))
    both = torch.stack([eye[j] + eye[k] for j, k in pairs]) if pairs else eye[:0]
    return torch.cat((eye[:1] * 0, torch.stack((eye, -eye), dim=1).reshape(2 * h, h), both)), pairs


def quadratic_model(phi: torch.Tensor, step: float, pairs: list[tuple[int, int]]) -> tuple[torch.Tensor, torch.Tensor]:
    """The gradient (B, H) and Hessian (B, H, H) of the cost from its values ``phi`` (B, P) at
    the :func:`stencil`'s offsets times ``step``."""
    h = (phi.shape[1] - 1 - len(pairs)) // 2
    f0, fp, fm = phi[:, :1], phi[:, 1:1 + 2 * h:2], phi[:, 2:2 + 2 * h:2]
    gradient = (fp - fm) / (2 * step)
    hessian = torch.diag_embed((fp - 2 * f0 + fm) / step ** 2)
    for n, (j, k) in enumerate(pairs):
        hessian[:, j, k] = hessian[:, k, j] = (phi[:, 1 + 2 * h + n] - fp[:, j] - fp[:, k] + f0[:, 0]) / step ** 2
    return gradient, hessian


def box_step(plan: torch.Tensor, gradient: torch.Tensor, hessian: torch.Tensor, damping: torch.Tensor,
             a_min: float, a_max: float) -> torch.Tensor:
    """The damped Newton step's plan in [a_min, a_max] (B, H): the minimum in the box of the
    quadratic model (gradient, Hessian + damping x its mean diagonal), by active sets. Each round
    solves for the free actions with the held ones at their bounds; a free one that leaves the
    box is held at the bound it crossed, and, once none leaves, a held one that the model would
    move back inside is freed; at most 2H + 1 rounds (a system with no finite solution moves nothing)."""
    b, h = plan.shape
    scale = hessian.diagonal(dim1=-2, dim2=-1).abs().mean(-1).clamp_min(torch.finfo(hessian.dtype).tiny)
    eye = torch.eye(h, dtype=hessian.dtype, device=hessian.device)
    system = hessian + (damping * scale)[:, None, None] * eye
    p = plan.to(hessian.dtype)
    low, high = (p <= a_min) & (gradient > 0), (p >= a_max) & (gradient < 0)  # held where the model leaves the box
    for _ in range(2 * h + 1):
        held = low | high
        bound = torch.where(low, a_min - p, a_max - p)
        move = torch.linalg.solve_ex(torch.where(held[..., None], eye, system), torch.where(held, bound, -gradient))[0]
        y = p + move
        leave_low, leave_high = ~held & (y < a_min), ~held & (y > a_max)
        slope = gradient + (system @ move[..., None])[..., 0]  # the model's gradient at the step
        inside = ~(leave_low | leave_high).any(-1, keepdim=True)  # no free action left the box: free the held
        free = inside & ((low & (slope < 0)) | (high & (slope > 0)))  # ones the model would move back inside
        if not (leave_low | leave_high | free).any():
            break
        low, high = (low | leave_low) & ~free, (high | leave_high) & ~free
    move = torch.where(move.isfinite().all(-1, keepdim=True), move, 0.0)
    return (p + move).clamp(a_min, a_max).to(plan.dtype)


def newton(linearised: Linearised, cost: Cost, plan: torch.Tensor, steps: int, step: float,
           a_min: float, a_max: float) -> torch.Tensor:
    """The best plan per episode of ``steps`` Gauss-Newton iterations from ``plan`` (B, H) under
    ``cost(predictions (B, N, ...), actions (B, N, H))`` -> (B, N); ``step``: the stencil's
    spacing (a cost quadratic in the predictions reads the same model at any spacing)."""
    best = plan.detach()
    z, jac = linearised(best)
    if hasattr(cost, "about"):  # every iteration is scored about the start (BoundCost.about)
        cost = cost.about(z[:, None])
    best_cost = cost(z[:, None], best[:, None])[:, 0]
    offsets, pairs = stencil(best.shape[1])
    offsets = (offsets * step).to(best)
    damping = torch.full_like(best_cost, DAMPING, dtype=torch.float64)
    for i in range(steps):
        near = z[:, None] + torch.einsum("b...j,pj->bp...", jac, offsets)  # the linearised rollout at the stencil
        gradient, hessian = quadratic_model(cost(near, best[:, None] + offsets).double(), step, pairs)
        x = box_step(best, gradient, hessian, damping, a_min, a_max)
        more = i < steps - 1  # the last iteration's Jacobian is unused
        zx, jx = linearised(x, jacobian=more)
        c = cost(zx[:, None], x[:, None])[:, 0]
        better = c < best_cost
        keep = better.view(-1, *[1] * (z.ndim - 1))
        best, best_cost, z = torch.where(better[:, None], x, best), torch.where(better, c, best_cost), torch.where(keep, zx, z)
        if more:
            jac = torch.where(keep[..., None], jx, jac)
        damping = torch.where(better, damping / DAMPING_DOWN, damping * DAMPING_UP)
    return best
