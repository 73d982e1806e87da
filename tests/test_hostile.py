"""What a hostile user tried, each case as it must behave: a one-line error naming the option,
nothing written, or the right result. The concurrency case runs a real second process; the
command line runs in-process (its exit code and output are what a shell sees)."""

import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

import pdejepa  # noqa: F401  (registers the envs)
from pdejepa import files
from pdejepa.data.dataset import TrajectoryDataset

COMMITTED = Path(pdejepa.__file__).resolve().parent / "checkpoints"


def cli(*args, cwd=None):
    """The real command line, in-process (from ``cwd`` when given): its exit code and output."""
    from pdejepa.cli import main

    stdout, stderr, here = io.StringIO(), io.StringIO(), os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            rc = main([str(a) for a in args])
    finally:
        os.chdir(here)
    return SimpleNamespace(returncode=rc, stdout=stdout.getvalue(), stderr=stderr.getvalue())


def one_line_error(out, *needles):
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and "error:" in lines[0], out.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*")}


# ---------------------------------------------------------------- one lock per output, through links
def test_a_link_and_its_target_share_one_lock(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "alias").symlink_to(real)
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from pdejepa import files\n"
                               f"with files.exclusive({str(real)!r}, 'run'):\n    print('held', flush=True); time.sleep(30)"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(files.Busy):
            with files.exclusive(tmp_path / "alias", "run"):
                pass
    finally:
        holder.kill()
        holder.wait()


def test_an_output_given_as_a_link_to_a_folder_not_made_yet_is_written_through_it(tmp_path, tiny_corpus):
    """--out a dangling link: the folder it names is made, and the output lands there."""
    for command, out in ((["evaluate", "--problem", "transport1d", "--controller", "constant-0", "--seeds", "0",
                           "--no-plots"], "results.json"),
                         (["train", "--preset", "tiny", "--data", tiny_corpus, "--max-steps", "1", "--no-progress",
                           "--threads", "1"], "config.json")):
        link = tmp_path / f"{command[0]}-link"
        link.symlink_to(tmp_path / f"{command[0]}-real")
        done = cli(*command, "--out", link)
        assert done.returncode == 0, done.stderr
        assert (tmp_path / f"{command[0]}-real" / out).is_file() and link.is_symlink()


def test_a_corpus_given_as_a_link_is_written_through_it_and_the_link_kept(tmp_path):
    """data generate --out LINK (dangling, then with --force onto the corpus it names): the corpus
    lands at the link's target, and the link stays a link."""
    (tmp_path / "real").mkdir()
    link = tmp_path / "link.h5"
    link.symlink_to(tmp_path / "real" / "c.h5")
    for extra in ((), ("--force",)):
        done = cli("data", "generate", "--preset", "tiny", "--out", link, "--quiet", *extra)
        assert done.returncode == 0, done.stderr
        assert link.is_symlink() and (tmp_path / "real" / "c.h5").is_file()
        assert cli("data", "describe", link).returncode == 0
    assert not [p for p in tmp_path.rglob("*.partial")]


def test_deeply_nested_json_and_damaged_metrics_records_are_one_line_errors(tmp_path):
    (tmp_path / "ck").mkdir()
    (tmp_path / "ck" / "meta.json").write_text("[" * 100000)
    one_line_error(cli("evaluate", "--controller", "latent-mppi", "--cost", "field:1", "--checkpoint", tmp_path / "ck",
                       "--seeds", "0", "--out", tmp_path / "e"), "is not valid JSON")
    for record in ('{"step": 4, "train/total": 1.0}', '{"train/total": 1.0, "train/roll": 1, "train/act": 1, '
                   '"train/var": 1, "train/str": 1}', '{"step": 4, "train/total": {"a": 1}}'):
        (tmp_path / "m").mkdir(exist_ok=True)
        (tmp_path / "m" / "metrics.jsonl").write_text(record + "\n")
        one_line_error(cli("plot", "training", tmp_path / "m"), "a damaged metrics file")
    assert not (tmp_path / "m" / "training.png").exists() and not (tmp_path / "e").exists()


