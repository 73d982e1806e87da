"""The evaluation CLI end to end: baselines without a checkpoint, the latent controllers with
the tiny checkpoint and its probe, paired comparison, regret, and the error paths."""

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from pdejepa.problems.ns2d.targets import load_target
from pdejepa.plan.probe import LinearProbe
from pdejepa.problems.ns2d import reward as ns2d_reward


def cli(*args, check=True):
    """The real command line, in-process (one interpreter start per test file, not per call)."""
    from pdejepa.cli import main

    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        rc = main([str(a) for a in args])
    out = SimpleNamespace(returncode=rc, stdout=stdout.getvalue(), stderr=stderr.getvalue())
    if check and rc != 0:
        raise AssertionError(out.stderr)
    return out


@pytest.fixture(scope="module")
def tiny(tiny_checkpoint):
    """The folder of the shared tiny run (conftest.py): ``tiny / "run"``, its KE probe in ``best``."""
    return tiny_checkpoint.parent.parent


def test_constant_baseline_needs_no_checkpoint_and_writes_results_and_plots(tmp_path, monkeypatch):
    out = tmp_path / "c25"
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    cli("evaluate", "--controller", "constant-2.5", "--seeds", "0-2", "--out", out)
    res = json.loads((out / "results.json").read_text())
    ep = res["episodes"][2]
    rewards = [e["native_reward"] for e in res["episodes"]]
    assert res["summary"]["native_reward"]["mean"] == pytest.approx(np.mean(rewards))
    assert res["summary"]["native_reward"]["ci95"] == pytest.approx(1.96 * np.std(rewards, ddof=1) / np.sqrt(3))
    assert ep["seed"] == 2 and len(ep["actions"]) == 199 and len(ep["field_rmse"]) == 200
    assert len(ep["plan_seconds"]) == 100 and ep["action_total_variation"] == 0.0
    target = load_target("linear")
    assert ep["late_field_rmse"] == pytest.approx(np.mean(ep["field_rmse"][150:]))
    assert ep["late_ke_rmse"] == pytest.approx(
        np.sqrt(np.mean((np.array(ep["kinetic_energy"][150:]) - ns2d_reward.kinetic_energy(target.fields[150:])) ** 2)))
    assert (out / "kinetic_energy.png").stat().st_size > 0 and (out / "actions.png").stat().st_size > 0


def test_compare_and_regret_are_plain_paired_differences(tmp_path):
    a, b, opt = tmp_path / "a", tmp_path / "b", tmp_path / "opt"
    cli("evaluate", "--controller", "optimal", "--optimal-iterations", "1", "--seeds", "0-1", "--out", opt, "--no-plots")
    cli("evaluate", "--controller", "constant-2.0", "--seeds", "0-2", "--out", a, "--no-plots")
    cli("evaluate", "--controller", "constant-3", "--seeds", "1-3", "--out", b, "--no-plots", "--optimum", opt,
        check=False)  # seed 2 and 3 have no optimum: an error
    assert not (b / "results.json").exists()
    cli("evaluate", "--controller", "constant-3", "--seeds", "1", "--out", b, "--no-plots", "--optimum", opt)
    ra, rb, ro = (json.loads((d / "results.json").read_text()) for d in (a, b, opt))
    import hashlib  # what the plant's last bits depend on is recorded: the pressure map it ran with

    from pdejepa.problems.ns2d.solver import pressure_map

    digest = hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in pressure_map())).hexdigest()
    assert ra["plant_numerics"]["pressure_map_sha256"] == digest and "OMP_NUM_THREADS" in ra["plant_numerics"]
    assert rb["summary"]["regret_to_optimum"]["mean"] == pytest.approx(
        ro["episodes"][1]["native_reward"] - rb["episodes"][0]["native_reward"])
    cmp = json.loads(cli("compare", a, b).stdout)
    assert cmp["matched_episodes"] == 1
    d = ra["episodes"][1]["native_reward"] - rb["episodes"][0]["native_reward"]
    assert cmp["native_reward"]["mean_difference"] == pytest.approx(d)
    assert cmp["native_reward"]["a_wins"] == int(d > 0) and cmp["native_reward"]["b_wins"] == int(d < 0)
    # three pairs: ci95 is 1.96 SE, ci95_t and p_value scipy's Student's t interval and paired t test
    from scipy import stats

    c = tmp_path / "c"
    cli("evaluate", "--controller", "constant-3", "--seeds", "0-2", "--out", c, "--no-plots")
    x, y = (np.array([e["native_reward"] for e in json.loads((d / "results.json").read_text())["episodes"]])
            for d in (a, c))
    got = json.loads(cli("compare", a, c).stdout)["native_reward"]
    diff = x - y
    se = diff.std(ddof=1) / np.sqrt(3)
    assert got["ci95"] == pytest.approx(1.96 * se, rel=1e-9)
    assert got["ci95_t"] == pytest.approx(stats.t.ppf(0.975, 2) * se, rel=1e-9)
    assert got["p_value"] == pytest.approx(stats.ttest_rel(x, y).pvalue, rel=1e-9)
    other = tmp_path / "other-task"  # the same seed on another target does not pair
    cli("evaluate", "--controller", "constant-3", "--target", "A", "--seeds", "1", "--out", other, "--no-plots")
    r = cli("compare", a, other, check=False)
    assert r.returncode == 2 and "different tasks (target 'linear' against 'A')" in r.stderr


