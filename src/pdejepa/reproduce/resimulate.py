"""Re-simulate the episodes of a results.json from their recorded actions (fields are not stored)."""

from __future__ import annotations

import numpy as np

from pdejepa.eval.controllers import RecordedController
from pdejepa.eval.runner import Episodes, run_episodes
from pdejepa.problem import DEFAULT, get_problem


def resimulate(results: dict, seeds=None) -> Episodes:
    """The true frames and returns of ``results``' episodes (or those of ``seeds``), from the
    same initial states (the Gym's seeded ones or the zero state) under the recorded actions."""
    problem = get_problem(results.get("problem", DEFAULT))
    plant = problem.make_plant()
    target = plant.target(results["target"])
    by_seed = {e["seed"]: e for e in results["episodes"]}
    seeds = list(by_seed) if seeds is None else [int(s) for s in seeds]
    actions = np.array([by_seed[s]["actions"] for s in seeds])
    initial = np.zeros((len(seeds),) + problem.state_shape) if results.get("initial") == "zero" else None
    return run_episodes(RecordedController(actions, problem), target, seeds, initial=initial)
