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