def test_latent_controllers_run_end_to_end_with_the_tiny_checkpoint(tiny, tmp_path):
    for name in ("ke-reward", "latent-reward"):
        out = tmp_path / name
        cli("evaluate", "--controller", name, "--checkpoint", tiny / "run", "--seeds", "0-1", "--samples", "32",
            "--missing", "10", "--precision", "fp32", "--out", out, "--no-plots")
        res = json.loads((out / "results.json").read_text())
        assert res["checkpoint_id"] and res["corruption"]["missing"] == 0.1
        assert res["precision"] == "fp32" and res["mppi_samples"] == 32 and res["seeds"] == [0, 1]
        assert res["planning_threads"] and set(res["planning_threads"]) <= set(range(1, (os.cpu_count() or 1) + 1))
        acts = np.array([e["actions"] for e in res["episodes"]])
        assert acts.shape == (2, 199) and acts.min() >= 0 and acts.max() <= 4
        # (that the planner follows its cost is tests/test_eval_latent.py's test_the_planner_follows_its_cost)


def test_probe_fit_for_another_horizon_leaves_the_checkpoints_readout_and_serves_evaluate_horizon(
        tiny_checkpoint, tiny_corpus, tmp_path):
    ckpt = tmp_path / "ckpt"
    shutil.copytree(tiny_checkpoint, ckpt)
    own = {p.name: p.read_bytes() for p in ckpt.glob("probe-ke.*")}
    fit = json.loads(cli("probe", "fit", "--checkpoint", ckpt, "--data", tiny_corpus, "--observable", "ke",
                         "--horizon", "3").stdout)
    assert fit["probe"] == str(ckpt / "probe-ke-h3") and len(fit["r2_heldout_by_step"]) == 3
    assert {p.name: p.read_bytes() for p in ckpt.glob("probe-ke.*")} == own  # untouched
    runs = {}
    for horizon in (None, "3"):
        out = runs[horizon] = tmp_path / f"h{horizon}"
        cli("evaluate", "--controller", "ke-reward", "--checkpoint", ckpt, "--seeds", "0", "--samples", "16",
            *(("--horizon", horizon) if horizon else ()), "--out", out, "--no-plots")
    steps = {h: len(json.loads((out / "results.json").read_text())["readouts"]["ke"]["ridge"])
             for h, out in runs.items()}
    assert steps == {None: 5, "3": 3}
    r = cli("evaluate", "--controller", "ke-reward", "--checkpoint", ckpt, "--seeds", "0", "--horizon", "4",
            "--out", tmp_path / "h4", check=False)
    assert r.returncode == 2 and "reads 5 rollout steps, not 4" in r.stderr and "--horizon 4" in r.stderr, r.stderr
    # a registered point of that horizon keeps it; one of a horizon without a readout plans the checkpoint's
    from pdejepa.eval.tuned import planned_point
    from pdejepa.plan.operating_point import SOLVERS, adjust_point, operating_points

    for horizon, planned, source in ((3, 3, "registered"), (4, 5, "readout")):
        point = adjust_point(operating_points("ns2d")["ke-tracking"], horizon=horizon)
        p, where = planned_point(point, "ke-tracking", ckpt, SOLVERS["mppi"], {})
        assert (p.horizon, where["horizon"]) == (planned, source)
    # a fit of the checkpoint's own readout replaces it only when asked to
    r = cli("probe", "fit", "--checkpoint", ckpt, "--data", tiny_corpus, "--observable", "ke", check=False)
    assert r.returncode == 2 and "has a clean 'ke' readout (probe-ke.json); pass --force" in r.stderr, r.stderr
    assert {p.name: p.read_bytes() for p in ckpt.glob("probe-ke.*")} == own
    from pdejepa.files import exclusive

    with exclusive(ckpt, "checkpoint's readouts"):  # another fit into it under way: refused at once
        r = cli("probe", "fit", "--checkpoint", ckpt, "--data", tiny_corpus, "--observable", "ke", "--force",
                check=False)
        assert r.returncode == 2 and "is in use by process" in r.stderr, r.stderr
    refit = json.loads(cli("probe", "fit", "--checkpoint", ckpt, "--data", tiny_corpus, "--observable", "ke",
                           "--force").stdout)
    assert refit["probe"] == str(ckpt / "probe-ke") and not list(ckpt.glob("probe-ke-h5*"))
    # a checkpoint of a training run that trains meanwhile (which replaces RUN/latest): refused at once,
    # by the probe fit and by the tune that would write a tuned point into it
    run = tmp_path / "run"
    shutil.copytree(ckpt, run / "latest")
    (run / "config.json").write_text("{}")
    with exclusive(run, "training run"):
        for command in (("probe", "fit", "--checkpoint", run / "latest", "--data", tiny_corpus, "--observable", "ke",
                         "--force"),
                        ("tune", "--checkpoint", run / "latest", "--controller", "ke-tracking", "--seeds", "100-101",
                         "--trials", "1", "--out", tmp_path / "tune")):
            r = cli(*command, check=False)
            assert r.returncode == 2 and f"training run {run} is in use by process" in r.stderr, r.stderr
    assert not (tmp_path / "tune").exists()


