"""Generation against real processes: a second writer, a reader holding the partial file, a
kill -9, a rerun under other BLAS threads; and the arguments refused before anything is
simulated. Each subprocess is the real CLI (plus, where a run must stop at a known point, a
patch that kills or pauses it right after its first chunk is written)."""

import hashlib
import inspect
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from pdejepa.cli import main
from pdejepa.problems.ns2d import simulate as simulate_mod
from pdejepa.data.config import preset
from pdejepa.data.generate import generate, partial_path
from pdejepa.problems.ns2d.solver import pressure_map

# the real CLI, stopped right after chunk 0 is written and flushed: killed (SIGKILL, no cleanup
# at all) when argv[2] is "kill", else paused until the file argv[2] exists
STOPPED_AFTER_CHUNK_0 = """
import os, signal, sys, time
from pathlib import Path
from pdejepa.cli import main
from pdejepa.data import storage
out, then = sys.argv[1], sys.argv[2]
real = storage.write_chunk
def write_chunk(f, chunk, *rest):
    real(f, chunk, *rest)
    if chunk == 0:
        if then == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        print("chunk 0 written", flush=True)
        while not Path(then).exists():
            time.sleep(0.05)
storage.write_chunk = write_chunk
sys.exit(main(["data", "generate", "--preset", "tiny", "--out", out, "--quiet"]))
"""


def _env(**threads):
    """This process's environment (so a subprocess computes what the in-process fixtures did),
    with passive OpenMP waits and optionally other thread settings."""
    return {**os.environ, "OMP_WAIT_POLICY": "PASSIVE", **threads}


def _generate(out, env=None):
    return subprocess.run([sys.executable, "-m", "pdejepa.cli", "data", "generate", "--preset", "tiny",
                           "--out", str(out), "--quiet"], capture_output=True, text=True, env=env or _env())


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _same_file(a, b):
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        assert set(fa) == set(fb) and dict(fa.attrs) == dict(fb.attrs)
        for k in fa:
            assert np.array_equal(fa[k][:], fb[k][:]), k


@pytest.fixture(scope="module")
def killed_partial(tmp_path_factory):
    """The partial file a real ``data generate`` leaves when it is killed -9 after chunk 0."""
    out = tmp_path_factory.mktemp("killed") / "c.h5"
    r = subprocess.run([sys.executable, "-c", STOPPED_AFTER_CHUNK_0, str(out), "kill"], env=_env())
    assert r.returncode == -9 and not out.exists()
    with h5py.File(partial_path(out), "r") as f:
        assert f.attrs["chunks_done"] == 1
    return partial_path(out)


@pytest.fixture
def partial(killed_partial, tmp_path):
    """A fresh copy of the killed run's partial file, as ``tmp_path/c.h5.partial``."""
    p = tmp_path / "c.h5.partial"
    p.write_bytes(killed_partial.read_bytes())
    return p


