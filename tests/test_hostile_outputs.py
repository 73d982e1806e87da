"""The hostile user's second round: outputs of one command written into another's folder, a user's
own files beside them, damaged files read back, runs of different tasks paired, unbounded sizes,
options refused only once the run had started, and interrupted commands. Each case a one-line
error naming the option or file, nothing written, or the right result."""

import contextlib
import hashlib
import json
import shutil
import signal

import h5py
import numpy as np
import pytest

from test_hostile import COMMITTED, cli, one_line_error, snapshot


def test_evaluate_prints_strict_json(tmp_path):
    out = cli("evaluate", "--problem", "transport1d", "--controller", "constant-0", "--seeds", "0", "--out",
              tmp_path / "ev", "--no-plots")
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout, parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))
    assert res["native_reward"]["ci95"] is None  # one episode: no interval


def test_data_audit_refuses_a_corpus_changed_after_generation(tiny_corpus, tmp_path):
    corpus = tmp_path / "c.h5"
    shutil.copy(tiny_corpus, corpus)
    with h5py.File(corpus, "r+") as f:
        f["fields"][0, 0, 0, 0, 0] = np.nan
    before = snapshot(tmp_path)
    one_line_error(cli("data", "audit", corpus, "--schedule", "A"), "is corrupt")
    assert snapshot(tmp_path) == before  # no audit_A.* beside it


def test_the_cavity_env_refuses_a_complex_target():
    from pdejepa.problems.ns2d.gym_env import NavierStokes2DEnv

    with pytest.raises(ValueError, match="must be real numbers"):
        NavierStokes2DEnv(target=np.full(199, 1 + 1j))
    env = NavierStokes2DEnv()
    with pytest.raises(ValueError, match="must be real numbers"):
        env.reset(options={"target": np.full(199, 1 + 1j)})


@pytest.mark.parametrize("module, nx", [("transport1d", 100), ("reaction_diffusion1d", 201)])
def test_a_policy_that_answers_nan_stops_the_rollout(module, nx):
    import importlib

    solver = importlib.import_module(f"pdejepa.problems.{module}.solver")
    with pytest.raises(ValueError, match="policy's actions at step 0 contain NaN"):
        solver.rollout(np.zeros((1, nx)), lambda u: np.full(u.shape[0], np.nan))
    with pytest.raises(ValueError, match="must be real numbers"):
        solver.rollout(np.zeros((1, nx)), lambda u: np.full(u.shape[0], 1j))
    # a finite policy still runs: the check is on what the policy answers, not on the states
    assert np.isfinite(solver.rollout(np.zeros((1, nx)), lambda u: np.zeros(u.shape[0])).returns).all()


@pytest.mark.parametrize("args, needle", [
    (["evaluate", "--controller", "optimal", "--optimal-iterations", "1000000000", "--seeds", "0"],
     "--optimal-iterations must be an integer in 1..100000"),
    (["train", "--preset", "tiny", "--set", "steps=1000000000000000000000", "--max-steps", "1"], "steps must be <="),
    (["train", "--preset", "tiny", "--set", "model.width=100000000", "--max-steps", "1"], "width must be <="),
    (["train", "--preset", "tiny", "--set", "model.width=16384", "--set", "model.depth=64", "--max-steps", "1"],
     "the model's size"),
    (["train", "--preset", "tiny", "--set", "horizon=100000000", "--max-steps", "1"], "horizon must be <="),
    (["train", "--preset", "tiny", "--threads", "100000", "--max-steps", "1"], "--threads must be <="),
    (["data", "generate", "--preset", "tiny", "--threads", "1000000"], "--threads must be <="),
])
def test_sizes_are_bounded_before_anything_is_written(args, needle, tiny_corpus, tmp_path):
    extra = ["--data", tiny_corpus] if args[0] == "train" else []
    one_line_error(cli(*args, *extra, "--out", tmp_path / "o"), needle)
    assert list(tmp_path.iterdir()) == []  # not even a lock


