"""What decides a corpus's bits besides its config: the arithmetic of the generating process.

A simulator built from matrix products (the cavity's pressure map, the transport PDE's affine
step maps) carries last bits that depend on the BLAS build, the CPU's kernel and the number of
BLAS threads. The simulator must not change, so instead of pinning the arithmetic the generator
records it: the plant's ``numerics()`` fingerprint goes into every file, and a partial file is
only continued by a process whose fingerprint is the same, which keeps one file from mixing two
arithmetics. This module holds what every problem shares: the thread settings recorded beside the
fingerprint, and the comparison.
"""

from __future__ import annotations

import os


THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def settings() -> dict[str, str | int | None]:
    """The thread settings that usually explain a different fingerprint (recorded, never
    compared): the thread variables as set, and the CPUs this process may run on."""
    return {**{v: os.environ.get(v) for v in THREAD_VARIABLES}, "cpus": len(os.sched_getaffinity(0))}


def differences(stored: dict, here: dict) -> list[str]:
    """The fingerprint entries in which ``stored`` and ``here`` differ, in words."""
    return [f"{k} {stored.get(k)!r} in the file, {here[k]!r} here" for k in here if stored.get(k) != here[k]]
