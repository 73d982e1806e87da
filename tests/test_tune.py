"""``pdejepa tune`` end to end on the tiny checkpoint: an Optuna study in SQLite that resumes,
honest seeds, the tuned point written beside the checkpoint bound to its id, and evaluate
planning with it (flags overriding it, every setting's source in results.json)."""

import contextlib
import io
import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest

import pdejepa
from pdejepa.eval.tuned import SOLVER_FIELDS
from pdejepa.plan.mppi import MPPIConfig

COMMITTED = Path(pdejepa.__file__).resolve().parent / "checkpoints"


def cli(*args):
    from pdejepa.cli import main

    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        rc = main([str(a) for a in args])
    return SimpleNamespace(returncode=rc, stdout=stdout.getvalue(), stderr=stderr.getvalue())


def one_line_error(r, *needles):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("pdejepa tune: error: "), r.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def snapshot(folder):
    """Every file and folder under ``folder`` and when it changed, but for the content of an output's
    lock (the pid of its last writer, rewritten by each command that takes it)."""
    return {str(p.relative_to(folder)): None if p.name.endswith(".lock") else p.stat().st_mtime_ns
            for p in folder.rglob("*")}


def study_size(run, name=None):
    import optuna

    name = name or json.loads((run / "tune.json").read_text())["study"]
    return len(optuna.load_study(study_name=name, storage=f"sqlite:///{run / 'study.db'}").trials)


@pytest.fixture(scope="module")
def tuned(tiny_checkpoint, tmp_path_factory):
    """A copy of the tiny checkpoint, tuned on ke-tracking: 1 trial (the registered settings), then 1
    more resumed, with the multivariate sampler."""
    root = tmp_path_factory.mktemp("tune")
    ckpt = root / "ckpt"
    shutil.copytree(tiny_checkpoint, ckpt)
    runs = [cli("tune", "--checkpoint", ckpt, "--controller", "ke-tracking", "--seeds", "100-101", "--trials", 1,
                "--out", root / "run", *extra) for extra in ((), ("--multivariate",))]
    return ckpt, root / "run", runs


def test_a_tune_is_a_study_in_sqlite_that_resumes(tuned):
    import optuna

    ckpt, run, runs = tuned
    assert [r.returncode for r in runs] == [0, 0], [r.stderr for r in runs]
    record = json.loads((run / "tune.json").read_text())
    study = optuna.load_study(study_name=record["study"], storage=f"sqlite:///{run / 'study.db'}")
    assert len(study.trials) == len(record["trials"]) == 2  # the second run added one to the first's
    assert record["seeds"] == [100, 101] and record["metric"] == "native_reward" and record["direction"] == "maximize"
    assert record["sampler"] == {"name": "TPE", "multivariate": True, "seed": 0}  # the last run's sampler
    assert [t["sampler"]["multivariate"] for t in record["trials"]] == [False, True]  # each trial's run's
    # the first trial is the registered point's settings: the baseline on the same seeds
    assert record["trials"][0]["params"] == {"samples": 512, "elites": "none", "noise": "white", "temperature": 0.1,
                                             "sigma": 0.6, "refine_steps": 0, "horizon": 5, "cost_from": 1,
                                             "iterations": 3, "first_iterations": 3, "goal": "frame"}
    assert record["registered"]["value"] == record["trials"][0]["value"] and record["trials"][0]["registered"]
    complete = [t for t in record["trials"] if t["state"] == "COMPLETE"]
    assert record["best"]["value"] == max(t["value"] for t in complete)
    # each trial's score is the mean of its episodes' rewards, in its own results.json chunks
    best = record["best"]["number"]
    rewards = [e["native_reward"] for i in (0, 1)
               for e in json.loads((run / "trials" / f"{best:04d}-{i}" / "results.json").read_text())["episodes"]]
    assert record["best"]["value"] == pytest.approx(sum(rewards) / 2, rel=1e-12)
    trial_point = json.loads((run / "trials" / f"{best:04d}-0" / "results.json").read_text())["operating_point"]
    assert {k: trial_point[k] for k in SOLVER_FIELDS} == {k: record["best"]["point"][k] for k in SOLVER_FIELDS}


def test_a_study_is_not_resumed_over_other_horizons(tuned, tmp_path):
    """A readout saved for another horizon after a study began changes what it may search:
    resuming it is refused, the study left as it was."""
    import optuna

    ckpt, run = tmp_path / "ckpt", tmp_path / "run"
    shutil.copytree(tuned[0], ckpt)
    shutil.copytree(tuned[1], run)
    for ext in ("json", "safetensors"):
        shutil.copy(ckpt / f"probe-ke.{ext}", ckpt / f"probe-ke-h3.{ext}")
    name = json.loads((run / "tune.json").read_text())["study"]
    r = cli("tune", "--checkpoint", ckpt, "--controller", "ke-tracking", "--seeds", "100-101", "--trials", 1,
            "--out", run)
    assert r.returncode == 2 and "searched the horizons [5]" in r.stderr and "allow [3, 5]" in r.stderr, r.stderr
    study = optuna.load_study(study_name=name, storage=f"sqlite:///{run / 'study.db'}")
    assert len(study.trials) == 2
    # a study that did not record its horizons: read from its trials' distributions
    from pdejepa.eval.tune import searched_horizons

    assert searched_horizons(study) == [5]
    old = optuna.create_study()
    old.optimize(lambda t: float(t.suggest_int("horizon", 3, 6)), n_trials=1)
    assert searched_horizons(old) == [3, 4, 5, 6] and searched_horizons(optuna.create_study()) is None


