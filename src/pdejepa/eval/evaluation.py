"""One evaluation: a controller on a task's seeded episodes, written to DIR/results.json.

``pdejepa evaluate`` and ``pdejepa quickstart`` both run through :func:`run_evaluation`, so
every results.json carries the same record of what produced it (controller, checkpoint id,
operating point, planner settings, precision, corruption, initial-state protocol). An output
directory is held by one evaluation at a time, and earlier results in it are replaced only
when asked to (``force``); their figures go with them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pdejepa import files
from pdejepa.corruption import Corruption
from pdejepa.target import Target
from pdejepa.eval import report
from pdejepa.eval.registry import build_controller
from pdejepa.eval.runner import run_episodes
from pdejepa.plan.costs import OperatingPoint
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.problem import DEFAULT


@dataclass(frozen=True)
class Evaluation:
    """Everything that decides an evaluation's results."""

    controller: str
    target: Target
    seeds: tuple[int, ...]
    problem: str = DEFAULT
    checkpoint: str | None = None
    point: OperatingPoint | None = None  # latent-MPPI controllers: the (adjusted) operating point
    corruption: Corruption = Corruption()
    fill: bool = False  # hidden points filled from the observed ones before the controller reads them
    zero_initial: bool = False
    mppi: MPPIConfig = MPPIConfig()
    mppi_seed: int = 0
    precision: str = "auto"
    readout: str = "clean"  # which fitted readouts an observable or field cost reads
    optimal_iterations: int | None = None  # the optimal schedule's optimiser steps (None: the problem's)
    optimum: str | None = None  # results of `optimal` on the same task, for regret
    settings_source: dict[str, str] | None = None  # solver setting -> registered, tuned, solver preset or flag

    @property
    def initial(self) -> str:
        return "zero" if self.zero_initial else "gym-seeded"


def build(ev: Evaluation):
    """``ev``'s controller (loading its checkpoint and readouts: everything that can refuse it)."""
    return build_controller(ev.controller, ev.checkpoint, seed=ev.mppi_seed, precision=ev.precision, mppi=ev.mppi,
                            optimal_iterations=ev.optimal_iterations, point=ev.point, readout=ev.readout,
                            problem=ev.problem)


def check_output(out: Path, force: bool) -> None:
    """Refuse, before anything runs, an --out that is a file or that holds earlier results."""
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out} is a file, not a directory")
    files.check_output_kind(out, "evaluation")
    if (out / report.RESULTS).exists() and not force:
        raise FileExistsError(f"{out} holds the results of an earlier evaluation; pass --force to replace "
                              "them, or choose another --out")


def run_evaluation(ev: Evaluation, out: Path, force: bool = False, plots: bool = True,
                   label: str | None = None, progress: bool = True, controller=None) -> dict:
    """Run ``ev``, write ``out/results.json`` (and the figures unless ``plots`` is False) and
    return what was written. ``controller``: ``ev``'s, already built (a caller that checks several
    evaluations before running any)."""
    out = Path(out)
    check_output(out, force)
    # everything that can be refused is checked before the lock and the output's folders exist
    controller = controller or build(ev)
    optimum = report.optimum_rewards(ev.optimum, ev.target.name, ev.initial) if ev.optimum else None
    if optimum is not None and set(ev.seeds) - set(optimum):
        raise ValueError(f"the optimum at {ev.optimum} has no episode for seeds "
                         f"{sorted(set(ev.seeds) - set(optimum))}")
    with files.exclusive(out, "evaluation output"):
        check_output(out, force)  # again under the lock: another writer may have finished meanwhile
        initial = np.zeros((len(ev.seeds),) + ev.target.fields.shape[1:]) if ev.zero_initial else None
        episodes = run_episodes(controller, ev.target, ev.seeds, ev.corruption, initial, progress=progress,
                                fill=ev.fill)
        problem = controller.problem
        regulating = ev.point is not None and ev.point.fixed
        # regulation reports the error of the setpoint's observable, or of the tracked one to the goal field's
        setpoint = regulated = None
        if regulating and ev.point.setpoint is not None:
            setpoint, regulated = ev.point.setpoint, next(iter(ev.point.objective.needs("goal")))
        elif regulating:
            setpoint = float(problem.observable(problem.tracked)(ev.target.fields[-1]))
        records = report.episode_records(episodes, ev.target, problem, setpoint, regulated)
        summary = report.summarise(records, optimum)
        results = {"problem": problem.name, "controller": ev.controller, "target": ev.target.name,
                   "checkpoint": ev.checkpoint,
                   "checkpoint_id": getattr(getattr(controller, "model", None), "checkpoint_id", None),
                   "corruption": {"noise": ev.corruption.noise, "missing": ev.corruption.missing, "fill": ev.fill},
                   "initial": ev.initial, "seeds": list(ev.seeds), "stride": controller.stride,
                   "mppi_seed": ev.mppi_seed, "mppi_samples": getattr(controller, "mppi", ev.mppi).n_samples,
                   "precision": getattr(controller, "precision", None),
                   "planning_threads": sorted(set(getattr(controller, "plan_threads", {}).values())) or None,
                   "operating_point": None if ev.point is None else dataclasses.asdict(ev.point),
                   "solver": dataclasses.asdict(controller.mppi) if hasattr(controller, "mppi") else None,
                   "settings_source": ev.settings_source,
                   "cost_terms": None if ev.point is None else ev.point.objective.describe(),
                   "readouts": None if ev.point is None else dict(controller.readouts.record),
                   "optimal": controller.config if ev.controller == "optimal" else None,
                   "optimum": ev.optimum}
        report.write_results(out, results, records, summary)
        written = report.plot(out, records, ev.target, label or ev.controller, problem) if plots else []
        for stale in report.stale_figures() - {p.name for p in written}:  # figures of the replaced results
            (out / stale).unlink(missing_ok=True)
    return {**results, "summary": summary, "results": str(out / report.RESULTS)}
