"""The reaction-diffusion PDE's section of ``pdejepa reproduce`` (not in the paper): the Gym's
stabilisation task with the committed model (its points as ``pdejepa tune`` chose them on seeds
100+), the RL policies and the baselines, on the quickstart's 50 seeded episodes."""

from __future__ import annotations

from pathlib import Path

from pdejepa.eval.evaluation import Evaluation
from pdejepa.plan.costs import SOLVERS, operating_points
from pdejepa.problems.reaction_diffusion1d import QUICKSTART, REACTION_DIFFUSION1D
from pdejepa.reproduce.report import Section, Settings, fmt, paired_line, table, values

ROWS = (*(row.controller for row in QUICKSTART.rows), "true-mppi", "optimal")
LABELS = {**{row.controller: row.label for row in QUICKSTART.rows},
          "true-mppi": "true-model MPPI (exact plant, stabilise-l2's cost)",
          "optimal": "optimal open-loop schedule (exact plant, the Gym's reward)"}
POLICIES = {row.controller: row.checkpoint for row in QUICKSTART.rows if row.checkpoint}


def plan_reaction_diffusion(s: Settings) -> list:
    from pdejepa.checkpoint import COMMITTED
    from pdejepa.eval.registry import exact_point
    from pdejepa.eval.tuned import planned_point

    problem = REACTION_DIFFUSION1D
    target = problem.make_plant().target(QUICKSTART.target)
    model = str(COMMITTED / QUICKSTART.checkpoint)
    out = []
    for c in ROWS:
        point = operating_points(problem).get(c)
        ckpt = POLICIES.get(c, model if point else None)
        if c == "true-mppi":
            point = s.sized(exact_point(problem.name), true_model=True)
        elif point is not None:  # its tuned settings, the quickstart's sampler
            point = s.sized(planned_point(point, c, COMMITTED / ckpt, SOLVERS[QUICKSTART.solver], {})[0])
        out.append((f"reaction_diffusion/{c}", Evaluation(
            controller=c, target=target, seeds=s.seeds(50), problem=problem.name, point=point,
            checkpoint=None if ckpt is None else str(COMMITTED / ckpt), mppi=s.mppi, precision=s.precision,
            optimal_iterations=s.optimal_iterations if c == "optimal" else None)))
    return out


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