def test_regulation_reports_steady_state_metrics(tiny, tmp_path):
    out = tmp_path / "reg"
    cli("evaluate", "--controller", "ke-regulate", "--checkpoint", tiny / "run", "--seeds", "0", "--samples", "16",
        "--out", out, "--no-plots")
    res = json.loads((out / "results.json").read_text())
    assert res["target"] == "constant:2.5"
    ep = res["episodes"][0]
    ke = np.array(ep["kinetic_energy"][-50:])
    assert ep["ke_relative_error"] == pytest.approx(np.mean(np.abs(ke - 0.232) / 0.232))
    assert ep["steady_action"] == pytest.approx(np.mean(ep["actions"][-50:]))


def test_cost_options_replace_the_named_point_and_are_recorded(tiny, tmp_path):
    out = tmp_path / "adjusted"
    cli("evaluate", "--controller", "ke-regulate", "--checkpoint", tiny / "run", "--seeds", "0", "--samples", "16",
        "--cost", "ke:30@3,5 + action:0.02", "--temperature", "0.5", "--setpoint", "0.2",
        "--out", out, "--no-plots")
    res = json.loads((out / "results.json").read_text())
    point = res["operating_point"]
    assert point["cost"] == "ke:30@3,5 + action:0.02"  # verbatim, and every weight named
    assert res["cost_terms"] == [{"name": "ke", "weight": 30.0, "steps": [3, 5]},
                                 {"name": "action", "weight": 0.02, "steps": None}]
    assert res["readouts"]["ke"]["variant"] == "clean"
    assert point["temperature"] == 0.5 and point["setpoint"] == 0.2 and point["fixed"]
    ke = np.array(res["episodes"][0]["kinetic_energy"][-50:])  # the error is to the adjusted setpoint
    assert res["episodes"][0]["ke_relative_error"] == pytest.approx(np.mean(np.abs(ke - 0.2) / 0.2))
    for bad, msg in ((("--controller", "constant-2.5", "--cost", "latent:1"), "the options --cost, --checkpoint apply to latent-MPPI controllers, not constant-2.5"),
                     (("--controller", "latent-regulate", "--setpoint", "0.2"), "goal of one observable"),
                     (("--controller", "constant-2.5", "--iterations", "4"), "the options --iterations, --checkpoint apply to latent-MPPI"),
                     (("--controller", "constant-2.5", "--first-iterations", "4"), "the options --first-iterations, --checkpoint apply to latent-MPPI"),
                     (("--controller", "ke-reward", "--first-iterations", "0"), "first plan's iteration count"),
                     (("--controller", "ke-reward", "--temperature", "0"), "temperature must be a finite number > 0"),
                     (("--controller", "ke-reward", "--iterations", "0"), "iteration count (--iterations) must be in 1.."),
                     (("--controller", "ke-reward", "--cost", "ke:1@0,2"), "distinct steps from 1 up"),
                     (("--controller", "ke-reward", "--cost", "ke:1@6"), "must lie in 1..5"),
                     (("--controller", "ke-reward", "--cost", "ke:-1"), "finite number >= 0"),
                     (("--controller", "latent-mppi",), "needs --cost"),
                     (("--controller", "latent-mppi", "--cost", "field:1"), "no clean 'field' readout"),
                     (("--controller", "ke-reward", "--readout", "robust"), "no robust 'ke' readout"),
                     (("--controller", "latent-tracking", "--readout", "robust"),
                      "latent-tracking's cost 'latent:1' reads none"),
                     (("--controller", "true-mppi", "--problem", "transport1d", "--readout", "robust"),
                      "true-mppi reads none")):
        r = cli("evaluate", *bad, "--checkpoint", tiny / "run", "--seeds", "0", "--out", tmp_path / "x", check=False)
        assert r.returncode == 2 and msg in r.stderr, r.stderr
    with pytest.raises(SystemExit) as usage:  # argparse's own usage error
        cli("evaluate", "--controller", "ke-reward", "--readout", "dirty", "--seeds", "0", "--out", tmp_path / "x")
    assert usage.value.code == 2


