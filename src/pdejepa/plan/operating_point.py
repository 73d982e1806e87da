"""Operating points: a task's cost string with the solver settings it plans with (a named
point of a problem, a tuned file's or the command line's), the solver presets (``--solver``) they
start from, and the setpoint integrator of offset-free regulation."""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from pdejepa.fill import harmonic_fill
from pdejepa.limits import (MAX_ITERATIONS, MAX_NOISE_BETA, MAX_SAMPLES, MAX_SETPOINT, MAX_SIGMA, MAX_STEPS_WINDOW,
                            MIN_TEMPERATURE)
from pdejepa.plan.costs import Objective
from pdejepa.plan.mppi import REFINERS, MPPIConfig
from pdejepa.problem import Problem, get_problem

# what each annotated type of an OperatingPoint's settings accepts (a bool is no number here)
_SETTING_TYPES: dict[str, tuple[str, Callable[[object], bool]]] = {
    "int": ("an integer", lambda v: isinstance(v, int) and not isinstance(v, bool)),
    "float": ("a real number", lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)),
    "bool": ("a bool (True or False)", lambda v: isinstance(v, bool)),
    "str": ("a string", lambda v: isinstance(v, str)),
}


@dataclass(frozen=True)
class OperatingPoint:
    """A named task configuration: its cost string, the MPPI temperature that fits the cost's
    scale (the solver's default unless the point needs its own), and the kind of goal: the
    target trajectory, or with ``fixed`` the target's final field (``setpoint``: a scalar q*
    for the observable terms) at every rollout step. ``integral`` (with a setpoint): the gain of
    offset-free regulation, :class:`SetpointIntegrator`. ``sigma``, ``horizon``, ``samples``,
    ``iterations`` and ``first_iterations`` replace the solver's sampling spread, horizon, candidate
    count and refinement counts where the problem needs its own (a wider action box, a longer delay,
    a longer rollout to pay for, a first plan far from a_init). ``goal_window``: each rollout step's
    field and observable goals are the target's mean over the native steps its action is held
    (:func:`pdejepa.target.window_means`), not the frame the step ends on; the latent goal stays
    the frame's."""

    cost: str
    temperature: float = MPPIConfig.temperature
    fixed: bool = False
    setpoint: float | None = None
    sigma: float | None = None
    horizon: int | None = None
    samples: int | None = None
    iterations: int | None = None
    integral: float | None = None
    first_iterations: int | None = None
    noise_beta: float | None = None  # the sampler's settings beside the paper's (MPPIConfig's docs)
    sigma_decay: float | None = None
    elites: int | None = None
    refine_steps: int | None = None
    refine: str | None = None  # how the refine steps move the plan (MPPIConfig.refine)
    cost_from: int | None = None  # the state terms' first scored rollout step (Objective.state_from)
    goal_window: bool | None = None  # field and observable goals: the target's mean over each held action's window

    def __post_init__(self) -> None:
        self._check_types()
        objective = Objective(self.cost)
        objective.terms  # parse now: a bad cost string fails before anything runs
        if not (math.isfinite(self.temperature) and self.temperature >= MIN_TEMPERATURE):
            raise ValueError(f"the MPPI temperature must be a finite number > 0, at least {MIN_TEMPERATURE:g} "
                             f"(--temperature), got {self.temperature}")
        if self.sigma is not None and not (math.isfinite(self.sigma) and 0 < self.sigma <= MAX_SIGMA):
            raise ValueError(f"the MPPI sigma must be a finite number > 0 and <= {MAX_SIGMA:g}, got {self.sigma}")
        if self.cost_from is not None and not 1 <= self.cost_from <= MAX_STEPS_WINDOW:
            raise ValueError(f"the cost's first scored step (--cost-from) must be in 1..{MAX_STEPS_WINDOW}, "
                             f"got {self.cost_from}")
        if self.horizon is not None and self.horizon < 1:
            raise ValueError(f"the MPPI horizon must be >= 1, got {self.horizon}")
        if self.samples is not None and not 1 <= self.samples <= MAX_SAMPLES:
            raise ValueError(f"the MPPI sample count (--samples) must be in 1..{MAX_SAMPLES}, got {self.samples}")
        if self.iterations is not None and not 1 <= self.iterations <= MAX_ITERATIONS:
            raise ValueError(f"the MPPI iteration count (--iterations) must be in 1..{MAX_ITERATIONS}, "
                             f"got {self.iterations}")
        if self.first_iterations is not None and not 1 <= self.first_iterations <= MAX_ITERATIONS:
            raise ValueError(f"the MPPI first plan's iteration count (--first-iterations) must be in "
                             f"1..{MAX_ITERATIONS}, got {self.first_iterations}")
        beta = self.noise_beta
        if beta is not None and not (math.isfinite(beta) and 0 <= beta <= MAX_NOISE_BETA):
            raise ValueError(f"the noise's exponent (--noise-beta) must be a number in [0, {MAX_NOISE_BETA:g}], "
                             f"got {self.noise_beta}")
        if self.sigma_decay is not None and not (math.isfinite(self.sigma_decay) and 0 < self.sigma_decay <= 1):
            raise ValueError(f"the sigma decay (--sigma-decay) must be a number in (0, 1], got {self.sigma_decay}")
        if self.refine_steps is not None and not 0 <= self.refine_steps <= MAX_ITERATIONS:
            raise ValueError(f"the refinement step count (--refine-steps) must be in 0..{MAX_ITERATIONS}, "
                             f"got {self.refine_steps}")
        if self.refine is not None and self.refine not in REFINERS:
            raise ValueError(f"the refinement (--refine) must be one of {', '.join(REFINERS)}, got {self.refine!r}")
        samples = self.samples or MPPIConfig.n_samples
        if self.elites is not None and not 0 <= self.elites <= samples:
            raise ValueError(f"the carried elites (--elites) must be in 0..{samples} (the candidates, --samples), "
                             f"got {self.elites}")
        if self.goal_window and not self.windowable:
            raise ValueError(f"a goal window (--goal-window) averages a tracked field or observable goal over each "
                             f"held action's native steps; the cost {self.cost!r} "
                             + ("holds a fixed goal (--no-goal-window plans it without one)" if self.fixed
                                else "tracks none"))
        if self.setpoint is not None:
            if not (math.isfinite(self.setpoint) and abs(self.setpoint) <= MAX_SETPOINT):
                raise ValueError(f"the setpoint must be a finite number within ±{MAX_SETPOINT:g}, got {self.setpoint}")
            if not self.fixed:
                raise ValueError("a setpoint applies only to regulation (a fixed goal, e.g. ke-regulate)")
            goals = objective.needs("goal")
            if len(goals) != 1 or goals & {"latent", "field"}:
                raise ValueError(f"a setpoint is the goal of one observable; the cost {self.cost!r} compares "
                                 f"with {sorted(goals) or 'nothing'}")
        if self.integral is not None:
            if not (math.isfinite(self.integral) and self.integral > 0):
                raise ValueError(f"the integral gain must be a finite number > 0, got {self.integral}")
            if self.setpoint is None:
                raise ValueError("integral action moves a setpoint: give the point a setpoint (e.g. mean-regulate)")

    def _check_types(self) -> None:
        """A ValueError naming the setting (and its flag) whose value is not of its field's type: a
        count of 2.5 or a horizon of true (a tuned file's JSON) would otherwise fail deep in torch."""
        for f in dataclasses.fields(self):
            kind, _, optional = f.type.partition(" | ")  # "int | None" -> ("int", "None")
            value = getattr(self, f.name)
            what, accepts = _SETTING_TYPES[kind]
            if not (accepts(value) or (optional and value is None)):
                raise ValueError(f"the operating point's {f.name} (--{f.name.replace('_', '-')}) must be "
                                 f"{what}{' or None' if optional else ''}, got {value!r}")

    @property
    def objective(self) -> Objective:
        return Objective(self.cost, self.cost_from or 1)

    @property
    def windowable(self) -> bool:
        """Whether a goal window can apply: the point tracks (not fixed) a field or an observable."""
        return not self.fixed and bool(self.objective.needs("goal") - {"latent"})

    def solver(self, mppi: MPPIConfig) -> MPPIConfig:
        """``mppi`` with this point's temperature (and its other solver settings, where it has them)."""
        own = {k: v for k, v in dict(sigma=self.sigma, horizon=self.horizon, n_samples=self.samples,
                                     iterations=self.iterations, first_iterations=self.first_iterations,
                                     noise_beta=self.noise_beta, sigma_decay=self.sigma_decay, elites=self.elites,
                                     refine_steps=self.refine_steps, refine=self.refine).items()
               if v is not None}
        return dataclasses.replace(mppi, temperature=self.temperature, **own)


