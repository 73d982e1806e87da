"""The run directory under real processes and crashes: one writer at a time, recovery from
what a kill leaves, what a resume must match, a non-finite loss, and interrupted runs that end
exactly as uninterrupted ones. The reference is always a separate, uninterrupted run. The
lock's holder and the writer it refuses are real processes; the other runs are the same
command line in this process (``_train``: a subprocess costs seconds of start-up here)."""

import contextlib
import dataclasses
import io
import hashlib
import json
import os
import shutil
import subprocess
import sys

import pytest
import torch

from pdejepa.checkpoint import load_checkpoint
from pdejepa.cli import main
from pdejepa.data.config import preset
from pdejepa.data.generate import generate
from pdejepa.model import WorldModel
from pdejepa.train.cli import apply_overrides
from pdejepa.train.config import TRAIN_PRESETS
from pdejepa.train.loop import train
from pdejepa.train.objective import TrainingObjective
from pdejepa.threads import torch_threads

# 8 steps: records at 2, 4, 6, 8, validations at 4 and 8, checkpoints at 4 and 8
SETS = ["steps=6", "continuation_steps=2", "warmup_steps=2", "log_every=2", "val_every=4", "ckpt_every=4"]
TINY = apply_overrides(TRAIN_PRESETS["tiny"], SETS)


def _train_cli(run, corpus, *args, sets=SETS):
    return subprocess.run([sys.executable, "-m", "pdejepa.cli", "train", "--preset", "tiny", "--data", str(corpus),
                           "--out", str(run), "--no-progress", "--threads", "1", *args, "--set", *sets],
                          capture_output=True, text=True)


def _train(run, corpus, *args, sets=SETS):
    """The command of ``_train_cli`` run in this process: its exit code and what it printed."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["train", "--preset", "tiny", "--data", str(corpus), "--out", str(run), "--no-progress",
                     "--threads", "1", *args, "--set", *sets])
    return subprocess.CompletedProcess([], code, out.getvalue(), err.getvalue())


def _snapshot(d):
    """Every path under ``d`` with the SHA-256 of each file's bytes (None for a directory)."""
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None
            for p in sorted(d.rglob("*"))}


def _records(run):
    return [{k: v for k, v in json.loads(x).items() if k != "seconds_per_step"}
            for x in (run / "metrics.jsonl").read_text().splitlines()]


def _assert_same_run(a, b):
    """Weights of latest and best, best's step, and the logs (timings aside) are identical."""
    for name in ("latest", "best"):
        wa, ma = load_checkpoint(a / name)
        wb, mb = load_checkpoint(b / name)
        assert ma["step"] == mb["step"], name
        assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa), name
    assert _records(a) == _records(b)


@pytest.fixture(scope="module")
def straight(tiny_corpus, tmp_path_factory):
    """TINY trained in one go: the reference (on one thread, as the CLI runs below train)."""
    with torch_threads(1):
        return train(TINY, tmp_path_factory.mktemp("straight") / "run", tiny_corpus, progress=False)


def test_a_second_run_into_a_locked_run_directory_is_refused_before_touching_it(tmp_path, tiny_corpus):
    run = tmp_path / "run"
    assert _train(run, tiny_corpus, "--max-steps", "2").returncode == 0
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom pdejepa import files\n"
         "with files.exclusive(sys.argv[1], 'training run'):\n    print('locked', flush=True)\n    time.sleep(120)",
         str(run)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        before = _snapshot(run)
        out = _train_cli(run, tiny_corpus)  # a second writer, in its own process
        assert out.returncode == 2
        assert out.stderr.strip() == (f"pdejepa train: error: training run {run} is in use by process {holder.pid}; "
                                      "wait for it to finish (or write elsewhere)")
        assert _snapshot(run) == before
    finally:
        holder.kill()
        holder.wait()
    assert _train(run, tiny_corpus).returncode == 0  # the lock died with its holder


def test_a_kill_between_the_renames_of_a_save_is_recovered_bit_identically(tmp_path, tiny_corpus, straight):
    run = tmp_path / "run"
    assert _train(run, tiny_corpus, "--max-steps", "4").returncode == 0
    # what save_checkpoint leaves when killed between its renames, and a save killed earlier
    os.rename(run / "latest", run / ".latest.old")
    (run / ".latest.k1ll3d.tmp").mkdir()
    (run / ".latest.k1ll3d.tmp" / "model.safetensors").write_bytes(b"half a file")
    (run / ".metrics.jsonl.k1ll3d.tmp.jsonl").write_text('{"step": 2')
    logged = (run / "metrics.jsonl").read_text()
    out = _train(run, tiny_corpus)
    assert out.returncode == 0, out.stderr
    assert "resuming from .latest.old (step 4)" in out.stdout
    assert (run / "metrics.jsonl").read_text().startswith(logged)  # records 2 and 4 kept as written
    assert not list(run.glob(".*.tmp*"))
    _assert_same_run(straight, run)


