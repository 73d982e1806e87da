"""Planner objectives: a weighted sum of cost terms, written as a string, the only thing a
control task changes (paper, eqs. latent-cost and observable-cost, generalised).

    "latent:1"                   alpha ||z_hat - z*||^2 (the paper's latent-L2 cost)
    "ke:100 + action:0.05"       beta (q_hat(z_hat) - q*)^2 + lambda_a (a - a_ref)^2
    "field:1 + action:0.05"      the decoded field's squared error to the goal field
    "latent:1@5 + action:0.01"   @ selects the scored rollout steps (1-based; 5, 3,4,5 or 3-5)
    "reward"                     the Gym's reward itself, on decoded fields

Grammar: ``TERM [+ TERM ...]``, ``TERM = NAME[:WEIGHT][@STEPS]`` (weight >= 0, default 1;
steps default all of 1..H). Terms (:data:`TERMS`; each value is (B, N, H) per rollout step,
summed over the scored steps and weighted):

* ``latent``: ||z_hat_h - z*_h||^2 (L2 to the encoded goal latents);
* ``field``: ||U_hat_h - U*_h||^2 / (grid points), the decoded state's squared error per grid
  point, in physical units (the cavity's: velocity^2; the Gym's reward scores the same sum / 2);
* any problem's observable, e.g. ``ke``: (q_hat(z_hat_h) - q*_h)^2 read by its scalar probe;
* ``field-OBS``, e.g. ``field-ke``: the same, with q computed from the decoded field;
* ``action``: (a_h - a_ref)^2, a_ref the problem's (the cavity's 2, the Gym's);
* ``effort``: |a_h - a_ref| (the transport reward's control cost is the sum of |U|);
* ``smooth``: (a_h - a_{h-1})^2, a_0 the action executed last (none before the first);
* ``reward`` (a problem whose reward is quadratic, the cavity's): minus the Gym's reward of the
  held native steps on decoded fields, stride * (||U_hat_h - U*_h||^2 / (2 ny nx) + (lambda_a / 2)
  (a_h - a_ref)^2), lambda_a the problem's ``reward_action_weight``.

A cost is a callable ``(predictions (B, N, H, D), actions (B, N, H)) -> (B, N)``, lower is
better, bound to one control step's :class:`Goal` and the readouts it needs (:class:`BoundCost`). The planner and
the world model never see the goal; a new goal is a new cost, and a new term one small class
and a registry line.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np
import torch

from pdejepa.limits import (MAX_ITERATIONS, MAX_NOISE_BETA, MAX_SAMPLES, MAX_SETPOINT, MAX_SIGMA, MAX_STEPS_WINDOW,
                            MAX_WEIGHT, MIN_TEMPERATURE)
from pdejepa.plan.mppi import REFINERS, MPPIConfig
from pdejepa.plan.observables import OBSERVABLES
from pdejepa.problem import PROBLEMS, Problem, get_problem

Readout = Callable[[torch.Tensor], torch.Tensor]  # latents (..., H, D) -> (..., H[, M])


@dataclass(frozen=True)
class Goal:
    """One control step's goal, each part broadcastable against (B, N, H, ...) predictions:
    (H, ...) for a tracked sequence, without the H axis for a fixed goal (a 0-d setpoint)."""

    latents: torch.Tensor | None = None  # (H, D) or (D,)
    fields: torch.Tensor | None = None  # (H, ny * nx * 2) or (ny * nx * 2,), flattened
    values: Mapping[str, torch.Tensor] = dataclasses.field(default_factory=dict)  # observable -> (H,), () or (B, 1, 1)
    last_action: torch.Tensor | None = None  # (B,) executed at the previous control step


@dataclass(frozen=True)
class Readouts:
    """How predictions are read: ``field`` decodes latents to flattened fields of
    ``field_shape``; ``probes`` maps an observable to its scalar probe; ``record`` describes
    them (for results.json)."""

    field: Readout | None = None
    field_shape: tuple[int, ...] = ()  # one state, (*grid, C): the field readout's out_shape
    probes: Mapping[str, Readout] = dataclasses.field(default_factory=dict)
    record: Mapping[str, dict] = dataclasses.field(default_factory=dict)


class Scored:
    """One batch of candidate predictions with each readout applied at most once. ``decode``:
    some term reads the decoded fields themselves, so the field error is taken from them too
    (otherwise it comes from the readout's quadratic form, without decoding)."""

    def __init__(self, latents: torch.Tensor, actions: torch.Tensor, goal: Goal, readouts: Readouts,
                 stride: int, decode: bool, problem: Problem, about: tuple | None = None) -> None:
        self.latents, self.actions, self.goal, self.readouts, self.stride = latents, actions, goal, readouts, stride
        self.decode, self.a_ref, self.reward_action_weight = decode, problem.a_ref, problem.reward_action_weight
        self.about = about  # the field readout's expansion about reference latents (:meth:`BoundCost.about`)

    @functools.cached_property
    def fields(self) -> torch.Tensor:
        """Decoded fields (B, N, H, ny * nx * 2)."""
        return self.readouts.field(self.latents)

    @functools.cached_property
    def _field_square_error(self) -> torch.Tensor:
        """||U_hat_h - U*_h||^2: (B, N, H)."""
        fast = getattr(self.readouts.field, "square_error", None)
        if fast is None or self.decode:
            return (self.fields - self.goal.fields).square().sum(dim=-1)
        return fast(self.latents, self.goal.fields, self.about)

    def field_error(self) -> torch.Tensor:
        """||U_hat_h - U*_h||^2 / (grid points) (the cavity's: / (ny nx)): (B, N, H)."""
        return self._field_square_error / math.prod(self.readouts.field_shape[:-1])

    def probe(self, name: str) -> torch.Tensor:
        return self.readouts.probes[name](self.latents)


class Term:
    """A cost term: ``per_step`` maps :class:`Scored` to (B, N, H). ``goal`` names the goal
    part it compares with, ``readout`` what it reads ("field", "probe" or None), ``problems``
    the problems it means something for (None: every one); ``decodes``: it reads the decoded
    fields themselves."""

    goal: str | None = None
    readout: str | None = None
    problems: tuple[str, ...] | None = None
    decodes = False

    def applies_to(self, problem: Problem) -> bool:
        return self.problems is None or problem.name in self.problems

    @property
    def reads_state(self) -> bool:
        """Whether the term reads the predicted states (not the actions alone)."""
        return self.goal is not None or self.readout is not None

    def per_step(self, s: Scored) -> torch.Tensor:
        raise NotImplementedError


class LatentTerm(Term):
    goal = "latent"

    def per_step(self, s):
        return (s.latents - s.goal.latents).square().sum(dim=-1)


class FieldTerm(Term):
    goal, readout = "field", "field"

    def per_step(self, s):
        return s.field_error()


def _owners(observable: str) -> tuple[str, ...]:
    return tuple(p.name for p in PROBLEMS.values() if observable in p.observables)


class ProbeTerm(Term):
    readout = "probe"

    def __init__(self, observable: str) -> None:
        self.goal = self.observable = observable
        self.problems = _owners(observable)

    def per_step(self, s):
        return (s.probe(self.observable) - s.goal.values[self.observable]).square()


class FieldObservableTerm(Term):
    readout, decodes = "field", True

    def __init__(self, observable: str) -> None:
        self.goal = self.observable = observable
        self.problems = _owners(observable)

    def per_step(self, s):
        fields = s.fields.reshape(*s.fields.shape[:-1], *s.readouts.field_shape)
        return (OBSERVABLES[self.observable](fields) - s.goal.values[self.observable]).square()


class SteadyTerm(Term):
    """||U_h - U_{h-1}||^2 / (grid points) of the decoded fields (0 at h = 1): a goal that asks
    for a steady state without naming it, e.g. beside a setpoint of one observable."""

    readout, decodes = "field", True

    def per_step(self, s):
        change = s.fields.diff(dim=-2).square().sum(dim=-1) / math.prod(s.readouts.field_shape[:-1])
        return torch.cat((torch.zeros_like(change[..., :1]), change), dim=-1)


class ActionTerm(Term):
    def per_step(self, s):
        return (s.actions - s.a_ref).square()


class EffortTerm(Term):
    def per_step(self, s):
        return (s.actions - s.a_ref).abs()


class SmoothTerm(Term):
    def per_step(self, s):
        a = s.actions
        if s.goal.last_action is None:
            return torch.cat((torch.zeros_like(a[..., :1]), a.diff(dim=-1).square()), dim=-1)
        previous = s.goal.last_action.to(a.dtype)[:, None, None].expand(*a.shape[:2], 1)
        return torch.cat((previous, a), dim=-1).diff(dim=-1).square()


class RewardTerm(Term):
    goal, readout = "field", "field"

    @property
    def problems(self) -> tuple[str, ...]:
        return tuple(p.name for p in PROBLEMS.values() if p.reward_action_weight is not None)

    def applies_to(self, problem: Problem) -> bool:
        return problem.reward_action_weight is not None

    def per_step(self, s):
        return s.stride * (s.field_error() / 2 + s.reward_action_weight / 2 * (s.actions - s.a_ref).square())


TERMS: dict[str, Callable[[], Term]] = {
    "latent": LatentTerm, "field": FieldTerm, "action": ActionTerm, "effort": EffortTerm, "smooth": SmoothTerm,
    "steady": SteadyTerm, "reward": RewardTerm,
    **{name: functools.partial(ProbeTerm, name) for name in OBSERVABLES},
    **{f"field-{name}": functools.partial(FieldObservableTerm, name) for name in OBSERVABLES},
}


_TERM = re.compile(r"^(?P<name>[a-z][a-z0-9-]*)(?::(?P<weight>[^@:]+))?(?:@(?P<steps>[0-9,\- ]+))?$")


@dataclass(frozen=True)
class WeightedTerm:
    name: str
    weight: float
    steps: tuple[int, ...] | None  # scored rollout steps, 1-based (None: all)

    @property
    def term(self) -> Term:
        return TERMS[self.name]()


def _steps(text: str, spec: str) -> tuple[int, ...]:
    bad = f"bad rollout steps @{text} in cost {spec!r}"
    steps = []
    for part in text.split(","):
        lo, dash, hi = (side.strip() for side in part.partition("-"))  # spaces around , and - only: "1 2" is no 12
        if not lo.isdigit() or (hi and not hi.isdigit()):
            raise ValueError(f"{bad}: expected e.g. @5, @3,4,5 or @3-5")
        if max(int(lo), int(hi or lo)) > MAX_STEPS_WINDOW:
            raise ValueError(f"rollout steps @{text} in cost {spec!r} go past {MAX_STEPS_WINDOW}, far beyond "
                             "any horizon")
        if dash and not (hi and int(lo) <= int(hi)):  # @5-3 or @3- would score fewer steps than written
            raise ValueError(f"{bad}: a range names both its ends, the first the lower (e.g. @3-5)")
        steps.extend(range(int(lo), int(hi or lo) + 1))
    if min(steps) < 1 or len(set(steps)) != len(steps):
        raise ValueError(f"{bad}: distinct steps from 1 up")
    return tuple(sorted(steps))


@functools.lru_cache(maxsize=64)
def parse_cost(spec: str) -> tuple[WeightedTerm, ...]:
    """The terms of a cost string (see the module docstring), checked: known names, finite
    weights in 0..MAX_WEIGHT, at least one term."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError("a cost must name at least one term, e.g. \"field:1 + action:0.05\"")
    terms = []
    for text in re.split(r"(?<![0-9][eE])\+", spec):  # the '+' of an exponent (1e+2) is a weight's
        m = _TERM.match(text.strip())
        if m is None:
            raise ValueError(f"bad cost term {text.strip()!r} in {spec!r}: expected NAME[:WEIGHT][@STEPS], "
                             "e.g. ke:100 or latent:1@5")
        name = m["name"]
        if name not in TERMS:
            raise ValueError(f"unknown cost term {name!r} in {spec!r}; known: {', '.join(sorted(TERMS))}")
        try:
            weight = 1.0 if m["weight"] is None else float(m["weight"])
        except ValueError:
            raise ValueError(f"bad weight {m['weight']!r} of term {name!r} in cost {spec!r}") from None
        if not (math.isfinite(weight) and 0 <= weight <= MAX_WEIGHT):
            raise ValueError(f"the weight of term {name!r} in cost {spec!r} (--cost) must be a finite number >= 0 "
                             f"and <= {MAX_WEIGHT:g}")
        terms.append(WeightedTerm(name, weight, None if m["steps"] is None else _steps(m["steps"], spec)))
    return tuple(terms)


def step_mask(steps: tuple[int, ...], horizon: int, like: torch.Tensor) -> torch.Tensor:
    """(H,) 0/1 selector of the scored rollout steps."""
    if any(not 1 <= s <= horizon for s in steps):
        raise ValueError(f"cost steps {steps} must lie in 1..{horizon}")
    mask = torch.zeros(horizon, dtype=like.dtype, device=like.device)
    mask[[s - 1 for s in steps]] = 1.0
    return mask


@dataclass(frozen=True)
class Objective:
    """A parsed cost string; :meth:`bind` makes the planner's cost for one control step."""

    spec: str
    # the state terms (those reading predictions) score rollout steps from this one on: the
    # steps before are set by the current state more than by the plan (a delay, a slow mode)
    state_from: int = 1

    @property
    def terms(self) -> tuple[WeightedTerm, ...]:
        return parse_cost(self.spec)

    def needs(self, part: str) -> set[str]:
        """The goal parts ("goal") or readouts ("readout": "field", probe names) the terms use."""
        out = set()
        for wt in self.terms:
            term = wt.term
            if part == "goal" and term.goal is not None:
                out.add(term.goal)
            elif part == "readout" and term.readout == "field":
                out.add("field")
            elif part == "readout" and term.readout == "probe":
                out.add(term.observable)
        return out

    def check_problem(self, problem: Problem) -> None:
        """A ValueError naming the first term that means nothing for ``problem``."""
        for wt in self.terms:
            term = wt.term
            if not term.applies_to(problem):
                raise ValueError(f"the cost term {wt.name!r} of {self.spec!r} is {', '.join(term.problems)}'s, not "
                                 f"{problem.name}'s (its observables: {', '.join(sorted(problem.observables))})")

    def check_horizon(self, horizon: int) -> None:
        for wt in self.terms:
            if wt.steps is not None:
                step_mask(wt.steps, horizon, torch.zeros(()))
        if not 1 <= self.state_from <= horizon:
            raise ValueError(f"the cost's first scored step (--cost-from {self.state_from}) must lie in 1..{horizon}")
        for wt in self.terms:
            if wt.steps is not None and wt.term.reads_state and max(wt.steps) < self.state_from:
                raise ValueError(f"the cost term {wt.name!r} scores rollout steps {list(wt.steps)}, all before the "
                                 f"first scored step (--cost-from {self.state_from}): it would score nothing")

    def bind(self, goal: Goal, readouts: Readouts, stride: int, problem: Problem) -> "BoundCost":
        """The cost of one control step of ``problem``: ``goal``, read through ``readouts``, one
        rollout step being ``stride`` native steps (the action terms centre on its a_ref)."""
        return BoundCost(self, goal, readouts, stride, problem)

    def describe(self) -> list[dict]:
        """The terms as JSON records (results.json names every weight)."""
        return [{**dataclasses.asdict(wt), **({"from_step": self.state_from} if self.state_from > 1
                                              and wt.term.reads_state else {})} for wt in self.terms]


class BoundCost:
    """An :class:`Objective` bound to one control step: ``cost(predictions (B, N, H, D), actions
    (B, N, H)) -> (B, N)``."""

    def __init__(self, objective: Objective, goal: Goal, readouts: Readouts, stride: int, problem: Problem,
                 field_about: tuple | None = None) -> None:
        self.objective, self.goal, self.readouts, self.stride, self.problem = objective, goal, readouts, stride, problem
        self.terms = [(wt, wt.term) for wt in objective.terms]
        self.decode = any(term.decodes for _, term in self.terms)
        self.field_about = field_about

    def __call__(self, predictions: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        s = Scored(predictions, actions, self.goal, self.readouts, self.stride, self.decode, self.problem,
                   self.field_about)
        state_from = self.objective.state_from
        total = None
        for wt, term in self.terms:
            per_step = term.per_step(s)
            if wt.steps is not None:
                per_step = per_step * step_mask(wt.steps, per_step.shape[-1], per_step)
            if state_from > 1 and term.reads_state:
                per_step = per_step * step_mask(tuple(range(state_from, per_step.shape[-1] + 1)),
                                                per_step.shape[-1], per_step)
            value = wt.weight * per_step.sum(dim=-1)
            total = value if total is None else total + value.to(total.dtype)
        return total

    def about(self, predictions: torch.Tensor) -> "BoundCost":
        """This cost for predictions near ``predictions`` (B, 1, H, D): the field readout's
        quadratic form expanded about them once (the same values up to rounding), so that a
        plan's gradient steps never decode a field; itself where no term reads the field so."""
        expand = getattr(self.readouts.field, "expansion", None)
        if expand is None or self.decode or "field" not in self.objective.needs("readout"):
            return self
        about = expand(predictions.detach(), self.goal.fields)
        return self if about is None else BoundCost(self.objective, self.goal, self.readouts, self.stride,
                                                    self.problem, about)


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

    def update(self, measurement: np.ndarray) -> None:
        """Accumulate this plan's error: ``measurement`` (B, *state_shape)."""
        self.offset += self.gain * (self.setpoint - np.asarray(self.observable(np.asarray(measurement))))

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
