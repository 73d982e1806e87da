"""Fixtures shared by the test modules (never imported from one test module into another)."""

import pytest
import torch

from pdejepa.data.config import preset
from pdejepa.data.generate import generate


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread: on a shared 2-core machine, two threads spin against other jobs."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def tiny_corpus(tmp_path_factory):
    """The ``tiny`` corpus preset (14 trajectories), generated once per test session (on one
    thread, as ``pdejepa data generate`` runs by default)."""
    return generate(preset("tiny"), tmp_path_factory.mktemp("tiny-corpus") / "tiny.h5", progress=False, threads=1)


@pytest.fixture(scope="session")
def tiny_checkpoint(tiny_corpus, tmp_path_factory):
    """A tiny world model trained 2 steps (its run's best checkpoint) with a KE probe, made
    through the real command line."""
    from pdejepa.cli import main

    run = tmp_path_factory.mktemp("tiny-run") / "run"
    assert main(["train", "--preset", "tiny", "--data", str(tiny_corpus), "--out", str(run), "--no-progress",
                 "--threads", "1", "--set", "steps=2", "continuation_steps=0", "warmup_steps=1", "log_every=1",
                 "val_every=2"]) == 0
    assert main(["probe", "fit", "--checkpoint", str(run / "best"), "--data", str(tiny_corpus)]) == 0
    return run / "best"