def test_probe_check_reads_the_replayed_target_as_a_plain_rollout_does(tiny):

    from pdejepa.problems.ns2d.initial_conditions import gym_initial_conditions
    from pdejepa.problems.ns2d.solver import rollout
    from pdejepa.eval.probe_check import replay_probe_errors, summarise_errors
    from pdejepa.model import WorldModel

    model = WorldModel.load(tiny / "run")
    probe = LinearProbe.load(tiny / "run" / "best", "ke", model.checkpoint_id, model.config.latent_dim)
    target, seeds, s = load_target("linear"), [3, 5], model.config.stride
    errors, truths = replay_probe_errors(model, probe, target, seeds, ns2d_reward.kinetic_energy, 5)
    # plain: simulate seed 5 under the held schedule, encode, roll from start j = 7 with model.rollout
    held = np.repeat(target.actions[::s], s)[:199]
    f0, p0 = gym_initial_conditions([5])
    fields = rollout(f0, held[None], p0)[0]
    j = 7
    with torch.no_grad():
        z = model.encode(torch.as_tensor(fields[: s * j + 1: s], dtype=torch.float32))[None]
        a = torch.as_tensor(held[: s * j: s], dtype=torch.float32)[None]
        z_hist, a_hist = model.pad_history(z, a)
        pred = model.rollout(z_hist, a_hist, torch.as_tensor(held[s * j: s * (j + 5): s], dtype=torch.float32)[None])
        reading = probe(pred)[0]
    true_ke = ns2d_reward.kinetic_energy(fields[s * (j + 1): s * (j + 6): s])
    assert errors.shape == truths.shape == (100 - 5, 2, 5)
    assert np.allclose(truths[j, 1].numpy(), true_ke, atol=1e-6)
    assert np.allclose(errors[j, 1].numpy(), reading.numpy() - true_ke, atol=1e-5)
    summary = summarise_errors(errors, truths, s)
    assert np.allclose(summary["bias_by_step"], errors.mean(dim=(0, 1)).numpy())
    assert [w["native_frames"] for w in summary["windows"]][::3] == [[0, 46], [144, 188]]
    out = json.loads(cli("probe", "check", "--checkpoint", tiny / "run", "--seeds", "3,5").stdout)
    assert out["target"] == "linear" and out["seeds"] == 2 and np.allclose(out["bias_by_step"], summary["bias_by_step"])