def test_compare_refuses_an_undefined_reward(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        assert cli("evaluate", "--problem", "transport1d", "--controller", "constant-0", "--seeds", "0-2", "--out", d,
                   "--no-plots").returncode == 0
    res = json.loads((a / "results.json").read_text())
    res["episodes"][1]["native_reward"] = float("nan")
    (a / "results.json").write_text(json.dumps(res))  # (Python writes NaN; strict JSON has none)
    one_line_error(cli("compare", a, b), "seed 1 has native_reward nan, not a finite number")


def test_one_commands_output_is_never_written_into_anothers(tiny_checkpoint, tiny_corpus, tmp_path):
    ev = tmp_path / "ev"
    assert cli("evaluate", "--problem", "transport1d", "--controller", "constant-0", "--seeds", "0", "--out", ev,
               "--no-plots").returncode == 0
    before = snapshot(tmp_path)
    one_line_error(cli("train", "--preset", "tiny", "--data", tiny_corpus, "--out", ev, "--max-steps", "1"),
                   "holds evaluation output", "not training run output")
    ck = tmp_path / "ck"
    shutil.copytree(tiny_checkpoint, ck)
    before = snapshot(tmp_path)
    for out in (ck, ck.parent / "run"):
        if out.name == "run":
            (out / "latest").mkdir(parents=True)
            (out / "metrics.jsonl").write_text("")
            before = snapshot(tmp_path)
        one_line_error(cli("evaluate", "--controller", "constant-2.5", "--seeds", "0", "--out", out, "--force",
                           "--no-plots"), "not evaluation output")
        for report in (["describe"], ["audit", "--schedule", "A"], ["audit", "--schedule", "random:100-101"]):
            one_line_error(cli("data", report[0], tiny_corpus, *report[1:], "--out", out), "not corpus report output")
        assert snapshot(tmp_path) == before


def test_plot_training_names_what_is_wrong_with_the_metrics(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.jsonl").write_text("")
    one_line_error(cli("plot", "training", run), "holds no training record yet")
    (run / "metrics.jsonl").write_text('{"step": 1, "train/total": 1.0}\n{bad\n')
    one_line_error(cli("plot", "training", run), "metrics.jsonl line 2 is not a JSON record")
    assert sorted(p.name for p in run.iterdir()) == ["metrics.jsonl"]


def test_a_probe_pair_is_not_half_written_over_a_folder(tmp_path):
    import torch

    from pdejepa.plan.probe import LinearProbe, ProbeInfo

    probe = LinearProbe(torch.ones(4), torch.zeros(()), ProbeInfo("ke", "0" * 64, 1.0, 0.5))
    (tmp_path / "probe-ke.json").mkdir()
    with pytest.raises(ValueError, match="is a folder"):
        probe.save(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["probe-ke.json"]


def test_a_figure_name_without_a_format_is_refused_before_the_work(tmp_path):
    one_line_error(cli("probe", "figure", "--checkpoint", COMMITTED / "transport-cpu", "--target", "zero",
                       "--out", tmp_path / "fig"), "must end in its format")
    assert list(tmp_path.iterdir()) == []


def test_fewer_candidates_than_a_tuned_points_elites_keep_their_share():
    from pdejepa.eval.tuned import planned_point
    from pdejepa.plan.operating_point import SOLVERS, operating_points
    from pdejepa.problem import get_problem

    problem = get_problem("reaction_diffusion1d")
    base = operating_points(problem)["stabilise-latent"]
    tuned, _ = planned_point(base, "stabilise-latent", COMMITTED / "rd-cpu", SOLVERS["mppi"], {})
    assert tuned.elites >= 8  # the committed tuned point carries more elites than 8 candidates
    point, source = planned_point(base, "stabilise-latent", COMMITTED / "rd-cpu", SOLVERS["mppi"], {"samples": 8})
    assert point.samples == 8 and 1 <= point.elites < 8 and "share" in source["elites"]
    assert point.elites == max(1, min(7, round(tuned.elites / tuned.samples * 8)))


def test_a_quickstart_with_another_problems_tuned_checkpoint_names_the_problem(tmp_path):
    one_line_error(cli("quickstart", "--problem", "transport1d", "--checkpoint", COMMITTED / "rd-cpu", "--seeds", "0",
                       "--out", tmp_path / "q"), "is a reaction_diffusion1d world model")
    assert list(tmp_path.iterdir()) == []


def test_a_missing_checkpoint_says_where_the_committed_ones_are(tmp_path):
    one_line_error(cli("evaluate", "--controller", "ke-tracking", "--seeds", "0", "--out", tmp_path / "o"),
                   "pass --checkpoint", "committed ones are in")


def test_an_output_below_a_file_is_one_line_naming_the_file(tmp_path):
    (tmp_path / "afile").write_text("x")
    one_line_error(cli("evaluate", "--controller", "constant-2.5", "--seeds", "0", "--out", tmp_path / "afile" / "sub",
                       "--no-plots"), f"{tmp_path / 'afile'} is a file, not a folder")


def test_an_interrupted_command_ends_in_one_line(monkeypatch, tmp_path):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("pdejepa.eval.cli.run_evaluation", interrupted)
    out = cli("evaluate", "--controller", "constant-2.5", "--seeds", "0", "--out", tmp_path / "o")
    assert out.returncode == 130 and out.stderr.strip().splitlines() == [
        "pdejepa evaluate: interrupted (what was written completely is kept; rerun to resume or redo the rest)"]


def test_a_run_in_its_branch_stage_resolves_to_its_latest_checkpoint(tmp_path):
    from pdejepa.model.world_model import resolve_checkpoint

    run = tmp_path / "run"
    for name, step in (("best", 5), ("latest", 5)):
        (run / name).mkdir(parents=True)
        (run / name / "meta.json").write_text(json.dumps(
            {"step": step, "train_config": {"steps": 4, "continuation_steps": 1}}))
    assert resolve_checkpoint(run) == run / "best"  # the main stages' best
    (run / "latest" / "meta.json").write_text(json.dumps(
        {"step": 12, "train_config": {"steps": 4, "continuation_steps": 1}}))
    assert resolve_checkpoint(run) == run / "latest"  # past them: the branch stage's model


# ---------------------------------------------------------------- refused before any episode runs
def never_runs(*args, **kwargs):
    raise AssertionError("an episode ran before the refusal")


@pytest.mark.parametrize("extra, needle", [(["--cost-from", "300"], "(--cost-from 300) must lie in 1..{h}"),
                                           (["--cost", "l2:1@300"], "must lie in 1..{h}")])
def test_true_mppi_refuses_a_cost_past_its_horizon_before_running(extra, needle, monkeypatch, tmp_path):
    """(A state cost that starts past the horizon scores nothing: the plan would ignore the state.)"""
    from pdejepa.problem import get_problem

    monkeypatch.setattr("pdejepa.eval.evaluation.run_episodes", never_runs)
    horizon = get_problem("transport1d").true_model_horizon
    one_line_error(cli("evaluate", "--problem", "transport1d", "--controller", "true-mppi", *extra, "--samples", "16",
                       "--seeds", "0", "--no-plots", "--out", tmp_path / "o"), needle.format(h=horizon))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("problem, episodes", [("ns2d", 12), ("transport1d", 3), ("reaction_diffusion1d", 6)])
def test_true_mppis_memory_estimate_counts_what_its_plant_rolls_out(problem, episodes):
    """The frames the plant really returns for the episodes one plan rolls out together (ns2d 10 at
    a time, reaction_diffusion1d 4, transport1d all), each of the horizon's values held its native
    steps, in the rollout's own precision."""
    import torch

    from pdejepa.eval.true_model import CANDIDATE_COPIES, candidate_bytes
    from pdejepa.problem import get_problem

    p = get_problem(problem)
    together = {"ns2d": 10, "transport1d": 3, "reaction_diffusion1d": 4}[problem]
    plant = p.make_plant()
    state = plant.start(list(range(together)))
    dtype = getattr(torch, p.true_model_dtype)
    frames = plant.candidate_rollout(state, torch.full((together, 3, 2), p.a_ref, dtype=dtype), 0, p.hold, dtype)
    assert candidate_bytes(p, 3, 2, episodes) == CANDIDATE_COPIES * frames.nelement() * frames.element_size()


@pytest.mark.parametrize("args", [["--samples", "65536", "--seeds", "0-9"],  # ns2d: no operating point of its own
                                  ["--problem", "reaction_diffusion1d", "--samples", "65536", "--seeds", "0"]])
def test_true_mppis_memory_is_checked_against_the_machines(args, monkeypatch, tmp_path):
    """8 GiB free: 65536 candidates of the cavity's 10 native frames (10 episodes at a time) or of
    reaction-diffusion's 200 (of 201 nodes, float64) are far more; 64 of them are not."""
    from pdejepa.eval.evaluation import build

    monkeypatch.setattr("pdejepa.limits.available_memory", lambda: 8 * 2**30)
    monkeypatch.setattr("pdejepa.eval.cli.run_evaluation",  # the controller built, no episode run
                        lambda ev, out, **kw: build(ev) and {"results": str(out), "summary": {}})
    one_line_error(cli("evaluate", "--controller", "true-mppi", *args, "--no-plots", "--out", tmp_path / "o"),
                   "true-mppi's --samples 65536", "GiB, more than half of the 8.0 GiB this machine has free")
    fits = ["64" if a == "65536" else a for a in args]
    assert cli("evaluate", "--controller", "true-mppi", *fits, "--no-plots", "--out", tmp_path / "o").returncode == 0


def test_every_evaluation_checks_its_planners_memory_before_its_first_episode(monkeypatch, tmp_path):
    """reproduce and tune run evaluations they build themselves: the check is the evaluation's."""
    from pdejepa.eval.cli import resolve_target
    from pdejepa.eval.evaluation import Evaluation, run_evaluation
    from pdejepa.plan.mppi import MPPIConfig

    monkeypatch.setattr("pdejepa.limits.available_memory", lambda: 8 * 2**30)
    ev = Evaluation(controller="true-mppi", target=resolve_target("linear", "ns2d"), seeds=tuple(range(10)),
                    mppi=MPPIConfig(n_samples=65536))
    with pytest.raises(ValueError, match="true-mppi's --samples 65536"):
        run_evaluation(ev, tmp_path / "o", plots=False, progress=False)
    assert not (tmp_path / "o").exists()


@contextlib.contextmanager
def within(seconds: int):
    """A TimeoutError instead of a call that never returns."""
    def stop(*_):
        raise TimeoutError(f"still running after {seconds} s")

    old = signal.signal(signal.SIGALRM, stop)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def test_a_target_of_another_pde_and_a_step_past_the_episode_are_refused():
    from pdejepa.eval.cli import resolve_target
    from pdejepa.eval.registry import build_controller
    from pdejepa.eval.runner import run_episodes
    from pdejepa.problems.affine import affine_power
    from pdejepa.problems.reaction_diffusion1d import solver as rd
    from pdejepa.problems.transport1d import solver as tp

    with within(60):
        for controller, problem, target in (("constant-0", "transport1d", resolve_target("linear")),
                                            ("constant-0", "transport1d", resolve_target("zero", "reaction_diffusion1d")),
                                            ("constant-2.5", "ns2d", resolve_target("zero", "transport1d"))):
            with pytest.raises(ValueError, match=f"is not a {problem} goal"):
                run_episodes(build_controller(controller, problem=problem), target, [0])
        for step, nx, last in ((tp.solver().step, 100, 49), (rd.solver().step, 201, 999)):  # 50 and 1000 steps
            assert np.isfinite(step(np.ones((1, nx)), np.zeros(1), last)).all()
            with pytest.raises(ValueError, match=f"control step {last + 1} is outside the episode's steps 0..{last}"):
                step(np.ones((1, nx)), np.zeros(1), last + 1)
        with pytest.raises(ValueError, match="must be >= 0, got -3"):
            affine_power(np.eye(2), np.ones(2), -3)


# ---------------------------------------------------------------- a user's files in an evaluation's folder
def test_evaluate_never_removes_or_replaces_a_file_it_did_not_write(tmp_path):
    ev = ["evaluate", "--controller", "constant-2.5", "--seeds", "0"]
    mine = tmp_path / "mine"
    mine.mkdir()
    for name in ("actions.png", "l2.png"):  # an evaluation's figure names (the cavity's; the transport's)
        (mine / name).write_text("mine")
    assert cli(*ev, "--no-plots", "--out", mine).returncode == 0  # writes results.json beside them, no figure
    assert json.loads((mine / "results.json").read_text())["figures"] == []
    results = (mine / "results.json").read_bytes()
    # plotting would overwrite actions.png, which its results do not record: refused even with --force
    one_line_error(cli(*ev, "--force", "--out", mine), f"{mine} holds actions.png, which no earlier evaluation's")
    assert cli(*ev, "--force", "--no-plots", "--out", mine).returncode == 0  # its own results replaced
    assert [(mine / n).read_text() for n in ("actions.png", "l2.png")] == ["mine", "mine"]
    assert (mine / "results.json").read_bytes() != results
    fresh = tmp_path / "fresh"  # no results at all: a figure's name is the user's file
    fresh.mkdir()
    (fresh / "kinetic_energy.png").write_text("mine")
    one_line_error(cli(*ev, "--out", fresh), f"{fresh} holds kinetic_energy.png, which no earlier evaluation's")
    assert [p.name for p in fresh.iterdir()] == ["kinetic_energy.png"]
    # an evaluation's own figures are what its results.json records; one written before the record
    # (no "figures" key) owns its problem's
    own = tmp_path / "own"
    assert cli(*ev, "--out", own).returncode == 0
    assert json.loads((own / "results.json").read_text())["figures"] == ["actions.png", "kinetic_energy.png"]
    res = json.loads((own / "results.json").read_text())
    del res["figures"]
    (own / "results.json").write_text(json.dumps(res))
    (own / "l2.png").write_text("mine")
    assert cli(*ev, "--force", "--no-plots", "--out", own).returncode == 0
    assert sorted(p.name for p in own.iterdir()) == ["l2.png", "results.json"]


def test_a_quickstart_is_never_written_into_another_commands_folder(monkeypatch, tmp_path):
    def started(*args, **kwargs):
        raise AssertionError("the quickstart started")

    monkeypatch.setattr("pdejepa.eval.quickstart.quickstart_evaluations", started)
    run, ev = tmp_path / "run", tmp_path / "ev"
    (run / "latest").mkdir(parents=True)
    (run / "config.json").write_text("{}")
    (run / "metrics.jsonl").write_text("")
    ev.mkdir()
    (ev / "results.json").write_text("{}")
    before = snapshot(tmp_path)
    for out, kind in ((run, "training run"), (ev, "evaluation")):
        one_line_error(cli("quickstart", "--problem", "transport1d", "--seeds", "0", "--out", out),
                       f"holds {kind} output", "not quickstart output")
    qs = tmp_path / "qs"  # and a quickstart's folder is no other command's
    qs.mkdir()
    (qs / "table.json").write_text("{}")
    before = snapshot(tmp_path)
    one_line_error(cli("evaluate", "--problem", "transport1d", "--controller", "constant-0", "--seeds", "0",
                       "--no-plots", "--out", qs, "--force"), "holds quickstart output", "not evaluation output")
    assert snapshot(tmp_path) == before
    # a folder whose row folders hold a user's evaluations (no table.json): its rows would replace them
    mine = tmp_path / "mine"
    (mine / "backstepping").mkdir(parents=True)
    (mine / "backstepping" / "results.json").write_text('{"seeds": [0, 1, 2, 3, 4]}')
    before = snapshot(tmp_path)
    one_line_error(cli("quickstart", "--problem", "transport1d", "--seeds", "0", "--out", mine),
                   "holds evaluations in backstepping/ that no quickstart wrote", "no table.json")
    assert snapshot(tmp_path) == before


# ---------------------------------------------------------------- runs paired across tasks, damaged runs
def test_runs_and_optima_of_another_pde_do_not_pair(tmp_path):
    """transport1d and reaction_diffusion1d share the target name "zero" and the Gym-seeded
    initial states: still two tasks."""
    runs = {}
    for problem, controller in (("transport1d", "constant-0"), ("reaction_diffusion1d", "constant-0"),
                                ("transport1d", "optimal")):
        runs[problem, controller] = tmp_path / f"{problem}-{controller}"
        iterations = ["--optimal-iterations", "1"] if controller == "optimal" else []
        assert cli("evaluate", "--problem", problem, "--controller", controller, *iterations, "--seeds", "0",
                   "--no-plots", "--out", runs[problem, controller]).returncode == 0
    one_line_error(cli("compare", runs["transport1d", "constant-0"], runs["reaction_diffusion1d", "constant-0"]),
                   "different tasks (problem 'transport1d' against 'reaction_diffusion1d')")
    one_line_error(cli("evaluate", "--problem", "reaction_diffusion1d", "--controller", "constant-0", "--seeds", "0",
                       "--optimum", runs["transport1d", "optimal"], "--no-plots", "--out", tmp_path / "x"),
                   "is the optimum of transport1d target 'zero'", "not of reaction_diffusion1d target 'zero'")
    optimum = runs["transport1d", "optimal"] / "results.json"
    res = json.loads(optimum.read_text())
    res["episodes"][0]["native_reward"] = None
    optimum.write_text(json.dumps(res))
    one_line_error(cli("evaluate", "--problem", "transport1d", "--controller", "constant-0", "--seeds", "0",
                       "--optimum", runs["transport1d", "optimal"], "--no-plots", "--out", tmp_path / "x"),
                   f"{optimum.parent}: the optimum's episode of seed 0 has native_reward None")
    assert not (tmp_path / "x").exists()


def test_a_schedule_file_is_named_by_its_content_never_as_a_named_target(tmp_path):
    from pdejepa.problems.ns2d.targets import load_target, named_target

    linear = named_target("linear").actions
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    np.save(tmp_path / "linear.npy", linear)
    np.save(tmp_path / "a" / "sched.npy", linear)
    np.save(tmp_path / "b" / "sched.npy", np.full(199, 2.5))
    sha = hashlib.sha256(np.asarray(linear, dtype=np.float64).tobytes()).hexdigest()[:12]
    assert load_target(str(tmp_path / "linear.npy")).name == f"file:linear:{sha}"
    assert load_target(str(tmp_path / "a" / "sched.npy")).name == f"file:sched:{sha}"
    assert load_target(str(tmp_path / "b" / "sched.npy")).name != f"file:sched:{sha}"  # another schedule
    ev = ["evaluate", "--controller", "constant-2.5", "--seeds", "0", "--no-plots", "--out"]
    assert cli(*ev, tmp_path / "named", "--target", "linear").returncode == 0
    for folder in ("file", "a-run", "b-run"):
        spec = {"file": "linear.npy", "a-run": "a/sched.npy", "b-run": "b/sched.npy"}[folder]
        assert cli(*ev, tmp_path / folder, "--target", tmp_path / spec).returncode == 0
    assert json.loads((tmp_path / "file" / "results.json").read_text())["target"] == f"file:linear:{sha}"
    one_line_error(cli("compare", tmp_path / "file", tmp_path / "named"),
                   f"different tasks (target 'file:linear:{sha}' against 'linear')")
    one_line_error(cli("compare", tmp_path / "a-run", tmp_path / "b-run"), "different tasks (target 'file:sched:")


def test_compare_names_the_file_of_an_episode_without_a_metric(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        assert cli("evaluate", "--problem", "transport1d", "--controller", "constant-0", "--seeds", "0-2", "--out", d,
                   "--no-plots").returncode == 0
    clean = (a / "results.json").read_text()
    for edit, needle in (
            (lambda eps: eps[2].pop("native_reward"), "the episode of seed 2 has no native_reward"),
            (lambda eps: eps[1].__setitem__("late_field_rmse", None), "seed 1 has late_field_rmse None, not a finite"),
            (lambda eps: eps.append(dict(eps[0])), "holds more than one episode of seed 0")):
        res = json.loads(clean)
        edit(res["episodes"])
        (a / "results.json").write_text(json.dumps(res))
        one_line_error(cli("compare", a, b), str(a), needle)


def test_simulate_plays_the_constant_it_is_given_exactly():
    from pdejepa.problems.ns2d.initial_conditions import gym_initial_conditions
    from pdejepa.problems.ns2d.reward import native_reward
    from pdejepa.problems.ns2d.solver import rollout
    from pdejepa.problems.ns2d.targets import named_target

    out = cli("simulate", "--seeds", "0", "--constant", "2.1234567")
    res = json.loads(out.stdout)
    f0, p0 = gym_initial_conditions([0])
    acts = np.full((1, 199), 2.1234567)
    assert res["controller"] == "constant-2.1234567"
    assert res["reward_mean"] == pytest.approx(native_reward(rollout(f0, acts, p0), named_target("linear").fields,
                                                             acts)[0], abs=1e-9)


def test_simulate_records_the_seeds_it_ran():
    """A range where the seeds are one, else the list: 0,2 is not 0..2."""
    for seeds, recorded in (("0,2", [0, 2]), ("3,1", [3, 1]), ("1-3", "1..3")):
        out = cli("simulate", "--seeds", seeds, "--constant", "2.5")
        res = json.loads(out.stdout)
        assert (res["seeds"], res["episodes"]) == (recorded, 3 if seeds == "1-3" else 2)


def test_a_checkpoint_replaces_only_an_older_checkpoint_and_is_written_through_a_link(tmp_path):
    import torch

    from pdejepa.checkpoint import save_checkpoint
    from pdejepa.files import read_json

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("work")
    before = snapshot(tmp_path)
    with pytest.raises(ValueError, match="is not a pdejepa checkpoint"):
        save_checkpoint(mine, {"w": torch.zeros(2)}, {"step": 0})
    assert snapshot(tmp_path) == before
    real, link = tmp_path / "real", tmp_path / "link"
    real.mkdir()
    link.symlink_to(real)
    for step in (0, 1):  # the second replaces the first, through the link
        save_checkpoint(link, {"w": torch.zeros(2)}, {"step": step})
    assert link.is_symlink() and read_json(real / "meta.json")["step"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "mine", "real"]  # no .old left behind


def test_an_evaluation_stopped_while_drawing_leaves_no_figure_of_the_results_it_replaced(tmp_path, monkeypatch):
    from pdejepa.eval.cli import resolve_target
    from pdejepa.eval.evaluation import Evaluation, run_evaluation

    out, target = tmp_path / "ev", resolve_target("linear", "ns2d")
    run_evaluation(Evaluation(controller="constant-2.5", target=target, seeds=(0,)), out, progress=False)
    assert (out / "actions.png").exists()

    def stopped(*_, **__):
        raise KeyboardInterrupt

    monkeypatch.setattr("pdejepa.eval.report.plot", stopped)
    with pytest.raises(KeyboardInterrupt):
        run_evaluation(Evaluation(controller="constant-3", target=target, seeds=(0,)), out, force=True, progress=False)
    assert json.loads((out / "results.json").read_text())["controller"] == "constant-3"
    assert not list(out.glob("*.png"))  # the constant-2.5 figures went before the new results were written


def test_a_link_loop_as_out_and_a_tensor_file_that_cannot_be_written_are_one_line_errors(tmp_path):
    """pathlib's resolve() of a link loop is a RuntimeError, safetensors' write errors (a full
    disk) a SafetensorError: each was a traceback."""
    from pdejepa.files import save_tensors

    (tmp_path / "l1").symlink_to(tmp_path / "l2")
    (tmp_path / "l2").symlink_to(tmp_path / "l1")
    import sys

    loop = ("Symlink loop", "a link that leads back to itself") if sys.version_info < (3, 13) else ("l1",)
    one_line_error(cli("evaluate", "--problem", "transport1d", "--controller", "constant-0", "--seeds", "0",
                       "--no-plots", "--out", tmp_path / "l1"), *loop)
    import torch

    with pytest.raises(OSError, match=f"cannot write {tmp_path}/no/such/w.safetensors: Error while serializing"):
        save_tensors({"w": torch.zeros(2)}, tmp_path / "no" / "such" / "w.safetensors")
