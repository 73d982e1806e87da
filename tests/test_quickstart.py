"""The main job end to end with a tiny checkpoint: fit its KE probe, run the quickstart table on
two seeds; every row's numbers against an independent re-simulation of its recorded actions,
and the latent planners against what a planner that ignored its cost would score. The command
line runs in this process (benchmarks/busy_machine.py, in test_benchmarks.py, runs the tiny
quickstart as whole processes)."""

import json
import shutil

import numpy as np
import pytest

from pdejepa import metrics
from pdejepa.cli import main
from pdejepa.problem import PROBLEMS
from pdejepa.problems.ns2d.initial_conditions import gym_initial_conditions
from pdejepa.problems.ns2d.solver import rollout
from pdejepa.problems.ns2d.targets import named_target
from pdejepa.problems.ns2d import reward as ns2d_reward
from pdejepa.reproduce.resimulate import resimulate

# Recorded once (this test's own steps on the conftest tiny checkpoint, fp32, one thread): per
# seed 0, 1 of each latent row, (reward, late field RMSE, late KE RMSE). With this 2-step model
# the latent-L2 planner drives the lid to about 3.6 and ends worse than constant 2.5 in the
# field, so its values are what pins it down. A planner that ignored its cost (a zero cost:
# uniform weights) wanders about its nominal 2.0 and scores (-10.91, 0.115, 0.090) and
# (-13.74, 0.144, 0.113) here; 1 % is far wider than another CPU's rounding moves these, and
# far narrower than that gap.
RECORDED = {
    "latent-tracking": [[-30.680674, 0.22914244, 0.25468931], [-31.231919, 0.23008382, 0.25620783]],
    "ke-tracking": [[-15.604016, 0.0057006921, 0.0040264064], [-15.641810, 0.0063932860, 0.0046919599]],
}


def _ke(fields):
    """The cavity's kinetic energy per frame, plainly: sum(u^2 + v^2) / (2 * 21 * 21)."""
    return (np.asarray(fields) ** 2).sum(axis=(-3, -2, -1)) / (2 * 21 * 21)


def test_quickstart_with_a_tiny_checkpoint(tmp_path, tiny_corpus, tiny_unprobed_checkpoint, monkeypatch, capsys):
    run = tmp_path / "ckpt"
    shutil.copytree(tiny_unprobed_checkpoint, run)  # the probe is fitted into it below
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # probe fit and quickstart on one thread, as RECORDED ran
    qs = ["quickstart", "--checkpoint", str(run), "--seeds", "0-1", "--out", str(tmp_path / "qs"),
          "--precision", "fp32", "--solver", "mppi"]  # fp32: the same planner arithmetic on every CPU (auto is bf16
    # on AMX); the paper's sampler, as RECORDED ran
    assert main(qs) == 2 and "probe" in capsys.readouterr().err  # no probe fitted yet: a clear error
    assert not (tmp_path / "qs").exists()
    assert main(["probe", "fit", "--checkpoint", str(run), "--data", str(tiny_corpus)]) == 0
    assert main(qs) == 0, capsys.readouterr().err
    rows = json.loads((tmp_path / "qs" / "table.json").read_text())
    assert [r["controller"] for r in rows] == ["target replay (oracle)", "constant 2.5",
                                               "latent-L2 MPPI (1, 0)", "KE-probe MPPI (100, 0.05)"]
    assert [r["precision"] for r in rows] == [None, None, "fp32", "fp32"]
    # the open-loop rows against an independent rollout of the same schedules
    t = named_target("linear")
    f0, p0 = gym_initial_conditions([0, 1])
    for row, acts in ((rows[0], np.tile(t.actions, (2, 1))), (rows[1], np.full((2, 199), 2.5))):
        ref = ns2d_reward.native_reward(rollout(f0, acts, p0), t.fields, acts).mean()
        assert row["reward"] == pytest.approx(ref, abs=1e-9)
    # every row's reward, late field RMSE and late KE RMSE are those of its recorded actions
    # played again through the simulator from the same initial states
    late_ke = {}
    for row, name in zip(rows, ("replay", "constant-2.5", "latent-tracking", "ke-tracking")):
        res = json.loads((tmp_path / "qs" / name / "results.json").read_text())
        assert [e["seed"] for e in res["episodes"]] == [0, 1] and res["controller"] == name
        ep = resimulate(res)
        late_field = metrics.late_field_rmse(ep.fields, t.fields)
        late_ke[name] = np.sqrt(np.mean((_ke(ep.fields)[:, 150:] - _ke(t.fields)[150:]) ** 2, axis=-1))
        np.testing.assert_allclose([e["native_reward"] for e in res["episodes"]], ep.returns, rtol=1e-9)
        np.testing.assert_allclose([e["late_field_rmse"] for e in res["episodes"]], late_field, rtol=1e-9)
        np.testing.assert_allclose([e["late_ke_rmse"] for e in res["episodes"]], late_ke[name], rtol=1e-9)
        assert row["reward"] == pytest.approx(ep.returns.mean(), rel=1e-9)
        assert row["late_field_rmse"] == pytest.approx(late_field.mean(), rel=1e-9)
        if name in RECORDED:  # the latent rows
            np.testing.assert_allclose(np.stack([ep.returns, late_field, late_ke[name]], 1), RECORDED[name],
                                       rtol=1e-2, err_msg=name)
    # the KE planner tracks the target's KE: in every episode far closer than constant 2.5 does
    # (0.025 here; a planner that ignored its cost, 0.09 to 0.11), the oracle closer still
    assert (late_ke["ke-tracking"] < 0.3 * late_ke["constant-2.5"]).all(), late_ke
    assert (late_ke["replay"] < late_ke["ke-tracking"]).all(), late_ke
    for name in ("replay", "ke-tracking"):
        assert (tmp_path / "qs" / name / "results.json").is_file()
        assert (tmp_path / "qs" / name / "kinetic_energy.png").stat().st_size > 0
    # a second quickstart into DIR while one runs there is refused before it replaces any row
    from pdejepa.files import exclusive

    before = {p: p.stat().st_mtime_ns for p in (tmp_path / "qs").rglob("*.json")}
    with exclusive(tmp_path / "qs", "quickstart output"):
        assert main(qs) == 2 and "is in use by process" in capsys.readouterr().err
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "qs").rglob("*.json")} == before


