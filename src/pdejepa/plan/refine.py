"""Projected gradient descent on a plan through the frozen, differentiable world model.

Sampling finds the basin; within it the predictor and the readouts are smooth, so a few
gradient steps move the plan further than more samples would for the same time. A step moves
an episode's plan by at most its step size per action (the gradient scaled to a largest entry
of one: the cost's scale differs by goal and problem), projected back onto the box; a step
that does not lower the cost is undone and the episode's step size halved (backtracking), so
refining never returns a plan the cost scores worse than the one it was given. A cost that
offers ``about(predictions)`` (:class:`pdejepa.plan.costs.BoundCost`) scores the steps about the
given plan's predictions, which every step stays near.
"""

from __future__ import annotations

from typing import Callable

import torch

Rollout = Callable[[torch.Tensor], object]
Cost = Callable[[object, torch.Tensor], torch.Tensor]


def _cost(rollout: Rollout, cost: Cost, x: torch.Tensor, gradient: bool = True,
          expand: bool = False) -> tuple[torch.Tensor, Callable[[], torch.Tensor] | None, Cost]:
    """The cost of plans ``x`` (B, H), with ``gradient`` a function that returns its gradient, and
    the cost that scored them: with ``expand``, ``cost.about(their predictions)`` where the cost
    offers it. The reverse pass runs only when asked for: a step that lowers no episode's cost
    discards its gradient, and most first steps do (the same forward pass either way, so the cost
    is the same number to the bit)."""
    if not gradient:
        with torch.no_grad():
            return cost(rollout(x[:, None]), x[:, None])[:, 0], None, cost
    with torch.enable_grad():
        x = x.detach().requires_grad_(True)
        predictions = rollout(x[:, None])
        if expand and hasattr(cost, "about"):
            cost = cost.about(predictions)
        c = cost(predictions, x[:, None])[:, 0]

    def grad() -> torch.Tensor:
        with torch.enable_grad():
            return torch.autograd.grad(c.sum(), x)[0]

    return c.detach(), grad, cost


def refine(rollout: Rollout, cost: Cost, plan: torch.Tensor, steps: int, step: float,
           a_min: float, a_max: float) -> torch.Tensor:
    """The best plan per episode of ``steps`` backtracking projected-gradient steps from ``plan``
    (B, H), the first of size ``step``, under ``cost(rollout(actions (B, 1, H)), actions)`` -> (B, 1)."""
    best = plan.detach()
    best_cost, grad, cost = _cost(rollout, cost, best, expand=True)  # every step is scored about the start
    gradient = grad()
    size = torch.full_like(best_cost, step)
    for i in range(steps):
        scale = gradient.abs().amax(dim=-1, keepdim=True)
        move = torch.where(scale > 0, gradient / scale.clamp_min(torch.finfo(gradient.dtype).tiny), 0.0)
        x = (best - size[:, None] * move).clamp(a_min, a_max)
        c, grad, _ = _cost(rollout, cost, x, gradient=i < steps - 1)  # the last step's gradient is unused
        better = c < best_cost
        best = torch.where(better[:, None], x, best)
        best_cost = torch.where(better, c, best_cost)
        if grad is not None and bool(better.any()):
            gradient = torch.where(better[:, None], grad(), gradient)
        size = torch.where(better, size, size / 2)
    return best
