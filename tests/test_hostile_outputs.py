"""The hostile user's second round: outputs of one command written into another's folder, damaged
files read back, unbounded sizes and interrupted commands. Each case a one-line error naming the
option or file, nothing written, or the right result."""

import json
import shutil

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
    from pdejepa.plan.costs import SOLVERS, operating_points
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