def test_a_second_writer_is_refused_and_the_first_finishes_intact(tmp_path, tiny_corpus):
    out, go = tmp_path / "c.h5", tmp_path / "go"
    first = subprocess.Popen([sys.executable, "-c", STOPPED_AFTER_CHUNK_0, str(out), str(go)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    try:
        assert first.stdout.readline() == "chunk 0 written\n"
        before = _sha(partial_path(out))
        second = _generate(out)
        assert second.returncode == 2
        assert f"error: corpus {out} is in use by process {first.pid}" in second.stderr
        assert len(second.stderr.strip().splitlines()) == 1
        assert _sha(partial_path(out)) == before
        go.touch()
        assert first.wait(60) == 0, first.stderr.read()
    finally:
        first.kill()
        first.wait()
    assert "wrote 14 trajectories" in first.stdout.read()
    _same_file(out, tiny_corpus)


def test_a_partial_open_in_another_process_is_left_alone(partial, tmp_path):
    """HDF5's own lock (a reader that is not a generator) refuses our write access: that is no
    reason to start over, so the run is refused and the file is not touched."""
    reader = subprocess.Popen([sys.executable, "-c", "import h5py, sys, time; f = h5py.File(sys.argv[1], 'r'); "
                               "print('open', flush=True); time.sleep(60)", str(partial)],
                              stdout=subprocess.PIPE, text=True, env=_env())
    try:
        assert reader.stdout.readline() == "open\n"
        before = _sha(partial)
        r = _generate(tmp_path / "c.h5")
        assert r.returncode == 2 and f"{partial} is open in another process (HDF5 file lock)" in r.stderr
        assert _sha(partial) == before and not (tmp_path / "c.h5").exists()
    finally:
        reader.kill()
        reader.wait()


def _effective_blas_threads():
    env = os.environ
    return env.get("OPENBLAS_NUM_THREADS") or env.get("OMP_NUM_THREADS") or str(len(os.sched_getaffinity(0)))


def _pressure_map_sha():
    return hashlib.sha256(b"".join(a.tobytes() for a in pressure_map())).hexdigest()


def _pressure_map_sha_in(env):
    """The simulator's pressure map, hashed in a process with the environment ``env``."""
    code = f"import hashlib\nfrom pdejepa.problems.ns2d.solver import pressure_map\n{inspect.getsource(_pressure_map_sha)}"
    r = subprocess.run([sys.executable, "-c", code + "print(_pressure_map_sha())"], capture_output=True, text=True,
                       env=env, check=True)
    return r.stdout.strip()


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs 2 CPUs for 2 BLAS threads")
def test_a_kill_9_resumes_bit_identically_but_only_under_the_same_blas_threads(partial, tmp_path, tiny_corpus):
    """The run was killed under this process's thread settings (OMP_NUM_THREADS=1 for the
    tests); a rerun under the other setting (2) would build another pressure map, so it is
    refused, and a rerun under the first setting continues it to the uninterrupted file."""
    out = tmp_path / "c.h5"
    other = "2" if _effective_blas_threads() == "1" else "1"
    other_env = _env(OMP_NUM_THREADS=other, OPENBLAS_NUM_THREADS=other)
    # measured on the project's 2-core machines: 159,354 of 353,682 entries differ; a BLAS that
    # builds the same map on both thread counts has nothing to refuse, and only the resume is checked
    if _pressure_map_sha_in(other_env) != _pressure_map_sha():
        before = _sha(partial)
        refused = _generate(out, other_env)
        assert refused.returncode == 2, refused.stderr
        assert f"{partial} was computed with other numerics than this process's (pressure_map_sha256" in refused.stderr
        omp = os.environ.get("OMP_NUM_THREADS")
        assert (f"OMP_NUM_THREADS={omp}" if omp else "OMP_NUM_THREADS unset") in refused.stderr  # how it was started
        assert _sha(partial) == before and not out.exists()

    resumed = _generate(out)
    assert resumed.returncode == 0 and "starting over" not in resumed.stderr, resumed.stderr
    assert not partial.exists()
    _same_file(out, tiny_corpus)


def test_a_foreign_partial_is_replaced_and_said_so(partial, tmp_path, tiny_corpus, capsys):
    with h5py.File(partial, "r+") as f:
        f.attrs["config"] = preset("tiny", seed=1).to_json()
    generate(preset("tiny"), tmp_path / "c.h5", progress=False)
    assert f"{partial} cannot be continued (written with another config); starting over" in capsys.readouterr().err
    _same_file(tmp_path / "c.h5", tiny_corpus)


def test_a_failed_write_keeps_the_finished_chunks_and_says_what_to_do(partial, tmp_path, tiny_corpus,
                                                                      monkeypatch):
    """HDF5's write error (a full disk) was a bare "File write failed" and, where it had damaged
    the file, every rerun failed the same way with nothing said: it is one line naming the file,
    the chunks kept, and the next step; a rerun once it can write continues bit-identically."""
    from pdejepa.data import storage

    real = storage.write_chunk

    def disk_full(f, chunk, *rest):
        raise RuntimeError("Can't synchronously write data (file write failed)\nmore lines")

    monkeypatch.setattr(storage, "write_chunk", disk_full)
    r = main(["data", "generate", "--preset", "tiny", "--out", str(tmp_path / "c.h5"), "--quiet"])
    assert r == 2
    with h5py.File(partial, "r") as f:
        assert f.attrs["chunks_done"] == 1  # the finished chunk is kept
    with pytest.raises(OSError, match=rf"writing {partial} failed \(Can't synchronously write data \(file write "
                                      r"failed\)\); its 1 finished chunks are kept: if the disk is full, free space "
                                      rf"and rerun to continue; if a rerun fails the same way, delete {partial}"):
        generate(preset("tiny"), tmp_path / "c.h5", progress=False)
    monkeypatch.setattr(storage, "write_chunk", real)
    generate(preset("tiny"), tmp_path / "c.h5", progress=False)
    _same_file(tmp_path / "c.h5", tiny_corpus)


@pytest.fixture
def no_simulation(monkeypatch):
    def fail(*args):
        raise AssertionError("simulated before refusing")
    monkeypatch.setattr(simulate_mod, "branching_rollout", fail)


def test_an_out_that_is_a_directory_is_refused_before_simulating(tmp_path, capsys, no_simulation):
    d = tmp_path / "d"
    d.mkdir()
    assert main(["data", "generate", "--preset", "tiny", "--out", str(d), "--force", "--quiet"]) == 2
    assert f"error: {d} is a directory; give the corpus file's path" in capsys.readouterr().err
    assert sorted(tmp_path.iterdir()) == [d] and list(d.iterdir()) == []
    # a corpus in a checkpoint's folder (--force over its model.safetensors, or beside it): refused
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    (ckpt / "meta.json").write_text("{}")
    (ckpt / "model.safetensors").write_bytes(b"weights")
    for name in ("model.safetensors", "c.h5"):
        assert main(["data", "generate", "--preset", "tiny", "--out", str(ckpt / name), "--force", "--quiet"]) == 2
        assert f"lies in the checkpoint {ckpt} (meta.json, model.safetensors)" in capsys.readouterr().err
    assert sorted(p.name for p in ckpt.iterdir()) == ["meta.json", "model.safetensors"]
    assert (ckpt / "model.safetensors").read_bytes() == b"weights"


@pytest.mark.parametrize("args, message", [
    (["--threads", "0"], "threads must be >= 1, got 0"),
    (["--threads", "-1"], "threads must be >= 1, got -1"),
    (["--seed", "-1"], "seed must be >= 0 (NumPy's seeds are non-negative), got -1"),
])
def test_bad_arguments_are_one_line_errors(tmp_path, capsys, no_simulation, args, message):
    assert main(["data", "generate", "--preset", "tiny", "--out", str(tmp_path / "c.h5"), "--quiet", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not partial_path(tmp_path / "c.h5").exists()


def test_the_library_refuses_bad_threads_too(tmp_path, no_simulation):
    for threads in (0, -1):
        with pytest.raises(ValueError, match="threads must be >= 1"):
            generate(preset("tiny"), tmp_path / "c.h5", threads=threads)


def test_the_finished_file_and_its_rename_are_fsynced(tmp_path, monkeypatch):
    synced, real = [], os.fsync

    def record(fd):
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)
    monkeypatch.setattr(os, "fsync", record)
    out = generate(preset("tiny"), tmp_path / "c.h5", progress=False)
    assert synced[-2:] == [os.path.realpath(partial_path(out)), os.path.realpath(tmp_path)]