class SetpointIntegrator:
    """Offset-free regulation: a model that is slightly wrong about which action holds the
    setpoint settles the closed loop beside it. At every plan (each ``act``) this moves the setpoint that
    the cost compares predictions with by ``gain`` x (setpoint - the observable of the measured
    frame), per episode (integral action on the measured error, as offset-free MPC does), so
    that a steady state is only possible where the measurement itself sits at the setpoint. It
    reads the measurement only, and the point's observable from it (the problem's formula)."""

    def __init__(self, point: OperatingPoint, observable: Callable, n_episodes: int) -> None:
        self.gain, self.setpoint, self.observable = point.integral, point.setpoint, observable
        self.part = SetpointIntegrator.observable_of(point)
        self.offset = np.zeros(n_episodes)

    @classmethod
    def of(cls, point: OperatingPoint, problem, n_episodes: int) -> "SetpointIntegrator | None":
        """``point``'s integrator over ``n_episodes`` episodes of ``problem``; None without integral action."""
        if point.integral is None:
            return None
        return cls(point, problem.observable(cls.observable_of(point)), n_episodes)

    @staticmethod
    def observable_of(point: OperatingPoint) -> str:
        """The one observable ``point``'s setpoint is the goal of (its __post_init__ checks there is one)."""
        return next(iter(point.objective.needs("goal")))

    def update(self, measurement: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Accumulate this plan's error: ``measurement`` (B, *state_shape); where ``mask`` (B, *grid)
        hides points, the observable reads them filled from the observed ones (:func:`harmonic_fill`),
        not the zeros a sensor leaves there, which would settle the loop beside the setpoint."""
        measurement = np.asarray(measurement) if mask is None else harmonic_fill(measurement, mask)
        self.offset += self.gain * (self.setpoint - np.asarray(self.observable(measurement)))

    def goal(self, dtype: torch.dtype, device) -> torch.Tensor:
        """The moved setpoints, (B, 1, 1): broadcast against (B, N, H) predictions."""
        return torch.as_tensor(self.setpoint + self.offset, dtype=dtype, device=device)[:, None, None]


def adjust_point(point: OperatingPoint, cost: str | None = None, **changes) -> OperatingPoint:
    """A named operating point with some of its settings (:class:`OperatingPoint`'s fields)
    replaced; None keeps the named one."""
    unknown = set(changes) - {f.name for f in dataclasses.fields(OperatingPoint)}
    if unknown:
        raise TypeError(f"not an operating point's setting: {', '.join(sorted(unknown))}")
    return dataclasses.replace(point, **{k: v for k, v in dict(cost=cost, **changes).items() if v is not None})


def fast_sampler(point: OperatingPoint) -> OperatingPoint:
    """``point`` planned with an eighth of its candidates (at least 16) in two iterations, made
    to count by iCEM's sampler (noise coloured as 1/f^2, the best eighth carried over) and one
    Gauss-Newton step on the final plan: docs/planning.md measures it against the paper's sampler."""
    n = max(16, (point.samples or MPPIConfig.n_samples) // 8)
    return dataclasses.replace(point, samples=n, iterations=min(2, point.iterations or MPPIConfig.iterations),
                               noise_beta=2.0, elites=max(1, n // 8), refine_steps=1, refine="newton")


# the solver presets (--solver): what a point's sampling settings start from, before its flags
SOLVERS: dict[str, Callable[[OperatingPoint], OperatingPoint]] = {"mppi": lambda point: point, "icem": fast_sampler}

GENERIC = "latent-mppi"  # the operating point given entirely on the command line (--cost)


def operating_points(problem: str | Problem) -> dict[str, OperatingPoint]:
    """``problem``'s named operating points (its ``points`` settings), checked."""
    return dict(_points(get_problem(problem).name))


@functools.lru_cache(maxsize=None)
def _points(name: str) -> tuple[tuple[str, OperatingPoint], ...]:
    return tuple((k, OperatingPoint(**spec)) for k, spec in get_problem(name).points.items())