def test_transport_quickstart_with_the_committed_models(tmp_path, monkeypatch):
    """The transport table on two seeds: every row runs, backstepping's is the batched rollout's,
    every row's reward is that of its recorded actions played again, and the decoded-profile
    planner holds the state far better than the zero action (a planner that ignored its cost
    would play about its nominal zero). A run stopped after its first row leaves that row and an
    empty table, and the next run into its folder replaces them."""
    from pdejepa.eval import quickstart
    from pdejepa.problems.transport1d import solver as tp

    command = ["quickstart", "--problem", "transport1d", "--seeds", "0-1", "--out", str(tmp_path / "qs")]
    real, calls = quickstart.run_evaluation, []

    def stopped_at_the_second_row(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(quickstart, "run_evaluation", stopped_at_the_second_row)
    assert main(command) == 130
    assert json.loads((tmp_path / "qs" / "table.json").read_text()) == []
    assert [p.name for p in (tmp_path / "qs").iterdir() if p.is_dir()] == ["backstepping"]
    monkeypatch.setattr(quickstart, "run_evaluation", real)
    assert main(command) == 0
    rows = json.loads((tmp_path / "qs" / "table.json").read_text())
    assert [r["controller"] for r in rows] == ["backstepping (full model)", "zero action", "JEPA decoded-profile MPPI",
                                               "JEPA latent MPPI (zero goal)", "PPO (stable-baselines3)", "SAC (stable-baselines3)"]
    ref = tp.rollout(tp.gym_initial_states([0, 1]), tp.backstepping_policy())
    assert rows[0]["reward"] == pytest.approx(ref.returns.mean(), rel=1e-12)
    assert rows[0]["reference_reward"] == 243.06
    assert all(np.isfinite(r["reward"]) for r in rows)
    returns = {}
    for row, name in zip(rows, ("backstepping", "constant-0", "stabilise-field", "stabilise-latent", "ppo", "sac")):
        res = json.loads((tmp_path / "qs" / name / "results.json").read_text())
        assert res["problem"] == "transport1d" and [e["seed"] for e in res["episodes"]] == [0, 1]
        returns[name] = resimulate(res).returns
        np.testing.assert_allclose([e["native_reward"] for e in res["episodes"]], returns[name], rtol=1e-9)
        assert row["reward"] == pytest.approx(returns[name].mean(), rel=1e-9)
    # per episode 205.7, 215.8 against the zero action's -255.4, -204.4 here (backstepping 247.9 on
    # 0..49); measured in fp32 (auto's choice but on AMX-BF16 CPUs)
    if rows[2]["precision"] == "fp32":
        assert (returns["stabilise-field"] > returns["constant-0"] + 300).all(), returns


def test_reaction_diffusion_quickstart_with_the_committed_models(tmp_path):
    """The reaction-diffusion table on two seeds: backstepping's row is the batched rollout's,
    every row's reward is that of its recorded actions played again, and the JEPA rows, planned
    with their tuned points, end far nearer zero than the zero action (which grows)."""
    from pdejepa.problems.reaction_diffusion1d import backstepping as rb
    from pdejepa.problems.reaction_diffusion1d import solver as rs

    assert main(["quickstart", "--problem", "reaction_diffusion1d", "--seeds", "0-1", "--out", str(tmp_path / "qs")]) == 0
    rows = json.loads((tmp_path / "qs" / "table.json").read_text())
    names = [r.controller for r in PROBLEMS["reaction_diffusion1d"].quickstart.rows]
    ref = rs.rollout(rs.gym_initial_states([0, 1]), rb.backstepping_policy())
    assert rows[0]["reward"] == pytest.approx(ref.returns.mean(), rel=1e-12)
    final = {}
    for row, name in zip(rows, names, strict=True):
        res = json.loads((tmp_path / "qs" / name / "results.json").read_text())
        assert res["problem"] == "reaction_diffusion1d" and [e["seed"] for e in res["episodes"]] == [0, 1]
        returns = resimulate(res).returns
        np.testing.assert_allclose([e["native_reward"] for e in res["episodes"]], returns, rtol=1e-9)
        assert row["reward"] == pytest.approx(returns.mean(), rel=1e-9)
        final[name] = np.array([e["final_rd-l2"] for e in res["episodes"]])
    for name in ("stabilise-latent", "stabilise-field"):
        assert (final[name] < final["constant-0"] / 10).all(), final