# ---------------------------------------------------------------- empty strings, repeated options
@pytest.mark.parametrize("args", [
    ["evaluate", "--controller", "constant-2.5", "--seeds", "0", "--out", ""],
    ["compare", "", "somewhere"],
    ["evaluate", "--controller", "constant-2.5", "--seeds", "0", "--target", "", "--out", "o"],
    ["simulate", "--problem", "transport1d", "--controller", "", "--seeds", "0"],
    ["simulate", "--problem", "reaction_diffusion1d", "--controller", "", "--seeds", "0"],
    ["evaluate", "--problem", "reaction_diffusion1d", "--controller", "backstepping", "--seeds", "0", "--target", "",
     "--out", "o"],
    ["probe", "fit", "--checkpoint", "c", "--data", "d.h5", "--corruption", ""],
    ["evaluate", "--controller", "constant-2.5", "--seeds", "0", "--out="],
])
def test_an_empty_value_is_refused_before_anything_runs(args, tmp_path):
    before = snapshot(tmp_path)
    one_line_error(cli(*args, cwd=tmp_path), "an empty value")
    assert snapshot(tmp_path) == before and not (tmp_path / "results.json").exists()


def test_repeated_set_options_all_apply():
    out = cli("train", "--preset", "tiny", "--set", "steps=300", "--set", "lr=0.0005", "--print-config")
    cfg = json.loads(out.stdout)
    assert out.returncode == 0 and cfg["steps"] == 300 and cfg["lr"] == 0.0005


# ---------------------------------------------------------------- sizes without a bound
NS2D_MPPI = ["--controller", "latent-mppi", "--checkpoint", COMMITTED / "cpu"]
RD_MPPI = ["--problem", "reaction_diffusion1d", "--controller", "stabilise-field", "--checkpoint", COMMITTED / "rd-cpu"]


@pytest.mark.parametrize("base, extra, needle", [
    (NS2D_MPPI, ["--samples", "1000000000"], "--samples must be an integer in 1..65536"),
    (NS2D_MPPI, ["--horizon", "100000"], "--horizon must be an integer in 1..199"),
    (NS2D_MPPI, ["--mppi-seed", "1180591620717411303424"], "--mppi-seed must be an integer in 0..9223372036854775807"),
    (NS2D_MPPI, ["--cost", "ke:1@1-1000000000"], "go past 10000"),
    (NS2D_MPPI, ["--iterations", "100000"], "--iterations) must be in 1..1000"),
    (RD_MPPI, ["--samples", "1000000000"], "--samples must be an integer in 1..65536"),
    (RD_MPPI, ["--horizon", "100000"], "--horizon must be an integer in 1..1000"),
    (RD_MPPI, ["--mppi-seed", "1180591620717411303424"], "--mppi-seed must be an integer in 0..9223372036854775807"),
    (RD_MPPI, ["--seeds", "0", "--cost", "ke:1"], "rd-flux0, rd-l2, rd-log-l2, rd-mean"),  # another problem's observable
    # within the native steps, past the latent ones: 1000 native steps are 50 latent steps of rd-cpu (stride 20)
    (RD_MPPI, ["--seeds", "0", "--horizon", "51"], "a reaction_diffusion1d episode is 50 latent steps of this model"),
])
def test_sizes_are_bounded_before_allocating(base, extra, needle, tmp_path):
    cost = [] if "--cost" in extra or base is RD_MPPI else ["--cost", "ke:1"]
    one_line_error(cli("evaluate", *base, *cost, "--out", tmp_path / "deep" / "out", *extra), needle)
    assert not (tmp_path / "deep").exists()


def test_the_planners_memory_is_checked_against_the_machines(tmp_path):
    out = cli("evaluate", "--controller", "latent-mppi", "--cost", "ke:1", "--checkpoint", COMMITTED / "cpu",
              "--samples", "65536", "--horizon", "199", "--seeds", "0-999", "--out", tmp_path / "o")
    one_line_error(out, "GiB", "this machine has free")


