"""Fixtures shared by the test modules (never imported from one test module into another)."""

import shutil

import pytest
import torch

from pdejepa import threads
from pdejepa.data.config import preset
from pdejepa.data.generate import generate


@pytest.fixture(autouse=True)
def one_thread(monkeypatch):
    """One torch thread: on a shared 2-core machine, two threads spin against other jobs. The
    command line run in this process (``main``) takes one as well where nothing names a count
    (no --threads, no OMP_NUM_THREADS): its measurement of the idle cores sleeps 0.2 s a call
    and moves with the load. That measurement is test_threads.py's to check, and every command
    run as a subprocess still makes it."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    monkeypatch.setattr(threads, "free_cores", lambda sample_seconds=0.2: 1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def tiny_corpus(tmp_path_factory):
    """The ``tiny`` corpus preset (14 trajectories), generated once per test session (on one
    thread, as ``pdejepa data generate`` runs by default)."""
    return generate(preset("tiny"), tmp_path_factory.mktemp("tiny-corpus") / "tiny.h5", progress=False, threads=1)


@pytest.fixture(scope="session")
def tiny_transport_corpus(tmp_path_factory):
    """The transport PDE's ``tiny`` corpus preset (14 trajectories), generated once per test
    session, on one thread."""
    return generate(preset("tiny", "transport1d"), tmp_path_factory.mktemp("tiny-transport-corpus") / "tiny.h5",
                    progress=False, threads=1)


@pytest.fixture(scope="session")
def _tiny_run(tiny_corpus, tmp_path_factory):
    """The shared tiny run: its best checkpoint with a KE probe, and a copy of that checkpoint
    taken before the probe was fitted."""
    from pdejepa.cli import main

    run = tmp_path_factory.mktemp("tiny-run") / "run"
    assert main(["train", "--preset", "tiny", "--data", str(tiny_corpus), "--out", str(run), "--no-progress",
                 "--threads", "1", "--set", "steps=2", "continuation_steps=0", "warmup_steps=1", "log_every=1",
                 "val_every=2"]) == 0
    unprobed = tmp_path_factory.mktemp("tiny-unprobed") / "best"
    shutil.copytree(run / "best", unprobed)
    assert main(["probe", "fit", "--checkpoint", str(run / "best"), "--data", str(tiny_corpus)]) == 0
    return run / "best", unprobed


@pytest.fixture(scope="session")
def tiny_checkpoint(_tiny_run):
    """A tiny world model trained 2 steps (its run's best checkpoint) with a KE probe, made
    through the real command line."""
    return _tiny_run[0]


@pytest.fixture(scope="session")
def tiny_unprobed_checkpoint(_tiny_run):
    """``tiny_checkpoint`` as it was before its KE probe was fitted (shared: a test that fits a
    probe into it, or changes it otherwise, works on its own copy, ``shutil.copytree``)."""
    return _tiny_run[1]
