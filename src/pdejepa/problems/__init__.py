"""The PDE problems pdejepa knows: one folder each (``ns2d``, ``transport1d``), one line here.

Every stage takes a problem by name (``--problem ns2d``, the default) and reads its
:class:`~pdejepa.problems.problem.Problem`. A problem's folder holds all of that PDE's code:
its simulator and plant, targets, corpus families, gymnasium env, baselines and operating
points. Adding one: docs/problems.md.
"""

from __future__ import annotations

from pdejepa.problems.problem import Observable, Problem
from pdejepa.problems.ns2d import NS2D
from pdejepa.problems.transport1d import TRANSPORT1D

PROBLEMS: dict[str, Problem] = {p.name: p for p in (NS2D, TRANSPORT1D)}
DEFAULT = "ns2d"


def get_problem(name: str | Problem) -> Problem:
    """A problem by name (a Problem passes through); a ValueError naming the known ones."""
    if isinstance(name, Problem):
        return name
    try:
        return PROBLEMS[name]
    except KeyError:
        raise ValueError(f"unknown problem {name!r}; known: {', '.join(PROBLEMS)}") from None


__all__ = ["DEFAULT", "PROBLEMS", "Observable", "Problem", "get_problem"]


def problem_table() -> str:
    """The Markdown table of what each problem sets (docs/problems.md holds it; a test compares)."""
    def box(p):
        return f"[{p.action_low:g}, {p.action_high:g}], a_ref {p.a_ref:g}"

    rows = [
        ("`state_shape`, `channels`", lambda p: f"{p.state_shape}: {', '.join(p.channels)}"),
        ("`dt`, `n_steps`", lambda p: f"{p.dt:g} s, {p.n_steps}"),
        ("`hold`, `stride`", lambda p: f"{p.hold}, {p.stride}"),
        ("action box, `a_ref`", box),
        ("`field_scale`, `field_transform`, `patch`", lambda p: f"{p.field_scale:g}, {p.field_transform}, {p.patch}"),
        ("`targets`", lambda p: ", ".join(p.targets)),
        ("`observables` (`tracked`)", lambda p: f"{', '.join(p.observables)} ({p.tracked})"),
        ("`families`", lambda p: ", ".join(p.families)),
        ("`init_kinds`", lambda p: ", ".join(p.init_kinds)),
        ("`corpus` presets", lambda p: ", ".join(p.corpus)),
        ("`points`", lambda p: ", ".join(p.points)),
        ("`baselines`", lambda p: ", ".join(p.baselines)),
        ("true-model MPPI's cost", lambda p: f"{p.true_model_point}, {p.true_model_horizon} steps"
         if p.true_model_point else "the native reward"),
        ("optimal schedule", lambda p: "—" if p.optimal is None else f"{p.optimal.iterations} Adam steps, lr {p.optimal.lr:g}, "
         + ("from a constant " + format(p.optimal.init, "g") if p.optimal.init is not None else "from the plant's start")
         + (", best kept" if p.optimal.keep_best else "")),
        ("`reward` cost term", lambda p: "—" if p.reward_action_weight is None else f"λ_a = {p.reward_action_weight:g}"),
        ("RL env, budget", lambda p: "—" if p.rl is None else f"{p.rl.env_id}, {p.rl.timesteps:.0e}"),
        ("`train_presets`", lambda p: ", ".join(p.train_presets) or "—"),
        ("quickstart rows", lambda p: "—" if p.quickstart is None else ", ".join(r.controller for r in p.quickstart.rows)),
    ]
    problems = list(PROBLEMS.values())
    lines = ["| field | " + " | ".join(f"`{p.name}`" for p in problems) + " |",
             "|---|" + "---|" * len(problems)]
    lines += ["| " + " | ".join([name] + [value(p) for p in problems]) + " |" for name, value in rows]
    return "\n".join(lines)
