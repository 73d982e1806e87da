"""The reaction-diffusion PDE's section of ``pdejepa reproduce`` (not in the paper): the Gym's
stabilisation task with the committed model (its points as ``pdejepa tune`` chose them on seeds
100+), the RL policies and the baselines, on the quickstart's 50 seeded episodes."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from pdejepa.eval.evaluation import Evaluation
from pdejepa.problems.reaction_diffusion1d import QUICKSTART, REACTION_DIFFUSION1D
from pdejepa.reproduce.report import Section, Settings, fmt, paired_line, table, values

ROWS = (*(row.controller for row in QUICKSTART.rows), "true-mppi", "optimal")
LABELS = {**{row.controller: row.label for row in QUICKSTART.rows},
          "true-mppi": "true-model MPPI (exact plant, stabilise-l2's cost)",
          "optimal": "optimal open-loop schedule (exact plant, the Gym's reward)"}


def plan_reaction_diffusion(s: Settings) -> list:
    """The quickstart's rows (its points as tuned, its sampler), then true-model MPPI and the
    optimal schedule, on the same seeds."""
    from pdejepa.eval.quickstart import quickstart_evaluations
    from pdejepa.eval.registry import exact_point

    problem = REACTION_DIFFUSION1D
    rows = [replace(ev, point=ev.point and s.sized(ev.point), mppi=s.mppi)
            for _, ev in quickstart_evaluations(problem, s.seeds(50), precision=s.precision)]
    target = rows[0].target
    rows += [Evaluation(controller="true-mppi", target=target, seeds=s.seeds(50), problem=problem.name,
                        point=s.sized(exact_point(problem.name), true_model=True), mppi=s.mppi),
             Evaluation(controller="optimal", target=target, seeds=s.seeds(50), problem=problem.name,
                        optimal_iterations=s.optimal_iterations)]
    assert tuple(ev.controller for ev in rows) == ROWS
    return [(f"reaction_diffusion/{ev.controller}", ev) for ev in rows]


def build_reaction_diffusion(s: Settings, runs: dict, fig_dir: Path) -> Section:
    sec = Section("reaction_diffusion", "10. The reaction-diffusion PDE (not in the paper): the Gym's stabilisation task")
    body = [[LABELS[c], f"{fmt(values(runs[f'reaction_diffusion/{c}'], 'native_reward'), 2)} "
             f"({len(runs[f'reaction_diffusion/{c}']['episodes'])})",
             fmt(values(runs[f"reaction_diffusion/{c}"], "final_rd-l2"), 4)] for c in ROWS]
    sec.lines += table(["controller", "reward (episodes)", "final ‖u‖"], body)
    sec.lines.append("")
    for c in ("stabilise-latent", "stabilise-field"):
        for other in ("ppo", "backstepping"):
            sec.lines.append(paired_line(runs[f"reaction_diffusion/{c}"], runs[f"reaction_diffusion/{other}"],
                                         "native_reward", True, f"{LABELS[c]} − {LABELS[other]}, reward", 2,
                                         ("JEPA", other)))
    sec.lines += ["", "The JEPA rows plan with the points `pdejepa tune` wrote beside the model (seeds 100+)."]
    return sec


SECTIONS = {"reaction_diffusion": (plan_reaction_diffusion, build_reaction_diffusion)}