def test_an_audit_range_and_a_training_batch_are_bounded(tmp_path):
    from pdejepa.problems.ns2d.audit import expand_schedules

    with pytest.raises(ValueError, match="more than 10000"):
        expand_schedules("random:0-2147483647")
    out = cli("train", "--preset", "tiny", "--set", "batch_size=100000000", "--out", tmp_path / "run")
    one_line_error(out, "batch_size must be <= 65536")
    assert not (tmp_path / "run").exists()


def test_a_weight_in_scientific_notation_is_one_term():
    from pdejepa.plan.costs import parse_cost

    (term,) = parse_cost("ke:1e+2")
    assert (term.name, term.weight) == ("ke", 100.0)
    assert [t.name for t in parse_cost("ke:1e+2+action:0.05")] == ["ke", "action"]


# ---------------------------------------------------------------- type- and value-checked input
def test_stored_corpus_configs_are_type_checked(tiny_corpus, tmp_path):
    bad = tmp_path / "bad.h5"
    for key, value, needle in (("n_trajectories", "14", "must be an integer"),
                               ("near_target_noise", float("nan"), "finite"), ("seed", True, "must be an integer")):
        bad.write_bytes(Path(tiny_corpus).read_bytes())
        with h5py.File(bad, "r+") as f:
            cfg = json.loads(f.attrs["config"])
            cfg[key] = value
            f.attrs["config"] = json.dumps(cfg)
        one_line_error(cli("data", "describe", bad, "--out", tmp_path / "d"), needle)
    bad.write_bytes(Path(tiny_corpus).read_bytes())
    with h5py.File(bad, "r+") as f:
        sim = json.loads(f.attrs["simulator"])
        sim["zzz"] = 1
        f.attrs["simulator"] = json.dumps(sim)
    one_line_error(cli("data", "describe", bad, "--out", tmp_path / "d"), "unknown config key zzz")
    one_line_error(cli("train", "--preset", "tiny", "--set", "data_preset=bogus", "--out", tmp_path / "r"),
                   "data_preset must be one of")


def test_a_changed_corpus_is_refused_by_every_reader(tiny_corpus, tmp_path):
    """A copy rewritten through h5py after generation (a NaN field, another split) keeps valid HDF5
    checksums; its generation CRCs and its config's layout catch it when it is read."""
    for name, change in (("fields", lambda f: f["fields"].__setitem__((3, 5, 0, 0, 0), np.nan)),
                         ("split", lambda f: f["split"].__setitem__(0, 1 - f["split"][0]))):
        bad = tmp_path / f"{name}.h5"
        bad.write_bytes(Path(tiny_corpus).read_bytes())
        with h5py.File(bad, "r+") as f:
            change(f)
        with pytest.raises(ValueError, match="corrupt"):
            TrajectoryDataset(bad, in_memory=True)
        with pytest.raises(ValueError, match="corrupt"):  # a lazy reader checks each generation chunk it reads
            with TrajectoryDataset(bad, in_memory=False) as ds:
                ds.fields(np.arange(ds.n))
    before = sorted(tmp_path.iterdir())
    out = cli("train", "--preset", "tiny", "--data", tmp_path / "fields.h5", "--out", tmp_path / "run")
    one_line_error(out, "corrupt")
    assert sorted(tmp_path.iterdir()) == before  # refused before the run's lock: nothing written, not even it


ENV_IDS = ("pdejepa/NavierStokes2D-v0", "pdejepa/Transport1D-v0", "pdejepa/ReactionDiffusion1D-v0")


def test_the_envs_check_a_reset_before_changing_anything():
    import gymnasium as gym

    for env_id in ENV_IDS:
        env = gym.make(env_id).unwrapped
        env.reset(seed=3)
        state = env.np_random.bit_generator.state
        for bad in (dict(seed=2**32), dict(seed=-1), dict(seed=True), dict(options="abc"), dict(options=[1, 2])):
            with pytest.raises(ValueError, match="seed must be|options must be a dict"):
                env.reset(**bad)
            assert env.np_random.bit_generator.state == state  # a failed reset changes nothing
        fresh = gym.make(env_id).unwrapped
        fresh.reset(seed=3)
        assert np.array_equal(env.reset()[0], fresh.reset()[0])  # the next draw is the one it would have been
    for env_id in ("pdejepa/Transport1D-v0", "pdejepa/ReactionDiffusion1D-v0"):
        with pytest.raises(ValueError, match="normalize must be True or False"):
            gym.make(env_id, normalize="no")


