"""Latent-MPPI planning latency: ms per control step (512 candidates x 5 steps x 3 iterations)
for one episode, and per episode-step with 50 episodes batched, fp32 and bf16 autocast side by
side. One control step = encode the measurement + R batched predictor rollouts + the cost.

    python benchmarks/plan_latency.py [--checkpoint CKPT] [--repeats 5] [--threads N] [--profile]

``--floor`` also times the arithmetic alone: the predictor's layers (torch.nn.functional.linear +
GELU on contiguous inputs of each rollout step's width: its predicted latents and actions, the
history's slots being projected once per control step) for three 5-step rollouts of 512
candidates, with no encoding, cost, sampling or data movement: what one control step cannot go
below on this CPU with torch's kernels.

``--profile`` also prints torch.profiler's table of the operators of ten fp32 one-episode
control steps (where the time goes: the GEMMs against everything else).

Without a checkpoint (none at src/pdejepa/checkpoints/cpu) it times a randomly initialised
model of the ``cpu`` preset's size: latency does not depend on the weights.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from pdejepa.problems.ns2d.targets import load_target
from pdejepa.eval.latent import LatentMPPIController, cpu_has_amx_bf16, resolve_precision
from pdejepa.model import MODEL_PRESETS, WorldModel
from pdejepa.plan.costs import OperatingPoint, Readouts, operating_points
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.plan.probe import LinearProbe, ProbeInfo
from pdejepa.threads import torch_threads

DEFAULT_CKPT = Path(__file__).resolve().parents[1] / "src" / "pdejepa" / "checkpoints" / "cpu"


def load_model(path: str | None) -> tuple[WorldModel, str]:
    if path or DEFAULT_CKPT.exists():
        return WorldModel.load(path or DEFAULT_CKPT), str(path or DEFAULT_CKPT)
    return WorldModel(MODEL_PRESETS["cpu"]).eval(), "random init, cpu preset size"


def random_readouts(point: OperatingPoint, latent_dim: int, field_shape=(21, 21, 2)) -> Readouts:
    """Per-step readouts of the right shapes with random weights: the time of a step does not
    depend on the values."""
    h, d, m = MPPIConfig.horizon, latent_dim, int(np.prod(field_shape))
    needs = point.objective.needs("readout")
    field = None
    if "field" in needs:
        info = ProbeInfo("field", "bench", [0.0] * h, 0.0, per_step=True, out_shape=list(field_shape))
        field = LinearProbe(torch.randn(h, d, m) / d, torch.zeros(h, m), info)
    probes = {name: LinearProbe(torch.randn(h, d) / d, torch.zeros(h), ProbeInfo(name, "bench", [0.0] * h, 0.0,
                                                                                  per_step=True))
              for name in needs - {"field"}}
    return Readouts(field, field_shape, probes)


def controller(model, n_episodes: int, precision: str, point: OperatingPoint):
    """A latent-MPPI controller reset on the linear target, and a measurement for it."""
    readouts = random_readouts(point, model.config.latent_dim)
    ctrl = LatentMPPIController(model, point, point.cost, readouts, precision=precision)
    target = load_target("linear")
    ctrl.reset(target, n_episodes)
    return ctrl, np.repeat(target.fields[None, 20], n_episodes, axis=0)


def time_step(model, n_episodes: int, precision: str, repeats: int, point: OperatingPoint) -> tuple[float, int]:
    """Median seconds of one control step for ``n_episodes`` episodes (after a warm-up), and the
    thread count the planner chose for it."""
    ctrl, fields = controller(model, n_episodes, precision, point)
    times = []
    for i in range(repeats + 1):
        tic = time.perf_counter()
        ctrl.act(fields, 2 * i)
        times.append(time.perf_counter() - tic)
    return float(np.median(times[1:])), next(iter(ctrl.plan_threads.values()))


def time_floor(model, precision: str, repeats: int) -> float:
    """Median seconds of the predictor's layers alone for one control step (see ``--floor``)."""
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    cfg = model.config
    layers = [(m.weight.to(dtype), m.bias.to(dtype)) for m in model.predictor.net if isinstance(m, torch.nn.Linear)]
    # rollout step h reads min(h, K) predicted latents and K actions: the history's slots are
    # projected once per control step (candidate_rollout), so they are left out here too
    widths = [min(h, cfg.history) * cfg.latent_dim + cfg.history for h in range(MPPIConfig.horizon)]
    first = [layers[0][0][:, -w:].contiguous() for w in widths]
    inputs = [torch.randn(MPPIConfig.n_samples, w, dtype=dtype) for w in widths]

    def step() -> None:
        with torch.no_grad():
            for _ in range(MPPIConfig.iterations):
                for w, x in zip(first, inputs):
                    y = torch.nn.functional.gelu(torch.nn.functional.linear(x, w, layers[0][1]))
                    for i, (wi, bi) in enumerate(layers[1:]):
                        y = torch.nn.functional.linear(y, wi, bi)
                        y = torch.nn.functional.gelu(y) if i < len(layers) - 2 else y

    times = []
    for _ in range(repeats + 1):
        tic = time.perf_counter()
        step()
        times.append(time.perf_counter() - tic)
    return float(np.median(times[1:]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--point", default="ke-reward", choices=sorted(operating_points("ns2d")))
    ap.add_argument("--cost", default=None, help='time this cost string instead, e.g. "field:1 + action:0.05"')
    ap.add_argument("--floor", action="store_true", help="also time the predictor's layers alone (1 episode)")
    ap.add_argument("--profile", action="store_true", help="also print the operator table of 10 fp32 steps")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    model, source = load_model(args.checkpoint)
    point = OperatingPoint(args.cost) if args.cost else operating_points("ns2d")[args.point]
    rows = {}
    for precision in ("fp32", "bf16"):
        one, one_threads = time_step(model, 1, precision, args.repeats, point)
        many, many_threads = time_step(model, args.episodes, precision, args.repeats, point)
        rows[precision] = {"ms_per_step_1_episode": 1e3 * one,
                           f"ms_per_episode_step_{args.episodes}_batched": 1e3 * many / args.episodes,
                           f"ms_per_step_{args.episodes}_batched": 1e3 * many,
                           "planning_threads_1_episode": one_threads,
                           f"planning_threads_{args.episodes}_batched": many_threads}
        if args.floor:
            with torch_threads(one_threads):
                rows[precision]["ms_floor_1_episode_layers_only"] = 1e3 * time_floor(model, precision, args.repeats)
    ratio = {k: rows["bf16"][k] / rows["fp32"][k]  # one episode, and per episode-step batched
             for k in ("ms_per_step_1_episode", f"ms_per_episode_step_{args.episodes}_batched")}
    print(json.dumps({"model": source, "threads": torch.get_num_threads(), "point": args.point, "cost": point.cost,
                      "candidates": 512, "horizon": 5, "iterations": 3, **rows, "bf16_over_fp32": ratio,
                      "cpu_has_amx_bf16": cpu_has_amx_bf16(),
                      "auto_precision": resolve_precision("auto", torch.device("cpu"))}, indent=2))
    if args.profile:
        ctrl, fields = controller(model, 1, "fp32", point)
        for i in range(3):
            ctrl.act(fields, 2 * i)
        with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
            for i in range(10):
                ctrl.act(fields, 2 * i + 6)
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12))


if __name__ == "__main__":
    main()