def test_a_damaged_latest_meta_is_resumed_past_and_replaced(tmp_path, tiny_corpus, straight):
    """latest with an emptied meta.json: the rerun said it resumed from best, then refused to
    replace latest as "not a pdejepa checkpoint". The run's own latest is replaced."""
    run = tmp_path / "run"
    assert _train(run, tiny_corpus, "--max-steps", "4").returncode == 0
    (run / "latest" / "meta.json").write_text("")
    out = _train(run, tiny_corpus)
    assert out.returncode == 0, out.stderr
    assert "latest is missing or broken: resuming from" in out.stdout
    _assert_same_run(straight, run)


def test_only_periodic_checkpoints_left_resumes_from_the_newest(tmp_path, tiny_corpus):
    sets = [*SETS, "ckpt_every=2", "keep_periodic=2"]
    reference = _train(tmp_path / "ref", tiny_corpus, sets=sets)
    assert reference.returncode == 0
    run = tmp_path / "run"
    assert _train(run, tiny_corpus, "--max-steps", "6", sets=sets).returncode == 0
    assert sorted(p.name for p in run.glob("step_*")) == ["step_0000004", "step_0000006"]
    shutil.rmtree(run / "latest")
    shutil.rmtree(run / "best")
    logged = (run / "metrics.jsonl").read_text()
    out = _train(run, tiny_corpus, sets=sets)
    assert out.returncode == 0, out.stderr
    assert "resuming from step_0000006 (step 6)" in out.stdout
    assert (run / "metrics.jsonl").read_text().startswith(logged)
    wa, wb = load_checkpoint(tmp_path / "ref" / "latest")[0], load_checkpoint(run / "latest")[0]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert _records(tmp_path / "ref") == _records(run)
    # pruning kept the newest two, the one just written among them
    assert sorted(p.name for p in run.glob("step_*")) == ["step_0000006", "step_0000008"]


def test_a_run_history_without_an_intact_checkpoint_is_refused_and_kept(tmp_path, tiny_corpus):
    run = tmp_path / "run"
    assert _train(run, tiny_corpus, "--max-steps", "4").returncode == 0
    shutil.rmtree(run / "latest")
    for name in ("best", "step_0000004"):  # corrupt: one flipped byte in the weights
        weights = run / name / "model.safetensors"
        data = bytearray(weights.read_bytes())
        data[-1] ^= 1
        weights.write_bytes(bytes(data))
    (run / ".best.k1ll3d.tmp").mkdir()
    before = _snapshot(run)
    out = _train(run, tiny_corpus)
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1
    assert f"{run} holds a training run (metrics.jsonl, best, step_0000004) but no intact checkpoint" in out.stderr
    assert "does not match the hash" in out.stderr
    assert _snapshot(run) == before
    # metrics records alone (a run killed before its first checkpoint) are history too
    shutil.rmtree(run / "best")
    shutil.rmtree(run / "step_0000004")
    before = _snapshot(run)
    out = _train(run, tiny_corpus)
    assert out.returncode == 2 and "holds a training run (metrics.jsonl) but no intact checkpoint" in out.stderr
    assert _snapshot(run) == before


def test_pruning_keeps_the_checkpoint_just_written_and_orders_steps_numerically(tmp_path):
    from pdejepa.train.rundir import prune_periodic

    for step in (9_999_997, 9_999_998, 9_999_999, 10_000_000, 10_000_001):
        (tmp_path / f"step_{step:07d}").mkdir()
    (tmp_path / "step_9999997" / "probe-ke.json").write_text("{}")  # a probe fitted into it: not the run's to delete
    prune_periodic(tmp_path, keep=2, current=10_000_000)
    # kept: the current one, the newest older one, and the newer one (a stale timeline's, replaced when reached)
    assert sorted(p.name for p in tmp_path.glob("step_*")) == ["step_10000000", "step_10000001", "step_9999997",
                                                                "step_9999999"]
    assert (tmp_path / "step_9999997" / "probe-ke.json").is_file()


def test_resume_on_another_corpus_is_refused_a_moved_copy_resumes(tmp_path, tiny_corpus, straight):
    other = generate(dataclasses.replace(preset("tiny"), seed=1), tmp_path / "other.h5", progress=False)
    run = tmp_path / "run"
    train(TINY, run, tiny_corpus, max_steps=4, progress=False)
    with pytest.raises(ValueError, match="trained on another corpus"):
        train(TINY, run, other, progress=False)
    moved = tmp_path / "moved" / "tiny.h5"
    moved.parent.mkdir()
    shutil.copy(tiny_corpus, moved)
    train(TINY, run, moved, progress=False)
    _assert_same_run(straight, run)


