"""Model predictive path integral (MPPI) planning, exactly as the paper's "Latent MPPI" section.

The solver is goal- and model-agnostic: it sees a ``rollout`` callable mapping candidate
action sequences to predictions and a ``cost`` callable scoring them. A new goal is a new
cost, never a new planner. Everything is batched over B episodes x N candidates: one call
of ``rollout`` and one of ``cost`` per refinement iteration.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

import torch

from pdejepa.limits import MAX_ITERATIONS, MAX_SAMPLES
from pdejepa.problem import Problem

Rollout = Callable[[torch.Tensor], object]  # actions (B, N, H) -> predictions (any structure)
Cost = Callable[[object, torch.Tensor], torch.Tensor]  # (predictions, actions (B, N, H)) -> (B, N)


@dataclass(frozen=True)
class MPPIConfig:
    """The paper's planner settings (hyperparameter table)."""

    n_samples: int = 512  # N_s
    iterations: int = 3  # R
    first_iterations: int | None = None  # R at an episode's first plan (None: R), docstring of `first_plan`
    sigma: float = 0.6
    horizon: int = 5  # H, in control steps
    temperature: float = 0.1  # lambda_T
    a_min: float = -1.0  # the action box and the nominal plan's start: a controller plans in its
    a_max: float = 1.0  # problem's box from its a_ref (:meth:`within`); these defaults are a unit box
    a_init: float = 0.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.sigma, self.temperature, self.a_min, self.a_max, self.a_init)):
            raise ValueError(f"MPPI settings must be finite numbers: {self}")
        if self.n_samples < 1 or self.iterations < 1 or self.horizon < 1:
            raise ValueError(f"n_samples, iterations and horizon must be >= 1: {self}")
        if self.n_samples > MAX_SAMPLES or max(self.iterations, self.first_iterations or 1) > MAX_ITERATIONS:
            raise ValueError(f"MPPI takes at most {MAX_SAMPLES} samples and {MAX_ITERATIONS} iterations: {self}")
        if self.first_iterations is not None and self.first_iterations < 1:
            raise ValueError(f"first_iterations must be >= 1 (or None: iterations): {self}")
        if self.sigma <= 0 or self.temperature <= 0:
            raise ValueError(f"sigma and temperature must be > 0: {self}")
        if not self.a_min <= self.a_init <= self.a_max:
            raise ValueError(f"a_init must lie in [a_min, a_max]: {self}")


    def first_plan(self) -> "MPPIConfig":
        """These settings at an episode's first plan. Every later plan refines the shifted plan of
        the step before; the first starts cold at a_init, and where the best first action lies
        many sigmas away (the transport PDE's large initial states: docs/transport_control.md)
        R iterations cannot reach it, so it gets ``first_iterations`` of its own."""
        if self.first_iterations is None:
            return self
        return dataclasses.replace(self, iterations=self.first_iterations)

    def within(self, problem: Problem) -> "MPPIConfig":
        """These settings in ``problem``'s action box, the plan starting at its a_ref."""
        return dataclasses.replace(self, a_min=problem.action_low, a_max=problem.action_high, a_init=problem.a_ref)


@dataclass(frozen=True)
class MPPIResult:
    """One control step's outcome, all (B, ...) tensors."""

    action: torch.Tensor  # (B,) the executed first action of the final nominal plan
    plan: torch.Tensor  # (B, H) the final nominal plan
    warm_start: torch.Tensor  # (B, H) the shifted plan for the next control step


def initial_plan(batch: int, config: MPPIConfig, dtype: torch.dtype = torch.float32,
                 device: torch.device | str = "cpu") -> torch.Tensor:
    """The nominal plan before the first control step: a_init everywhere, (B, H)."""
    return torch.full((batch, config.horizon), config.a_init, dtype=dtype, device=device)


def shift(plan: torch.Tensor) -> torch.Tensor:
    """Warm start (a_1, ..., a_{H-1}, a_{H-1}) from the executed plan (a_0, ..., a_{H-1})."""
    return torch.cat((plan[..., 1:], plan[..., -1:]), dim=-1)


def weights(costs: torch.Tensor, temperature: float) -> torch.Tensor:
    """w_i = exp(-(J_i - min J) / lambda_T) / sum_j (...), over the last axis."""
    shifted = costs - costs.min(dim=-1, keepdim=True).values
    return torch.softmax(-shifted / temperature, dim=-1)


def solve(rollout: Rollout, cost: Cost, plan: torch.Tensor, config: MPPIConfig,
          generator: torch.Generator | None = None) -> MPPIResult:
    """R refinement iterations of MPPI from the nominal ``plan`` (B, H).

    Each samples A_i = clip(plan + eps_i, a_min, a_max), eps_i ~ N(0, sigma^2 I_H), scores
    the clipped candidates and moves the plan to their softmax-weighted mean.
    """
    if plan.ndim != 2 or plan.shape[1] != config.horizon:
        raise ValueError(f"plan must be (B, {config.horizon}), got {tuple(plan.shape)}")
    b, h = plan.shape
    gen_device = generator.device if generator is not None else plan.device
    for _ in range(config.iterations):
        eps = torch.randn((b, config.n_samples, h), generator=generator, device=gen_device,
                          dtype=plan.dtype).to(plan.device)
        candidates = (plan[:, None, :] + config.sigma * eps).clamp(config.a_min, config.a_max)
        costs = cost(rollout(candidates), candidates)
        if costs.shape != (b, config.n_samples):
            raise ValueError(f"cost must return (B, N) = {(b, config.n_samples)}, got {tuple(costs.shape)}")
        w = weights(costs.to(plan.dtype), config.temperature)
        # a convex combination of in-bound candidates; the clamp only undoes float rounding
        # (a mean of candidates all at a_max can come out one ulp above it)
        plan = (w[..., None] * candidates).sum(dim=1).clamp(config.a_min, config.a_max)
    return MPPIResult(plan[:, 0], plan, shift(plan))