def test_error_paths(tiny, tmp_path):
    r = cli("evaluate", "--controller", "ke-reward", "--seeds", "0", "--out", tmp_path / "x", check=False)
    assert r.returncode == 2 and "pass --checkpoint" in r.stderr
    r = cli("evaluate", "--controller", "ke-reward", "--checkpoint", tmp_path / "nope", "--seeds", "0",
            "--out", tmp_path / "x", check=False)
    assert r.returncode == 2 and "no checkpoint" in r.stderr
    other = tmp_path / "other"  # the same weights' probe, claimed by another checkpoint id
    shutil.copytree(tiny / "run" / "best", other)
    meta = json.loads((other / "probe-ke.json").read_text())
    (other / "probe-ke.json").write_text(json.dumps({**meta, "checkpoint_id": "someone-else"}))
    r = cli("evaluate", "--controller", "ke-reward", "--checkpoint", other, "--seeds", "0", "--out", tmp_path / "x",
            check=False)
    assert r.returncode == 2 and "fitted on checkpoint 'someone-else'" in r.stderr
    bad_shape, nan = tmp_path / "short.npy", tmp_path / "nan.npy"
    np.save(bad_shape, np.full(50, 2.0))
    sched = np.full(199, 2.0)
    sched[7] = np.nan
    np.save(nan, sched)
    for path, msg in ((bad_shape, "shape (199,)"), (nan, "NaN")):
        r = cli("evaluate", "--controller", "constant-2.5", "--target", path, "--seeds", "0", "--out", tmp_path / "x",
                check=False)
        assert r.returncode == 2 and msg in r.stderr
    r = cli("evaluate", "--controller", "warp-drive", "--seeds", "0", "--out", tmp_path / "x", check=False)
    assert r.returncode == 2 and "unknown controller" in r.stderr
    for seeds, msg in (("a", "bad seeds 'a'"), ("5-3", "no seeds in '5-3'")):
        r = cli("evaluate", "--controller", "constant-2.5", "--seeds", seeds, "--out", tmp_path / "x", check=False)
        assert r.returncode == 2 and msg in r.stderr
    taken = tmp_path / "notes.txt"  # --out naming a file: refused before any episode, the file untouched
    taken.write_text("keep me")
    r = cli("evaluate", "--controller", "constant-2.5", "--seeds", "0", "--out", taken, check=False)
    assert r.returncode == 2 and "is a file, not a directory" in r.stderr and taken.read_text() == "keep me"


def test_zero_initial_protocol_and_an_optimum_of_another_task_is_refused(tmp_path):
    from pdejepa.problems.ns2d.solver import rollout

    out = tmp_path / "zero"
    cli("evaluate", "--controller", "constant-2.5", "--zero-initial", "--seeds", "0-1", "--out", out, "--no-plots")
    res = json.loads((out / "results.json").read_text())
    target = load_target("linear")
    acts = np.full((1, 199), 2.5)
    ref = ns2d_reward.native_reward(rollout(np.zeros((1, 21, 21, 2)), acts), target.fields, acts)[0]
    assert res["initial"] == "zero"
    assert [e["native_reward"] for e in res["episodes"]] == pytest.approx([ref, ref])
    opt = tmp_path / "opt"
    cli("evaluate", "--controller", "optimal", "--optimal-iterations", "1", "--seeds", "0", "--out", opt, "--no-plots")
    r = cli("evaluate", "--controller", "constant-2.5", "--zero-initial", "--seeds", "0", "--optimum", opt,
            "--out", tmp_path / "x", check=False)
    assert r.returncode == 2 and "from 'gym-seeded' initial states" in r.stderr


def test_an_earlier_evaluation_is_replaced_only_with_force(tmp_path):
    out = tmp_path / "run"
    cli("evaluate", "--controller", "constant-2.5", "--seeds", "0", "--out", out)
    before = (out / "results.json").read_bytes()
    assert (out / "actions.png").exists()
    r = cli("evaluate", "--controller", "constant-3", "--seeds", "0", "--out", out, "--no-plots", check=False)
    assert r.returncode == 2 and "holds the results of an earlier evaluation; pass --force" in r.stderr
    assert (out / "results.json").read_bytes() == before
    cli("evaluate", "--controller", "constant-3", "--seeds", "0", "--out", out, "--no-plots", "--force")
    res = json.loads((out / "results.json").read_text())
    assert res["controller"] == "constant-3"
    assert not (out / "actions.png").exists() and not (out / "kinetic_energy.png").exists()  # not the old run's


