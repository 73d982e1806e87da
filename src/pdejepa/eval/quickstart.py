"""``pdejepa quickstart``: the main job. With the committed ``cpu`` checkpoint, run the
paper's clean linear-reference benchmark (its first table's ten-episode rows) and print our
numbers beside the paper's."""

from __future__ import annotations

from pathlib import Path

from pdejepa import files
from pdejepa.envs.cli import parse_seeds
from pdejepa.envs.targets import load_target
from pdejepa.eval.evaluation import Evaluation, run_evaluation
from pdejepa.eval.latent import PRECISIONS
from pdejepa.plan.costs import OPERATING_POINTS

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "checkpoints" / "cpu"

# The paper's table of clean linear-reference results (ten matched episodes):
# controller -> (label, reward mean, reward 95% CI, late field RMSE)
PAPER_ROWS = {
    "replay": ("target replay (oracle)", -18.192, 1.367, 0.00390),
    "constant-2.5": ("constant 2.5", -10.877, 1.410, 0.05441),
    "latent-tracking": ("latent-L2 MPPI (1, 0)", -22.011, 1.371, 0.02057),
    "ke-tracking": ("KE-probe MPPI (100, 0.05)", -21.228, 2.005, 0.01109),
}


def add_parser(sub) -> None:
    p = sub.add_parser(
        "quickstart", help="the main job: the paper's linear-reference table with the committed cpu model",
        description="Run target replay, constant 2.5, latent-L2 MPPI (1, 0) and KE-probe MPPI (100, 0.05) "
        "on the Gym's linear target from seeded initial conditions, with the exact simulator in the loop; "
        "print native reward and late field RMSE beside the paper's, and write results.json and plots.")
    p.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT),
                   help="world-model checkpoint with a KE probe (default: the committed cpu model)")
    p.add_argument("--seeds", default="0-9", help="episode seeds (default 0-9, the paper's ten)")
    p.add_argument("--out", default="out/quickstart", type=Path, help="output directory")
    p.add_argument("--precision", choices=PRECISIONS, default="auto",
                   help="predictor precision (default auto: bf16 where the CPU has AMX-BF16; the README's table is fp32)")
    p.set_defaults(func=run_quickstart)


def run_quickstart(args) -> int:
    """Each row is an ordinary evaluation (the same results.json as ``pdejepa evaluate``) into
    DIR/<controller>; the quickstart owns DIR and replaces what an earlier run left there."""
    target, seeds = load_target("linear"), tuple(parse_seeds(args.seeds))
    rows = []
    for name, (label, p_reward, p_ci, p_late) in PAPER_ROWS.items():
        ev = Evaluation(controller=name, target=target, seeds=seeds, checkpoint=args.checkpoint,
                        point=OPERATING_POINTS.get(name), precision=args.precision)
        res = run_evaluation(ev, args.out / name, force=True, label=label)
        summary = res["summary"]
        rows.append({"controller": label, "episodes": len(seeds),
                     "reward": summary["native_reward"]["mean"], "reward_ci95": summary["native_reward"]["ci95"],
                     "late_field_rmse": summary["late_field_rmse"]["mean"],
                     "paper_reward": p_reward, "paper_reward_ci95": p_ci, "paper_late_field_rmse": p_late,
                     "plan_ms_per_episode_step": summary["plan_ms_per_episode_step"], "precision": res["precision"]})
    print(format_table(rows))
    used = sorted({r["precision"] for r in rows if r["precision"]})
    print(f"latent planners ran in {', '.join(used)} (--precision {args.precision})")
    files.write_json(args.out / "table.json", rows)
    print(f"results and plots: {args.out}/")
    return 0


def format_table(rows: list[dict]) -> str:
    head = f"{'controller':28s} {'ep':>3s} {'reward (ours)':>17s} {'reward (paper)':>17s} " \
           f"{'late RMSE (ours)':>17s} {'late RMSE (paper)':>18s}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['controller']:28s} {r['episodes']:3d} {r['reward']:9.3f} ± {r['reward_ci95']:5.3f} "
                     f"{r['paper_reward']:9.3f} ± {r['paper_reward_ci95']:5.3f} {r['late_field_rmse']:17.5f} "
                     f"{r['paper_late_field_rmse']:18.5f}")
    return "\n".join(lines)
