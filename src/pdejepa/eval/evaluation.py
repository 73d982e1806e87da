"""One evaluation: a controller on a task's seeded episodes, written to DIR/results.json.

``pdejepa evaluate`` and ``pdejepa quickstart`` both run through :func:`run_evaluation`, so
every results.json carries the same record of what produced it (controller, checkpoint id,
operating point, planner settings, precision, corruption, initial-state protocol). An output
directory is held by one evaluation at a time, and earlier results in it are replaced only
when asked to (``force``); the figures they record go with them. A file of a figure's name that
no earlier results there record is the user's: never replaced or removed, even with ``force``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pdejepa import files
from pdejepa.controller import PrivilegedController
from pdejepa.corruption import Corruption
from pdejepa.data import numerics
from pdejepa.target import Target
from pdejepa.eval import report
from pdejepa.eval.registry import build_controller
from pdejepa.eval.runner import run_episodes
from pdejepa.eval.true_model import candidate_bytes, planned_together
from pdejepa.limits import check_fits
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.plan.operating_point import OperatingPoint
from pdejepa.problem import DEFAULT, Problem, get_problem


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


def check_planner_memory(controller: str, problem: Problem, point: OperatingPoint | None, mppi: MPPIConfig,
                         episodes: int) -> None:
    """Refuse, before anything runs, a planner whose candidates would not fit in memory: true-model
    MPPI's frames of every native step (:func:`candidate_bytes`), a latent planner's candidate latents
    with headroom for the predictor's activations."""
    if point is None and controller != "true-mppi":
        return  # no planner
    samples = (point and point.samples) or mppi.n_samples
    horizon = (point and point.horizon) or mppi.horizon
    if controller == "true-mppi":
        check_fits(candidate_bytes(problem, samples, horizon, episodes),
                   f"true-mppi's --samples {samples} x --horizon {horizon} (of {problem.hold} native steps) x "
                   f"{planned_together(problem, episodes)} episodes planned together")
    else:
        check_fits(episodes * samples * horizon * 4096, f"--samples {samples} x --horizon {horizon} x "
                   f"{episodes} episodes")


def build(ev: Evaluation):
    """``ev``'s controller (loading its checkpoint and readouts: everything that can refuse it,
    its planner's memory included)."""
    problem = get_problem(ev.problem)
    check_planner_memory(ev.controller, problem, ev.point, ev.mppi, len(ev.seeds))
    controller = build_controller(ev.controller, ev.checkpoint, seed=ev.mppi_seed, precision=ev.precision,
                                  mppi=ev.mppi, optimal_iterations=ev.optimal_iterations, point=ev.point,
                                  readout=ev.readout, problem=ev.problem)
    if isinstance(controller, PrivilegedController) and (ev.corruption.noise or ev.corruption.missing):
        raise ValueError(f"{ev.controller} reads the true state, not the measurement: corrupted measurements "
                         "(--noise, --missing) would not change its episodes; evaluate it without them")
    return controller


def earlier_figures(results: Path) -> set[str]:
    """The figures that the evaluation of ``results`` (a results.json) wrote beside it: those it
    records (one written before that record: every figure of its problem's)."""
    res = report.load_results(results)
    named = res["figures"] if "figures" in res else list(report.figures(get_problem(res.get("problem", DEFAULT))))
    names = isinstance(named, list) and all(isinstance(n, str) for n in named)
    if not names or not set(named) <= report.stale_figures():
        raise ValueError(f"{results} records the figures {named!r}, not a list of an evaluation's figures: move it "
                         "away, or choose another --out")
    return set(named)


def check_output(out: Path, force: bool, figures: set[str]) -> set[str]:
    """Refuse, before anything runs, an --out that is a file, that holds earlier results (unless
    ``force``), or where a file stands that this evaluation would write (one of ``figures``) and no
    earlier results there record. Return the earlier results' figures (replaced with them)."""
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out} is a file, not a directory")
    files.check_output_kind(out, "evaluation")
    results = out / report.RESULTS
    if results.exists() and not force:
        raise FileExistsError(f"{out} holds the results of an earlier evaluation; pass --force to replace "
                              "them, or choose another --out")
    earlier = earlier_figures(results) if results.exists() else set()
    theirs = sorted(name for name in figures - earlier if (out / name).exists())
    if theirs:
        raise FileExistsError(f"{out} holds {', '.join(theirs)}, which no earlier evaluation's results there record "
                              "(--force replaces only those): move it away, pass --no-plots, or choose another --out")
    return earlier


