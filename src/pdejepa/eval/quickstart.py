"""``pdejepa quickstart``: the main job. Each problem names its table (``Problem.quickstart``):
the cavity's is the paper's clean linear-reference benchmark with the committed ``cpu``
checkpoint, ten seeded episodes, beside the paper's numbers; the transport PDE's is the Gym's
stabilisation task, 50 episodes with the committed models and RL policies, beside the Gym's."""

from __future__ import annotations

from pathlib import Path

from pdejepa import files
from pdejepa.eval import report
from pdejepa.checkpoint import COMMITTED
from pdejepa.eval.evaluation import Evaluation, build, run_evaluation
from pdejepa.eval.latent import PRECISIONS
from pdejepa.eval.registry import check_checkpoint_problem
from pdejepa.eval.simulate import parse_seeds
from pdejepa.eval.tuned import planned_point
from pdejepa.plan.operating_point import SOLVERS, operating_points
from pdejepa.problem import DEFAULT, PROBLEMS, get_problem

DEFAULT_CHECKPOINT = COMMITTED / PROBLEMS[DEFAULT].quickstart.checkpoint


def add_parser(sub) -> None:
    p = sub.add_parser(
        "quickstart", help="the main job: the paper's linear-reference table with the committed cpu model",
        description="Run the problem's table with its committed models and the exact simulator in the loop "
        "(by default the paper's clean linear-reference rows), print native reward and the problem's metrics "
        "beside the published ones, and write results.json and plots.")
    have = sorted(name for name, problem in PROBLEMS.items() if problem.quickstart is not None)
    p.add_argument("--problem", choices=have, default=DEFAULT, help=f"the PDE (default {DEFAULT}: the paper's table)")
    p.add_argument("--checkpoint", default=None,
                   help="world model the latent rows plan with (default: the problem's committed one; the "
                   f"committed checkpoints are in {COMMITTED})")
    p.add_argument("--seeds", default=None, help="episode seeds (default the problem's: " + ", ".join(
        f"{q.quickstart.seeds} on {q.name}" for q in PROBLEMS.values() if q.quickstart is not None) + ")")
    p.add_argument("--out", default=None, type=Path,
                   help="output directory (default out/quickstart; out/quickstart-PROBLEM for another problem)")
    p.add_argument("--precision", choices=PRECISIONS, default="auto",
                   help="predictor precision (default auto: bf16 where the CPU has AMX-BF16; the README's table is fp32)")
    p.add_argument("--solver", choices=sorted(SOLVERS), default=None,
                   help="the latent rows' sampler: mppi (the paper's) or icem (docs/planning.md); default the "
                   "problem's: " + ", ".join(f"{q.quickstart.solver} on {q.name}" for q in PROBLEMS.values()
                                             if q.quickstart is not None))
    p.add_argument("--untuned", action="store_true",
                   help="the latent rows plan with their points' registered settings even where the checkpoint has "
                   "tuned ones (`pdejepa tune`)")
    p.set_defaults(func=run_quickstart)


def quickstart_evaluations(problem, seeds, checkpoint: str | None = None, solver: str | None = None,
                           untuned: bool = False, precision: str = "auto") -> list:
    """(row, Evaluation) for each row of ``problem``'s quickstart: its latent rows at their points as
    planned with ``checkpoint`` (default the committed one; tuned settings unless ``untuned``) and
    the sampler ``solver`` (default the problem's), its policy rows with their committed policies."""
    spec = problem.quickstart
    checkpoint = str(checkpoint or COMMITTED / spec.checkpoint)
    check_checkpoint_problem(checkpoint, problem)
    target = problem.make_plant().target(spec.target)
    points = operating_points(problem)
    out = []
    for row in spec.rows:
        ckpt = str(COMMITTED / row.checkpoint) if row.checkpoint else checkpoint
        point, source = (planned_point(points[row.controller], row.controller, ckpt, SOLVERS[solver or spec.solver],
                                       {}, untuned) if row.controller in points else (None, None))
        out.append((row, Evaluation(controller=row.controller, target=target, seeds=tuple(seeds),
                                    problem=problem.name, checkpoint=ckpt, point=point, precision=precision,
                                    settings_source=source)))
    return out


