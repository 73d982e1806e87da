"""CPU thread settings that degrade gracefully when the machine is doing something else.

torch's OpenMP threads spin-wait for work by default; with another process busy on one of two
cores, a spinning thread takes the core the work needs and commands ran 10-26x slower. The
command line therefore sets a passive wait policy before torch loads (idle threads sleep) and
runs as many threads as there are idle cores, measured at start-up. Both stay overridable:
``OMP_WAIT_POLICY`` and ``OMP_NUM_THREADS`` in the environment win, as does a command's
``--threads``.
"""

from __future__ import annotations

import contextlib
import os
import time

from pdejepa.limits import max_threads

PASSIVE = {"OMP_WAIT_POLICY": "PASSIVE"}


def set_passive_wait() -> None:
    """Idle OpenMP threads sleep instead of spinning (takes effect only before torch loads)."""
    for key, value in PASSIVE.items():
        os.environ.setdefault(key, value)


def _cpu_times() -> tuple[int, int] | None:
    """(idle, total) jiffies of all CPUs from /proc/stat (None where there is none)."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return fields[3] + fields[4], sum(fields[:8])  # idle + iowait; user..steal


def free_cores(sample_seconds: float = 0.2) -> int:
    """Cores of this process's CPU set that were idle over a short sample (at least 1)."""
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    first = _cpu_times()
    if first is None:
        return n
    time.sleep(sample_seconds)
    second = _cpu_times()
    idle, total = second[0] - first[0], second[1] - first[1]
    if total <= 0:
        return n
    online = os.cpu_count() or n
    return max(1, min(n, round(online * idle / total)))


def choose_threads(requested: int | None = None) -> int:
    """Threads for this command: ``requested`` if given, else OMP_NUM_THREADS if set, else the
    idle cores."""
    if requested is not None:
        if requested < 1:
            raise ValueError(f"--threads must be >= 1, got {requested}")
        if requested > max_threads():
            raise ValueError(f"--threads must be <= {max_threads()} (four per core of this machine), got {requested}")
        return requested
    env = os.environ.get("OMP_NUM_THREADS", "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise ValueError(f"OMP_NUM_THREADS must be a positive integer, got {env!r}") from None
    return free_cores()


@contextlib.contextmanager
def torch_threads(n: int | None):
    """Run the block with ``n`` torch intra-op threads (``None``: leave torch's setting)."""
    import torch

    before = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def apply(requested: int | None = None) -> int:
    """Set torch's intra-op threads (see :func:`choose_threads`) and return the number."""
    import torch

    n = choose_threads(requested)
    torch.set_num_threads(n)
    return n


def fastest(call, counts: list[int], repeats: int = 3, margin: float = 0.1, long: float = 0.2) -> int:
    """The thread count in ``counts`` under which ``call()`` runs fastest (best of ``repeats``
    timed calls after one warm-up each); a larger count must beat a smaller one by ``margin``
    (a near-tie goes to fewer threads: a timing at start-up is noisy, and a wrong larger count
    costs more than a wrong smaller one here). Small GEMMs and elementwise ops (a one-episode
    planning step: 512 candidate rows) wait on thread wake-ups under a passive wait policy and
    ran 1.6x slower on two threads than on one here; large batches gain from every core.
    Measured, not assumed: machines differ. A warm-up longer than ``long`` seconds (a batch of
    many episodes) makes one timed call per count enough, after that one warm-up alone: beside
    such a call the timing's noise is small, and every call of the trial is planning time."""
    best, best_time, warm_up = None, float("inf"), None

    def timed() -> float:
        tic = time.perf_counter()
        call()
        return time.perf_counter() - tic

    for n in sorted(set(counts)):
        with torch_threads(n):
            if warm_up is None or warm_up <= long:
                warm_up = timed()
            elapsed = min(timed() for _ in range(1 if warm_up > long else repeats))
        if best is None or elapsed < (1 - margin) * best_time:
            best, best_time = n, elapsed
    return best
