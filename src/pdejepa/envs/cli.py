"""``pdejepa simulate``: roll a schedule through the exact simulator and report the native metrics."""

from __future__ import annotations

import collections
import json

import numpy as np

from pdejepa import metrics
from pdejepa.envs.initial_conditions import gym_initial_conditions
from pdejepa.envs.ns2d import rollout
from pdejepa.envs.targets import load_target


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
        help="run an open-loop action schedule on the Gym's seeded episodes",
        description="Roll a constant action or a target's own schedule from the Gym's seeded "
        "initial conditions and print native reward and late field RMSE against the target.",
    )
    p.add_argument("--target", default="linear", help="linear, A, B, C or a .npy schedule (default linear)")
    p.add_argument("--seeds", default="0-49", help="seed range, e.g. 0-49 or 0,3,5 (default 0-49)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--constant", type=float, default=None, help="constant lid speed in [0, 4]")
    group.add_argument("--replay", action="store_true", help="replay the target's generating actions")
    p.set_defaults(func=run)


def run(args) -> int:
    target = load_target(args.target)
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
