"""Training throughput (windows per second), side by side in one run: fp32 and bf16 autocast,
for the ``paper`` and ``cpu`` model sizes, on the CPU (and CUDA when present).

    python benchmarks/train_throughput.py [--steps 3] [--batch 32] [--presets cpu,paper]

Each row times full optimisation steps (masked encode, rollout, every loss, backward, AdamW)
on synthetic windows of the preset's shape: throughput does not depend on the data.
"""

from __future__ import annotations

import argparse
import time

import torch

from pdejepa.model import WorldModel
from pdejepa.train.config import TRAIN_PRESETS
from pdejepa.train.masks import sample_masks
from pdejepa.train.objective import TrainingObjective


def windows_per_second(preset: str, precision: str, device: str, batch: int, steps: int) -> float:
    cfg = TRAIN_PRESETS[preset]
    torch.manual_seed(0)
    obj = TrainingObjective(WorldModel(cfg.model).to(device), cfg)
    opt = torch.optim.AdamW(obj.parameters(), lr=1e-4)
    k, h = cfg.model.history, cfg.horizon
    g = torch.Generator().manual_seed(0)
    fields = torch.randn(batch, k + h, 21, 21, 2, generator=g).to(device)
    actions = (torch.rand(batch, k + h - 1, generator=g) * 4).to(device)
    masks = sample_masks(batch * k, 21, cfg.mask, g)[0].reshape(batch, k, 21, 21).to(device)
    n_pad = torch.zeros(batch, dtype=torch.long, device=device)
    autocast = torch.autocast(device.split(":")[0], dtype=torch.bfloat16, enabled=precision == "bf16")

    def step():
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
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--batch", type=int, default=32, help="windows per step on the CPU (presets' own on CUDA)")
    ap.add_argument("--presets", default="cpu,paper", help="comma-separated training presets")
    args = ap.parse_args()
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    print(f"{'device':6s} {'preset':6s} {'batch':>5s} {'fp32 win/s':>11s} {'bf16 win/s':>11s} {'bf16/fp32':>9s}")
    for device in devices:
        for preset in args.presets.split(","):
            batch = args.batch if device == "cpu" else TRAIN_PRESETS[preset].batch_size
            fp32 = windows_per_second(preset, "fp32", device, batch, args.steps)
            bf16 = windows_per_second(preset, "bf16", device, batch, args.steps)
            print(f"{device:6s} {preset:6s} {batch:5d} {fp32:11.1f} {bf16:11.1f} {bf16 / fp32:8.2f}x")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} CPU threads")


if __name__ == "__main__":
    main()
