"""``pdejepa quickstart``: the main job. With the committed ``cpu`` checkpoint, run the
paper's clean linear-reference benchmark (its first table's ten-episode rows) and print our
numbers beside the paper's; with ``--problem transport1d``, the transport PDE's stabilisation
(the Gym's task, 50 seeded episodes) with the committed transport model and RL policies, beside
the Gym's published numbers."""

from __future__ import annotations

from pathlib import Path

from pdejepa import files
from pdejepa.envs.cli import parse_seeds
from pdejepa.envs.targets import load_target
from pdejepa.eval.evaluation import Evaluation, run_evaluation
from pdejepa.eval.latent import PRECISIONS
from pdejepa.plan.costs import OPERATING_POINTS
from pdejepa.problems import get_problem

CHECKPOINTS = Path(__file__).resolve().parent.parent / "checkpoints"
DEFAULT_CHECKPOINT = CHECKPOINTS / "cpu"

# The paper's table of clean linear-reference results (ten matched episodes):
# controller -> (label, reward mean, reward 95% CI, late field RMSE)
PAPER_ROWS = {
    "replay": ("target replay (oracle)", -18.192, 1.367, 0.00390),
    "constant-2.5": ("constant 2.5", -10.877, 1.410, 0.05441),
    "latent-tracking": ("latent-L2 MPPI (1, 0)", -22.011, 1.371, 0.02057),
    "ke-tracking": ("KE-probe MPPI (100, 0.05)", -21.228, 2.005, 0.01109),
}


# The transport PDE's rows: controller -> (label, its checkpoint under CHECKPOINTS or None, the
# Gym notebook's 50-episode reward or None)
TRANSPORT_ROWS = {
    "backstepping": ("backstepping (full model)", None, 243.06),
    "constant-0": ("zero action", None, None),
    "stabilise-field": ("JEPA decoded-profile MPPI", "transport-cpu", None),
    "stabilise-latent": ("JEPA latent MPPI (zero goal)", "transport-cpu", None),
    "ppo": ("PPO (stable-baselines3)", "transport-ppo", 189.98),
    "sac": ("SAC (stable-baselines3)", "transport-sac", 179.90),
}


def add_parser(sub) -> None:
    p = sub.add_parser(
        "quickstart", help="the main job: the paper's linear-reference table with the committed cpu model",
        description="Run target replay, constant 2.5, latent-L2 MPPI (1, 0) and KE-probe MPPI (100, 0.05) "
        "on the Gym's linear target from seeded initial conditions, with the exact simulator in the loop; "
        "print native reward and late field RMSE beside the paper's, and write results.json and plots.")
    p.add_argument("--problem", choices=("ns2d", "transport1d"), default="ns2d",
                   help="ns2d (default): the paper's table; transport1d: the Gym's stabilisation task")
    p.add_argument("--checkpoint", default=None,
                   help="world-model checkpoint with a KE probe (default: the committed cpu model; the cavity's)")
    p.add_argument("--seeds", default=None, help="episode seeds (default 0-9, the paper's ten; transport1d 0-49)")
    p.add_argument("--out", default=None, type=Path,
                   help="output directory (default out/quickstart; out/quickstart-transport1d)")
    p.add_argument("--precision", choices=PRECISIONS, default="auto",
                   help="predictor precision (default auto: bf16 where the CPU has AMX-BF16; the README's table is fp32)")
    p.set_defaults(func=run_quickstart)


def run_quickstart(args) -> int:
    """Each row is an ordinary evaluation (the same results.json as ``pdejepa evaluate``) into
    DIR/<controller>; the quickstart owns DIR and replaces what an earlier run left there."""
    args.out = args.out or Path("out/quickstart" + ("" if args.problem == "ns2d" else f"-{args.problem}"))
    if args.problem == "transport1d":
        if args.checkpoint is not None:
            raise ValueError("--checkpoint is the cavity's; the transport rows use the committed checkpoints")
        return run_transport(args, tuple(parse_seeds(args.seeds or "0-49")))
    args.checkpoint = args.checkpoint or str(DEFAULT_CHECKPOINT)
    target, seeds = load_target("linear"), tuple(parse_seeds(args.seeds or "0-9"))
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


def run_transport(args, seeds: tuple[int, ...]) -> int:
    """The transport PDE's task 1 (stabilise u -> 0 from u0 = c, the Gym's reward) on ``seeds``."""
    from pdejepa.plan.costs import POINTS

    problem = get_problem("transport1d")
    target = problem.make_plant().target("zero")
    rows = []
    for name, (label, ckpt, published) in TRANSPORT_ROWS.items():
        ev = Evaluation(controller=name, target=target, seeds=seeds, problem=problem.name,
                        checkpoint=None if ckpt is None else str(CHECKPOINTS / ckpt),
                        point=POINTS[problem.name].get(name), precision=args.precision)
        summary = run_evaluation(ev, args.out / name, force=True, label=label)["summary"]
        rows.append({"controller": label, "episodes": len(seeds), "reward": summary["native_reward"]["mean"],
                     "reward_ci95": summary["native_reward"]["ci95"], "final_l2": summary["final_l2"]["mean"],
                     "published_reward": published, "plan_ms_per_episode_step": summary["plan_ms_per_episode_step"]})
    head = f"{'controller':30s} {'ep':>3s} {'reward (ours)':>17s} {'Gym notebook':>13s} {'final ||u||':>12s}"
    lines = [head, "-" * len(head)]
    for r in rows:
        pub = "" if r["published_reward"] is None else f"{r['published_reward']:.2f}"
        lines.append(f"{r['controller']:30s} {r['episodes']:3d} {r['reward']:9.3f} ± {r['reward_ci95']:5.3f} "
                     f"{pub:>13s} {r['final_l2']:12.4f}")
    print("\n".join(lines))
    print("Gym notebook: PDE Control Gym's HyperbolicPDEExample (50 episodes; its PPO and SAC are its own runs)")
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