def test_a_study_is_resumed_only_by_a_tune_of_its_metric_point_and_checkpoint(tuned, tiny_checkpoint, tmp_path):
    """A study's scores are one metric of one point on one checkpoint: resuming it with another
    --metric (whatever its direction), or naming it (--storage, --study) from a tune of another
    controller or checkpoint, is refused with nothing written; its own metric resumes it."""
    run = tmp_path / "run"
    tune = ("tune", "--controller", "ke-tracking", "--seeds", "100", "--chunks", 1, "--no-write", "--out", run)
    assert cli(*tune, "--checkpoint", tiny_checkpoint, "--metric", "late_field_rmse", "--trials", 1).returncode == 0
    before = snapshot(tmp_path)
    one_line_error(cli(*tune, "--checkpoint", tiny_checkpoint, "--trials", 1),
                   "minimizes its trials' late_field_rmse; this tune must maximize native_reward")
    one_line_error(cli(*tune, "--checkpoint", tiny_checkpoint, "--metric", "final_field_rmse", "--trials", 1),
                   "scores trials by late_field_rmse; this tune's --metric is final_field_rmse")
    assert snapshot(tmp_path) == before and study_size(run) == 1
    # its own metric resumes it, the best trial the least late RMSE (at the last sampler seed there is)
    assert cli(*tune, "--checkpoint", tiny_checkpoint, "--metric", "late_field_rmse", "--trials", 1,
               "--sampler-seed", 2**32 - 1).returncode == 0
    record = json.loads((run / "tune.json").read_text())
    rmse = [json.loads((run / "trials" / f"{n:04d}-0" / "results.json").read_text())["episodes"][0]["late_field_rmse"]
            for n in (0, 1)]
    assert record["best"]["value"] == min(rmse) and record["direction"] == "minimize" and study_size(run) == 2
    # the ke-tracking study of the module's tune, named from a tune of another controller or checkpoint
    ckpt, first, _ = tuned
    name = json.loads((first / "tune.json").read_text())["study"]
    storage = ("--storage", f"sqlite:///{first / 'study.db'}", "--study", name)
    before = snapshot(first)
    for checkpoint, controller, needle in ((ckpt, "latent-tracking", "this tune is of ns2d's latent-tracking"),
                                           (COMMITTED / "cpu", "ke-tracking", "this tune is of ns2d's ke-tracking")):
        r = cli("tune", "--checkpoint", checkpoint, "--controller", controller, "--seeds", "100-101", "--trials", 1,
                *storage, "--no-write", "--out", tmp_path / "other")
        one_line_error(r, f"tunes ns2d's ke-tracking on checkpoint {record['checkpoint_id'][:12]}", needle)
        assert not (tmp_path / "other").exists()
    assert snapshot(first) == before and study_size(first) == 2


def test_a_tune_writes_only_its_own_output_and_one_at_a_time(tuned, tmp_path):
    """--out holding an evaluation or a training run is refused, as is one another tune is writing;
    and the other commands refuse a tune's folder, even one holding nothing but its trials."""
    from pdejepa import files

    ckpt, run, _ = tuned
    ev, train = tmp_path / "ev", tmp_path / "train"
    assert cli("evaluate", "--problem", "transport1d", "--controller", "constant-0", "--seeds", "0", "--out", ev,
               "--no-plots").returncode == 0
    (train / "latest").mkdir(parents=True)
    (train / "metrics.jsonl").write_text("")
    tune = ("tune", "--checkpoint", ckpt, "--controller", "ke-tracking", "--seeds", "100-101", "--trials", 1,
            "--no-write")
    before = snapshot(tmp_path)
    one_line_error(cli(*tune, "--out", ev), f"--out {ev} holds evaluation output (results.json), not tune output")
    one_line_error(cli(*tune, "--out", train), "holds training run output", "not tune output")
    assert snapshot(tmp_path) == before
    trials_only = tmp_path / "killed"  # a tune into another --storage, killed before its tune.json
    shutil.copytree(run / "trials", trials_only / "trials")
    for out in (run, trials_only):
        r = cli("evaluate", "--controller", "ke-tracking", "--checkpoint", ckpt, "--seeds", "0", "--out", out,
                "--no-plots", "--force")
        assert r.returncode == 2 and "holds tune output" in r.stderr and not (out / "results.json").exists(), r.stderr
    copy = tmp_path / "busy"
    shutil.copytree(run, copy)
    before = snapshot(copy)
    with files.exclusive(copy, "tune run"):  # another tune of this folder (flock: a second open is a second writer)
        one_line_error(cli(*tune, "--out", copy), f"tune run {copy} is in use by process")
        # and a tune into another folder whose --storage is this folder's own study: it would take the
        # trials running here for stopped ones
        one_line_error(cli(*tune, "--storage", f"sqlite:///{copy / 'study.db'}", "--out", tmp_path / "elsewhere"),
                       f"tune run {copy} is in use by process")
    assert snapshot(copy) == before and study_size(copy) == 2 and not (tmp_path / "elsewhere").exists()


