"""Model predictive path integral (MPPI) planning, exactly as the paper's "Latent MPPI" section.

The solver is goal- and model-agnostic: it sees a ``rollout`` callable mapping candidate
action sequences to predictions and a ``cost`` callable scoring them. A new goal is a new
cost, never a new planner. Everything is batched over B episodes x N candidates: one call
of ``rollout`` and one of ``cost`` per refinement iteration.

Beside the paper's sampler (white noise of fixed sigma, the default, bit for bit) the solver
takes the sampling improvements of iCEM (Pinneri et al. 2020), each off by default: coloured
noise over the horizon (``noise_beta``), a sigma that shrinks over the iterations
(``sigma_decay``), and the best candidates carried into the next iteration and, shifted, into
the next control step (``elites``); and ``refine_steps`` on the final plan through the frozen
model: projected gradient descent through a differentiable rollout (:mod:`pdejepa.plan.refine`)
or Gauss-Newton through a linearised one (``refine="newton"``, :mod:`pdejepa.plan.newton`).
docs/planning.md says what each buys.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Callable

import torch

from pdejepa.limits import MAX_ITERATIONS, MAX_NOISE_BETA, MAX_SAMPLES, MAX_SIGMA, MAX_STEPS_WINDOW, MIN_TEMPERATURE
from pdejepa.plan.newton import Linearised, newton
from pdejepa.plan.noise import coloured
from pdejepa.plan.refine import refine
from pdejepa.problem import Problem
from pdejepa.threads import torch_threads

Rollout = Callable[[torch.Tensor], object]  # actions (B, N, H) -> predictions (any structure)
Cost = Callable[[object, torch.Tensor], torch.Tensor]  # (predictions, actions (B, N, H)) -> (B, N)
REFINERS = ("gradient", "newton")  # how refinement steps move the final plan (MPPIConfig.refine)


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
    noise_beta: float = 0.0  # the sampling noise's spectrum 1/f^beta over the horizon (0: white, the paper's)
    sigma_decay: float = 1.0  # sigma of iteration r: sigma * sigma_decay^r (1: fixed, the paper's)
    elites: int = 0  # best candidates kept into the next iteration and, shifted, the next step (0: none)
    refine_steps: int = 0  # refinement steps on the final plan through the model (0: none, the paper's)
    refine_rate: float = 0.05  # each one's largest move (newton: its stencil's spacing), a fraction of the box's width
    refine: str = "gradient"  # how: "gradient" (projected gradient descent) or "newton" (Gauss-Newton)

    def __post_init__(self) -> None:
        counts = ("n_samples", "iterations", "horizon", "elites", "refine_steps") + \
            (("first_iterations",) if self.first_iterations is not None else ())
        if not all(isinstance(getattr(self, k), numbers.Integral) and not isinstance(getattr(self, k), bool)
                   for k in counts):
            raise ValueError(f"MPPI counts ({', '.join(counts)}) must be integers: {self}")
        if not all(math.isfinite(v) for v in (self.sigma, self.temperature, self.a_min, self.a_max, self.a_init,
                                              self.noise_beta, self.sigma_decay, self.refine_rate)):
            raise ValueError(f"MPPI settings must be finite numbers: {self}")
        if self.temperature < MIN_TEMPERATURE or self.sigma > MAX_SIGMA or self.horizon > MAX_STEPS_WINDOW:
            raise ValueError(f"temperature must be >= {MIN_TEMPERATURE:g}, sigma <= {MAX_SIGMA:g} and horizon <= "
                             f"{MAX_STEPS_WINDOW} (float32 costs and weights stay finite): {self}")
        if not 0 <= self.noise_beta <= MAX_NOISE_BETA or not 0 < self.sigma_decay <= 1 or not 0 < self.refine_rate <= 1:
            raise ValueError(f"noise_beta must lie in [0, {MAX_NOISE_BETA:g}], sigma_decay and refine_rate in "
                             f"(0, 1]: {self}")
        if not 0 <= self.elites <= self.n_samples or not 0 <= self.refine_steps <= MAX_ITERATIONS:
            raise ValueError(f"elites must lie in 0..n_samples and refine_steps in 0..{MAX_ITERATIONS}: {self}")
        if self.refine not in REFINERS:
            raise ValueError(f"refine must be one of {', '.join(REFINERS)}: {self}")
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
    carry: torch.Tensor | None = None  # (B, E, H) the shifted elites for the next control step (elites > 0)


def initial_plan(batch: int, config: MPPIConfig, dtype: torch.dtype = torch.float32,
                 device: torch.device | str = "cpu") -> torch.Tensor:
    """The nominal plan before the first control step: a_init everywhere, (B, H)."""
    return torch.full((batch, config.horizon), config.a_init, dtype=dtype, device=device)


def shift(plan: torch.Tensor) -> torch.Tensor:
    """Warm start (a_1, ..., a_{H-1}, a_{H-1}) from the executed plan (a_0, ..., a_{H-1})."""
    return torch.cat((plan[..., 1:], plan[..., -1:]), dim=-1)


def weights(costs: torch.Tensor, temperature: float) -> torch.Tensor:
    """w_i = exp(-(J_i - min J) / lambda_T) / sum_j (...), over the last axis (an infinite cost
    weighs 0; a NaN or -inf cost, or no finite cost at all, would turn every weight NaN: refused)."""
    if not (costs > -math.inf).all() or not torch.isfinite(costs).any(dim=-1).all():  # (NaN > -inf is false)
        raise ValueError("the planner's costs are NaN or -inf, or infinite for every candidate: a goal, readout or "
                         "weight out of float32's range, a prediction that overflowed, or a cost unbounded below")
    shifted = costs - costs.min(dim=-1, keepdim=True).values
    return torch.softmax(-shifted / temperature, dim=-1)


def solve(rollout: Rollout, cost: Cost, plan: torch.Tensor, config: MPPIConfig,
          generator: torch.Generator | None = None, carry: torch.Tensor | None = None,
          gradient: Rollout | None = None, linearised: Linearised | None = None) -> MPPIResult:
    """R refinement iterations of MPPI from the nominal ``plan`` (B, H).

    Each samples A_i = clip(plan + eps_i, a_min, a_max), eps_i ~ N(0, sigma^2 I_H) (coloured
    over H with noise_beta > 0), scores the clipped candidates together with the carried elites
    (``carry``, (B, E, H), from the previous step's result; an elite's cost, once scored, is kept
    for the step's later iterations) and moves the plan to their softmax-weighted mean. With
    refine_steps > 0, ``gradient`` is a differentiable rollout that :func:`pdejepa.plan.refine.refine`
    descends through (refine "gradient"), ``linearised`` one that gives its Jacobian too, for
    :func:`pdejepa.plan.newton.newton` (refine "newton").
    """
    if plan.ndim != 2 or plan.shape[1] != config.horizon:
        raise ValueError(f"plan must be (B, {config.horizon}), got {tuple(plan.shape)}")
    refiner = gradient if config.refine == "gradient" else linearised
    if config.refine_steps and refiner is None:
        raise ValueError(f"refine_steps > 0 needs a differentiable rollout "
                         f"({'gradient' if config.refine == 'gradient' else 'linearised'}=)")
    b, h = plan.shape
    sigma = config.sigma
    elites = carry if config.elites else None
    elite_costs = None  # the carried elites' costs once scored: a candidate's cost is the same all step
    for _ in range(config.iterations):
        eps = coloured((b, config.n_samples, h), config.noise_beta, generator, plan.dtype, plan.device)
        samples = (plan[:, None, :] + sigma * eps).clamp(config.a_min, config.a_max)
        candidates = samples if elites is None else torch.cat((samples, elites.to(plan.dtype)), dim=1)
        scored = candidates if elite_costs is None else samples
        costs = cost(rollout(scored), scored)
        if costs.shape != scored.shape[:2]:
            raise ValueError(f"cost must return (B, N) = {tuple(scored.shape[:2])}, got {tuple(costs.shape)}")
        if scored is not candidates:
            costs = torch.cat((costs, elite_costs), dim=1)
        w = weights(costs.to(plan.dtype), config.temperature)
        # a convex combination of in-bound candidates; the clamp only undoes float rounding
        # (a mean of candidates all at a_max can come out one ulp above it)
        plan = (w[..., None] * candidates).sum(dim=1).clamp(config.a_min, config.a_max)
        if config.elites:
            best = costs.topk(config.elites, dim=1, largest=False)
            elites = candidates.gather(1, best.indices[..., None].expand(-1, -1, h))
            elite_costs = best.values
        sigma = sigma * config.sigma_decay
    if config.refine_steps:
        # on one thread: the sampled candidates' GEMMs split rows across threads, but the backward
        # pass of a few rows splits its sums, and the plan would depend on the thread count
        with torch_threads(1):
            plan = (refine if config.refine == "gradient" else newton)(
                refiner, cost, plan, config.refine_steps, config.refine_rate * (config.a_max - config.a_min),
                config.a_min, config.a_max)
    return MPPIResult(plan[:, 0], plan, shift(plan), None if elites is None else shift(elites))
