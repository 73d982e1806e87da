"""What decides a corpus's bits besides its config: the arithmetic of the generating process.

The simulator's pressure map (``envs.ns2d.pressure_map``, binary powers of a 441x441 matrix) is
built with NumPy matrix products, whose last bits depend on the BLAS build, the CPU's kernel
and the number of BLAS threads (``OMP_NUM_THREADS`` / ``OPENBLAS_NUM_THREADS``, by default
one per core). Measured here: maps built on 1 and on 2 OpenBLAS threads differ in 159,354 of
353,682 entries (by at most 1.7e-18), and so do 87 of the 2.47 M values of a ``tiny`` corpus.
Torch's float64 products in the solver step (MKL) depend on its intra-op thread count for
batches of one or two rows; the only such batch, the targets' rollouts (near-target initial
fields are drawn from the linear one), runs on one thread whatever ``--threads`` says, and the
thread count is kept in the fingerprint as a precaution. The simulator must not
change, so instead of pinning the arithmetic the generator records it: :func:`fingerprint`
goes into every file, and a partial file is only continued by a process whose fingerprint is
the same, which keeps one file from mixing two arithmetics.
"""

from __future__ import annotations

import hashlib
import os

import numpy as np
import torch

from pdejepa.envs.ns2d import NSConfig, pressure_map

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def fingerprint(ns: NSConfig) -> dict[str, str | int]:
    """What must be equal for two processes to compute the same corpus bit for bit: the
    pressure map's SHA-256 (the BLAS build, CPU kernel and BLAS threads, as they acted), the
    NumPy and torch versions, and torch's intra-op thread count (call it under the threads
    the simulation runs with)."""
    h = hashlib.sha256()
    for a in pressure_map(ns):
        h.update(np.ascontiguousarray(a).tobytes())
    return {"pressure_map_sha256": h.hexdigest(), "numpy": np.__version__, "torch": torch.__version__,
            "torch_threads": torch.get_num_threads()}


def settings() -> dict[str, str | int | None]:
    """The thread settings that usually explain a different fingerprint (recorded, never
    compared): the thread variables as set, and the CPUs this process may run on."""
    return {**{v: os.environ.get(v) for v in THREAD_VARIABLES}, "cpus": len(os.sched_getaffinity(0))}


def differences(stored: dict, here: dict) -> list[str]:
    """The fingerprint entries in which ``stored`` and ``here`` differ, in words."""
    return [f"{k} {stored.get(k)!r} in the file, {here[k]!r} here" for k in here if stored.get(k) != here[k]]
