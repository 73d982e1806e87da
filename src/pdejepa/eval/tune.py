"""``pdejepa tune``: the planner's settings of one operating point, searched by Optuna on
tuning seeds and scored by closed-loop episodes on the exact plant.

Each trial is an ordinary evaluation (its results.json under OUT/trials/) of the point with the
trial's settings, in chunks of episodes: after each chunk the running mean of the goal's metric
is reported, so that the median pruner stops a poor trial early, and a trial whose planning
takes more than ``--budget-ms`` per episode-step is pruned. The study lives in a database
(``--storage``, SQLite beside the run by default, any URL Optuna accepts): a killed tune resumes,
and several machines can share one study. The best trial is written as a tuned point
(:mod:`pdejepa.eval.tuned`) beside the checkpoint, bound to its id, with the trials' table.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import math
import time
import warnings
from pathlib import Path

import numpy as np

from pdejepa import files
from pdejepa.eval import report
from pdejepa.eval.evaluation import Evaluation, build, regulation, run_evaluation
from pdejepa.eval.runner import Episodes
from pdejepa.eval.simulate import parse_seeds
from pdejepa.eval.tuned import (TUNED_DIR, check_tuned_writable, checkpoint_id, load_tuned, planned_point,
                                readout_horizon, saved_horizons, tuned_path, write_tuned)
from pdejepa.limits import check_int
from pdejepa.model.world_model import resolve_checkpoint
from pdejepa.plan.mppi import REFINERS, MPPIConfig
from pdejepa.plan.operating_point import OperatingPoint, adjust_point, operating_points
from pdejepa.problem import DEFAULT, PROBLEMS, Problem, get_problem
from pdejepa.target import HELD_OUT_K, member_index
from pdejepa.typed_config import parse_settings

FIRST_TUNING_SEED = 100  # seeds below are the reported ones (README, docs/results.md)
MAX_TRIALS = 10_000
SEEDS = 2**32  # a sampler's seed is one of 0..2**32 - 1 (numpy's)


MAX_LATER_ITERATIONS = 4  # of the later plans, each warm-started from the last
MAX_REFINE_STEPS = 10  # refinement steps: each differentiates one plan per episode, a fraction of a sampling iteration
MAX_FIRST_ITERATIONS = 12
SEARCH_SPACE = 5  # suggest()'s parameters; a study of another space cannot be resumed
WARM_TRIALS = 3


def horizons(point: OperatingPoint, fitted: int | None, saved: set[int] = frozenset()) -> tuple[int, ...]:
    """The horizons a tune searches: the per-step readouts' ``fitted`` horizon and those of the
    readouts ``saved`` beside them (they read exactly that many steps; :func:`readout_horizon`),
    else half to twice the point's."""
    h = point.horizon or MPPIConfig.horizon
    if fitted is None:
        return tuple(range(max(2, (h + 1) // 2), 2 * h + 1))
    return tuple(sorted({h, fitted} | set(saved)))


def suggest_horizon(trial, choices: tuple[int, ...]) -> int:
    """One of ``choices``: an integer range where they are one (so a study keeps its distribution
    whatever readouts are added later), else a choice among them."""
    lo, hi = choices[0], choices[-1]
    if choices == tuple(range(lo, hi + 1)):
        return trial.suggest_int("horizon", lo, hi)
    return trial.suggest_categorical("horizon", list(choices))


def suggest(trial, point: OperatingPoint, problem: Problem, horizon_choices: tuple[int, ...]) -> OperatingPoint:
    """``point`` with the trial's planner settings: temperature (log-scaled, two decades either
    side of the point's: a cost is a sum in the problem's own units, so the temperature that suits
    it is the problem's) and sigma (log-scaled over the action box), candidates, the noise, the
    carried elites, the refinement steps and their method (gradient or Gauss-Newton), the horizon (one of ``horizon_choices``), the state terms' first
    scored step, the goal's timing (the frame each step ends on or the mean over its hold window,
    where the point tracks a field or an observable), and the iterations of the first plan and of
    the later ones (the later plans start from the last plan shifted, so they may need fewer: one
    iteration of more candidates can beat three of fewer at the same time). White noise and no
    carried elites are choices of their own (``noise``, ``elites``), β and the elite share asked
    only when coloured or carried: as points of a continuous range they would have no weight, and
    the paper's sampler is white with no elites."""
    width = problem.action_high - problem.action_low
    samples = trial.suggest_int("samples", 16, 512, log=True)
    carried = trial.suggest_categorical("elites", ["none", "carried"]) == "carried"
    elite_fraction = trial.suggest_float("elite_fraction", 0.01, 0.25) if carried else 0.0
    coloured = trial.suggest_categorical("noise", ["white", "coloured"]) == "coloured"
    horizon = suggest_horizon(trial, horizon_choices)
    cost_from = trial.suggest_int("cost_from", 1, max(1, horizon // 2))
    goal_window = trial.suggest_categorical("goal", ["frame", "window"]) == "window" if point.windowable else None
    refine_steps = trial.suggest_int("refine_steps", 0, MAX_REFINE_STEPS)
    refine = trial.suggest_categorical("refine", list(REFINERS)) if refine_steps else None
    return adjust_point(
        point,
        temperature=trial.suggest_float("temperature", point.temperature / 100, point.temperature * 100, log=True),
        sigma=trial.suggest_float("sigma", 0.02 * width, 0.4 * width, log=True),
        samples=samples,
        noise_beta=trial.suggest_float("noise_beta", 0.25, 3.0) if coloured else 0.0,
        elites=max(1, int(round(elite_fraction * samples))) if carried else 0,
        refine_steps=refine_steps,
        refine=refine,
        horizon=horizon,
        cost_from=cost_from,
        iterations=trial.suggest_int("iterations", 1, MAX_LATER_ITERATIONS),
        first_iterations=trial.suggest_int("first_iterations", 1, MAX_FIRST_ITERATIONS),
        goal_window=goal_window,
    )


def searched_horizons(study) -> list[int] | None:
    """The horizons a study searches: as it recorded them, else as its first trial drew one."""
    import optuna

    if "horizons" in study.user_attrs:
        return study.user_attrs["horizons"]
    dist = next((t.distributions["horizon"] for t in study.trials if "horizon" in t.distributions), None)
    if isinstance(dist, optuna.distributions.IntDistribution):
        return list(range(dist.low, dist.high + 1))
    return None if dist is None else list(dist.choices)


def registered_params(point: OperatingPoint, problem: Problem) -> dict:
    """The registered point's settings as a trial's parameters (the study's first trial, so that
    every tune reports its baseline on the same seeds), clipped into the search space."""
    width = problem.action_high - problem.action_low
    solver = point.solver(MPPIConfig())
    samples = min(512, max(16, point.samples or MPPIConfig.n_samples))
    params = {"samples": samples, "elites": "carried" if point.elites else "none",
              "noise": "coloured" if point.noise_beta else "white",
              "horizon": point.horizon or MPPIConfig.horizon, "cost_from": point.cost_from or 1,
              "temperature": point.temperature,
              "sigma": min(0.4 * width, max(0.02 * width, point.sigma or MPPIConfig.sigma)),
              "refine_steps": min(MAX_REFINE_STEPS, point.refine_steps or 0),
              "iterations": min(MAX_LATER_ITERATIONS, solver.iterations),
              "first_iterations": min(MAX_FIRST_ITERATIONS, solver.first_plan().iterations)}
    if point.windowable:
        params["goal"] = "window" if point.goal_window else "frame"
    if params["refine_steps"]:
        params["refine"] = point.refine or MPPIConfig.refine
    if point.elites:
        params["elite_fraction"] = min(0.25, max(0.01, point.elites / samples))
    if point.noise_beta:
        params["noise_beta"] = min(3.0, max(0.25, point.noise_beta))
    return params


def warm_trials(path: Path, direction: str) -> list[dict]:
    """The :data:`WARM_TRIALS` best complete trials' parameters of an earlier tune's tune.json,
    for a new study to try first; refused if it was searched over another space. A complete trial
    scored null (an infinite score, which strict JSON writes so) is not among the best."""
    try:
        record = files.read_json(path)
        trials = [t for t in record["trials"] if t["state"] == "COMPLETE"]
        space = record.get("search_space", 1)
        bad = next((t for t in trials if not isinstance(t["params"], dict) or t["value"] is not None and (
            isinstance(t["value"], bool) or not isinstance(t["value"], (int, float)))), None)
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise ValueError(f"--warm-start {path}: not a readable tune.json ({e})") from None
    if bad is not None:
        raise ValueError(f"--warm-start {path}: not a readable tune.json (complete trial {bad.get('number')} has "
                         f"the score {bad['value']!r}, not a number or null, or parameters that are not an object)")
    if space != SEARCH_SPACE:
        raise ValueError(f"--warm-start {path}: its trials were searched over another version of the settings' "
                         f"space ({space}, this tune's is {SEARCH_SPACE})")
    if record.get("direction") != direction:
        raise ValueError(f"--warm-start {path}: its tune {record.get('direction')}d {record.get('metric')}, "
                         f"this one must {direction} its metric")
    scored = [t for t in trials if t["value"] is not None]  # null: a score strict JSON could not write (inf)
    scored.sort(key=lambda t: t["value"], reverse=direction == "maximize")
    return [t["params"] for t in scored[:WARM_TRIALS]]


def tuned_point(ckpt: Path, controller: str, base: OperatingPoint) -> OperatingPoint | None:
    """The checkpoint's tuned point of ``controller``; None where there is none, or one that no
    longer loads (another checkpoint's, another cost's, an older version's)."""
    try:
        return load_tuned(ckpt, controller, checkpoint_id(ckpt), base)
    except ValueError:
        return None


def current_tuned_params(ckpt: Path, controller: str, base: OperatingPoint, problem: Problem) -> list[dict]:
    """The checkpoint's tuned point of ``controller`` as trial parameters, with each goal choice
    where the point tracks a field or an observable and each refinement method where it refines:
    a new study tries them first, so that a retune (over a grown space, or other settings) starts
    from what it would replace. None where there is none that loads (:func:`tuned_point`)."""
    point = tuned_point(ckpt, controller, base)
    if point is None:
        return []
    params = registered_params(point, problem)
    choices = {"goal": ("frame", "window"), "refine": REFINERS}
    options = [[(name, v) for v in values] for name, values in choices.items() if name in params]
    return [{**params, **dict(chosen)} for chosen in itertools.product(*options)]


PARAMETERS = ("samples", "elites", "elite_fraction", "noise", "noise_beta", "horizon", "cost_from", "goal",
              "refine_steps", "refine", "temperature", "sigma", "iterations", "first_iterations")  # suggest()'s


class TriedTrial:
    """The trial of a ``--try``'s parameters, for :func:`suggest`: each parameter as it asks it,
    refused where it is not given or lies outside the range or choices it is asked among (Optuna's
    FixedTrial only warns, and the trial runs with it, or fails)."""

    def __init__(self, given: dict):
        self.given, self.params = given, {}

    def _take(self, name: str, allowed: str, ok) -> object:
        if name not in self.given:
            raise ValueError(f"the trial asks {name}, which is not given: add {name}=VALUE ({allowed})")
        value = self.given[name]
        if not ok(value):
            raise ValueError(f"{name}={value!r} is outside the search: {name} is {allowed}")
        self.params[name] = value
        return value

    def suggest_int(self, name: str, low: int, high: int, log: bool = False) -> int:
        return self._take(name, f"an integer in {low}..{high}", lambda v: isinstance(v, int)
                          and not isinstance(v, bool) and low <= v <= high)

    def suggest_float(self, name: str, low: float, high: float, log: bool = False) -> float:
        return float(self._take(name, f"a number in {low:.6g}..{high:.6g}", lambda v: isinstance(v, (int, float))
                                and not isinstance(v, bool) and low <= v <= high))

    def suggest_categorical(self, name: str, choices: list):
        return self._take(name, f"one of {', '.join(map(str, choices))}",
                          lambda v: any(type(v) is type(c) and v == c for c in choices))


def tried_params(text: str, start: dict) -> dict:
    """``--try`` SETTINGS: the trial parameters ``start`` (the tuned point's, else the registered
    one's) with some replaced, "refine=newton,refine_steps=2"; refused for a name the search does
    not have."""
    return {**start, **parse_settings(text, PARAMETERS, "--try")}


def tuning_targets(problem: Problem, spec: str | None, allow_held_out: bool = False) -> list:
    """The goals of ``--target`` (comma-separated; default the problem's first), each made by the
    problem's plant, which refuses a malformed one; a goal named twice is refused, and so is a
    held-out member (K >= 100) of the problem's seeded family unless ``allow_held_out``."""
    names = [n.strip() for n in (spec or problem.targets[0]).split(",")]
    if any(not n for n in names):
        raise ValueError(f"--target {spec!r}: an empty goal name; expected e.g. random:0,random:1")
    plant = problem.make_plant()
    targets = [plant.target(n) for n in names]
    if len({t.name for t in targets}) < len(targets):
        raise ValueError(f"--target {spec!r} names a goal twice")
    # the plant names a family member PREFIX K, K in digits (it refused any other form)
    held = [t.name for t in targets if (member_index(t.name, problem.goal_family, t.name) or 0) >= HELD_OUT_K]
    if held and not allow_held_out:
        raise ValueError(f"--target {spec!r}: {', '.join(held)} held out for reporting (K >= {HELD_OUT_K}): tune "
                         f"on {problem.goal_family}K with K < {HELD_OUT_K}, or pass --allow-reported-seeds")
    return targets


def baseline_summary(baseline, metric: str) -> str:
    """What the registered settings' trial scored, in words: its metric, or why it has none (a
    budget below their planning time prunes them)."""
    if baseline is None:
        return "not in this study"
    if baseline.value is None:
        return f"{baseline.state.name.lower()} ({baseline.user_attrs.get('pruned_for', 'no score')})"
    return f"{metric} {baseline.value}"


def direction_of(metric: str) -> str | None:
    """"maximize" or "minimize" for a summary metric of an evaluation; None for one with no
    direction (a final value, the steady action)."""
    directions = {**report.SCALARS, **report.REGULATION}
    if directions.get(metric) is True:
        return "maximize"
    if directions.get(metric) is False or metric.endswith(("_rmse", "_error")):
        return "minimize"
    return None


def metric_direction(metric: str) -> str:
    """:func:`direction_of` ``metric``, refused where it has none."""
    direction = direction_of(metric)
    if direction is None:
        directions = {**report.SCALARS, **report.REGULATION}
        raise ValueError(f"--metric {metric!r} has no direction: one of "
                         f"{', '.join(k for k, v in directions.items() if v is not None)} or a *_rmse / *_error metric")
    return direction


def episode_metrics(problem: Problem, point: OperatingPoint, target) -> set[str]:
    """The scalar metrics an evaluation of ``point`` on ``target`` records for each episode: those
    of :func:`report.episode_records` for the target itself as the episode, with the regulation
    ones where the point regulates, as :func:`run_evaluation` asks for them."""
    episode = Episodes(seeds=[0], fields=target.fields[None], actions=target.actions[None],
                       plan_seconds=np.zeros((1, 1)), returns=np.zeros(1))
    record = report.episode_records(episode, target, problem, *regulation(point, target, problem))[0]
    return {k for k, v in record.items() if isinstance(v, float)}


def check_metric(metric: str, problem: Problem, controller: str, point: OperatingPoint, targets: list) -> None:
    """Refuse, before any episode runs, a ``--metric`` that the episodes of ``point`` on some of
    ``targets`` do not record (a direction read off its name is no metric)."""
    recorded = set.intersection(*(episode_metrics(problem, point, t) for t in targets))
    if metric not in recorded:
        raise ValueError(f"--metric {metric!r} is not recorded for {controller}'s episodes on {problem.name}: one "
                         f"of {', '.join(sorted(m for m in recorded if direction_of(m)))}")


def add_parser(sub) -> None:
    p = sub.add_parser("tune", help="search an operating point's planner settings with Optuna on tuning seeds",
                       description="Search the planner's settings of one latent-MPPI operating point (temperature, "
                       "sigma, candidates, coloured noise, elites, gradient steps) with Optuna's TPE sampler, each "
                       "trial scored by closed-loop episodes on the exact plant, and write the best as the "
                       "checkpoint's tuned point, which evaluate and quickstart then use.")
    p.add_argument("--problem", choices=sorted(PROBLEMS), default=DEFAULT)
    p.add_argument("--checkpoint", required=True, help="the world-model checkpoint the point plans with")
    p.add_argument("--controller", required=True, help="the operating point to tune (e.g. ke-tracking)")
    p.add_argument("--target", default=None,
                   help="the goal, or several comma-separated (e.g. random:0,random:1,random:2: the point is "
                   "scored on every seed of each; default the problem's first goal)")
    p.add_argument("--seeds", default="100-109", help=f"tuning seeds (default 100-109; all >= {FIRST_TUNING_SEED})")
    p.add_argument("--allow-reported-seeds", action="store_true",
                   help=f"allow seeds < {FIRST_TUNING_SEED} and goals K >= {HELD_OUT_K}, the reported ones (a tune "
                   "on them is not honest)")
    p.add_argument("--metric", default="native_reward",
                   help="the goal's metric, one the point's episodes record (default native_reward; a *_rmse or "
                   "*_error is minimised); a study keeps its metric")
    p.add_argument("--trials", type=int, default=20, help="trials this run adds to the study (default 20)")
    p.add_argument("--chunks", type=int, default=2, help="episode chunks a trial reports after (default 2)")
    p.add_argument("--budget-ms", type=float, default=None,
                   help="prune trials planning slower than this, ms per episode-step")
    p.add_argument("--storage", default=None, help="Optuna storage URL (default sqlite:///OUT/study.db)")
    p.add_argument("--study", default=None, help="study name (default PROBLEM-CONTROLLER-CHECKPOINT_ID[:12])")
    p.add_argument("--sampler-seed", type=int, default=0, help="seed of the TPE sampler, 0..2**32-1 (default 0)")
    p.add_argument("--multivariate", action="store_true",
                   help="Optuna's multivariate TPE: one joint density over the settings, for settings that "
                   "act together (temperature with candidates, noise with elites)")
    p.add_argument("--warm-start", type=Path, default=None, metavar="TUNE_JSON",
                   help=f"a new study's first trials after the registered one and any --try: the {WARM_TRIALS} best "
                   "complete trials of an earlier tune.json (e.g. of the model before a retraining)")
    p.add_argument("--try", dest="tries", action="append", default=[], metavar="SETTINGS",
                   help="trials this run tries first (repeatable; a resumed study too), after those queued ahead "
                   "of them: a new study's registered settings, a resumed study's trials still waiting (--trials "
                   "must reach them): the checkpoint's tuned point, else the registered one, with these parameters "
                   "replaced, e.g. refine=newton,refine_steps=2; each within the search's range")
    p.add_argument("--out", required=True, type=Path,
                   help="run directory: trials, study.db, tune.json (one tune at a time; not another command's)")
    p.add_argument("--no-write", action="store_true", help="do not write the tuned point beside the checkpoint")
    p.set_defaults(func=run_tune)


def open_storage(url: str):
    """Optuna's storage at ``url``; a one-line error where Optuna cannot open it (a file that is no
    database, a database driver not installed, a server not reached)."""
    import optuna
    import sqlalchemy

    try:
        # trials beat every 30 s: a trial of a killed run is marked failed by the next run's first trial
        with warnings.catch_warnings():  # (heartbeats are an experimental argument of Optuna's)
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.storages.RDBStorage(url, heartbeat_interval=30, grace_period=120)
    except (ImportError, RuntimeError, sqlalchemy.exc.SQLAlchemyError) as e:  # RuntimeError: another schema
        raise ValueError(f"cannot open the study's storage {url}: {str(e).splitlines()[0]}") from None


def stored_study(url: str, name: str):
    """The storage at ``url`` and the study ``name`` in it, each None where there is none yet. A
    SQLite file not made yet is not made here: a tune refused after this leaves nothing behind."""
    import optuna
    import sqlalchemy

    try:
        parsed = sqlalchemy.engine.make_url(url)
    except sqlalchemy.exc.ArgumentError as e:
        raise ValueError(f"--storage {url!r} is not a database URL ({e}): e.g. sqlite:///study.db") from None
    if parsed.get_backend_name() == "sqlite" and not (parsed.database and Path(parsed.database).exists()):
        return None, None
    storage = open_storage(url)
    if name not in optuna.get_all_study_names(storage):
        return storage, None
    return storage, optuna.load_study(study_name=name, storage=storage)


def check_resumable(study, name: str, url: str, direction: str, attrs: dict) -> None:
    """Refuse to resume ``study`` where its scores are not this tune's: another direction, and for
    a study with trials another operating point or checkpoint, another metric, another version of
    the space, other horizons or other episodes (``attrs``: this tune's record of them). A study of
    an older tune is checked on what it recorded."""
    where, again = f"study {name!r} in {url}", "pass a new --study or --out"
    stored = study.user_attrs
    if study.direction.name.lower() != direction:
        raise ValueError(f"{where} {study.direction.name.lower()}s its trials' {stored.get('metric', 'scores')}; "
                         f"this tune must {direction} {attrs['metric']}: {again}")
    if not study.trials:  # nothing scored yet: begun afresh
        return
    if stored.get("point", attrs["point"]) != attrs["point"]:
        was, now = stored["point"], attrs["point"]
        raise ValueError(f"{where} tunes {was['problem']}'s {was['controller']} on checkpoint "
                         f"{was['checkpoint_id'][:12]}; this tune is of {now['problem']}'s {now['controller']} on "
                         f"{now['checkpoint_id'][:12]}: {again}")
    if stored.get("metric", attrs["metric"]) != attrs["metric"]:
        raise ValueError(f"{where} scores trials by {stored['metric']}; this tune's --metric is {attrs['metric']}: "
                         f"{again}")
    if stored.get("search_space") != SEARCH_SPACE:
        raise ValueError(f"{where} was searched over another version of the settings' space "
                         f"({stored.get('search_space', 1)}, this tune's is {SEARCH_SPACE}): {again}")
    if (searched := searched_horizons(study)) not in (None, attrs["horizons"]):
        raise ValueError(f"{where} searched the horizons {searched}; this checkpoint's readouts allow "
                         f"{attrs['horizons']}: {again}")
    if stored.get("episodes", attrs["episodes"]) != attrs["episodes"]:  # its scores are means over other episodes
        was, now = stored["episodes"], attrs["episodes"]
        raise ValueError(f"{where} scores trials on the goals {was['targets']} and seeds {was['seeds']}; this "
                         f"tune's are {now['targets']} and {now['seeds']}: {again}")


def check_tries(texts: list[str], start: dict, base: OperatingPoint, problem: Problem,
                horizon_choices: tuple[int, ...]) -> list[dict]:
    """``--try``'s trial parameters, each refused before the study exists where a setting lies
    out of its range or is one the trial would not ask (refine with no refine steps)."""
    tries = [tried_params(text, start) for text in texts]
    for params, text in zip(tries, texts):
        trial = TriedTrial(params)
        try:
            suggest(trial, base, problem, horizon_choices)
        except ValueError as e:
            raise ValueError(f"--try {text!r}: {e}") from None
        unasked = sorted(k for k in params if k not in trial.params and params[k] != start.get(k))
        if unasked:
            raise ValueError(f"--try {text!r}: this trial does not ask {', '.join(unasked)} (a method with "
                             "refine_steps > 0, β with noise=coloured, a share with elites=carried)")
    return tries


def scored_trial(args, first: Evaluation, base: OperatingPoint, problem: Problem, horizon_choices: tuple[int, ...],
                 targets: list, seeds: tuple[int, ...], out: Path):
    """Optuna's objective: a trial's settings evaluated chunk by chunk of ``seeds`` on every goal
    (the pruner compares like with like), its mean metric reported after each chunk; pruned by the
    median pruner, or as soon as its planning takes more than ``--budget-ms``."""
    import optuna

    chunks = [c for c in np.array_split(np.array(seeds), args.chunks) if len(c)]

    def objective(trial) -> float:
        # the sampler of the run the trial ran in (a study may be resumed under another)
        trial.set_user_attr("sampler", {"multivariate": args.multivariate, "seed": args.sampler_seed})
        point = suggest(trial, base, problem, horizon_choices)
        values, ms = [], 0.0
        for i, chunk in enumerate(chunks):
            for g, target in enumerate(targets):
                ev = dataclasses.replace(first, target=target, seeds=tuple(int(s) for s in chunk), point=point)
                run = f"{trial.number:04d}-{i}" if len(targets) == 1 else f"{trial.number:04d}-{i}-{g}"
                res = run_evaluation(ev, out / "trials" / run, force=True, plots=False, progress=False)
                values += [e[args.metric] for e in report.load_results(res["results"])["episodes"]]
                ms = max(ms, res["summary"]["plan_ms_per_episode_step"])
                trial.set_user_attr("plan_ms_per_episode_step", ms)
                if args.budget_ms is not None and ms > args.budget_ms:
                    trial.set_user_attr("pruned_for", f"planning {ms:.1f} ms > budget {args.budget_ms:g} ms")
                    raise optuna.TrialPruned()
            trial.report(float(np.mean(values)), i)
            if i < len(chunks) - 1 and trial.should_prune():
                trial.set_user_attr("pruned_for", "median pruner")
                raise optuna.TrialPruned()
        return float(np.mean(values))

    return objective


OWN_STUDY = "study.db"  # a tune folder's own study: a tune that uses it holds that folder's lock


def study_url(storage: str | None, out: Path) -> tuple[str, Path | None]:
    """The study's storage URL, and the tune folder whose own study it is (DIR/study.db: DIR's by
    default, or the one a --storage names), or None for a shared storage. A tune of a folder's
    own study holds that folder's lock, so that no other tune uses it meanwhile: it may then take
    the trials it finds running for stopped ones."""
    if storage is None:
        return f"sqlite:///{(out / OWN_STUDY).resolve()}", out
    path = Path(storage[len("sqlite:///"):]).resolve() if storage.startswith("sqlite:///") else None
    return storage, path.parent if path is not None and path.name == OWN_STUDY else None


def open_study(args, url: str, own: bool, name: str, out: Path, direction: str, attrs: dict, n_tries: int):
    """The study ``name`` at ``url``, made or resumed (refused where it cannot be: another
    search, other episodes, or too few ``--trials`` to reach the last ``--try``), with its
    sampler, and whether it is new and whether its registered settings must be scored again (a
    resumed study whose run stopped inside that trial: they are the baseline every trial is
    against). ``own``: a tune folder's own study, whose lock the caller holds."""
    import optuna

    storage, study = stored_study(url, name)
    if study is not None:
        check_resumable(study, name, url, direction, attrs)
    fresh = study is None or not study.trials
    # in DIR's own study.db only the lock's holder runs trials; a shared --storage may run them elsewhere
    redo = own and not fresh and not any(t.user_attrs.get("registered") and t.state in (
        optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED, optuna.trial.TrialState.WAITING)
        for t in study.trials)
    # the --try trials run after those queued ahead: a new study's registered settings, a resumed one's waiting
    ahead = 1 if fresh else sum(t.state == optuna.trial.TrialState.WAITING for t in study.trials) + redo
    if n_tries and ahead + n_tries > args.trials:
        queued = "the registered settings run" if fresh else f"{ahead} trial(s) still waiting in the study run"
        raise ValueError(f"--trials {args.trials} ends this run before its last --try: {queued} ahead of the "
                         f"{n_tries} tried; pass --trials {ahead + n_tries} or more")
    if storage is None:  # a SQLite file not made yet: the default one is made in the run directory
        if args.storage is None:
            files.make_folder(out)
        storage = open_storage(url)
    study = optuna.create_study(study_name=name, storage=storage, direction=direction, load_if_exists=True,
                                pruner=optuna.pruners.MedianPruner(n_startup_trials=3, n_warmup_steps=0))
    # a resumed study's sampler seed moves on by its trials, so that it does not propose the first ones again
    with warnings.catch_warnings():  # (multivariate is an experimental argument of Optuna's)
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study.sampler = optuna.samplers.TPESampler(seed=(args.sampler_seed + len(study.trials)) % SEEDS,
                                                   multivariate=args.multivariate)
    for t in study.trials if own else ():  # under the lock nothing runs there: a running trial was stopped
        if t.state == optuna.trial.TrialState.RUNNING:
            study.tell(t.number, state=optuna.trial.TrialState.FAIL)
    return study, fresh, redo


def best_trial(study):
    """The study's best complete trial; None where none completed."""
    import optuna

    complete = any(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    return study.best_trial if complete else None


def registered_trial(study):
    """The trial of the registered settings: a scored one before a stopped one; None without one."""
    import optuna

    baselines = [t for t in study.trials if t.user_attrs.get("registered")]
    return next((t for t in baselines if t.state == optuna.trial.TrialState.COMPLETE), None) or \
        next(iter(baselines), None)


def tune_record(args, study, name: str, url: str, problem: Problem, targets: list, seeds: tuple[int, ...],
                base: OperatingPoint, best_point: OperatingPoint | None, checkpoint_id: str, direction: str,
                wall: float) -> dict:
    """tune.json: the run's settings, every trial of the study, the registered settings' trial
    (a scored one before a stopped one) and the best."""
    best, baseline = best_trial(study), registered_trial(study)
    return {"problem": problem.name, "controller": args.controller, "checkpoint": str(args.checkpoint),
            "checkpoint_id": checkpoint_id, "target": ",".join(t.name for t in targets),
            "seeds": list(seeds),
            "metric": args.metric, "direction": direction, "study": name, "storage": url,
            "search_space": SEARCH_SPACE,
            "sampler": {"name": "TPE", "multivariate": args.multivariate, "seed": args.sampler_seed},
            "trials_this_run": args.trials, "wall_seconds_this_run": wall,
            "trials": [{"number": t.number, "state": t.state.name, "value": t.value, "params": t.params,
                        **t.user_attrs} for t in study.trials],
            "registered": None if baseline is None else {"number": baseline.number, "params": baseline.params,
                                                         "value": baseline.value, "state": baseline.state.name},
            "best": None if best is None else {"number": best.number, "value": best.value, "params": best.params,
                                               "point": dataclasses.asdict(best_point),
                                               "baseline_point": dataclasses.asdict(base)}}


def run_tune(args) -> int:
    import optuna

    problem = get_problem(args.problem)
    seeds = tuple(parse_seeds(args.seeds))
    if min(seeds) < FIRST_TUNING_SEED and not args.allow_reported_seeds:
        raise ValueError(f"--seeds {args.seeds} include reported seeds (< {FIRST_TUNING_SEED}): tune on other "
                         "seeds than those you report, or pass --allow-reported-seeds")
    check_int(args.trials, "--trials", 1, MAX_TRIALS)
    check_int(args.chunks, "--chunks", 1, len(seeds))
    check_int(args.sampler_seed, "--sampler-seed", 0, SEEDS - 1)
    if args.budget_ms is not None and not (math.isfinite(args.budget_ms) and args.budget_ms > 0):
        raise ValueError(f"--budget-ms must be a finite number > 0, got {args.budget_ms}")
    points = operating_points(problem)
    if args.controller not in points:
        raise ValueError(f"--controller {args.controller!r} is not one of {problem.name}'s operating points: "
                         f"{', '.join(points)}")
    direction = metric_direction(args.metric)
    warm = [] if args.warm_start is None else warm_trials(args.warm_start, direction)
    # the registered settings, at a horizon the checkpoint's per-step readouts read (theirs, or one saved beside them)
    base, _ = planned_point(points[args.controller], args.controller, args.checkpoint, lambda p: p, {}, untuned=True)
    ckpt = resolve_checkpoint(args.checkpoint)
    fitted = readout_horizon(ckpt, base)
    saved = saved_horizons(ckpt, base) if fitted is not None else set()
    targets = tuning_targets(problem, args.target, args.allow_reported_seeds)
    check_metric(args.metric, problem, args.controller, base, targets)
    first = Evaluation(controller=args.controller, target=targets[0], seeds=seeds[:1], problem=problem.name,
                       checkpoint=args.checkpoint, point=base)
    model = build(first).model  # refuses a bad checkpoint or missing readouts before the study exists
    horizon_choices = horizons(base, fitted, saved)
    start = registered_params(tuned_point(ckpt, args.controller, base) or base, problem)
    tries = check_tries(args.tries, start, base, problem, horizon_choices)
    out = Path(args.out)
    files.check_output_kind(out, "tune")
    if not args.no_write:  # where the tuned point goes, refused now rather than after every trial
        check_tuned_writable(ckpt)
        with files.checkpoint_writer(ckpt, "checkpoint's tuned points"):
            pass  # (a training run writing the checkpoint meanwhile: refused)
    url, folder = study_url(args.storage, out)
    other = folder is not None and folder.resolve() != out.resolve()  # another tune folder's own study
    name = args.study or f"{problem.name}-{args.controller}-{model.checkpoint_id[:12]}"
    episodes = {"targets": [t.name for t in targets], "seeds": list(seeds)}  # what a trial's score is a mean over
    attrs = {"search_space": SEARCH_SPACE, "horizons": list(horizon_choices), "episodes": episodes,
             "metric": args.metric, "point": {"problem": problem.name, "controller": args.controller,
                                              "checkpoint_id": model.checkpoint_id}}
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with files.exclusive(out, "tune run"), files.exclusive(folder, "tune run") if other else contextlib.nullcontext():
        files.check_output_kind(out, "tune")  # again under the lock: another writer may have finished meanwhile
        study, fresh, redo = open_study(args, url, folder is not None, name, out, direction, attrs, len(tries))
        if fresh:  # a new study: the registered settings first, the baseline every trial is against
            for key, value in attrs.items():
                study.set_user_attr(key, value)
        if fresh or redo:
            study.enqueue_trial(registered_params(base, problem), user_attrs={"registered": True})
        for params, text in zip(tries, args.tries):
            study.enqueue_trial(params, user_attrs={"tried": text})
        if fresh:  # then an earlier tune's best, and the tuned point this one would replace
            for params in warm:
                study.enqueue_trial(params, user_attrs={"warm_start": str(args.warm_start)})
            for params in current_tuned_params(ckpt, args.controller, base, problem):
                study.enqueue_trial(params, user_attrs={"tuned_before": str(tuned_path(ckpt, args.controller))})
        tic = time.perf_counter()
        study.optimize(scored_trial(args, first, base, problem, horizon_choices, targets, seeds, out),
                       n_trials=args.trials, catch=(ValueError,))
        wall = time.perf_counter() - tic
        best = best_trial(study)
        best_point = None if best is None else suggest(optuna.trial.FixedTrial(best.params), base, problem,
                                                       horizon_choices)
        record = tune_record(args, study, name, url, problem, targets, seeds, base, best_point, model.checkpoint_id,
                             direction, wall)
        files.write_json(out / "tune.json", record, indent=1)
    registered = baseline_summary(registered_trial(study), args.metric)
    if best is None:  # the trials are kept in the study and tune.json; nothing is tuned
        raise ValueError(f"no trial of study {name!r} completed (all pruned or failed; the registered settings: "
                         f"{registered}), so no tuned point is written: {out / 'tune.json'} says why each stopped")
    waiting = sum(t.state == optuna.trial.TrialState.WAITING for t in study.trials)  # queued, not yet run
    complete = sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    print(f"study {name}: {len(study.trials) - waiting} trials ({complete} complete"
          f"{f', {waiting} more queued' if waiting else ''}), this run {args.trials} in "
          f"{wall:.0f} s; the registered settings: {registered}; best #{best.number}: {best.value:.5f} "
          f"with {best.params}")
    if not args.no_write:
        with files.checkpoint_writer(ckpt, "checkpoint's tuned points"):
            path = write_tuned(ckpt, args.controller, model.checkpoint_id, best_point, record)
        print(f"tuned point: {path} (evaluate and quickstart use it; {TUNED_DIR}/ beside the checkpoint)")
    return 0
