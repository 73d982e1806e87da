"""The main job end to end with a tiny checkpoint: train a few steps, fit its KE probe, run
the quickstart table on two seeds."""

import json
import subprocess
import sys

import numpy as np
import pytest

from pdejepa.data.config import preset
from pdejepa.data.generate import generate
from pdejepa.problems.ns2d.initial_conditions import gym_initial_conditions
from pdejepa.problems.ns2d.solver import rollout
from pdejepa.problems.ns2d.targets import named_target
from pdejepa.train.config import TRAIN_PRESETS
from pdejepa.train.loop import train
from pdejepa.problems.ns2d import reward as ns2d_reward


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "pdejepa.cli", *args], capture_output=True, text=True)


def test_quickstart_with_a_tiny_checkpoint(tmp_path):
    data = generate(preset("tiny"), tmp_path / "tiny.h5", progress=False)
    run = train(TRAIN_PRESETS["tiny"], tmp_path / "run", data, progress=False)
    out = _cli("quickstart", "--checkpoint", str(run), "--seeds", "0-1", "--out", str(tmp_path / "qs"))
    assert out.returncode == 2 and "probe" in out.stderr  # no probe fitted yet: a clear error
    fit = _cli("probe", "fit", "--checkpoint", str(run), "--data", str(data))
    assert fit.returncode == 0, fit.stderr
    out = _cli("quickstart", "--checkpoint", str(run), "--seeds", "0-1", "--out", str(tmp_path / "qs"))
    assert out.returncode == 0, out.stderr
    rows = json.loads((tmp_path / "qs" / "table.json").read_text())
    assert [r["controller"] for r in rows] == ["target replay (oracle)", "constant 2.5",
                                               "latent-L2 MPPI (1, 0)", "KE-probe MPPI (100, 0.05)"]
    # the open-loop rows against an independent rollout of the same schedules
    t = named_target("linear")
    f0, p0 = gym_initial_conditions([0, 1])
    for row, acts in ((rows[0], np.tile(t.actions, (2, 1))), (rows[1], np.full((2, 199), 2.5))):
        ref = ns2d_reward.native_reward(rollout(f0, acts, p0), t.fields, acts).mean()
        assert row["reward"] == pytest.approx(ref, abs=1e-9)
    for row in rows[2:]:
        assert np.isfinite(row["reward"]) and row["late_field_rmse"] > 0
    for name in ("replay", "ke-tracking"):
        assert (tmp_path / "qs" / name / "results.json").is_file()
        assert (tmp_path / "qs" / name / "kinetic_energy.png").stat().st_size > 0


def test_transport_quickstart_with_the_committed_models(tmp_path):
    """The transport table on two seeds: every row runs, backstepping's is the batched rollout's."""
    from pdejepa.problems.transport1d import solver as tp

    out = _cli("quickstart", "--problem", "transport1d", "--seeds", "0-1", "--out", str(tmp_path / "qs"))
    assert out.returncode == 0, out.stderr
    rows = json.loads((tmp_path / "qs" / "table.json").read_text())
    assert [r["controller"] for r in rows] == ["backstepping (full model)", "zero action", "JEPA decoded-profile MPPI",
                                               "JEPA latent MPPI (zero goal)", "PPO (stable-baselines3)", "SAC (stable-baselines3)"]
    ref = tp.rollout(tp.gym_initial_states([0, 1]), tp.backstepping_policy())
    assert rows[0]["reward"] == pytest.approx(ref.returns.mean(), rel=1e-12)
    assert rows[0]["reference_reward"] == 243.06
    assert all(np.isfinite(r["reward"]) for r in rows)
