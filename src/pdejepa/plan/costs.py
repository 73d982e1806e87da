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

import torch

from pdejepa.limits import MAX_STEPS_WINDOW, MAX_WEIGHT
from pdejepa.plan.observables import OBSERVABLES
from pdejepa.problem import PROBLEMS, Problem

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
