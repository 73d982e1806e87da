"""The transport PDE's section of ``pdejepa reproduce`` (not in the paper): the Gym's
stabilisation task with the committed transport models and RL policies, beside the Gym
notebook's numbers (docs/transport_control.md)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from pdejepa.eval.evaluation import Evaluation
from pdejepa.plan.operating_point import adjust_point, operating_points
from pdejepa.problems.transport1d import TRANSPORT1D
from pdejepa.reproduce.report import Section, Settings, fmt, paired_line, table, values

# The transport PDE's task 1, beside the Gym notebook's numbers, with the committed
# transport model and RL policies (docs/transport_control.md); not a section of the paper.
TRANSPORT = ("backstepping", "constant-0", "ppo", "sac", "true-mppi", "stabilise-field", "stabilise-l2",
             "stabilise-latent")
TRANSPORT_LABELS = {"backstepping": "backstepping (full model)", "constant-0": "zero action",
                    "ppo": "PPO (committed policy)", "sac": "SAC (committed policy)",
                    "true-mppi": "true-model MPPI (exact plant, stabilise-l2's cost)",
                    "stabilise-field": "JEPA decoded-profile MPPI", "stabilise-l2": "JEPA L2-probe MPPI", "stabilise-latent": "JEPA latent MPPI (zero goal)"}
# The refitted predictor at the settings that meet task 1's goal (chosen on seeds 100..149;
# docs/transport_control.md, "The delay in the cost"): H 10 latent steps, the decoded profile scored
# from the 4th on, ten MPPI iterations at each episode's cold first plan.
REFIT = ("transport-cpu-refit", dict(cost="field:10@4-10 + effort:1", temperature=100.0, sigma=1.5, horizon=10,
                                     first_iterations=10))
REFIT_LABEL = "JEPA decoded-profile MPPI, refitted predictor, the delay in the cost (H 10)"
# The quickstart's model (`pdejepa train --preset transport-branch-cpu`) at the point `pdejepa tune`
# wrote beside it (tuning seeds 100+).
BRANCH_LABEL = "JEPA decoded-profile MPPI, branch-stage model, tuned point (the quickstart's)"


def plan_transport(s: Settings) -> list:
    from pdejepa.checkpoint import COMMITTED
    from pdejepa.eval.registry import exact_point
    from pdejepa.eval.quickstart import quickstart_evaluations

    problem = TRANSPORT1D
    target = problem.make_plant().target("zero")
    out = []
    for c in TRANSPORT:
        point = operating_points(problem).get(c)
        ckpt = {"ppo": "transport-ppo", "sac": "transport-sac"}.get(c, "transport-cpu" if point else None)
        if c == "true-mppi":
            point = s.sized(exact_point(problem.name), true_model=True)
        elif point is not None:
            point = s.sized(point)
        out.append((f"transport/{c}", Evaluation(
            controller=c, target=target, seeds=s.seeds(50), problem=problem.name, point=point,
            checkpoint=None if ckpt is None else str(COMMITTED / ckpt), mppi=s.mppi, precision=s.precision)))
    ckpt, settings = REFIT
    point = s.sized(adjust_point(operating_points(problem)["stabilise-field"], **settings))
    out.append(("transport/stabilise-field-refit", Evaluation(
        controller="stabilise-field", target=target, seeds=s.seeds(50), problem=problem.name, point=point,
        checkpoint=str(COMMITTED / ckpt), mppi=s.mppi, precision=s.precision)))
    branch = next(ev for row, ev in quickstart_evaluations(problem, s.seeds(50), precision=s.precision)
                  if row.controller == "stabilise-field")
    out.append(("transport/stabilise-field-branch", replace(branch, point=s.sized(branch.point), mppi=s.mppi)))
    return out


def build_transport(s: Settings, runs: dict, fig_dir: Path) -> Section:
    from pdejepa.problems.transport1d.plant import TransportPlant

    sec = Section("transport", "9. The transport PDE (not in the paper): the Gym's stabilisation task")
    published = TransportPlant.published_returns
    body = []
    for c in TRANSPORT:
        r = runs[f"transport/{c}"]
        pub = published.get(c)
        body.append([TRANSPORT_LABELS[c], f"{fmt(values(r, 'native_reward'), 2)} ({len(r['episodes'])})",
                     "" if pub is None else f"{pub:.2f}", fmt(values(r, "final_l2"), 2)])
    refit, branch = runs["transport/stabilise-field-refit"], runs["transport/stabilise-field-branch"]
    for label, r in ((REFIT_LABEL, refit), (BRANCH_LABEL, branch)):
        body.append([label, f"{fmt(values(r, 'native_reward'), 2)} ({len(r['episodes'])})", "",
                     fmt(values(r, "final_l2"), 2)])
    sec.lines += table(["controller", "reward (episodes)", "Gym notebook", "final ‖u‖"], body)
    jepa = runs["transport/stabilise-field"]  # the interface that stabilises (docs/transport_control.md)
    sec.lines.append("")
    for run, name in ((jepa, "JEPA decoded-profile MPPI"), (refit, "JEPA refitted, delay in the cost"),
                      (branch, "JEPA branch-stage model, tuned")):
        sec.lines += [paired_line(run, runs["transport/ppo"], "native_reward", True, f"{name} − PPO, reward", 2,
                                  ("JEPA", "PPO")),
                      paired_line(run, runs["transport/backstepping"], "native_reward", True,
                                  f"{name} − backstepping, reward", 2, ("JEPA", "backstepping"))]
    sec.lines += ["", f"Gym notebook: {TransportPlant.published_source}; its PPO and SAC are its own policies."]
    return sec


SECTIONS = {"transport": (plan_transport, build_transport)}