@pytest.mark.parametrize("storage, needle", [
    ("bogus", "--storage 'bogus' is not a database URL"),
    ("sqlite:///{tmp}/notes.txt", "file is not a database"),
    ("sqlite:///{tmp}/no/such/folder/shared.db", "unable to open database file"),
    ("postgresql://tuner@127.0.0.1:1/study", "cannot open the study's storage postgresql://"),
])
def test_a_storage_optuna_cannot_open_is_one_line_before_anything_is_written(storage, needle, tiny_checkpoint,
                                                                              tmp_path):
    (tmp_path / "notes.txt").write_text("not a database\n")
    before = snapshot(tmp_path)
    r = cli("tune", "--checkpoint", tiny_checkpoint, "--controller", "ke-tracking", "--seeds", "100-101",
            "--storage", storage.format(tmp=tmp_path), "--no-write", "--out", tmp_path / "t")
    one_line_error(r, needle)
    assert snapshot(tmp_path) == before


def test_a_tune_where_no_trial_completes_records_why_and_tunes_nothing(tiny_checkpoint, tmp_path):
    ckpt, run = tmp_path / "ckpt", tmp_path / "run"
    shutil.copytree(tiny_checkpoint, ckpt)
    r = cli("tune", "--checkpoint", ckpt, "--controller", "ke-tracking", "--seeds", "100", "--chunks", 1,
            "--trials", 1, "--budget-ms", 1e-6, "--out", run)
    one_line_error(r, "no trial of study", "completed", "no tuned point is written", f"{run / 'tune.json'} says why")
    record = json.loads((run / "tune.json").read_text())
    assert record["best"] is None and not (ckpt / "tuned").exists()
    [trial] = record["trials"]
    planned = json.loads((run / "trials" / "0000-0" / "results.json").read_text())["summary"]
    assert trial["state"] == "PRUNED" and trial["registered"] and trial["pruned_for"] == (
        f"planning {planned['plan_ms_per_episode_step']:.1f} ms > budget 1e-06 ms")
    assert record["registered"]["state"] == "PRUNED" and study_size(run) == 1


def test_the_metric_is_one_the_points_episodes_record(tiny_checkpoint, tmp_path):
    """--metric is checked against what an evaluation of the point really records (the
    regulation metrics where it regulates) before anything runs, not read off a name's suffix."""
    from pdejepa.eval.tune import direction_of, episode_metrics
    from pdejepa.plan.operating_point import operating_points
    from pdejepa.problem import get_problem

    problem = get_problem("ns2d")
    target = problem.make_plant().target(problem.targets[0])
    recorded = {}
    for controller in ("ke-tracking", "ke-regulate", "latent-regulate"):
        out = tmp_path / controller
        assert cli("evaluate", "--controller", controller, "--checkpoint", tiny_checkpoint, "--seeds", "0",
                   "--untuned", "--samples", 16, "--out", out, "--no-plots").returncode == 0
        episode = json.loads((out / "results.json").read_text())["episodes"][0]
        recorded[controller] = {k for k, v in episode.items() if isinstance(v, float)}
        assert episode_metrics(problem, operating_points(problem)[controller], target) == recorded[controller]
    assert "ke_relative_error" in recorded["ke-regulate"] and "ke_relative_error" not in recorded["ke-tracking"]
    before = snapshot(tmp_path)
    r = cli("tune", "--checkpoint", tiny_checkpoint, "--controller", "ke-regulate", "--seeds", "100-101",
            "--metric", "bogus_rmse", "--out", tmp_path / "t")
    one_line_error(r, "--metric 'bogus_rmse' is not recorded for ke-regulate's episodes on ns2d: one of "
                   + ", ".join(sorted(m for m in recorded["ke-regulate"] if direction_of(m))))
    assert snapshot(tmp_path) == before


