"""Training throughput (windows per second), side by side in one run: torch's plain (math)
attention kernel against its default fused (flash) one (the ``attention`` setting), and fp32
against bf16 autocast, for each training preset on its problem's state shape, on the CPU (and
CUDA when present).

    python benchmarks/train_throughput.py [--steps 3] [--batch 32] [--presets cpu,transport-branch-cpu]

Each row times full optimisation steps of the main stages (masked encode, rollout, every loss,
backward, AdamW) on synthetic windows of the preset's shape: throughput does not depend on the
data.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import torch

from pdejepa.limits import positive_int
from pdejepa.model import WorldModel
from pdejepa.train.config import train_preset
from pdejepa.train.loop import attention_kernel
from pdejepa.train.masks import sample_masks
from pdejepa.train.objective import TrainingObjective


def windows_per_second(preset: str, precision: str, attention: str, device: str, batch: int, steps: int) -> float:
    cfg = dataclasses.replace(train_preset(preset), attention=attention)
    torch.manual_seed(0)
    obj = TrainingObjective(WorldModel(cfg.model).to(device), cfg)
    opt = torch.optim.AdamW(obj.parameters(), lr=1e-4)
    k, h, m = cfg.model.history, cfg.horizon, cfg.model
    g = torch.Generator().manual_seed(0)
    fields = torch.randn(batch, k + h, *m.state_shape, generator=g).to(device)
    actions = (torch.rand(batch, k + h - 1, generator=g) * 4).to(device)
    masks = sample_masks(batch * k, m.grid, cfg.mask, g, dims=m.dims)[0]
    masks = masks.reshape(batch, k, *m.state_shape[:-1]).to(device)
    n_pad = torch.zeros(batch, dtype=torch.long, device=device)
    autocast = torch.autocast(device.split(":")[0], dtype=torch.bfloat16, enabled=precision == "bf16")

    def step():
        with attention_kernel(cfg, device):
            with autocast:
                loss = obj(fields, actions, masks, n_pad)["total"]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

    step()  # warm-up
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    return batch * steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=positive_int, default=3)
    ap.add_argument("--batch", type=positive_int, default=32, help="windows per step on the CPU (presets' own on CUDA)")
    ap.add_argument("--presets", default="cpu,transport-branch-cpu", help="comma-separated training presets")
    args = ap.parse_args()
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    print(f"{'device':6s} {'preset':22s} {'batch':>5s} {'fp32 default':>12s} {'fp32 math':>9s} "
          f"{'math/def':>8s} {'bf16 win/s':>11s} {'bf16/fp32':>9s}  (windows/s)")
    for device in devices:
        for preset in args.presets.split(","):
            batch = args.batch if device == "cpu" else train_preset(preset).batch_size
            own = train_preset(preset).attention  # the preset's kernel: bf16 against its fp32
            default, math, bf16 = (windows_per_second(preset, precision, attention, device, batch, args.steps)
                                   for precision, attention in (("fp32", "default"), ("fp32", "math"), ("bf16", own)))
            print(f"{device:6s} {preset:22s} {batch:5d} {default:12.1f} {math:9.1f} {math / default:8.2f}x "
                  f"{bf16:11.1f} {bf16 / (math if own == 'math' else default):8.2f}x")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} CPU threads")


if __name__ == "__main__":
    main()