def test_a_second_evaluation_into_a_busy_output_is_refused(tmp_path):
    """A real second process holds the output's lock: the evaluation is refused before it runs."""
    from pdejepa.files import lock_path

    out = tmp_path / "busy"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from pdejepa.files import exclusive\n"
                               "with exclusive(sys.argv[1], 'x'):\n print('held', flush=True); time.sleep(60)", str(out)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held" and lock_path(out).exists()
        r = cli("evaluate", "--controller", "constant-2.5", "--seeds", "0", "--out", out, check=False)
        assert r.returncode == 2 and f"evaluation output {out} is in use by process {holder.pid}" in r.stderr
        assert not (out / "results.json").exists()
    finally:
        holder.kill()
        holder.wait()
    cli("evaluate", "--controller", "constant-2.5", "--seeds", "0", "--out", out, "--no-plots")  # the lock died with it


def test_one_episode_results_are_strict_json(tmp_path):
    out = tmp_path / "one"
    cli("evaluate", "--controller", "constant-2.5", "--seeds", "4", "--out", out, "--no-plots")
    text = (out / "results.json").read_text()
    res = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert res["summary"]["native_reward"]["ci95"] is None and res["episodes"][0]["seed"] == 4


def test_optimal_records_its_settings_and_refuses_no_iterations(tmp_path):
    r = cli("evaluate", "--controller", "optimal", "--optimal-iterations", "0", "--seeds", "0", "--out",
            tmp_path / "x", check=False)
    assert r.returncode == 2 and "--optimal-iterations must be an integer in 1..100000" in r.stderr
    assert not (tmp_path / "x").exists()
    opt = tmp_path / "opt"
    cli("evaluate", "--controller", "optimal", "--optimal-iterations", "2", "--seeds", "0", "--out", opt, "--no-plots")
    assert json.loads((opt / "results.json").read_text())["optimal"]["iterations"] == 2
    res = json.loads((opt / "results.json").read_text())  # an optimum without its settings is refused
    (opt / "results.json").write_text(json.dumps({**res, "optimal": None}))
    r = cli("evaluate", "--controller", "constant-2.5", "--seeds", "0", "--optimum", opt, "--out", tmp_path / "y",
            check=False)
    assert r.returncode == 2 and "does not record the optimiser's settings" in r.stderr


@pytest.mark.parametrize("args, msg", [
    (("--seeds", "0,0,0"), "repeat [0]: each episode must be counted once"),
    (("--seeds", "0-1000000000"), "more than 1000"),
    (("--seeds", "-3"), "seeds must lie in [0,"),
    (("--target", "constant:abc"), "constant:X needs a lid speed X in [0, 4]"),
    (("--target", "constant:9"), "leaves the action range"),
    (("--noise", "nan"), "--noise must be a percentage"),
    (("--samples", "0"), "--samples must be an integer in 1..65536"),
])
def test_bad_evaluation_inputs_are_one_line_errors(tmp_path, args, msg):
    r = cli("evaluate", "--controller", "constant-2.5", "--out", tmp_path / "x", *(("--seeds", "0") if
            "--seeds" not in args else ()), *args, check=False)
    assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "x").exists()


def test_bad_cost_numbers_are_refused_before_running(tiny, tmp_path):
    for bad, msg in ((("--cost", "ke:nan"), "finite number >= 0"),
                     (("--temperature", "nan"), "temperature must be a finite number > 0"),
                     (("--setpoint", "inf"), "setpoint must be a finite number"),
                     (("--setpoint=-1e20",), "setpoint must be a finite number within ±1e+09"),
                     (("--sigma", "1e39"), "sigma must be a finite number > 0 and <= 1e+12")):
        r = cli("evaluate", "--controller", "ke-regulate", "--checkpoint", tiny / "run", "--seeds", "0",
                "--out", tmp_path / "x", *bad, check=False)
        assert r.returncode == 2 and msg in r.stderr, r.stderr
    # at the bounds, with the largest weight, the float32 planner's costs stay finite: it plans
    cli("evaluate", "--controller", "ke-regulate", "--checkpoint", tiny / "run", "--seeds", "0", "--no-plots",
        "--setpoint=-1e9", "--cost", "ke:1e12", "--sigma", "1e12", "--precision", "fp32", "--out", tmp_path / "y")
    assert json.loads((tmp_path / "y" / "results.json").read_text())["summary"]["episodes"] == 1


