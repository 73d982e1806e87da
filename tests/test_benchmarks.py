"""Every benchmark script runs for a few iterations, so none of them can rot unnoticed (the
numbers they print are measured by running them in full; nothing here is timed)."""

import json
import os
import subprocess
import sys
from pathlib import Path


BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def run(script, *args):
    out = subprocess.run([sys.executable, str(BENCH / script), *args], capture_output=True, text=True,
                         timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_plan_latency():
    res = json.loads(run("plan_latency.py", "--repeats", "1", "--episodes", "2"))
    assert res["candidates"] == 512 and res["fp32"]["ms_per_step_1_episode"] > 0
    assert res["auto_precision"] == ("bf16" if res["cpu_has_amx_bf16"] else "fp32")
    assert res["bf16"]["planning_threads_1_episode"] == 1  # OMP_NUM_THREADS=1: nothing else to choose
    res = json.loads(run("plan_latency.py", "--repeats", "1", "--episodes", "2", "--cost", "reward + field-ke:1",
                         "--floor"))
    assert 0 < res["fp32"]["ms_floor_1_episode_layers_only"]
    assert res["cost"] == "reward + field-ke:1" and res["bf16"]["ms_per_step_1_episode"] > 0


def test_sim_throughput():
    lines = run("sim_throughput.py", "--quick").splitlines()
    assert "speed-up" in lines[0] and sum("x" == ln.rstrip()[-1:] for ln in lines) == 6
    lines = run("sim_throughput.py", "--problem", "transport1d", "--quick").splitlines()
    assert "episodes/s" in lines[0] and sum("x" == ln.rstrip()[-1:] for ln in lines) == 3

def test_train_throughput():
    out = run("train_throughput.py", "--steps", "1", "--batch", "4", "--presets", "tiny")
    assert "tiny" in out and "x" in out.splitlines()[1]


def test_data_generation():
    res = json.loads(run("data_generation.py", "--preset", "tiny"))
    assert res["trajectories"] == 14 and res["pulse_A_nn_rmse"] > 0


def test_busy_machine(tiny_checkpoint):
    res = json.loads(run("busy_machine.py", "--seeds", "0", "--checkpoint", str(tiny_checkpoint)).split("\n", 4)[4])
    assert set(res["seconds"]) == {"quiet, pdejepa settings", "busy, pdejepa settings", "quiet, torch defaults",
                                   "busy, torch defaults"}
    assert all(0 < t < 600 for t in res["seconds"].values())  # each quickstart ran to its end (check=True)
