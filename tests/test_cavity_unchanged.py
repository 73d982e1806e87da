"""The cavity's pipeline against values recorded before the problem interface existed
(commit a3f9ad6): short closed-loop latent-MPPI episodes with the committed ``cpu``
checkpoint, an open-loop rollout, the targets and the ``tiny`` corpus. A refactor for the
cavity must move none of them.

Recorded with ``python tests/test_cavity_unchanged.py`` (it rewrites the JSON; do that only
on purpose, and say why in the commit). Float equality is exact where the CPU's torch kernel
family (``torch.backends.cpu.get_cpu_capability()``) is the recording machine's; on another
family fp32 kernels may round differently, and the comparison is to 1e-5.
"""

import dataclasses
import hashlib
import json
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from pdejepa.data.config import preset
from pdejepa.data.generate import generate
from pdejepa.envs.initial_conditions import gym_initial_conditions
from pdejepa.envs.ns2d import rollout
from pdejepa.envs.targets import load_target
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


def measure() -> dict:
    torch.set_num_threads(1)
    f0, p0 = gym_initial_conditions([3])
    fields = rollout(f0, np.full((1, 20), 2.5), p0)
    out = {"cpu_capability": torch.backends.cpu.get_cpu_capability(),
           "latent-tracking": closed_loop_actions("latent-tracking"),
           "ke-tracking": closed_loop_actions("ke-tracking"),
           "rollout_last_frame_sum": float(fields[0, -1].sum()),
           "rollout_sha": hashlib.sha256(np.ascontiguousarray(fields).tobytes()).hexdigest()}
    for name in ("linear", "A", "B", "C", "random:100"):
        t = load_target(name)
        out[f"target_{name}_sha"] = hashlib.sha256(t.fields.tobytes() + t.actions.tobytes()).hexdigest()
    return out


def corpus_sha(path) -> str:
    with h5py.File(path, "r") as f:
        return hashlib.sha256(f["fields"][()].tobytes() + f["actions"][()].tobytes()).hexdigest()


@pytest.fixture(scope="module")
def recorded():
    return json.loads(RECORD.read_text())


@pytest.fixture(scope="module")
def measured():
    return measure()


def same_kernels(recorded) -> bool:
    return torch.backends.cpu.get_cpu_capability() == recorded["cpu_capability"]


@pytest.mark.parametrize("controller", ["latent-tracking", "ke-tracking"])
def test_closed_loop_actions_are_the_recorded_ones(recorded, measured, controller):
    got, want = np.array(measured[controller]), np.array(recorded[controller])
    assert got.shape == want.shape == (2 * N_STEPS,)
    if same_kernels(recorded):
        assert got.tolist() == want.tolist()
    else:
        np.testing.assert_allclose(got, want, atol=1e-5)


def test_simulator_and_targets_are_the_recorded_ones(recorded, measured):
    for key in [k for k in recorded if k.startswith("target_")] + ["rollout_sha"]:
        assert measured[key] == recorded[key], key


def test_tiny_corpus_is_the_recorded_one(recorded, tiny_corpus):
    assert corpus_sha(tiny_corpus) == recorded["tiny_corpus_sha"]


if __name__ == "__main__":
    import tempfile

    values = measure()
    with tempfile.TemporaryDirectory() as d:
        values["tiny_corpus_sha"] = corpus_sha(generate(preset("tiny"), Path(d) / "tiny.h5", progress=False, threads=1))
    RECORD.write_text(json.dumps(values, indent=1) + "\n")
    sys.exit(0)