def test_a_text_file_named_npy_and_bad_results_files_are_clear_errors(tmp_path):
    fake = tmp_path / "schedule.npy"
    fake.write_text("0.5, 1.0, 2.0\n")
    r = cli("evaluate", "--controller", "constant-2.5", "--target", fake, "--seeds", "0", "--out", tmp_path / "x",
            check=False)
    assert r.returncode == 2 and "not a NumPy .npy array" in r.stderr and "allow_pickle" not in r.stderr
    # a header that claims 1e11 values over 16 bytes of data: refused from the header, nothing allocated
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (100000000000,), }"
    header += " " * (117 - len(header)) + "\n"
    huge = tmp_path / "huge.npy"
    huge.write_bytes(b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode() + bytes(16))
    with open(huge, "rb") as f:  # (what numpy reads it as)
        assert np.lib.format.read_magic(f) == (1, 0) and np.lib.format.read_array_header_1_0(f)[0] == (10**11,)
    r = cli("simulate", "--seeds", "0", "--replay", "--target", huge, check=False)
    assert r.returncode == 2 and "holds an array of shape (100000000000,)" in r.stderr, r.stderr
    good = tmp_path / "good"
    cli("evaluate", "--controller", "constant-2.5", "--seeds", "0", "--out", good, "--no-plots")
    for name, content in (("list.json", "[1, 2]"), ("noeps.json", json.dumps({"controller": "x"})),
                          ("text.json", "not json")):
        (tmp_path / name).write_text(content)
        r = cli("compare", good, tmp_path / name, check=False)
        assert r.returncode == 2 and "Traceback" not in r.stderr and name in r.stderr, r.stderr


# Goals beyond one scalar: the field readout, robust readouts, the generic controller

@pytest.fixture(scope="module")
def ckpt(tiny_checkpoint, tiny_corpus, tmp_path_factory):
    """A copy of the tiny checkpoint with clean and robust field readouts and a robust KE probe."""
    out = tmp_path_factory.mktemp("goals") / "ckpt"
    shutil.copytree(tiny_checkpoint, out)
    report = cli("probe", "fit", "--checkpoint", out, "--data", tiny_corpus, "--observable", "field").stdout
    (out.parent / "field-fit.json").write_text(report)
    fit = json.loads(report)
    assert fit["variant"] == "clean" and len(fit["r2_heldout_by_step"]) == 5
    assert len(fit["heldout_field_rmse_by_step"]) == 5 and min(fit["heldout_field_rmse_by_step"]) > 0
    # every observable read twice: by its own scalar probe and from the decoded field
    assert set(fit["observables"]) >= {"ke", "enstrophy", "upper-u", "centre-u", "centre-v"}
    for rec in fit["observables"].values():
        assert len(rec["scalar_probe"]["rmse_by_step"]) == len(rec["decoded_field"]["rmse_by_step"]) == 5
    mix = "noise:0.05-0.15,missing:0.05-0.25"
    for obs in ("field", "ke"):
        rob = json.loads(cli("probe", "fit", "--checkpoint", out, "--data", tiny_corpus, "--observable", obs,
                             "--corruption", mix).stdout)
        assert rob["variant"] == "robust" and rob["corruption"] == mix and "r2_heldout_corrupted" in rob
    return out


def test_the_decoded_field_report_matches_the_saved_readout(ckpt, tiny_corpus):
    """What probe fit prints for the field readout (held-out R^2 and RMSE by step, and KE of the
    decoded field) against plain NumPy formulas applied to the saved weights and the val split's
    rollout latents and true fields."""
    from safetensors.numpy import load_file

    from pdejepa.data.dataset import TrajectoryDataset
    from pdejepa.eval.registry import load_model
    from pdejepa.plan.probe_data import dataset_rollout_latents

    fit = json.loads((ckpt.parent / "field-fit.json").read_text())
    model, _ = load_model(ckpt)
    with TrajectoryDataset(tiny_corpus, in_memory=False) as data:
        z, y = dataset_rollout_latents(model, data, sorted(int(i) for i in data.indices("val")), lambda f: f)
    z, y = z.double().numpy(), y.double().numpy()  # (n, H, D), (n, H, 21, 21, 2)
    wb = load_file(str(ckpt / "probe-field.safetensors"))
    w = wb["weight"].astype(np.float64)  # (H, D, 882)
    b = wb["bias"].astype(np.float64).reshape(w.shape[0], -1)  # stored flat: (H * 882,)
    n, h = y.shape[:2]
    pred = (np.einsum("nhd,hdm->nhm", z, w) + b).reshape(y.shape)
    flat_y, flat_p = y.reshape(n, h, -1), pred.reshape(n, h, -1)
    rmse = np.sqrt(((flat_p - flat_y) ** 2).mean(axis=(0, 2)))
    r2 = 1 - ((flat_p - flat_y) ** 2).sum(axis=(0, 2)) / ((flat_y - flat_y.mean(axis=0)) ** 2).sum(axis=(0, 2))
    np.testing.assert_allclose(fit["heldout_field_rmse_by_step"], rmse, rtol=1e-4)
    np.testing.assert_allclose(fit["r2_heldout_by_step"], r2, rtol=1e-4, atol=1e-6)
    ke = lambda f: (f ** 2).sum(axis=(-3, -2, -1)) / (2 * 21 * 21)  # noqa: E731
    ke_rmse = np.sqrt(((ke(pred) - ke(y)) ** 2).mean(axis=0))
    np.testing.assert_allclose(fit["observables"]["ke"]["decoded_field"]["rmse_by_step"], ke_rmse, rtol=1e-4)