def test_train_state_is_covered_by_its_hash(tmp_path, tiny_corpus, straight, capsys):
    run = tmp_path / "run"
    train(TINY, run, tiny_corpus, max_steps=4, progress=False)
    state = run / "latest" / "train_state.safetensors"
    data = bytearray(state.read_bytes())
    data[-1] ^= 1  # a flipped bit in the tensor data: still a well-formed safetensors file
    state.write_bytes(bytes(data))
    load_checkpoint(run / "latest")  # the weights alone are intact
    with pytest.raises(ValueError, match="train_state.safetensors does not match the hash in meta.json"):
        load_checkpoint(run / "latest", with_train_state=True)
    capsys.readouterr()
    train(TINY, run, tiny_corpus, progress=False)  # resumes from best, the intact copy of step 4
    assert "resuming from best (step 4)" in capsys.readouterr().out
    _assert_same_run(straight, run)


def test_a_non_finite_loss_stops_training_and_keeps_the_last_good_checkpoint(tmp_path, tiny_corpus, monkeypatch,
                                                                           capsys):
    reference = train(TINY, tmp_path / "ref", tiny_corpus, max_steps=4, progress=False)
    forward, calls = TrainingObjective.forward, []

    def nan_at_step_6(self, *args, **kwargs):
        terms = forward(self, *args, **kwargs)
        if self.training:
            calls.append(1)
            if len(calls) == 6:
                terms["total"] = terms["total"] * float("nan")
        return terms

    monkeypatch.setattr(TrainingObjective, "forward", nan_at_step_6)
    run = tmp_path / "run"
    args = ["train", "--preset", "tiny", "--data", str(tiny_corpus), "--out", str(run), "--no-progress",
            "--threads", "1", "--set", *SETS]  # one thread, as the reference trained
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pdejepa train: error: the training loss of step 6 is not finite") and "\n" not in err
    for name in ("latest", "best"):
        wa, ma = load_checkpoint(reference / name)
        wb, mb = load_checkpoint(run / name)
        assert ma["step"] == mb["step"] == 4 and all(torch.equal(wa[k], wb[k]) for k in wa)
    assert [r["step"] for r in _records(run)] == [2, 4]
    assert err.endswith(f"the checkpoints in {run} are from earlier steps")
    calls.clear()  # at a new run's first step: nothing was saved, and the message says so
    calls.extend([1] * 5)
    first = tmp_path / "first"
    assert main([*args[:args.index("--out") + 1], str(first), *args[args.index("--out") + 2:]]) == 2
    assert capsys.readouterr().err.strip().endswith("no checkpoint was written (no step finished)")


def test_resume_after_a_stop_off_the_logging_period_equals_an_uninterrupted_run(tmp_path, tiny_corpus, straight):
    run = tmp_path / "run"
    for stop in (3, 6, None):  # 3: between records; 6: on a record, between validations
        train(TINY, run, tiny_corpus, max_steps=3 if stop else None, progress=False)
        if stop:
            assert load_checkpoint(run / "latest")[1]["step"] == stop
    _assert_same_run(straight, run)
    assert [r["step"] for r in _records(run) if "val/roll" in r] == [4, 8]
    loaded, best = WorldModel.load(run), load_checkpoint(straight / "best")[0]  # what evaluate loads
    assert all(torch.equal(v, best[k]) for k, v in loaded.state_dict().items())


def test_a_torn_last_metrics_line_is_dropped_on_resume(tmp_path, tiny_corpus, straight):
    run = tmp_path / "run"
    train(TINY, run, tiny_corpus, max_steps=4, progress=False)
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"step": 6, "train/ro')  # a kill in the middle of an append
    train(TINY, run, tiny_corpus, progress=False)
    _assert_same_run(straight, run)


@pytest.mark.parametrize("name", ["metrics.jsonl", "config.json"])
def test_run_files_are_replaced_atomically(tmp_path, tiny_corpus, monkeypatch, name):
    run = tmp_path / "run"
    train(TINY, run, tiny_corpus, max_steps=4, progress=False)
    with open(run / "metrics.jsonl", "a") as f:
        f.write(json.dumps({"step": 6}) + "\n")  # a record past the checkpoint: the resume rewrites the file
    before = (run / name).read_bytes()
    replace = os.replace

    def killed_before_the_rename(src, dst):
        if os.path.basename(dst) == name:
            raise OSError("killed")
        replace(src, dst)

    monkeypatch.setattr(os, "replace", killed_before_the_rename)
    with pytest.raises(OSError, match="killed"):
        train(TINY, run, tiny_corpus, progress=False)
    assert (run / name).read_bytes() == before
    assert not list(run.glob(f".{name}.*"))


