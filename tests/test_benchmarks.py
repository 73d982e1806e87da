"""Every benchmark script runs for a few iterations, so none of them can rot unnoticed (the
numbers they print are measured by running them in full; nothing here is timed). Each runs on
the smallest arguments it takes (one repeat, the tiny checkpoint where it takes one), and what
it reports is checked against what it was asked for and against values computed here
independently of it."""

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
QUICKSTARTS = ("quiet, pdejepa settings", "busy, pdejepa settings", "quiet, torch defaults", "busy, torch defaults")


def run(script, *args, env=None):
    """The script's output, run on one thread (``env``: in this environment instead)."""
    out = subprocess.run([sys.executable, str(BENCH / script), *args], capture_output=True, text=True,
                         timeout=600, env=env or {**os.environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr
    return out.stdout


def _positive(x):
    return isinstance(x, float) and np.isfinite(x) and x > 0


def test_plan_latency(tiny_checkpoint):
    """The committed checkpoint's latency is what the script reports when run in full; here the
    tiny one's (the arithmetic differs in size only; the committed checkpoint's planning is
    exercised in test_eval_latent.py)."""
    from pdejepa.eval.latent import cpu_has_amx_bf16, resolve_precision
    from pdejepa.plan.mppi import MPPIConfig
    from pdejepa.plan.operating_point import operating_points

    cfg = MPPIConfig()
    compare = ("--compare", "samples=16,noise_beta=2.0,elites=2,refine_steps=1,refine=newton,goal_window=true")
    for extra, point, cost in ((compare, "ke-reward", operating_points("ns2d")["ke-reward"].cost),
                               (("--cost", "reward + field-ke:1", "--floor", "--precisions", "fp32"), None,
                                "reward + field-ke:1")):  # (--cost plans a point of its own: it was labelled ke-reward)
        res = json.loads(run("plan_latency.py", "--repeats", "1", "--episodes", "2", "--checkpoint",
                             str(tiny_checkpoint), *extra))
        assert res["model"] == str(tiny_checkpoint) and res["threads"] == 1  # OMP_NUM_THREADS=1
        assert (res["point"], res["cost"]) == (point, cost)
        assert (res["candidates"], res["horizon"], res["iterations"]) == (cfg.n_samples, cfg.horizon, cfg.iterations)
        floor = "--floor" in extra
        precisions = ("fp32",) if "--precisions" in extra else ("fp32", "bf16")
        assert tuple(k for k in ("fp32", "bf16") if k in res) == precisions
        for precision in precisions:
            row = res[precision]
            assert set(row) == {"ms_per_step_1_episode", "ms_per_episode_step_2_batched", "ms_per_step_2_batched",
                                "planning_threads_1_episode", "planning_threads_2_batched",
                                "predictor_gflops_1_episode", "predictor_gflops_2_batched",
                                "gemm_peak_gflops_measured"} | (
                {"ms_floor_1_episode_layers_only", "floor_gflops"} if floor else set())
            # achieved GFLOP/s is the step's counted FLOPs over its time
            assert row["predictor_gflops_1_episode"] == pytest.approx(
                res["predictor_gflop_per_step_1_episode"] * 1e3 / row["ms_per_step_1_episode"], rel=1e-9)
            assert all(_positive(v) for k, v in row.items() if k.startswith("ms_"))
            # the per episode-step time is the batched step's over its two episodes
            assert row["ms_per_episode_step_2_batched"] == pytest.approx(row["ms_per_step_2_batched"] / 2, rel=1e-12)
            # one thread to choose from: the planner's trial can pick nothing else
            assert row["planning_threads_1_episode"] == row["planning_threads_2_batched"] == 1
        if len(precisions) == 1:
            assert res["bf16_over_fp32"] == {}
        for k in ("ms_per_step_1_episode", "ms_per_episode_step_2_batched") if len(precisions) == 2 else ():
            assert res["bf16_over_fp32"][k] == pytest.approx(res["bf16"][k] / res["fp32"][k], rel=1e-12)
        assert res["cpu_has_amx_bf16"] == cpu_has_amx_bf16()  # this process reads the same /proc/cpuinfo
        assert res["auto_precision"] == resolve_precision("auto", torch.device("cpu"))
        assert res["auto_precision"] == ("bf16" if res["cpu_has_amx_bf16"] else "fp32")
        if "--compare" in extra:
            _check_compare(res, tiny_checkpoint)
        else:
            assert "compare" not in res


def _check_compare(res, tiny_checkpoint):
    """``--compare samples=16,noise_beta=2.0,elites=2,refine_steps=1,refine=newton,goal_window=true``: both planners on the
    same states."""
    from pdejepa.model import WorldModel

    cmp = res["compare"]
    assert cmp["paper"]["settings"] == dict(n_samples=512, iterations=3, horizon=5, sigma=0.6, noise_beta=0.0,
                                            sigma_decay=1.0, elites=0, refine_steps=0, refine="gradient",
                                            goal_window=False)
    assert cmp["new"]["settings"] == dict(n_samples=16, iterations=3, horizon=5, sigma=0.6, noise_beta=2.0,
                                          sigma_decay=1.0, elites=2, refine_steps=1, refine="newton",
                                          goal_window=True)
    assert cmp["paper"]["steps"] == cmp["new"]["steps"] == 100  # frames 0, 2, ..., 198 of the replay
    assert cmp["paper"]["rounds"] == cmp["new"]["rounds"] == 2
    for k in ("time", "cost"):
        key = "ms_per_step_median" if k == "time" else "planning_cost_mean"
        assert cmp[f"new_over_paper_{k}"] == pytest.approx(cmp["new"][key] / cmp["paper"][key], rel=1e-12)
    key = "ms_per_episode_step_10_batched"  # --compare-episodes' default: the quickstart's batch
    assert _positive(cmp["paper"][key]) and _positive(cmp["new"][key])
    assert cmp["new_over_paper_time_10_batched"] == pytest.approx(cmp["new"][key] / cmp["paper"][key], rel=1e-12)
    # the predictor's FLOPs per step, counted here from the layers' shapes
    cfg = WorldModel.load(tiny_checkpoint).config
    layers = [m for m in WorldModel.load(tiny_checkpoint).predictor.net if isinstance(m, torch.nn.Linear)]
    per_rollout = sum(((min(h, cfg.history) * cfg.latent_dim + cfg.history) * layers[0].out_features
                       + sum(m.in_features * m.out_features for m in layers[1:])) for h in range(5))
    assert cmp["paper"]["predictor_gflop_per_step"] == pytest.approx(2 * 512 * 3 * per_rollout / 1e9, rel=1e-12)
    # 16 samples in each of 3 iterations, the 2 carried elites scored once
    assert cmp["new"]["predictor_gflop_per_step"] == pytest.approx(2 * (16 * 3 + 2) * per_rollout / 1e9, rel=1e-12)


def test_sim_throughput():
    lines = run("sim_throughput.py", "--quick").splitlines()
    assert "speed-up" in lines[0] and sum("x" == ln.rstrip()[-1:] for ln in lines) == 6
    lines = run("sim_throughput.py", "--problem", "transport1d", "--quick").splitlines()
    assert "episodes/s" in lines[0] and sum("x" == ln.rstrip()[-1:] for ln in lines) == 3

def test_train_throughput():
    out = run("train_throughput.py", "--steps", "1", "--batch", "4", "--presets", "tiny")
    assert "tiny" in out and "x" in out.splitlines()[1]


def test_data_generation(tmp_path, tiny_corpus):
    """The kept corpus is the tiny preset's, bit for bit the shared one made in this process (so
    the script runs in this process's environment: the BLAS threads move the pressure map's last
    bits), and the audit's pulse-A distance is the one recomputed here with numpy from the file
    and the paper's formula."""
    kept = tmp_path / "tiny.h5"
    res = json.loads(run("data_generation.py", "--preset", "tiny", "--keep", str(kept), env=dict(os.environ)))
    assert (res["preset"], res["trajectories"], res["threads"]) == ("tiny", 14, 1)
    assert res["file_gib"] == round(kept.stat().st_size / 2**30, 2)
    s, rate = res["seconds"], res["trajectories_per_s"]  # each rounded to 0.1: 14 / the unrounded seconds
    assert s > 0.05 and 14 / (s + 0.05) - 0.05 <= rate <= 14 / (s - 0.05) + 0.05
    with h5py.File(kept, "r") as f, h5py.File(tiny_corpus, "r") as g:
        assert set(f) == set(g) and dict(f.attrs) == dict(g.attrs)
        for k in f:
            assert np.array_equal(f[k][:], g[k][:]), k
        train = f["actions"][:][f["split"][:] == 0].astype(np.float64)
    t = (np.arange(199) + 1) * 1e-3
    gauss = lambda mu, s: np.exp(-0.5 * ((t - mu) / s) ** 2)  # noqa: E731
    pulse_a = 2.4 + 1.10 * gauss(0.040, 0.012) - 1.00 * gauss(0.095, 0.015) + 1.20 * gauss(0.155, 0.010)
    nn = np.sqrt(((train - pulse_a) ** 2).mean(axis=1)).min()
    assert res["pulse_A_nn_rmse"] == pytest.approx(nn, abs=5.01e-5)  # printed to 4 decimals


def test_busy_machine(tiny_checkpoint):
    """Pdejepa's two whole quickstarts, quiet and busy (one seed, one repeat, the tiny checkpoint:
    the least it runs); each ran to its end (the script runs them with check=True) and the report
    is their times."""
    lines = run("busy_machine.py", "--seeds", "0", "--checkpoint", str(tiny_checkpoint), "--ours-only").split("\n", 2)
    res = json.loads(lines[2])
    assert (res["seeds"], res["repeats"], res["cores"]) == ("0", 1, len(os.sched_getaffinity(0)))
    assert list(res["seconds"]) == list(QUICKSTARTS)[:2] and all(_positive(t) for t in res["seconds"].values())
    for line, name in zip(lines[:2], QUICKSTARTS):  # the table printed as each run ended
        assert line == f"{name:26s} {res['seconds'][name]:7.1f} s"
    quiet = res["seconds"]["quiet, pdejepa settings"]
    assert res["ratio_to_quiet"] == pytest.approx({k: v / quiet for k, v in res["seconds"].items()}, rel=1e-12)


def _load(script):
    import importlib.util

    spec = importlib.util.spec_from_file_location(script, BENCH / f"{script}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_timings_names_the_machine_kinds_from_the_cpu_flags_and_refuses_unknown_problems():
    """The timing table's row names each kind the README lists from its CPU flags (its quickstarts
    and latency are the quickstart's and plan_latency.py's, run in full, not here)."""
    t = _load("timings")
    assert t.machine_kind("GenuineIntel", {"avx2", "avx512f", "amx_bf16"}) == "Intel Xeon with AMX-BF16"
    assert t.machine_kind("GenuineIntel", {"avx2", "avx512f"}) == "Intel Xeon, AVX-512, no AMX"
    assert t.machine_kind("AuthenticAMD", {"avx2", "avx512f"}) == "AMD EPYC Zen 4, AVX-512"
    assert t.machine_kind("AuthenticAMD", {"avx2"}) == "AMD EPYC, AVX2 only"
    vendor, flags = t.cpu_flags()
    assert t.machine_kind(vendor, flags) and (not flags or "fpu" in flags)  # this machine's, read from /proc
    assert (t.minutes(59.6), t.minutes(143.2), t.minutes(600)) == ("1 min 0 s", "2 min 23 s", "10 min 0 s")
    assert t.SUITE[2:] == ["pytest", "-q", "-n", "2", "--dist", "loadfile", "tests"]
    for file in ("README.md", ".ci/run"):  # the command it times is the README's, which CI runs
        assert " ".join(t.SUITE[1:]) in (BENCH.parent / file).read_text(), file
    out = subprocess.run([sys.executable, str(BENCH / "timings.py"), "--problems", "ns2d,heat"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode != 0 and "--problems: unknown heat" in out.stderr


@pytest.mark.parametrize("script, args, needle", [
    ("plan_latency.py", ["--repeats", "0"], "--repeats: expected a whole number >= 1, got 0"),
    ("plan_latency.py", ["--threads", "0"], "--threads: expected a whole number >= 1, got 0"),
    ("train_throughput.py", ["--steps", "-3"], "--steps: expected a whole number >= 1, got -3"),
    ("busy_machine.py", ["--repeats", "0"], "--repeats must be >= 1, got 0"),
    ("timings.py", ["--repeats", "0"], "--repeats: expected a whole number >= 1, got 0"),  # (a child's traceback)
])
def test_the_benchmarks_refuse_counts_that_time_nothing(script, args, needle):
    """A count of 0 printed NaN timings (or negative throughputs) with exit code 0."""
    r = subprocess.run([sys.executable, str(BENCH / script), *args], capture_output=True, text=True)
    assert r.returncode == 2 and needle in r.stderr, r.stderr


def test_data_generation_checks_where_it_keeps_the_corpus_before_generating(tmp_path):
    mine = tmp_path / "mine.h5"
    mine.write_text("precious")
    for keep in (mine, tmp_path / "no" / "such" / "x.h5"):
        r = subprocess.run([sys.executable, str(BENCH / "data_generation.py"), "--preset", "tiny", "--keep", str(keep)],
                           capture_output=True, text=True)
        assert r.returncode == 2 and "a new file's path in an existing folder" in r.stderr, r.stderr
    assert mine.read_text() == "precious"
