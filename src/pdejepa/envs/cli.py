"""``pdejepa simulate``: roll a schedule through the exact simulator and report the native metrics."""

from __future__ import annotations

import json

import numpy as np

from pdejepa import metrics
from pdejepa.envs.initial_conditions import gym_initial_conditions
from pdejepa.envs.ns2d import rollout
from pdejepa.envs.targets import load_target


def parse_seeds(spec: str) -> list[int]:
    """'0-49' or '0,3,7' or '5' -> list of ints."""
    seeds: list[int] = []
    try:
        for part in spec.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = part.split("-", 1)
                seeds.extend(range(int(lo), int(hi) + 1))
            elif part:
                seeds.append(int(part))
    except ValueError:
        raise ValueError(f"bad seeds {spec!r}: expected a range, a list or one seed (0-49, 0,3,7, 5)") from None
    if not seeds:
        raise ValueError(f"no seeds in {spec!r}")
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
