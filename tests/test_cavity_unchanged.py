"""The cavity's pipeline against values recorded before the problem interface existed
(commit a3f9ad6): short closed-loop latent-MPPI episodes with the committed ``cpu``
checkpoint, an open-loop rollout, the targets and the ``tiny`` corpus. A refactor for the
cavity must move none of them.

Recorded with ``python tests/test_cavity_unchanged.py`` run on a checkout of a3f9ad6 (it
rewrites the JSON; do that only on purpose, and say why in the commit). Equality is exact
(bit for bit, by SHA-256) where this machine's arithmetic is the recording machine's (an Intel
Xeon): the same CPU vendor (the math libraries dispatch on it: a 2-core AMD EPYC with AVX-512
kernels moves a3f9ad6's own actions by up to 8e-5), the same torch CPU kernel family
(``torch.backends.cpu.get_cpu_capability()``) and the same pressure map (whose last bits depend
on the BLAS build and its thread count, ``data/numerics.py``). Elsewhere the values are compared
to within what a different rounding can move them.
"""

import dataclasses
import hashlib
import json
import platform
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from pdejepa.data.config import preset
from pdejepa.data.generate import generate
from pdejepa.problems.ns2d.initial_conditions import gym_initial_conditions
from pdejepa.problems.ns2d.solver import pressure_map, rollout
from pdejepa.problems.ns2d.targets import load_target
from pdejepa.eval.quickstart import DEFAULT_CHECKPOINT
from pdejepa.eval.registry import build_controller
from pdejepa.eval.runner import run_episodes
from pdejepa.plan.mppi import MPPIConfig

RECORD = Path(__file__).parent / "recorded" / "cavity_before_problems.json"
N_STEPS = 16  # native steps of the short closed-loop episodes (8 control steps)


def short_target(name="linear"):
    t = load_target(name)
    return dataclasses.replace(t, actions=t.actions[:N_STEPS], fields=t.fields[:N_STEPS + 1])


def closed_loop_actions(controller: str) -> list[float]:
    ctrl = build_controller(controller, str(DEFAULT_CHECKPOINT), seed=0, precision="fp32",
                            mppi=MPPIConfig(n_samples=64))
    return run_episodes(ctrl, short_target(), [0, 1]).actions.ravel().tolist()


def sha(*arrays) -> str:
    return hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)).hexdigest()


def summary(a) -> list[float]:
    """Sum and sum of squares: what is compared where the arithmetic differs."""
    a = np.asarray(a, dtype=np.float64)
    return [float(a.sum()), float(np.square(a).sum())]


def cpu_vendor() -> str:
    """The CPU's vendor id (GenuineIntel, AuthenticAMD) where /proc/cpuinfo has one."""
    cpuinfo = Path("/proc/cpuinfo")
    lines = cpuinfo.read_text().splitlines() if cpuinfo.is_file() else []
    return next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("vendor_id")), platform.processor())


def measure() -> dict:
    torch.set_num_threads(1)
    f0, p0 = gym_initial_conditions([3])
    fields = rollout(f0, np.full((1, 20), 2.5), p0)
    out = {"cpu_vendor": cpu_vendor(), "cpu_capability": torch.backends.cpu.get_cpu_capability(),
           "pressure_map_sha": sha(*pressure_map()),
           "latent-tracking": closed_loop_actions("latent-tracking"),
           "ke-tracking": closed_loop_actions("ke-tracking"),
           "rollout_sha": sha(fields), "rollout_summary": summary(fields)}
    for name in ("linear", "A", "B", "C", "random:100"):
        t = load_target(name)
        out[f"target_{name}_sha"], out[f"target_{name}_summary"] = sha(t.fields, t.actions), summary(t.fields)
    return out


def corpus(path) -> tuple[str, list[float]]:
    with h5py.File(path, "r") as f:
        fields, actions = f["fields"][()], f["actions"][()]
    return sha(fields, actions), summary(fields) + summary(actions)


@pytest.fixture(scope="module")
def recorded():
    return json.loads(RECORD.read_text())


@pytest.fixture(scope="module")
def measured():
    return measure()


def same_arithmetic(recorded, measured) -> bool:
    return all(measured[k] == recorded[k] for k in ("cpu_vendor", "cpu_capability", "pressure_map_sha"))


@pytest.mark.parametrize("controller", ["latent-tracking", "ke-tracking"])
def test_closed_loop_actions_are_the_recorded_ones(recorded, measured, controller):
    got, want = np.array(measured[controller]), np.array(recorded[controller])
    assert got.shape == want.shape == (2 * N_STEPS,)
    if same_arithmetic(recorded, measured):
        assert got.tolist() == want.tolist()
    else:  # MPPI carries a rounding difference into its next plans: on an AMD EPYC the KE planner's
        # actions moved by up to 1.6e-4 (AVX2 kernels) and 8.1e-5 (AVX-512) of a 0-4 box at the recording's commit too
        np.testing.assert_allclose(got, want, atol=1e-3)


def test_simulator_and_targets_are_the_recorded_ones(recorded, measured):
    names = [k[:-len("_sha")] for k in recorded if k.endswith("_sha") and k not in ("pressure_map_sha", "tiny_corpus_sha")]
    assert len(names) == 6
    for name in names:
        if same_arithmetic(recorded, measured):
            assert measured[f"{name}_sha"] == recorded[f"{name}_sha"], name
        else:
            np.testing.assert_allclose(measured[f"{name}_summary"], recorded[f"{name}_summary"], rtol=1e-10)


def test_tiny_corpus_is_the_recorded_one(recorded, measured, tiny_corpus):
    digest, values = corpus(tiny_corpus)
    if same_arithmetic(recorded, measured):
        assert digest == recorded["tiny_corpus_sha"]
    else:
        np.testing.assert_allclose(values, recorded["tiny_corpus_summary"], rtol=1e-6)


if __name__ == "__main__":
    import tempfile

    values = measure()
    with tempfile.TemporaryDirectory() as d:
        values["tiny_corpus_sha"], values["tiny_corpus_summary"] = corpus(
            generate(preset("tiny"), Path(d) / "tiny.h5", progress=False, threads=1))
    RECORD.write_text(json.dumps(values, indent=1) + "\n")
    sys.exit(0)