def test_complex_values_are_refused_by_the_envs_and_the_simulators(tmp_path):
    import gymnasium as gym

    from pdejepa.problems.ns2d.solver import rollout
    from pdejepa.problems.reaction_diffusion1d import solver as rd
    from pdejepa.problems.transport1d import solver as tp

    for env_id in ENV_IDS:
        env = gym.make(env_id).unwrapped
        env.reset(seed=0)
        with pytest.raises(ValueError, match="real numbers"):
            env.step(np.array([0.5 + 1j]))
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array([np.nan]))
    with pytest.raises(ValueError, match="real numbers"):
        gym.make("pdejepa/NavierStokes2D-v0").unwrapped.reset(options={"initial_fields": np.zeros((21, 21, 2)) * 1j})
    for env_id in ("pdejepa/Transport1D-v0", "pdejepa/ReactionDiffusion1D-v0"):  # the 1D envs take no reset options
        for key in ("initial_fields", "target"):
            with pytest.raises(ValueError, match=f"unknown reset options \\['{key}'\\]"):
                gym.make(env_id).unwrapped.reset(options={key: np.zeros(201) * 1j})
    with pytest.raises(ValueError, match="real numbers"):
        rollout(np.zeros((1, 21, 21, 2)), np.ones((1, 3)) * (1 + 1j))
    with pytest.raises(ValueError, match="empty batch"):
        rollout(np.zeros((0, 21, 21, 2)), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="real"):
        tp.rollout(np.ones((1, 100)) * 1j, np.zeros((1, 50)))
    with pytest.raises(ValueError, match="NaN"):
        tp.rollout(np.full((1, 100), np.nan), np.zeros((1, 50)))
    for sim, nx, k in ((tp, 100, 50), (rd, 201, 1000)):  # the 1D simulators' batched episodes
        with pytest.raises(ValueError, match="real"):
            sim.rollout(np.ones((1, nx)) * 1j, np.zeros((1, k)))
        with pytest.raises(ValueError, match="real"):
            sim.rollout(np.ones((1, nx)), np.zeros((1, k)) * 1j)
        with pytest.raises(ValueError, match="NaN"):
            sim.rollout(np.full((1, nx), np.nan), np.zeros((1, k)))
        with pytest.raises(ValueError, match="the actions contain NaN"):
            sim.rollout(np.ones((1, nx)), np.full((1, k), np.nan))
        with pytest.raises(ValueError, match="empty batch"):
            sim.rollout(np.zeros((0, nx)), np.zeros((0, k)))
    schedule = tmp_path / "complex.npy"
    np.save(schedule, np.full(199, 2.0 + 1j))
    one_line_error(cli("simulate", "--target", schedule, "--seeds", "0"), "real numbers")


def test_import_pdejepa_registers_the_envs():
    code = f"import gymnasium as gym, pdejepa\nfor e in {ENV_IDS!r}: gym.make(e)"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_policy_json_that_names_another_algorithm_than_its_weights(tmp_path):
    from pdejepa.eval.rl import load_policy

    bad = tmp_path / "policy"
    bad.mkdir()
    for f in (COMMITTED / "transport-ppo").iterdir():
        (bad / f.name).write_bytes(f.read_bytes())
    meta = json.loads((bad / "policy.json").read_text())
    (bad / "policy.json").write_text(json.dumps({**meta, "algorithm": "sac"}))
    with pytest.raises(ValueError, match="does not fit the sac policy"):
        load_policy(bad)
    for seed in (None, [1], "abc", 1.5, -1, True, 2**32):  # and a seed that is no seed names the file (past
        (bad / "policy.json").write_text(json.dumps({**meta, "seed": seed}))  # 2**32 - 1: stable-baselines3's error)
        with pytest.raises(ValueError, match=r"policy.json: seed must be an integer in 0..4294967295"):
            load_policy(bad)
    one_line_error(cli("rl", "train", "--problem", "transport1d", "--algo", "ppo", "--timesteps", "1", "--seed",
                       str(2**32), "--out", tmp_path / "p"), "--seed must be an integer in 0..4294967295")
    assert not (tmp_path / "p").exists()
    for key, value in (("algorithm", None), ("algorithm", ["ppo"]), ("problem", "heat"), ("initial", 0)):
        (bad / "policy.json").write_text(json.dumps({k: v for k, v in {**meta, key: value}.items() if v is not None}))
        with pytest.raises(ValueError, match=f"policy.json: {key} must be one of"):
            load_policy(bad)


