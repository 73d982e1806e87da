"""``pdejepa tune`` end to end on the tiny checkpoint: an Optuna study in SQLite that resumes,
honest seeds, the tuned point written beside the checkpoint bound to its id, and evaluate
planning with it (flags overriding it, every setting's source in results.json)."""

import contextlib
import io
import json
import re
import shutil
from types import SimpleNamespace

import pytest

from pdejepa.eval.tuned import SOLVER_FIELDS
from pdejepa.plan.mppi import MPPIConfig


def cli(*args):
    from pdejepa.cli import main

    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        rc = main([str(a) for a in args])
    return SimpleNamespace(returncode=rc, stdout=stdout.getvalue(), stderr=stderr.getvalue())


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
            res["solver"]["refine_steps"], res["solver"]["refine"]) == (n, 2, max(1, n // 8), 2.0, 3, "newton")
    preset = {"samples": n, "iterations": 2, "elites": max(1, n // 8), "noise_beta": 2.0, "refine_steps": 3,
              "refine": "newton"}
    assert res["settings_source"] == {k: "solver preset" if k in preset and preset[k] != stored["settings"][k]
                                      else "tuned" for k in SOLVER_FIELDS}
    # --refine on top: the preset's three steps taken by gradient steps
    cli("evaluate", "--controller", "ke-tracking", "--checkpoint", ckpt, "--seeds", "0", "--solver", "icem",
        "--refine", "gradient", "--out", out, "--no-plots", "--force")
    res = json.loads((out / "results.json").read_text())
    assert (res["solver"]["refine_steps"], res["solver"]["refine"], res["settings_source"]["refine"]) == (
        3, "gradient", "flag")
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
    from pdejepa.plan.costs import operating_points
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
    from pdejepa.plan.costs import adjust_point

    own = registered_params(adjust_point(base, iterations=2, first_iterations=9), problem)
    assert (own["iterations"], own["first_iterations"]) == (2, 9)
    own = registered_params(adjust_point(base, iterations=7, refine_steps=12), problem)
    assert (own["iterations"], own["first_iterations"], own["refine_steps"]) == (4, 7, 10)


def test_the_goals_frame_or_window_is_searched_where_a_point_tracks_a_field_or_observable():
    from optuna.trial import FixedTrial

    from pdejepa.eval.tune import registered_params, suggest
    from pdejepa.plan.costs import operating_points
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
    from pdejepa.plan.costs import adjust_point, operating_points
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
    from pdejepa.plan.costs import operating_points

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
    r = cli("tune", "--checkpoint", ckpt, "--controller", "ke-tracking", "--seeds", "102-103", "--trials", 2,
            "--warm-start", run / "tune.json", "--no-write", "--out", tmp_path / "warm")
    assert r.returncode == 0, r.stderr
    record = json.loads((tmp_path / "warm" / "tune.json").read_text())
    best = max((t for t in earlier["trials"] if t["state"] == "COMPLETE"), key=lambda t: t["value"])
    assert record["trials"][0]["registered"] and record["trials"][1]["params"] == best["params"]
    assert record["trials"][1]["warm_start"] == str(run / "tune.json")
    # a tune.json of another search space, or not one at all, is refused before anything is written
    (tmp_path / "old.json").write_text(json.dumps({**earlier, "search_space": 1}))
    (tmp_path / "bad.json").write_text("{")
    for path, needle in ((tmp_path / "old.json", "another version"), (tmp_path / "bad.json", "not a readable")):
        r = cli("tune", "--checkpoint", ckpt, "--controller", "ke-tracking", "--seeds", "102-103",
                "--warm-start", path, "--out", tmp_path / "refused")
        assert r.returncode == 2 and needle in r.stderr, r.stderr
        assert not (tmp_path / "refused").exists()


def test_a_new_study_tries_the_checkpoints_tuned_point_first_with_each_goal_and_refinement_choice(tuned, tmp_path):
    """After the registered settings, a new study tries the tuned point it would replace: with the
    goal at the frame and over the window (ke-tracking tracks an observable), and, as it refines,
    with each refinement method; so a retune over a grown space starts there."""
    ckpt = tmp_path / "ckpt"
    shutil.copytree(tuned[0], ckpt)
    stored = json.loads((ckpt / "tuned" / "ke-tracking.json").read_text())
    settings = {**stored["settings"], "refine_steps": 2, "refine": None}
    (ckpt / "tuned" / "ke-tracking.json").write_text(json.dumps({**stored, "settings": settings}))
    r = cli("tune", "--checkpoint", ckpt, "--controller", "ke-tracking", "--seeds", "102", "--chunks", 1,
            "--trials", 6, "--try", "refine=newton, refine_steps=1,sigma=0.25", "--no-write", "--out", tmp_path / "again")
    assert r.returncode == 0, r.stderr
    trials = json.loads((tmp_path / "again" / "tune.json").read_text())["trials"]
    assert trials[0]["registered"] and [t.get("tuned_before") for t in trials[1:5]] == [str(ckpt / "tuned" /
                                                                                          "ke-tracking.json")] * 4
    choices = [("frame", "gradient"), ("frame", "newton"), ("window", "gradient"), ("window", "newton")]
    for trial, (goal, refine) in zip(trials[1:], choices):
        p = trial["params"]
        assert (p["samples"], p["temperature"], p["sigma"], p["horizon"], p["refine_steps"], p["goal"], p["refine"]) == (
            settings["samples"], settings["temperature"], settings["sigma"], settings["horizon"], 2, goal, refine)
    # then --try: the tuned point with the named parameters replaced
    p = trials[5]["params"]
    assert trials[5]["tried"] == "refine=newton, refine_steps=1,sigma=0.25"
    assert (p["samples"], p["temperature"], p["goal"], p["refine_steps"], p["refine"], p["sigma"]) == (
        settings["samples"], settings["temperature"], "window" if settings["goal_window"] else "frame", 1, "newton", 0.25)


def test_try_settings_replace_trial_parameters_and_refuse_a_name_the_search_has_not(tiny_checkpoint, tmp_path):
    from pdejepa.eval.tune import tried_params

    start = {"samples": 64, "refine_steps": 0, "sigma": 0.2}
    assert tried_params("refine=newton,refine_steps=2, sigma=1e-1", start) == {
        "samples": 64, "refine_steps": 2, "refine": "newton", "sigma": 0.1}
    assert tried_params("", start) == start
    for bad in ("refine", "samplez=3", "=3"):
        with pytest.raises(ValueError, match="is not NAME=VALUE with NAME one of samples, elites"):
            tried_params(bad, start)
    # a value out of its setting's range is refused before the study exists
    for bad, msg in (("refine_steps=2,refine=lbfgs", r"'lbfgs' not in \('gradient', 'newton'\)"),
                     ("samples=100000", r"sample count \(--samples\) must be in 1.."),
                     ("refine=newton", "this trial does not ask refine")):  # ke-tracking's point has no steps
        r = cli("tune", "--checkpoint", tiny_checkpoint, "--controller", "ke-tracking", "--seeds", "100-101",
                "--trials", 1, "--try", bad, "--no-write", "--out", tmp_path / "x")
        assert r.returncode == 2 and f"--try {bad!r}" in r.stderr and re.search(msg, r.stderr), r.stderr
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
    from pdejepa.plan.costs import operating_points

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