def test_the_tuned_point_is_bound_to_its_checkpoint_and_evaluate_plans_with_it(tuned, tiny_checkpoint, tmp_path):
    ckpt, run, _ = tuned
    record = json.loads((run / "tune.json").read_text())
    stored = json.loads((ckpt / "tuned" / "ke-tracking.json").read_text())
    assert stored["checkpoint_id"] == record["checkpoint_id"] and stored["tune"]["trials"] == 2
    assert stored["settings"] == {k: record["best"]["point"][k] for k in SOLVER_FIELDS}
    out = tmp_path / "ev"
    assert cli("evaluate", "--controller", "ke-tracking", "--checkpoint", ckpt, "--seeds", "0", "--temperature",
               "0.3", "--out", out, "--no-plots").returncode == 0
    res = json.loads((out / "results.json").read_text())
    assert res["settings_source"]["temperature"] == "flag" and res["operating_point"]["temperature"] == 0.3
    assert res["settings_source"]["sigma"] == "tuned" and res["operating_point"]["sigma"] == stored["settings"]["sigma"]
    assert res["solver"]["n_samples"] == stored["settings"]["samples"]
    # the solver preset on top of the tuned point: an eighth of its candidates, iCEM's sampler
    cli("evaluate", "--controller", "ke-tracking", "--checkpoint", ckpt, "--seeds", "0", "--solver", "icem",
        "--out", out, "--no-plots", "--force")
    res = json.loads((out / "results.json").read_text())
    n = max(16, stored["settings"]["samples"] // 8)
    assert (res["solver"]["n_samples"], res["solver"]["iterations"], res["solver"]["elites"], res["solver"]["noise_beta"],
            res["solver"]["refine_steps"], res["solver"]["refine"]) == (n, 2, max(1, n // 8), 2.0, 1, "newton")
    preset = {"samples": n, "iterations": 2, "elites": max(1, n // 8), "noise_beta": 2.0, "refine_steps": 1,
              "refine": "newton"}
    assert res["settings_source"] == {k: "solver preset" if k in preset and preset[k] != stored["settings"][k]
                                      else "tuned" for k in SOLVER_FIELDS}
    # --refine on top: the preset's step taken by a gradient step
    cli("evaluate", "--controller", "ke-tracking", "--checkpoint", ckpt, "--seeds", "0", "--solver", "icem",
        "--refine", "gradient", "--out", out, "--no-plots", "--force")
    res = json.loads((out / "results.json").read_text())
    assert (res["solver"]["refine_steps"], res["solver"]["refine"], res["settings_source"]["refine"]) == (
        1, "gradient", "flag")
    cli("evaluate", "--controller", "ke-tracking", "--checkpoint", ckpt, "--seeds", "0", "--untuned",
        "--out", out, "--no-plots", "--force")
    res = json.loads((out / "results.json").read_text())
    assert set(res["settings_source"].values()) == {"registered"} and res["solver"]["n_samples"] == 512
    # another checkpoint's tuned point, or a malformed one, is refused before anything runs
    other = tmp_path / "other"
    shutil.copytree(tiny_checkpoint, other)
    (other / "tuned").mkdir()
    (other / "tuned" / "ke-tracking.json").write_text(json.dumps({**stored, "checkpoint_id": "f" * 64}))
    r = cli("evaluate", "--controller", "ke-tracking", "--checkpoint", other, "--seeds", "0", "--out", tmp_path / "x")
    assert r.returncode == 2 and "was tuned on checkpoint" in r.stderr and not (tmp_path / "x").exists()
    (other / "tuned" / "ke-tracking.json").write_text(json.dumps({**stored, "settings": {"sigma": "wide"}}))
    r = cli("evaluate", "--controller", "ke-tracking", "--checkpoint", other, "--seeds", "0", "--out", tmp_path / "x")
    assert r.returncode == 2 and "not a readable tuned point" in r.stderr


def test_white_noise_and_no_elites_are_choices_of_the_search():
    """The paper's sampler (white noise, no carried elites) is a point the search can draw, not a
    measure-zero corner of the continuous β and elite-share ranges."""
    from optuna.trial import FixedTrial

    from pdejepa.eval.tune import registered_params, suggest
    from pdejepa.plan.mppi import MPPIConfig
    from pdejepa.plan.operating_point import operating_points
    from pdejepa.problem import get_problem

    problem = get_problem("transport1d")
    base = operating_points(problem)["stabilise-field"]
    common = {"samples": 200, "horizon": 10, "cost_from": 4, "temperature": 50.0, "sigma": 1.5, "refine_steps": 0,
              "iterations": 1, "first_iterations": 10}
    plain = suggest(FixedTrial({**common, "elites": "none", "noise": "white"}), base, problem, (10,))
    assert (plain.noise_beta, plain.elites, plain.samples, plain.cost_from) == (0.0, 0, 200, 4)
    # the later plans' iterations are searched apart from the first plan's
    solver = plain.solver(MPPIConfig())
    assert (solver.iterations, solver.first_plan().iterations) == (1, 10)
    shaped = suggest(FixedTrial({**common, "elites": "carried", "elite_fraction": 0.1, "noise": "coloured",
                                 "noise_beta": 2.5}), base, problem, (10,))
    assert (shaped.noise_beta, shaped.elites) == (2.5, 20)
    # the registered point round-trips through its own parameters
    again = suggest(FixedTrial(registered_params(base, problem)), base, problem, tuple(range(2, 21)))
    assert (again.noise_beta or 0.0, again.elites or 0, again.temperature) == (base.noise_beta or 0.0,
                                                                               base.elites or 0, base.temperature)
    assert again.solver(MPPIConfig()).iterations == base.solver(MPPIConfig()).iterations
    assert again.solver(MPPIConfig()).first_plan().iterations == base.solver(MPPIConfig()).first_plan().iterations
    # a point's own iterations become the trial's, clipped into the space; no first plan's: the later ones'
    from pdejepa.plan.operating_point import adjust_point

    own = registered_params(adjust_point(base, iterations=2, first_iterations=9), problem)
    assert (own["iterations"], own["first_iterations"]) == (2, 9)
    own = registered_params(adjust_point(base, iterations=7, refine_steps=12), problem)
    assert (own["iterations"], own["first_iterations"], own["refine_steps"]) == (4, 7, 10)


def test_the_goals_frame_or_window_is_searched_where_a_point_tracks_a_field_or_observable():
    from optuna.trial import FixedTrial

    from pdejepa.eval.tune import registered_params, suggest
    from pdejepa.plan.operating_point import operating_points
    from pdejepa.problem import get_problem

    problem = get_problem("ns2d")
    points = operating_points(problem)
    assert points["field-tracking"].windowable and points["ke-tracking"].windowable
    assert not points["latent-tracking"].windowable and not points["field-regulate"].windowable
    base = points["field-tracking"]
    params = registered_params(base, problem)
    assert params["goal"] == "frame"
    assert suggest(FixedTrial(params), base, problem, (5,)).goal_window is False
    assert suggest(FixedTrial({**params, "goal": "window"}), base, problem, (5,)).goal_window is True
    fixed = points["field-regulate"]
    params = registered_params(fixed, problem)
    assert "goal" not in params and suggest(FixedTrial(params), fixed, problem, (5,)).goal_window is None


def test_the_refinement_method_is_searched_where_a_trial_refines():
    """``refine`` (gradient or newton) is asked only of a trial with refinement steps; the
    registered point's parameters name its method (the solver's default where it names none)."""
    import optuna
    from optuna.trial import FixedTrial

    from pdejepa.eval.tune import registered_params, suggest
    from pdejepa.plan.operating_point import adjust_point, operating_points
    from pdejepa.problem import get_problem

    problem = get_problem("ns2d")
    base = operating_points(problem)["field-tracking"]
    params = registered_params(base, problem)
    assert params["refine_steps"] == 0 and "refine" not in params
    assert suggest(FixedTrial(params), base, problem, (5,)).refine is None
    params = registered_params(adjust_point(base, refine_steps=3), problem)
    assert params["refine"] == "gradient"
    for method in ("gradient", "newton"):
        point = suggest(FixedTrial({**params, "refine": method}), base, problem, (5,))
        assert (point.refine_steps, point.refine, point.solver(MPPIConfig()).refine) == (3, method, method)
    assert registered_params(adjust_point(base, refine_steps=3, refine="newton"), problem)["refine"] == "newton"
    study = optuna.create_study()
    for _ in range(12):  # the method's distribution appears exactly on the trials that refine
        trial = study.ask()
        point = suggest(trial, base, problem, (5,))
        assert ("refine" in trial.distributions) == bool(point.refine_steps)
        study.tell(trial, 0.0)


def test_a_tune_searches_the_horizons_the_checkpoints_readouts_are_fitted_for(tiny_checkpoint, tmp_path):
    """Per-step readouts fix the horizon, to theirs and to those of readouts saved beside them
    for another (probe-NAME-hH, for every readout the cost reads); an integer range stays one."""
    import optuna

    from pdejepa.eval.tune import horizons, suggest_horizon
    from pdejepa.eval.tuned import saved_horizons
    from pdejepa.plan.operating_point import operating_points

    points = operating_points("ns2d")
    base = points["ke-tracking"]
    assert horizons(base, None) == tuple(range(3, 11)) and horizons(base, 5) == (5,)
    assert horizons(base, 5, {10, 3}) == (3, 5, 10)
    ckpt = tmp_path / "ckpt"
    shutil.copytree(tiny_checkpoint, ckpt)
    for name in ("probe-ke-h10.json", "probe-ke-robust-h3.json", "probe-ke-hx.json"):
        shutil.copy(ckpt / "probe-ke.json", ckpt / name)
    assert saved_horizons(ckpt, base) == {10}
    assert saved_horizons(ckpt, points["field-tracking"]) == set()  # no field readout saved for 10
    for choices, kind in (((3, 5, 10), optuna.distributions.CategoricalDistribution),
                          ((4, 5, 6), optuna.distributions.IntDistribution)):
        study = optuna.create_study()
        trial = study.ask()
        assert suggest_horizon(trial, choices) in choices and isinstance(trial.distributions["horizon"], kind)
        study.tell(trial, 0.0)


def test_a_study_of_another_search_space_is_refused(tiny_checkpoint, tmp_path):
    import optuna

    url = f"sqlite:///{tmp_path / 'study.db'}"
    old = optuna.create_study(study_name="old", storage=url, direction="maximize")
    old.enqueue_trial({"samples": 64})
    old.optimize(lambda t: float(t.suggest_int("samples", 16, 512)), n_trials=1)
    r = cli("tune", "--checkpoint", tiny_checkpoint, "--controller", "ke-tracking", "--seeds", "100-101",
            "--storage", url, "--study", "old", "--out", tmp_path / "t")
    assert r.returncode == 2 and "another version of the settings' space" in r.stderr, r.stderr
    assert len(optuna.load_study(study_name="old", storage=url).trials) == 1  # nothing added


def test_a_warm_start_tries_an_earlier_tunes_best_trials_first(tuned, tmp_path):
    ckpt, run, _ = tuned
    earlier = json.loads((run / "tune.json").read_text())
    # a complete trial scored null (strict JSON's infinity) ranks nowhere
    unscored = {**earlier["trials"][0], "number": 99, "value": None, "params": {**earlier["trials"][0]["params"],
                                                                                  "samples": 17}}
    (tmp_path / "earlier.json").write_text(json.dumps({**earlier, "trials": [unscored, *earlier["trials"]]}))
    r = cli("tune", "--checkpoint", ckpt, "--controller", "ke-tracking", "--seeds", "102-103", "--trials", 2,
            "--warm-start", tmp_path / "earlier.json", "--no-write", "--out", tmp_path / "warm")
    assert r.returncode == 0, r.stderr
    record = json.loads((tmp_path / "warm" / "tune.json").read_text())
    best = max((t for t in earlier["trials"] if t["state"] == "COMPLETE"), key=lambda t: t["value"])
    assert record["trials"][0]["registered"] and record["trials"][1]["params"] == best["params"]
    assert record["trials"][1]["warm_start"] == str(tmp_path / "earlier.json")
    # a tune.json of another search space, or not one at all, is refused before anything is written
    (tmp_path / "old.json").write_text(json.dumps({**earlier, "search_space": 1}))
    (tmp_path / "bad.json").write_text("{")
    (tmp_path / "text.json").write_text(json.dumps({**earlier, "trials": [{**unscored, "value": "high"}]}))
    for path, needle in ((tmp_path / "old.json", "another version"), (tmp_path / "bad.json", "not a readable"),
                         (tmp_path / "text.json", "complete trial 99 has the score 'high'")):
        r = cli("tune", "--checkpoint", ckpt, "--controller", "ke-tracking", "--seeds", "102-103",
                "--warm-start", path, "--out", tmp_path / "refused")
        assert r.returncode == 2 and needle in r.stderr, r.stderr
        assert not (tmp_path / "refused").exists()


def test_a_new_study_tries_the_checkpoints_tuned_point_first_with_each_goal_and_refinement_choice(tuned, tmp_path):
    """After the registered settings and any --try, a new study tries the tuned point it would
    replace: with the goal at the frame and over the window (ke-tracking tracks an observable), and,
    as it refines, with each refinement method; so a retune over a grown space starts there."""
    ckpt, run = tmp_path / "ckpt", tmp_path / "again"
    shutil.copytree(tuned[0], ckpt)
    stored = json.loads((ckpt / "tuned" / "ke-tracking.json").read_text())
    settings = {**stored["settings"], "refine_steps": 2, "refine": None}
    (ckpt / "tuned" / "ke-tracking.json").write_text(json.dumps({**stored, "settings": settings}))
    flags = ("--checkpoint", ckpt, "--controller", "ke-tracking", "--seeds", "102", "--chunks", 1, "--no-write",
             "--out", run)
    # --try runs in this run: right after the registered settings, which --trials must reach past
    r = cli("tune", *flags, "--trials", 1, "--try", "sigma=0.25")
    assert r.returncode == 2 and "pass --trials 2 or more" in r.stderr and not run.exists(), r.stderr
    r = cli("tune", *flags, "--trials", 2, "--try", "refine=newton, refine_steps=1,sigma=0.25")
    assert r.returncode == 0, r.stderr
    assert ": 2 trials (2 complete, 4 more queued), this run 2 in " in r.stdout, r.stdout  # queued ones not counted
    trials = json.loads((run / "tune.json").read_text())["trials"]
    assert trials[0]["registered"] and trials[1]["tried"] == "refine=newton, refine_steps=1,sigma=0.25"
    assert [t["state"] for t in trials] == ["COMPLETE"] * 2 + ["WAITING"] * 4
    p = trials[1]["params"]  # the tuned point with the named parameters replaced
    assert (p["samples"], p["temperature"], p["goal"], p["refine_steps"], p["refine"], p["sigma"]) == (
        settings["samples"], settings["temperature"], "window" if settings["goal_window"] else "frame", 1, "newton", 0.25)
    # on the resumed study a --try runs after the trials still waiting: refused where it would not run
    before = snapshot(run)
    r = cli("tune", *flags, "--trials", 4, "--try", "sigma=0.3")
    assert r.returncode == 2 and "4 trial(s) still waiting" in r.stderr and "--trials 5" in r.stderr, r.stderr
    assert snapshot(run) == before and study_size(run) == 6
    assert cli("tune", *flags, "--trials", 5, "--try", "sigma=0.3").returncode == 0
    trials = json.loads((run / "tune.json").read_text())["trials"]
    assert [t["state"] for t in trials] == ["COMPLETE"] * 7 and trials[6]["tried"] == "sigma=0.3"
    assert [t.get("tuned_before") for t in trials[2:6]] == [str(ckpt / "tuned" / "ke-tracking.json")] * 4
    choices = [("frame", "gradient"), ("frame", "newton"), ("window", "gradient"), ("window", "newton")]
    for trial, (goal, refine) in zip(trials[2:6], choices):
        p = trial["params"]
        assert (p["samples"], p["temperature"], p["sigma"], p["horizon"], p["refine_steps"], p["goal"], p["refine"]) == (
            settings["samples"], settings["temperature"], settings["sigma"], settings["horizon"], 2, goal, refine)


def test_try_settings_replace_trial_parameters_and_refuse_a_name_the_search_has_not(tiny_checkpoint, tmp_path):
    from pdejepa.eval.tune import tried_params

    start = {"samples": 64, "refine_steps": 0, "sigma": 0.2}
    assert tried_params("refine=newton,refine_steps=2, sigma=1e-1", start) == {
        "samples": 64, "refine_steps": 2, "refine": "newton", "sigma": 0.1}
    assert tried_params("", start) == start
    for bad in ("refine", "samplez=3", "=3"):
        with pytest.raises(ValueError, match="is not NAME=VALUE with NAME one of samples, elites"):
            tried_params(bad, start)
    # a value outside the range or the choices the search asks it among is refused before the study exists
    ckpt = tmp_path / "ckpt"
    shutil.copytree(tiny_checkpoint, ckpt)
    for bad, msg in (("refine_steps=2,refine=lbfgs", "refine='lbfgs' is outside the search: refine is one of "
                                                      "gradient, newton"),
                     ("samples=100000", "samples=100000 is outside the search: samples is an integer in 16..512"),
                     ("samples=8", "samples=8 is outside the search: samples is an integer in 16..512"),
                     ("samples=64.0", "samples=64.0 is outside the search: samples is an integer in 16..512"),
                     ("sigma=9", "sigma=9 is outside the search: sigma is a number in 0.08..1.6"),
                     ("horizon=9", "horizon=9 is outside the search: horizon is an integer in 5..5"),  # its readouts'
                     ("elites=carried", "the trial asks elite_fraction, which is not given"),
                     ("refine=newton", "this trial does not ask refine")):  # ke-tracking's point has no steps
        r = cli("tune", "--checkpoint", ckpt, "--controller", "ke-tracking", "--seeds", "100-101",
                "--trials", 3, "--try", bad, "--no-write", "--out", tmp_path / "x")
        assert r.returncode == 2 and f"--try {bad!r}: {msg}" in r.stderr, r.stderr
        assert not (tmp_path / "x").exists()
    # a readout saved for another horizon: the horizon is a choice among the readouts' (3 and 5)
    for ext in ("json", "safetensors"):
        shutil.copy(ckpt / f"probe-ke.{ext}", ckpt / f"probe-ke-h3.{ext}")
    r = cli("tune", "--checkpoint", ckpt, "--controller", "ke-tracking", "--seeds", "100-101", "--trials", 3,
            "--try", "horizon=4", "--no-write", "--out", tmp_path / "x")
    assert r.returncode == 2 and "horizon=4 is outside the search: horizon is one of 3, 5" in r.stderr, r.stderr
    assert not (tmp_path / "x").exists()


def test_a_tune_over_several_goals_scores_every_seed_on_each(tiny_checkpoint, tmp_path):
    run = tmp_path / "run"
    r = cli("tune", "--checkpoint", tiny_checkpoint, "--controller", "ke-tracking", "--target", "linear, random:3",
            "--seeds", "100-101", "--trials", 1, "--no-write", "--out", run)
    assert r.returncode == 0, r.stderr
    record = json.loads((run / "tune.json").read_text())
    assert record["target"] == "linear,random:3"
    # chunk i holds seed 100 + i on each goal g, in trials/0000-i-g
    episodes = {}
    for i in (0, 1):
        for g, goal in enumerate(("linear", "random:3")):
            res = json.loads((run / "trials" / f"0000-{i}-{g}" / "results.json").read_text())
            assert res["target"] == goal and [e["seed"] for e in res["episodes"]] == [100 + i]
            episodes[goal, 100 + i] = res["episodes"][0]["native_reward"]
    assert len(set(episodes.values())) == 4  # four different episodes
    assert record["trials"][0]["value"] == pytest.approx(sum(episodes.values()) / 4, rel=1e-12)
    assert not (tiny_checkpoint / "tuned").exists()  # --no-write
    # resuming the study over other goals or seeds would average its trials over other episodes: refused
    for flags in (("--target", "linear"), ("--target", "linear,random:3", "--seeds", "100-102")):
        r = cli("tune", "--checkpoint", tiny_checkpoint, "--controller", "ke-tracking", "--seeds", "100-101",
                *flags, "--trials", 1, "--no-write", "--out", run)
        assert r.returncode == 2 and "scores trials on the goals ['linear', 'random:3']" in r.stderr, r.stderr
    import optuna

    assert len(optuna.load_study(study_name=record["study"], storage=f"sqlite:///{run / 'study.db'}").trials) == 1


def test_tune_refuses_reported_seeds_and_bad_settings(tiny_checkpoint, tmp_path):
    for args, msg in ((("--seeds", "0-9"), "include reported seeds"),
                      (("--trials", "0"), "--trials"),
                      (("--budget-ms", "nan"), "--budget-ms"),
                      (("--metric", "actions"), "has no direction"),
                      (("--sampler-seed", "-1"), "--sampler-seed must be an integer in 0..4294967295, got -1"),
                      (("--sampler-seed", str(2**32)), "--sampler-seed must be an integer in 0..4294967295"),
                      (("--controller", "constant-2.5"), "not one of ns2d's operating points"),
                      (("--target", "random:100"), "random:100 held out for reporting"),
                      (("--target", "random:7,linear,random:007"), "names a goal twice"),
                      (("--target", "linear,"), "an empty goal name")):
        base = {"--controller": "ke-tracking", "--seeds": "100-101"}
        flags = dict(zip(args[::2], args[1::2]))
        argv = [x for k, v in {**base, **flags}.items() for x in (k, v)]
        r = cli("tune", "--checkpoint", tiny_checkpoint, *argv, "--out", tmp_path / "t")
        assert r.returncode == 2 and msg in r.stderr, r.stderr
        assert not (tmp_path / "t").exists()


def test_every_committed_tuned_point_loads_against_its_checkpoint():
    from pdejepa.checkpoint import COMMITTED
    from pdejepa.eval.tuned import TUNED_DIR, checkpoint_id, load_tuned
    from pdejepa.model.config import ModelConfig
    from pdejepa.checkpoint import read_meta
    from pdejepa.plan.operating_point import operating_points

    found = sorted(COMMITTED.glob(f"*/{TUNED_DIR}/*.json"))
    assert found  # the cavity's field-tracking point is tuned
    for path in found:
        ckpt = path.parent.parent
        problem = ModelConfig.from_dict(read_meta(ckpt)["model_config"]).problem
        point = operating_points(problem)[path.stem]
        tuned = load_tuned(ckpt, path.stem, checkpoint_id(ckpt), point)
        stored = json.loads(path.read_text())
        assert {k: getattr(tuned, k) for k in SOLVER_FIELDS} == stored["settings"] and tuned.cost == point.cost
        assert min(stored["tune"]["seeds"]) >= 100  # tuned on other seeds than the reported ones


def test_the_summary_says_why_the_registered_settings_have_no_score():
    import optuna

    from pdejepa.eval.tune import baseline_summary

    pruned = optuna.trial.create_trial(state=optuna.trial.TrialState.PRUNED,
                                       user_attrs={"pruned_for": "planning 110.0 ms > budget 28 ms"})
    assert baseline_summary(pruned, "late_field_rmse") == "pruned (planning 110.0 ms > budget 28 ms)"
    done = optuna.trial.create_trial(state=optuna.trial.TrialState.COMPLETE, value=0.25)
    assert baseline_summary(done, "late_field_rmse") == "late_field_rmse 0.25"
    assert baseline_summary(None, "native_reward") == "not in this study"


def test_a_stopped_tune_reruns_the_registered_settings_it_never_scored(tiny_checkpoint, tmp_path, monkeypatch):
    """Ctrl-C inside the first trial (the registered settings, the baseline) fails it, kill -9 leaves a
    trial running: the resumed tune marks the running one failed and scores the baseline again."""
    import optuna

    from pdejepa.eval import tune as tune_module

    run = tmp_path / "run"
    tune = ("tune", "--checkpoint", tiny_checkpoint, "--controller", "ke-tracking", "--seeds", "100", "--chunks", 1,
            "--no-write", "--out", run, "--trials", 1)
    real = tune_module.run_evaluation

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(tune_module, "run_evaluation", stopped)
    assert cli(*tune).returncode == 130
    monkeypatch.setattr(tune_module, "run_evaluation", real)
    name = next(s.study_name for s in optuna.get_all_study_summaries(f"sqlite:///{run / 'study.db'}"))
    study = optuna.load_study(study_name=name, storage=f"sqlite:///{run / 'study.db'}")
    study.ask()  # a trial a killed run left running
    assert [t.state.name for t in study.trials] == ["FAIL", "RUNNING"]
    assert cli(*tune).returncode == 0
    record = json.loads((run / "tune.json").read_text())
    assert [t["state"] for t in record["trials"]] == ["FAIL", "FAIL", "COMPLETE"]
    assert record["registered"]["state"] == "COMPLETE" and record["trials"][2]["registered"]


def test_a_tune_that_could_not_write_its_tuned_point_is_refused_before_its_trials(tiny_checkpoint, tmp_path,
                                                                                   monkeypatch):
    """A read-only checkpoint failed only after every trial had run (`cannot make the folder`)."""
    import os

    from pdejepa.eval import tuned

    real = os.access
    monkeypatch.setattr(tuned.os, "access", lambda path, mode: False if Path(path) == Path(tiny_checkpoint)
                        else real(path, mode))  # (root may write a folder whatever its mode: the check is mocked)
    r = cli("tune", "--checkpoint", tiny_checkpoint, "--controller", "ke-tracking", "--seeds", "100-101",
            "--trials", 1, "--out", tmp_path / "t")
    one_line_error(r, f"cannot write a tuned point into {tiny_checkpoint} (read-only)", "--no-write")
    assert not (tmp_path / "t").exists()
