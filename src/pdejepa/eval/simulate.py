"""``pdejepa simulate``: roll a schedule or a baseline controller through a problem's exact
simulator and report the native metrics."""

from __future__ import annotations

import collections

from pdejepa import files, metrics
from pdejepa.limits import MAX_GYM_SEED
from pdejepa.problem import DEFAULT, PROBLEMS, get_problem

MAX_SEEDS = 1000  # episodes per command: each keeps its 200 frames in memory (1.4 MB)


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
    if min(seeds) < 0 or max(seeds) > MAX_GYM_SEED:
        raise ValueError(f"seeds must lie in [0, {MAX_GYM_SEED}] (the Gym's np.random.seed), got {spec!r}")
    repeated = sorted(s for s, n in collections.Counter(seeds).items() if n > 1)
    if repeated:
        raise ValueError(f"seeds {spec!r} repeat {repeated[:5]}: each episode must be counted once")
    return seeds


def add_parser(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="run an open-loop schedule or a baseline controller on the Gym's seeded episodes",
        description="Roll a constant action, a target's own schedule or a baseline controller from the "
        "Gym's seeded initial states through the problem's exact simulator and print the native reward "
        "(mean and 95% CI) and the late field RMSE against the target, beside the benchmark's published "
        "figures where the plant has them.",
    )
    p.add_argument("--problem", choices=sorted(PROBLEMS), default=DEFAULT, help=f"the PDE (default {DEFAULT})")
    p.add_argument("--target", default=None,
                   help="one of the problem's targets (" + "; ".join(
                       f"{name}: {', '.join(problem.targets)}" + (f", {problem.target_forms}" if problem.target_forms
                                                                  else "") for name, problem in PROBLEMS.items())
                   + "); default the problem's first")
    p.add_argument("--seeds", default="0-49", help="seed range, e.g. 0-49 or 0,3,5 (default 0-49)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--constant", type=float, default=None, help="a constant action in the problem's box")
    group.add_argument("--replay", action="store_true", help="replay the target's generating actions")
    group.add_argument("--controller", default=None,
                       help="a baseline controller in closed loop: " + "; ".join(
                           f"{name}: {', '.join(problem.baselines)} or constant-X" for name, problem in PROBLEMS.items())
                       + " (default the problem's first)")
    p.set_defaults(func=run)


def run(args) -> int:
    problem = get_problem(args.problem)
    if args.constant is not None:
        if not problem.action_low <= args.constant <= problem.action_high:
            raise ValueError(f"--constant must be in [{problem.action_low:g}, {problem.action_high:g}] for "
                             f"{problem.name}, got {args.constant!r}")
        name = f"constant-{args.constant!r}"  # exactly the value given (``:g`` keeps 6 digits)
    else:
        name = "replay" if args.replay else args.controller or problem.baselines[0]
    return run_controller(problem, name, args.target, parse_seeds(args.seeds))


def run_controller(problem, name: str, target_spec: str | None, seeds: list[int]) -> int:
    """A baseline controller in closed loop on ``problem``'s plant: its native return and late
    field RMSE (mean and 95% CI), beside the benchmark's published figures where the plant has them."""
    from pdejepa.eval.registry import build_controller, controller_names
    from pdejepa.eval.runner import run_episodes

    if name in controller_names(problem) and name not in problem.baselines:
        raise ValueError(f"--controller {name} plans with a world model, a trained policy or a cost, which simulate "
                         f"does not take (it runs {problem.name}'s baselines {', '.join(problem.baselines)} or "
                         f"constant-X): run it with `pdejepa evaluate --problem {problem.name} --controller {name}`")
    plant = problem.make_plant()
    target = plant.target(problem.default_target if target_spec is None else target_spec)
    controller = build_controller(name, problem=problem)
    episodes = run_episodes(controller, target, seeds, progress=False)
    reward = metrics.mean_ci95(episodes.returns)
    late = metrics.mean_ci95(metrics.late_field_rmse(episodes.fields, target.fields, len(problem.state_shape)))
    published = getattr(plant, "published_returns", {})
    print(files.dumps_json({
        "problem": problem.name, "controller": controller.name, "target": target.name, "episodes": len(seeds),
        "seeds": f"{seeds[0]}..{seeds[-1]}" if list(seeds) == list(range(seeds[0], seeds[-1] + 1)) else list(seeds),
        "reward_mean": reward[0], "reward_ci95": reward[1],
        "late_field_rmse_mean": late[0], "late_field_rmse_ci95": late[1],
        "published": published or None, "published_source": getattr(plant, "published_source", None)}))
    return 0