def run_quickstart(args) -> int:
    """Each row is an ordinary evaluation (the same results.json as ``pdejepa evaluate``) into
    DIR/<controller>; the quickstart owns DIR and replaces what an earlier run left there."""
    problem = get_problem(args.problem)
    spec = problem.quickstart
    out = Path(args.out or "out/quickstart" + ("" if problem.name == DEFAULT else f"-{problem.name}"))
    files.check_output_kind(out, "quickstart")  # its rows' folders are its own; another command's folder is not
    check_rows_are_its_own(out, spec)
    seeds = tuple(parse_seeds(args.seeds or spec.seeds))
    solver = args.solver or spec.solver
    evaluations = quickstart_evaluations(problem, seeds, args.checkpoint, solver, args.untuned, args.precision)
    controllers = [build(ev) for _, ev in evaluations]  # every row's loads before the first row writes
    with files.exclusive(out, "quickstart output"):  # one quickstart at a time in DIR: rows of one run only
        files.check_output_kind(out, "quickstart")  # (both again under the lock: another writer may have finished)
        check_rows_are_its_own(out, spec)
        # the table of an earlier run is emptied first: a run stopped halfway leaves its rows and an empty
        # table, which marks DIR as a quickstart's for the next run
        files.write_json(out / "table.json", [])
        rows = []
        for (row, ev), controller in zip(evaluations, controllers):
            res = run_evaluation(ev, out / row.controller, force=True, label=row.label, controller=controller)
            rows.append(table_row(spec, row, len(seeds), res["summary"], res["precision"]))
        files.write_json(out / "table.json", rows)
    print(format_table(spec, rows))
    used = sorted({r["precision"] for r in rows if r["precision"]})
    if used:
        print(f"latent planners ran in {', '.join(used)} (--precision {args.precision}) with the {solver} sampler "
              f"(--solver; mppi is the paper's)")
    if spec.note:
        print(spec.note)
    print(f"results and plots: {out}/")
    return 0


def check_rows_are_its_own(out: Path, spec) -> None:
    """Refuse a DIR whose row folders hold evaluations that no quickstart wrote (no table.json
    beside them): each row replaces its folder's results."""
    theirs = [row.controller for row in spec.rows if (out / row.controller / report.RESULTS).exists()]
    if theirs and not (out / "table.json").is_file():
        raise ValueError(f"--out {out} holds evaluations in {', '.join(theirs)}/ that no quickstart wrote (there is no "
                         "table.json: another command's, or an earlier version's stopped quickstart), which its rows "
                         "would replace: choose another folder, or move them away")


def table_row(spec, row, episodes: int, summary: dict, precision: str | None) -> dict:
    """One row of table.json: ours (mean of each column, the reward's CI) and the reference's."""
    out = {"controller": row.label, "episodes": episodes,
           "reward": summary["native_reward"]["mean"], "reward_ci95": summary["native_reward"]["ci95"]}
    reference = list(row.reference)
    out["reference_reward"] = reference.pop(0) if reference else None
    if spec.reference_ci:
        out["reference_reward_ci95"] = reference.pop(0) if reference else None
    for key, _, _ in spec.columns[1:]:
        out[key] = summary[key]["mean"]
        out[f"reference_{key}"] = reference.pop(0) if reference else None
    out.update(plan_ms_per_episode_step=summary["plan_ms_per_episode_step"], precision=precision)
    return out


def format_table(spec, rows: list[dict]) -> str:
    """The printed table: each column, ours beside the reference's."""
    ref = spec.reference_name
    head = f"{'controller':30s} {'ep':>3s} {'reward (ours)':>17s} {f'reward ({ref})':>17s}"
    head += "".join(f" {f'{h} (ours)':>17s} {f'{h} ({ref})':>18s}" for _, h, _ in spec.columns[1:])
    lines = [head, "-" * len(head)]
    for r in rows:
        pub = "" if r["reference_reward"] is None else f"{r['reference_reward']:9.3f}"
        if pub and r.get("reference_reward_ci95") is not None:
            pub += f" ± {r['reference_reward_ci95']:5.3f}"
        line = f"{r['controller']:30s} {r['episodes']:3d} {r['reward']:9.3f} ± {r['reward_ci95']:5.3f} {pub:>17s}"
        for key, _, fmt in spec.columns[1:]:
            theirs = r[f"reference_{key}"]
            line += f" {r[key]:17{fmt}} {'' if theirs is None else format(theirs, fmt):>18s}"
        lines.append(line)
    return "\n".join(lines)
