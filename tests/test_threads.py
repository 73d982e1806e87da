"""Thread settings: an explicit request wins, then OMP_NUM_THREADS, then the idle cores; the
command line sets a passive OpenMP wait before torch loads."""

import os
import subprocess
import sys

import pytest

from pdejepa import threads

FREE_CORES = threads.free_cores  # the real one (conftest.py stands in for it during each test)


def test_requested_then_environment_then_idle_cores(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    assert threads.choose_threads(2) == 2 and threads.choose_threads() == 3
    monkeypatch.setenv("OMP_NUM_THREADS", "many")
    with pytest.raises(ValueError, match="OMP_NUM_THREADS must be a positive integer"):
        threads.choose_threads()
    for bad in (0, -1):
        with pytest.raises(ValueError, match="--threads must be >= 1"):
            threads.choose_threads(bad)
    monkeypatch.delenv("OMP_NUM_THREADS")
    monkeypatch.setattr(threads, "free_cores", lambda: 1)
    assert threads.choose_threads() == 1


def test_idle_cores_from_two_cpu_samples(monkeypatch):
    """(idle, total) jiffies before and after the sample: half the time idle on 2 CPUs is one core."""
    monkeypatch.setattr(threads, "free_cores", FREE_CORES)
    monkeypatch.setattr(threads.time, "sleep", lambda s: None)
    monkeypatch.setattr(threads.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: {0, 1})
    for (before, after), expected in ((((100, 1000), (200, 1200)), 1),   # 100 of 200 jiffies idle
                                      (((100, 1000), (300, 1200)), 2),   # all idle
                                      (((100, 1000), (100, 1200)), 1)):  # none idle: still one thread
        samples = iter((before, after))
        monkeypatch.setattr(threads, "_cpu_times", lambda: next(samples))
        assert threads.free_cores() == expected


def test_the_command_line_sets_a_passive_wait_before_torch_loads():
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    code = ("import sys, pdejepa.cli, os; assert 'torch' not in sys.modules; "
            "print(os.environ['OMP_WAIT_POLICY'])")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "PASSIVE"
    out = subprocess.run([sys.executable, "-c", code], env={**env, "OMP_WAIT_POLICY": "ACTIVE"},
                         capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "ACTIVE"  # the user's setting wins


def test_fastest_picks_the_thread_count_whose_call_is_quickest_and_restores_the_setting():
    import time

    import torch

    before = torch.get_num_threads()
    seen = []

    def call(slow_on):  # e.g. a one-episode planning step, slow on two threads under a passive wait
        seen.append(torch.get_num_threads())
        time.sleep(0.02 if torch.get_num_threads() == slow_on else 0.002)

    assert threads.fastest(lambda: call(2), [2, 1]) == 1
    assert seen == [1] * 4 + [2] * 4  # fewest threads first; one warm-up and three timed calls each
    assert torch.get_num_threads() == before
    assert threads.fastest(lambda: call(1), [2, 1]) == 2  # a large batch: more threads win
    seen.clear()
    assert threads.fastest(lambda: call(0), [1, 2]) == 1  # a tie goes to fewer threads
    seen.clear()
    assert threads.fastest(lambda: call(0), [1, 1]) == 1 and seen == [1] * 4  # a count is timed once

    def long_call(slow_on):  # e.g. fifty episodes batched: one warm-up, then one timed call a count
        seen.append(torch.get_num_threads())
        time.sleep(0.06 if torch.get_num_threads() == slow_on else 0.03)

    seen.clear()
    assert threads.fastest(lambda: long_call(1), [1, 2], long=0.02) == 2 and seen == [1, 1, 2]
    seen.clear()
    assert threads.fastest(lambda: long_call(2), [1, 2], long=0.02) == 1 and seen == [1, 1, 2]
    assert torch.get_num_threads() == before
