"""Latent-MPPI planning latency: ms per control step (512 candidates x 5 steps x 3 iterations)
for one episode, and per episode-step with 50 episodes batched, fp32 and bf16 autocast side by
side. One control step = encode the measurement + R batched predictor rollouts + the cost.

    python benchmarks/plan_latency.py [--checkpoint CKPT] [--repeats 5] [--threads N] [--profile]
                                      [--compare SETTINGS]

``--floor`` also times the arithmetic alone: the predictor's layers (torch.nn.functional.linear +
GELU on contiguous inputs of each rollout step's width: its predicted latents and actions, the
history's slots being projected once per control step) for three 5-step rollouts of 512
candidates, with no encoding, cost, sampling or data movement: what one control step cannot go
below on this CPU with torch's kernels.

``--profile`` also prints torch.profiler's table of the operators of ten fp32 one-episode
control steps (where the time goes: the GEMMs against everything else).

Each row reports the predictor's achieved GFLOP/s (its layers' multiply-adds of one control
step, counted from the model's shapes, over the step's time) beside this CPU's measured GEMM
peak (a square matmul in the same precision and thread count).

``--compare SETTINGS`` runs the paper's MPPI and a second planner (operating-point settings,
e.g. ``samples=128,noise_beta=2,elites=16,refine_steps=3``; a flag true or false, a method by name:
``refine=newton``) side by side in this process on the
same states: both are fed the target replay's measurements, one control step every two frames,
in two rounds (paper, new, new, paper: a slow spell of the machine falls on both), and each
reports its median ms per step and the mean planning cost its final plans reach (the
same cost, the checkpoint's readouts; scored in a third, untimed round), with the ratio of their
times; then both again with
``--compare-episodes`` episodes (default 10, the quickstart's rows) planned in one batch, ms per
episode-step and its ratio.

Without a checkpoint (none at src/pdejepa/checkpoints/cpu) it times a randomly initialised
model of the ``cpu`` preset's size: latency does not depend on the weights.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch

from pdejepa.limits import positive_int
from pdejepa.problems.ns2d.targets import load_target
from pdejepa.eval.latent import LatentMPPIController, cpu_has_amx_bf16, resolve_precision
from pdejepa.model import MODEL_PRESETS, WorldModel
from pdejepa.plan.costs import Readouts
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.plan.operating_point import OperatingPoint, adjust_point, operating_points
from pdejepa.plan.probe import LinearProbe, ProbeInfo, load_readouts
from pdejepa.threads import torch_threads
from pdejepa.typed_config import parse_settings

DEFAULT_CKPT = Path(__file__).resolve().parents[1] / "src" / "pdejepa" / "checkpoints" / "cpu"


def load_model(path: str | None) -> tuple[WorldModel, str]:
    if path or DEFAULT_CKPT.exists():
        return WorldModel.load(path or DEFAULT_CKPT), str(path or DEFAULT_CKPT)
    return WorldModel(MODEL_PRESETS["cpu"]).eval(), "random init, cpu preset size"


def random_readouts(point: OperatingPoint, model: WorldModel, field_shape=(21, 21, 2)) -> Readouts:
    """Per-step readouts of ``model``'s latents, of the right shapes with random weights: the time
    of a step does not depend on the values."""
    h, d, m = MPPIConfig.horizon, model.config.latent_dim, int(np.prod(field_shape))
    bench = model.checkpoint_id or "random init"
    needs = point.objective.needs("readout")
    field = None
    if "field" in needs:
        info = ProbeInfo("field", bench, [0.0] * h, 0.0, per_step=True, out_shape=list(field_shape))
        field = LinearProbe(torch.randn(h, d, m) / d, torch.zeros(h, m), info)
    probes = {name: LinearProbe(torch.randn(h, d) / d, torch.zeros(h), ProbeInfo(name, bench, [0.0] * h, 0.0,
                                                                                  per_step=True))
              for name in needs - {"field"}}
    return Readouts(field, field_shape, probes)


def controller(model, n_episodes: int, precision: str, point: OperatingPoint):
    """A latent-MPPI controller reset on the linear target, and a measurement for it."""
    readouts = random_readouts(point, model)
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


def predictor_flops(model, samples: int, horizon: int, iterations: int) -> float:
    """Floating-point operations of the predictor's layers in one control step, as
    ``candidate_rollout`` runs them: rollout step h's first layer reads min(h, K) predicted
    latents and K actions (the history's slots are projected once per step), the others all."""
    cfg = model.config
    layers = [m for m in model.predictor.net if isinstance(m, torch.nn.Linear)]
    rest = sum(m.in_features * m.out_features for m in layers[1:])
    first = sum((min(h, cfg.history) * cfg.latent_dim + cfg.history) * layers[0].out_features for h in range(horizon))
    return 2.0 * samples * iterations * (first + horizon * rest)


def gemm_peak_gflops(precision: str) -> float:
    """This CPU's GEMM rate under the current thread count: the best of a few square matmuls
    (1024^3 in fp32; 512^3 in bf16, which without hardware support runs at ~1 GFLOP/s)."""
    size = 1024 if precision == "fp32" else 512
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    a, b = torch.randn(size, size, dtype=dtype), torch.randn(size, size, dtype=dtype)
    times, start = [], time.perf_counter()
    while len(times) < 3 or (time.perf_counter() - start < 1.0 and len(times) < 20):
        tic = time.perf_counter()
        torch.mm(a, b)
        times.append(time.perf_counter() - tic)
    return 2 * size ** 3 / min(times[1:]) / 1e9


def compare(model, checkpoint: str | None, point: OperatingPoint, settings: str, precision: str,
            batched: int, repeats: int) -> dict:
    """The paper's MPPI against ``point`` with ``settings``, on the same replayed states: one
    episode (ms per step, planning cost), and ``batched`` episodes planned together (ms per
    episode-step, the quickstart's way of planning its rows: :func:`time_step`)."""
    fields = [f.name for f in dataclasses.fields(OperatingPoint)]
    other = adjust_point(point, **parse_settings(settings, fields, "--compare"))
    target = load_target("linear")
    readouts = (load_readouts(Path(checkpoint), model, point) if checkpoint
                else random_readouts(point, model))
    rows = {}
    points = {"paper": point, "new": other}
    ctrls = {name: LatentMPPIController(model, p, p.cost, readouts, precision=precision) for name, p in points.items()}
    times = {name: [] for name in ctrls}

    def episode(ctrl, clock=None):
        ctrl.reset(target, 1)
        for t in range(0, target.fields.shape[0] - 1, model.config.stride):
            tic = time.perf_counter()
            ctrl.act(target.fields[None, t], t)
            if clock is not None:
                clock.append(time.perf_counter() - tic)

    # two rounds of one episode each, in turn first (paper, new, new, paper): a slow spell of the
    # machine falls on both, and each planner's steps run back to back, with its weights and
    # buffers in cache as they would be in use
    for name in ("paper", "new", "new", "paper"):
        episode(ctrls[name], times[name])
    # the planning cost of each step's plan, in an untimed round of its own (scoring a plan is
    # not part of a control step): the same states and plans, as the replayed episode is open loop
    scored = {name: LatentMPPIController(model, p, p.cost, readouts, precision=precision, score_plans=True)
              for name, p in points.items()}
    for ctrl in scored.values():
        episode(ctrl)
    for name, p in points.items():
        ctrl = scored[name]
        mppi = ctrl.mppi
        # the carried elites are scored once a step (the first iteration), the samples every iteration
        rows_scored = mppi.n_samples * mppi.iterations + mppi.elites
        gflop = predictor_flops(model, rows_scored, mppi.horizon, 1) / 1e9
        rows[name] = {"predictor_gflop_per_step": gflop,  # refinement not counted
                      "settings": {k: getattr(mppi, k) for k in ("n_samples", "iterations", "horizon", "sigma",
                                                                  "noise_beta", "sigma_decay", "elites",
                                                                  "refine_steps", "refine")}
                      | {"goal_window": bool(p.goal_window)},
                      "ms_per_step_median": 1e3 * float(np.median(times[name])),  # both rounds' steps
                      "planning_cost_mean": float(np.mean(ctrl.plan_costs)),
                      "steps": len(times[name]) // 2, "rounds": 2}
        if batched > 1:
            seconds, _ = time_step(model, batched, precision, repeats, p)
            rows[name][f"ms_per_episode_step_{batched}_batched"] = 1e3 * seconds / batched
    rows["new_over_paper_time"] = rows["new"]["ms_per_step_median"] / rows["paper"]["ms_per_step_median"]
    if batched > 1:
        key = f"ms_per_episode_step_{batched}_batched"
        rows[f"new_over_paper_time_{batched}_batched"] = rows["new"][key] / rows["paper"][key]
    rows["new_over_paper_cost"] = rows["new"]["planning_cost_mean"] / rows["paper"]["planning_cost_mean"]
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--repeats", type=positive_int, default=5)
    ap.add_argument("--episodes", type=positive_int, default=50)
    ap.add_argument("--threads", type=positive_int, default=None)
    ap.add_argument("--point", default="ke-reward", choices=sorted(operating_points("ns2d")))
    ap.add_argument("--cost", default=None, help='time this cost string instead, e.g. "field:1 + action:0.05"')
    ap.add_argument("--floor", action="store_true", help="also time the predictor's layers alone (1 episode)")
    ap.add_argument("--profile", action="store_true", help="also print the operator table of 10 fp32 steps")
    ap.add_argument("--precisions", default="fp32,bf16", choices=("fp32,bf16", "fp32", "bf16"),
                    help="which precisions to time (default both; bf16 without AMX is slow to time)")
    ap.add_argument("--compare", default=None, metavar="SETTINGS",
                    help="also run the paper's MPPI and the point with these settings side by side, e.g. "
                    "samples=128,noise_beta=2,elites=16,refine_steps=3")
    ap.add_argument("--compare-episodes", type=positive_int, default=10, metavar="N",
                    help="--compare also times both planners with N episodes batched (default 10, the "
                    "quickstart's rows; 1: one episode only)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    model, source = load_model(args.checkpoint)
    point = OperatingPoint(args.cost) if args.cost else operating_points("ns2d")[args.point]
    rows = {}
    flops = predictor_flops(model, MPPIConfig.n_samples, MPPIConfig.horizon, MPPIConfig.iterations)
    for precision in args.precisions.split(","):
        one, one_threads = time_step(model, 1, precision, args.repeats, point)
        many, many_threads = time_step(model, args.episodes, precision, args.repeats, point)
        rows[precision] = {"ms_per_step_1_episode": 1e3 * one,
                           f"ms_per_episode_step_{args.episodes}_batched": 1e3 * many / args.episodes,
                           f"ms_per_step_{args.episodes}_batched": 1e3 * many,
                           "planning_threads_1_episode": one_threads,
                           f"planning_threads_{args.episodes}_batched": many_threads,
                           "predictor_gflops_1_episode": flops / one / 1e9,
                           f"predictor_gflops_{args.episodes}_batched": args.episodes * flops / many / 1e9}
        with torch_threads(one_threads):
            rows[precision]["gemm_peak_gflops_measured"] = gemm_peak_gflops(precision)
        if args.floor:
            with torch_threads(one_threads):
                floor = time_floor(model, precision, args.repeats)
            rows[precision]["ms_floor_1_episode_layers_only"] = 1e3 * floor
            rows[precision]["floor_gflops"] = flops / floor / 1e9
    ratio = {k: rows["bf16"][k] / rows["fp32"][k]  # one episode, and per episode-step batched
             for k in ("ms_per_step_1_episode", f"ms_per_episode_step_{args.episodes}_batched")
             if {"fp32", "bf16"} <= set(rows)}
    auto = resolve_precision("auto", torch.device("cpu"))
    out = {"model": source, "threads": torch.get_num_threads(),
           "point": args.point if args.cost is None else None, "cost": point.cost,  # (--cost: a point of its own)
           "candidates": 512, "horizon": 5, "iterations": 3, "predictor_gflop_per_step_1_episode": flops / 1e9,
           **rows, "bf16_over_fp32": ratio, "cpu_has_amx_bf16": cpu_has_amx_bf16(), "auto_precision": auto}
    if args.compare is not None:  # in the precision the planner picks here
        checkpoint = source if (args.checkpoint or DEFAULT_CKPT.exists()) else None
        out["compare"] = {"precision": auto, **compare(model, checkpoint, point, args.compare, auto,
                                                             args.compare_episodes, args.repeats)}
    print(json.dumps(out, indent=2))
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