# ---------------------------------------------------------------- errors before the first write
def test_a_bad_checkpoint_is_refused_before_the_output_exists(tmp_path):
    line = one_line_error(cli("evaluate", "--controller", "ke-tracking", "--checkpoint", tmp_path / "nope",
                              "--out", tmp_path / "a" / "b" / "c"), "no checkpoint at")
    assert "committed ones are in" in line and "cpu" in line
    assert not (tmp_path / "a").exists()


@pytest.mark.parametrize("problem, checkpoint, needle", [
    ("ns2d", "transport-cpu", "transport1d world model"),
    ("reaction_diffusion1d", "cpu", "ns2d world model"),
])
def test_a_quickstart_with_a_checkpoint_of_another_problem_writes_nothing(problem, checkpoint, needle, tmp_path):
    out = cli("quickstart", "--problem", problem, "--checkpoint", COMMITTED / checkpoint, "--seeds", "0",
              "--out", tmp_path / "qs")
    one_line_error(out, needle)
    assert not (tmp_path / "qs").exists()


def test_tuning_on_reported_seeds_is_refused_before_writing(tmp_path):
    out = cli("tune", "--problem", "reaction_diffusion1d", "--checkpoint", COMMITTED / "rd-cpu",
              "--controller", "stabilise-field", "--seeds", "0-3", "--out", tmp_path / "tune")
    one_line_error(out, "--seeds 0-3", "reported seeds (< 100)")
    assert not (tmp_path / "tune").exists()


def test_a_baseline_refuses_the_options_it_would_ignore(tmp_path):
    """A flag a controller never reads is refused, not recorded beside results it did not change."""
    out = cli("evaluate", "--problem", "transport1d", "--controller", "backstepping", "--seeds", "0", "--samples", "7",
              "--checkpoint", COMMITTED / "rd-cpu", "--precision", "bf16", "--mppi-seed", "9", "--untuned",
              "--out", tmp_path / "o")
    one_line_error(out, "the options --samples, --precision, --untuned, --mppi-seed, --checkpoint apply to "
                   "latent-MPPI controllers, not backstepping")
    one_line_error(cli("evaluate", "--controller", "stabilise-field", "--temperature", "2", "--seeds", "0",
                       "--out", tmp_path / "o"), "unknown controller 'stabilise-field' for ns2d",
                   "stabilise-field is transport1d's: pass --problem transport1d")
    for controller, corrupt in (("true-mppi", "--noise"), ("optimal", "--missing")):  # they read the true state
        one_line_error(cli("evaluate", "--problem", "transport1d", "--controller", controller, "--seeds", "0",
                           corrupt, "10", "--out", tmp_path / "o"), f"{controller} reads the true state")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("args, needle", [
    (["probe", "fit", "--checkpoint", COMMITTED / "cpu", "--data", "x.h5", "--horizon", "100000"], "--horizon must be"),
    (["probe", "fit", "--checkpoint", COMMITTED / "cpu", "--data", "x.h5", "--seed", "-1"], "--seed must be"),
    # two trajectories passed the range, then the split refused them (fit, choose and test need one each)
    (["probe", "fit", "--checkpoint", COMMITTED / "cpu", "--data", "x.h5", "--max-trajectories", "2"],
     "--max-trajectories must be an integer in 3..1000000"),
    (["probe", "fit", "--checkpoint", COMMITTED / "cpu", "--data", "x.h5", "--max-trajectories", "10000000000"],
     "--max-trajectories must be an integer in 3..1000000"),
])
def test_probe_fit_names_the_option(args, needle):
    one_line_error(cli(*args), needle)


