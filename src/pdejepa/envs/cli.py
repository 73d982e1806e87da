"""``pdejepa simulate``: roll a schedule or a baseline controller through a problem's exact
simulator and report the native metrics."""

from __future__ import annotations

import collections
import json

import numpy as np

from pdejepa import metrics
from pdejepa.envs.initial_conditions import gym_initial_conditions
from pdejepa.envs.ns2d import rollout
from pdejepa.envs.targets import load_target
from pdejepa.problems import DEFAULT, PROBLEMS, get_problem


MAX_SEEDS = 1000  # episodes per command: each keeps its 200 frames in memory (1.4 MB)
MAX_SEED = 2**32 - 1  # the Gym draws with np.random.seed(s)


def parse_seeds(spec: str) -> list[int]:
    """'0-49' or '0,3,7' or '5' -> list of distinct ints in [0, 2**32 - 1], at most MAX_SEEDS.

    A repeated seed is refused (its episodes are the same episode: a mean and CI over
    duplicates would be silently wrong), and so is a list too long to run."""
    ranges = []
    try:
        for part in (p.strip() for p in spec.split(",")):
            if part:
                lo, _, hi = part.partition("-") if "-" in part[1:] else (part, "", part)
                ranges.append((int(lo), int(hi)))
    except ValueError:
        raise ValueError(f"bad seeds {spec!r}: expected a range, a list or one seed (0-49, 0,3,7, 5)") from None
    total = sum(max(0, hi - lo + 1) for lo, hi in ranges)
    if total == 0:
        raise ValueError(f"no seeds in {spec!r}")
    if total > MAX_SEEDS:
        raise ValueError(f"seeds {spec!r} name {total} episodes, more than {MAX_SEEDS}; split the run")
    seeds = [s for lo, hi in ranges for s in range(lo, hi + 1)]
    if min(seeds) < 0 or max(seeds) > MAX_SEED:
        raise ValueError(f"seeds must lie in [0, {MAX_SEED}] (the Gym's np.random.seed), got {spec!r}")
    repeated = sorted(s for s, n in collections.Counter(seeds).items() if n > 1)
    if repeated:
        raise ValueError(f"seeds {spec!r} repeat {repeated[:5]}: each episode must be counted once")
    return seeds


def add_parser(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="run an open-loop schedule or a baseline controller on the Gym's seeded episodes",
        description="Roll a constant action, a target's own schedule or a baseline controller from the "
        "Gym's seeded initial states and print the native reward (the cavity's: and late field RMSE "
        "against the target).",
    )
    p.add_argument("--problem", choices=sorted(PROBLEMS), default=DEFAULT, help=f"the PDE (default {DEFAULT})")
    p.add_argument("--target", default=None,
                   help="the cavity's: linear, A, B, C or a .npy schedule (default linear); transport1d: zero")
    p.add_argument("--seeds", default="0-49", help="seed range, e.g. 0-49 or 0,3,5 (default 0-49)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--constant", type=float, default=None, help="constant lid speed in [0, 4] (the cavity)")
    group.add_argument("--replay", action="store_true", help="replay the target's generating actions (the cavity)")
    group.add_argument("--controller", default=None,
                       help="a baseline controller in closed loop: transport1d: backstepping (its default) or "
                       "constant-X (X a boundary value in [-20, 20]); the cavity: constant-X or replay")
    p.set_defaults(func=run)


def run(args) -> int:
    problem = get_problem(args.problem)
    if args.controller is not None or problem.name != "ns2d":
        if args.constant is not None or args.replay:
            raise ValueError(f"--constant and --replay are the cavity's; for {problem.name} pass --controller")
        return run_controller(problem, args.controller or "backstepping", args.target, parse_seeds(args.seeds))
    target = load_target(args.target or problem.default_target)
    seeds = parse_seeds(args.seeds)
    fields0, pressure0 = gym_initial_conditions(seeds)
    if args.replay:
        actions = np.tile(target.actions, (len(seeds), 1))
        label = "target replay"
    else:
        a = 2.5 if args.constant is None else args.constant
        if not 0.0 <= a <= 4.0:
            raise ValueError(f"--constant must be in [0, 4], got {a}")
        actions = np.full((len(seeds), target.actions.shape[0]), a)
        label = f"constant {a:g}"
    fields = rollout(fields0, actions, pressure0)
    tf = target.fields
    reward = metrics.mean_ci95(metrics.native_reward(fields, tf, actions))
    late = metrics.mean_ci95(metrics.late_field_rmse(fields, tf))
    print(json.dumps({
        "controller": label, "target": target.name, "episodes": len(seeds),
        "reward_mean": reward[0], "reward_ci95": reward[1],
        "late_field_rmse_mean": late[0], "late_field_rmse_ci95": late[1],
    }, indent=2))
    return 0


def run_controller(problem, name: str, target_spec: str | None, seeds: list[int]) -> int:
    """A baseline controller in closed loop on ``problem``'s plant: its native return (mean and
    95% CI), beside the benchmark's published figures where the plant has them."""
    from pdejepa.eval.registry import build_controller
    from pdejepa.eval.runner import run_episodes

    plant = problem.make_plant()
    target = plant.target(target_spec or problem.default_target)
    controller = build_controller(name, problem=problem)
    episodes = run_episodes(controller, target, seeds)
    mean, ci = metrics.mean_ci95(episodes.returns)
    rows = [{"controller": controller.name, "reward_mean": mean, "reward_ci95": ci, "episodes": len(seeds)}]
    published = getattr(plant, "published_returns", {})
    rows += [{"controller": k, "reward_mean": None, "published": v} for k, v in published.items() if k != controller.name]
    if controller.name in published:
        rows[0]["published"] = published[controller.name]
    print(json.dumps({"problem": problem.name, "target": target.name, "seeds": f"{seeds[0]}..{seeds[-1]}",
                      "rows": rows, "published_source": getattr(plant, "published_source", None)}, indent=2))
    return 0
