"""Planner costs: the only thing a control task changes (paper, eqs. latent-cost and
observable-cost).

A cost is a callable ``(predictions, actions (B, N, H)) -> (B, N)``, lower is better. The
goal (target latents, target observable values, a fixed latent or a scalar setpoint) is
bound into the cost object; the planner and the world model never see it. Goals broadcast
against the predictions, so a fixed target is just a goal without a horizon axis.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable

import torch

Readout = Callable[[torch.Tensor], torch.Tensor]  # latents (..., D) -> observable (...)


@dataclass(frozen=True)
class CostWeights:
    """Weights of a tracking cost: ``scale`` is alpha (latent) or beta (observable);
    ``steps`` is the scored subset of rollout steps (1-based, None = all of 1..H)."""

    scale: float
    action_weight: float  # lambda_a
    a_ref: float = 2.0
    steps: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.scale, self.action_weight, self.a_ref)):
            raise ValueError(f"cost weights must be finite numbers, got {self}")
        if self.scale < 0 or self.action_weight < 0:
            raise ValueError(f"cost weights must be >= 0, got {self}")
        if self.steps is not None and not self.steps:
            raise ValueError("cost steps must name at least one rollout step (None = all)")

    def step_mask(self, horizon: int, like: torch.Tensor) -> torch.Tensor:
        """(H,) 0/1 selector of the scored rollout steps."""
        if self.steps is None:
            return torch.ones(horizon, dtype=like.dtype, device=like.device)
        if any(not 1 <= s <= horizon for s in self.steps):
            raise ValueError(f"cost steps {self.steps} must lie in 1..{horizon}")
        mask = torch.zeros(horizon, dtype=like.dtype, device=like.device)
        mask[[s - 1 for s in self.steps]] = 1.0
        return mask


def action_penalty(actions: torch.Tensor, w: CostWeights) -> torch.Tensor:
    """lambda_a * sum_h (a_h - a_ref)^2 over all H actions: (B, N, H) -> (B, N)."""
    return w.action_weight * (actions - w.a_ref).square().sum(dim=-1)


@dataclass(frozen=True)
class LatentTracking:
    """alpha * sum_{h in H} ||z_hat_{t+h} - z*_{t+h}||^2 + action penalty.

    predictions (B, N, H, D); goal broadcastable to them: (B, 1, H, D) for a tracked
    sequence, (D,) for a fixed encoded field.
    """

    weights: CostWeights
    goal: torch.Tensor

    def __call__(self, predictions: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        err = (predictions - self.goal).square().sum(dim=-1)  # (B, N, H)
        mask = self.weights.step_mask(err.shape[-1], err)
        return self.weights.scale * (err * mask).sum(dim=-1) + action_penalty(actions, self.weights).to(err.dtype)


@dataclass(frozen=True)
class ObservableTracking:
    """beta * sum_{h in H} (q(z_hat_{t+h}) - q*_{t+h})^2 + action penalty.

    ``readout`` maps predictions (B, N, H, D) to (B, N, H); goal broadcastable to that:
    (B, 1, H) for a tracked sequence, a 0-d tensor for a scalar setpoint.
    """

    weights: CostWeights
    readout: Readout = field(repr=False)
    goal: torch.Tensor

    def __call__(self, predictions: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        err = (self.readout(predictions) - self.goal).square()  # (B, N, H)
        mask = self.weights.step_mask(err.shape[-1], err)
        return self.weights.scale * (err * mask).sum(dim=-1) + action_penalty(actions, self.weights).to(err.dtype)


@dataclass(frozen=True)
class OperatingPoint:
    """A named task configuration: which cost interface, its weights, the MPPI temperature,
    and, for fixed-target regulation, the kind of fixed goal."""

    interface: str  # "latent" or "observable"
    weights: CostWeights
    temperature: float = 0.1
    fixed: bool = False  # True: a single goal (encoded field or scalar setpoint) for all h
    setpoint: float | None = None  # the scalar q* of observable regulation

    def __post_init__(self) -> None:
        if self.interface not in ("latent", "observable"):
            raise ValueError(f"interface must be 'latent' or 'observable', got {self.interface!r}")
        if not (math.isfinite(self.temperature) and self.temperature > 0):
            raise ValueError(f"the MPPI temperature must be a finite number > 0, got {self.temperature}")
        if self.setpoint is not None and not math.isfinite(self.setpoint):
            raise ValueError(f"the setpoint must be a finite number, got {self.setpoint}")
        if self.setpoint is not None and not (self.fixed and self.interface == "observable"):
            raise ValueError("a setpoint applies only to observable regulation (e.g. ke-regulate)")


def adjust_point(point: OperatingPoint, scale: float | None = None, action_weight: float | None = None,
                 steps: tuple[int, ...] | None = None, temperature: float | None = None,
                 setpoint: float | None = None) -> OperatingPoint:
    """A named operating point with some of its numbers replaced (None keeps the named value).

    Checked where each number is used: the weights and setpoint here (the dataclasses), the
    steps against the horizon by the cost, the temperature by ``MPPIConfig``.
    """
    def given(**values):
        return {k: v for k, v in values.items() if v is not None}

    weights = dataclasses.replace(point.weights, **given(scale=scale, action_weight=action_weight, steps=steps))
    return dataclasses.replace(point, weights=weights, **given(temperature=temperature, setpoint=setpoint))


# The paper's operating points ("Latent MPPI", "Fixed kinetic-energy regulation").
# The two regulation weights are not given in the paper; chosen here so that the cost spread
# is O(lambda_T) and documented in docs/planning.md.
OPERATING_POINTS: dict[str, OperatingPoint] = {
    "latent-tracking": OperatingPoint("latent", CostWeights(1.0, 0.0)),
    "latent-reward": OperatingPoint("latent", CostWeights(0.05, 0.05)),
    "ke-reward": OperatingPoint("observable", CostWeights(1.0, 0.05)),
    "ke-tracking": OperatingPoint("observable", CostWeights(100.0, 0.05)),
    "ke-aperiodic": OperatingPoint("observable", CostWeights(1.0, 0.0), temperature=0.004),
    "ke-regulate": OperatingPoint("observable", CostWeights(100.0, 0.0), fixed=True, setpoint=0.232),
    "latent-regulate": OperatingPoint("latent", CostWeights(1.0, 0.01, steps=(5,)), fixed=True),
}