def test_generic_controller_plans_with_a_cost_string_and_records_it(ckpt, tmp_path):
    spec = "field:1 + field-ke:10@2-5 + smooth:0.01 + action:0.05"
    out = tmp_path / "field"
    cli("evaluate", "--controller", "latent-mppi", "--cost", spec, "--checkpoint", ckpt, "--seeds", "0",
        "--samples", "16", "--precision", "fp32", "--out", out, "--no-plots")
    res = json.loads((out / "results.json").read_text())
    assert res["operating_point"]["cost"] == spec and res["controller"] == "latent-mppi"
    assert [t["name"] for t in res["cost_terms"]] == ["field", "field-ke", "smooth", "action"]
    assert res["cost_terms"][1] == {"name": "field-ke", "weight": 10.0, "steps": [2, 3, 4, 5]}
    assert set(res["readouts"]) == {"field"} and res["readouts"]["field"]["variant"] == "clean"
    acts = np.array(res["episodes"][0]["actions"])
    assert acts.shape == (199,) and (0 <= acts).all() and (acts <= 4).all()


def test_robust_readouts_are_chosen_by_name_and_change_the_plan(ckpt, tmp_path):
    runs = {}
    for readout in ("clean", "robust"):
        out = tmp_path / readout
        cli("evaluate", "--controller", "ke-regulate", "--readout", readout, "--missing", "20", "--checkpoint", ckpt,
            "--seeds", "0", "--samples", "16", "--precision", "fp32", "--out", out, "--no-plots")
        runs[readout] = json.loads((out / "results.json").read_text())
    assert runs["robust"]["readouts"]["ke"]["corruption"] == "noise:0.05-0.15,missing:0.05-0.25"
    assert runs["clean"]["readouts"]["ke"]["corruption"] is None
    assert runs["robust"]["episodes"][0]["actions"] != runs["clean"]["episodes"][0]["actions"]


def test_field_goals_are_the_target_frames_two_native_steps_apart(ckpt):
    from pdejepa.eval.registry import build_controller

    ctrl = build_controller("field-tracking", str(ckpt), precision="fp32")
    target = load_target("linear")
    ctrl.reset(target, 1)
    goal = ctrl._goal(10)
    np.testing.assert_allclose(goal.fields.numpy(), target.fields[[12, 14, 16, 18, 20]].reshape(5, -1), rtol=1e-6)
    assert goal.latents is None and not goal.values
    reg = build_controller("field-regulate", str(ckpt), precision="fp32")
    reg.reset(target, 1)
    np.testing.assert_allclose(reg._goal(40).fields.numpy(), target.fields[-1].reshape(-1), rtol=1e-6)


def test_the_decoded_field_figure(ckpt, tmp_path):
    out = tmp_path / "decoded.png"
    cli("probe", "figure", "--checkpoint", ckpt, "--out", out)
    assert out.stat().st_size > 10_000
    mine = tmp_path / "audit_A.png"  # another command's figure, or a user's file
    mine.write_bytes(b"not ours")
    r = cli("probe", "figure", "--checkpoint", ckpt, "--out", mine, check=False)
    assert r.returncode == 2 and "exists; pass --force to replace it" in r.stderr and mine.read_bytes() == b"not ours"