@pytest.mark.parametrize("fraction", ["nan", "-0.1", "1.5"])
def test_plot_masks_names_a_bad_fraction(fraction, tmp_path):
    one_line_error(cli("plot", "masks", "--fraction", fraction, "--out", tmp_path / "m.png"),
                   f"--fraction must be a hidden fraction in [0, 1], got {float(fraction)}")
    assert not (tmp_path / "m.png").exists()


# ---------------------------------------------------------------- every problem's probe tools
def test_the_decoded_field_figure_reads_frames_a_latent_step_ends_on():
    """transport's frames 15 and 31 were drawn against the predictions of frames 14 and 30."""
    from pdejepa.eval.readout_study import figure_frames

    assert figure_frames(51, 2, (0.1, 0.3, 0.6), 5) == [10, 16, 30]  # (was 10, 15, 31)
    assert figure_frames(200, 2, (0.1, 0.3, 0.6), 5) == [20, 60, 120]  # the cavity's, as before
    assert figure_frames(1001, 1, (0.6,), 5) == [601] and figure_frames(1001, 2, (0.6,), 5) == [600]



def test_the_decoded_field_figure_of_a_readout_of_fewer_steps_draws_those(tmp_path):
    """A per-step field readout of 3 steps was an IndexError (the figure read step 5)."""
    import numpy as np
    import torch

    from pdejepa.eval.probe_check import replay_fields
    from pdejepa.eval.readout_study import plot_decoded_fields
    from pdejepa.eval.registry import load_model
    from pdejepa.plan.probe import LinearProbe, ProbeInfo
    from pdejepa.problem import get_problem

    model, _ = load_model(COMMITTED / "transport-cpu")
    d, m = model.config.latent_dim, int(np.prod(model.config.state_shape))
    probe = LinearProbe(torch.zeros(3, d, m), torch.zeros(3, m),
                        ProbeInfo("field", model.checkpoint_id, [0.0] * 3, 0.0, per_step=True,
                                  out_shape=list(model.config.state_shape)))
    target = get_problem("transport1d").make_plant().target("zero")
    fields, actions = replay_fields(target, [0], model.config.stride, "transport1d")
    path = plot_decoded_fields(model, probe, target.fields, fields[0].numpy(), actions[0].numpy(), tmp_path / "f.png")
    assert path.stat().st_size > 1000


@pytest.mark.parametrize("checkpoint, observable", [("transport-cpu", "l2"), ("rd-cpu", "rd-mean")])
def test_probe_check_and_figure_run_on_the_1d_pdes(checkpoint, observable, tmp_path):
    ckpt = COMMITTED / checkpoint
    # no --observable: the tracked one where the checkpoint has its probe (transport), else the first it has
    # (rd-cpu has no probe of the tracked rd-l2)
    out = cli("probe", "check", "--checkpoint", ckpt, "--seeds", "0-1")
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["observable"] == observable and len(res["rmse_by_step"]) >= 1 and np.isfinite(res["r2"])
    assert res["target"] == "zero"  # the problem's default goal, not the cavity's
    out = cli("probe", "figure", "--checkpoint", ckpt, "--target", "zero", "--out", tmp_path / "f.png")
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "f.png").stat().st_size > 10_000


@pytest.mark.parametrize("command", [("evaluate",), ("probe", "check"), ("probe", "figure")])
def test_the_help_lists_every_target_form(command):
    out = subprocess.run([sys.executable, "-m", "pdejepa.cli", *command, "--help"], capture_output=True, text=True)
    text = " ".join(out.stdout.split())
    assert "random:K" in text and "track:K" in text and "constant:X" in text and "zero" in text


def test_simulate_prints_strict_json():
    out = cli("simulate", "--seeds", "0", "--constant", "2.5")
    res = json.loads(out.stdout, parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))
    assert res["late_field_rmse_ci95"] is None  # one episode: no interval, null rather than NaN