def regulation(point, target, problem) -> tuple[float | None, str | None]:
    """(setpoint, observable) whose error a regulating ``point`` reports: its setpoint's
    observable, or the tracked one to the goal field's; (None, None) for a point that tracks."""
    if point is None or not point.fixed:
        return None, None
    if point.setpoint is not None:
        return point.setpoint, next(iter(point.objective.needs("goal")))
    return float(problem.observable(problem.tracked)(target.fields[-1])), None


def run_evaluation(ev: Evaluation, out: Path, force: bool = False, plots: bool = True,
                   label: str | None = None, progress: bool = True, controller=None) -> dict:
    """Run ``ev``, write ``out/results.json`` (and the figures unless ``plots`` is False) and
    return what was written. ``controller``: ``ev``'s, already built (a caller that checks several
    evaluations before running any)."""
    out = Path(out)
    figures = set(report.figures(get_problem(ev.problem))) if plots else set()
    check_output(out, force, figures)
    # everything that can be refused is checked before the lock and the output's folders exist
    controller = controller or build(ev)
    optimum = report.optimum_rewards(ev.optimum, ev.problem, ev.target.name, ev.initial) if ev.optimum else None
    if optimum is not None and set(ev.seeds) - set(optimum):
        raise ValueError(f"the optimum at {ev.optimum} has no episode for seeds "
                         f"{sorted(set(ev.seeds) - set(optimum))}")
    with files.exclusive(out, "evaluation output"):
        earlier = check_output(out, force, figures)  # again under the lock: another writer may have finished meanwhile
        initial = np.zeros((len(ev.seeds),) + ev.target.fields.shape[1:]) if ev.zero_initial else None
        episodes = run_episodes(controller, ev.target, ev.seeds, ev.corruption, initial, progress=progress,
                                fill=ev.fill)
        problem = controller.problem
        records = report.episode_records(episodes, ev.target, problem, *regulation(ev.point, ev.target, problem))
        summary = report.summarise(records, optimum)
        results = {"problem": problem.name, "controller": ev.controller, "target": ev.target.name,
                   "checkpoint": ev.checkpoint,
                   "checkpoint_id": getattr(getattr(controller, "model", None), "checkpoint_id", None),
                   "corruption": {"noise": ev.corruption.noise, "missing": ev.corruption.missing, "fill": ev.fill},
                   "initial": ev.initial, "seeds": list(ev.seeds), "stride": controller.stride,
                   "mppi_seed": ev.mppi_seed, "mppi_samples": getattr(controller, "mppi", ev.mppi).n_samples,
                   "precision": getattr(controller, "precision", None),
                   # what the plant's last bits depend on (the cavity's pressure map follows NumPy's BLAS
                   # threads), as corpora record it: equal fingerprints resimulate bit for bit
                   "plant_numerics": {**problem.make_plant().numerics(), **numerics.settings()},
                   "planning_threads": sorted(set(getattr(controller, "plan_threads", {}).values())) or None,
                   "operating_point": None if ev.point is None else dataclasses.asdict(ev.point),
                   "solver": dataclasses.asdict(controller.mppi) if hasattr(controller, "mppi") else None,
                   "settings_source": ev.settings_source,
                   "cost_terms": None if ev.point is None else ev.point.objective.describe(),
                   "readouts": None if ev.point is None else dict(controller.readouts.record),
                   "optimal": controller.config if ev.controller == "optimal" else None,
                   "optimum": ev.optimum, "figures": sorted(figures)}
        for stale in earlier:  # the replaced results' figures go first: a run stopped from here on never
            (out / stale).unlink(missing_ok=True)  # leaves its results beside the figures of others
        report.write_results(out, results, records, summary)
        if plots:
            report.plot(out, records, ev.target, label or ev.controller, problem)
    return {**results, "summary": summary, "results": str(out / report.RESULTS)}