@pytest.mark.parametrize("line", ['{"note": 1}', '{"step": "3"}', "[1]", '{"step": true}'])
def test_an_edited_metrics_record_is_refused_on_resume_and_the_log_kept(tmp_path, tiny_corpus, line):
    run = tmp_path / "run"
    train(TINY, run, tiny_corpus, max_steps=4, progress=False)
    with open(run / "metrics.jsonl", "a") as f:
        f.write(line + "\n" + json.dumps({"step": 4}) + "\n")  # not the last line: not a torn append
    before = (run / "metrics.jsonl").read_bytes()
    with pytest.raises(ValueError, match=r"metrics.jsonl: record \d+ is not a metrics record with an integer step"):
        train(TINY, run, tiny_corpus, progress=False)
    assert (run / "metrics.jsonl").read_bytes() == before


def test_a_training_state_of_other_code_is_a_one_line_refusal(tmp_path, tiny_corpus):
    """A train_state.safetensors that hashes (meta.json resealed by hand) but lacks the RNG state:
    a ValueError naming the file, not a KeyError from inside the resume."""
    from safetensors.torch import load_file, save_file

    from pdejepa.checkpoint import sealed
    from pdejepa.files import sha256_file

    run = tmp_path / "run"
    train(TINY, run, tiny_corpus, max_steps=4, progress=False)
    for name in ("latest", "best"):
        state = run / name / "train_state.safetensors"
        tensors = load_file(state)
        tensors["rng.other"] = tensors.pop("rng.torch")
        save_file(tensors, state)
        meta = json.loads((run / name / "meta.json").read_text())
        meta["train_state_sha256"] = sha256_file(state)
        (run / name / "meta.json").write_text(json.dumps(sealed(meta)))
    with pytest.raises(ValueError, match="train_state.safetensors is not this run's training state"):
        train(TINY, run, tiny_corpus, progress=False)


def test_a_checkpoint_with_non_finite_weights_is_refused_when_loaded(tmp_path, tiny_checkpoint):
    from safetensors.torch import load_file, save_file

    from pdejepa.checkpoint import sealed
    from pdejepa.files import sha256_file

    ckpt = tmp_path / "ckpt"
    shutil.copytree(tiny_checkpoint, ckpt)
    weights = load_file(ckpt / "model.safetensors")
    name = sorted(weights)[0]
    weights[name] = torch.full_like(weights[name], float("nan"))
    save_file(weights, ckpt / "model.safetensors")
    meta = json.loads((ckpt / "meta.json").read_text())
    meta["model_sha256"] = sha256_file(ckpt / "model.safetensors")
    (ckpt / "meta.json").write_text(json.dumps(sealed(meta)))
    with pytest.raises(ValueError, match=f"weights \\['{name}'\\] hold non-finite values"):
        WorldModel.load(ckpt)


def test_a_resumed_run_never_deletes_what_was_put_into_its_checkpoints(tmp_path, tiny_corpus):
    """A probe fitted into latest (or a note in best) would go with the checkpoint a resumed run
    replaces: the resume is refused before its first step, the run untouched; a finished run
    asked again does nothing and is not refused."""
    run = tmp_path / "run"
    assert _train(run, tiny_corpus, "--max-steps", "4").returncode == 0
    (run / "latest" / "probe-ke.json").write_text("{}")
    before = _snapshot(run)
    out = _train(run, tiny_corpus)
    assert out.returncode == 2 and "holds files of its own (probe-ke.json)" in out.stderr, out.stderr
    assert _snapshot(run) == before
    (run / "latest" / "probe-ke.json").unlink()
    assert _train(run, tiny_corpus).returncode == 0  # to the end
    (run / "best" / "NOTES.txt").write_text("mine")
    before = _snapshot(run / "best")
    assert _train(run, tiny_corpus).returncode == 0 and _snapshot(run / "best") == before


def test_a_resume_on_another_thread_count_says_it_is_not_bit_for_bit(tmp_path, tiny_corpus):
    """A run continued on another torch thread count ended equal to neither count's uninterrupted
    run, silently: the checkpoints record the count, and such a resume says so."""
    import torch

    run = tmp_path / "run"
    assert _train(run, tiny_corpus, "--max-steps", "4").returncode == 0
    assert json.loads((run / "latest" / "meta.json").read_text())["torch_threads"] == 1
    before = torch.get_num_threads()
    try:  # the last --threads wins: two threads for the resume
        out = _train(run, tiny_corpus, "--max-steps", "2", "--threads", "2")
    finally:
        torch.set_num_threads(before)
    assert out.returncode == 0, out.stderr
    assert "trained on 1 torch threads and resumes on 2: it continues, but not bit for bit" in out.stderr
    assert "--threads 1" in out.stderr
