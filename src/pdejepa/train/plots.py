"""Training figures: the paper's four-panel diagnostics and the masking protocol."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from pdejepa import files  # noqa: E402
from pdejepa.train.masks import KIND_NAMES, PIXELS, RECT, ROWS, MaskConfig, sample_masks  # noqa: E402


# what a main-stage record and its validation part hold (train/loop.py logs them)
TRAIN_KEYS = ("step", "train/total", "train/roll", "train/act", "train/var", "train/str")
VAL_KEYS = ("val/roll", "val/act", "val/var", "val/str", "val/effective_rank", "val/latent_std")


def read_metrics(run_dir: Path) -> list[dict]:
    path = run_dir / "metrics.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"no metrics.jsonl in {run_dir}")
    records = []
    for i, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                records.append(json.loads(line))
            except (json.JSONDecodeError, RecursionError) as e:
                raise ValueError(f"{path} line {i} is not a JSON record ({getattr(e, 'msg', 'nested too deep')}): "
                                 "a damaged metrics file") from None
    return records


def plot_training(run_dir: Path, out: str | None = None) -> Path:
    """(a) total objective, (b) rollout and action-decoding losses, (c) train vs validation,
    (d) validation effective rank and mean per-coordinate latent std."""
    recs = [r for r in read_metrics(run_dir) if isinstance(r, dict) and "train/total" in r]  # the main stages'
    if not recs:
        raise ValueError(f"{run_dir / 'metrics.jsonl'} holds no training record yet: nothing to plot")
    val = [r for r in recs if "val/roll" in r]
    for r, keys in [(r, TRAIN_KEYS) for r in recs] + [(r, VAL_KEYS) for r in val]:
        bad = [k for k in keys if type(r.get(k)) not in (int, float)]
        if bad:
            raise ValueError(f"{run_dir / 'metrics.jsonl'}: the record of step {r.get('step')!r} has no number "
                             f"for {', '.join(bad)}: a damaged metrics file")
    steps = [r["step"] for r in recs]
    vs = [r["step"] for r in val]
    fig, ax = plt.subplots(1, 4, figsize=(18, 3.8))
    ax[0].plot(steps, [r["train/total"] for r in recs])
    ax[0].set(title="(a) training objective", xlabel="step", yscale="log")
    ax[1].plot(steps, [r["train/roll"] for r in recs], label="rollout")
    ax[1].plot(steps, [r["train/act"] for r in recs], label="action decoding")
    ax[1].set(title="(b) JEPA terms", xlabel="step", yscale="log")
    ax[1].legend()
    for key, c in (("roll", "C0"), ("act", "C1"), ("var", "C2"), ("str", "C3")):
        ax[2].plot(steps, [r[f"train/{key}"] for r in recs], c, alpha=0.5, label=f"train {key}")
        ax[2].plot(vs, [r[f"val/{key}"] for r in val], c + "--", label=f"val {key}")
    ax[2].set(title="(c) train vs held-out", xlabel="step", yscale="log")
    ax[2].legend(fontsize=7)
    ax[3].plot(vs, [r["val/effective_rank"] for r in val], "C0")
    ax[3].set(title="(d) validation latents", xlabel="step")
    ax[3].set_ylabel("effective rank", color="C0")
    tw = ax[3].twinx()
    tw.plot(vs, [r["val/latent_std"] for r in val], "C1")
    tw.set_ylabel("mean coordinate std", color="C1")
    fig.tight_layout()
    path = files.save_figure(fig, Path(out) if out else run_dir / "training.png", dpi=110)
    plt.close(fig)
    return path


def plot_masks(out: Path, fraction: float = 0.6, grid: int = 21) -> Path:
    """One example of each pattern at a fixed hidden fraction (grey = hidden)."""
    cfg_for = {
        RECT: MaskConfig(p_full=0.0, frac_low=fraction, frac_high=fraction, p_rect=1, p_pixels=0, p_rows=0),
        PIXELS: MaskConfig(p_full=0.0, frac_low=fraction, frac_high=fraction, p_rect=0, p_pixels=1, p_rows=0),
        ROWS: MaskConfig(p_full=0.0, frac_low=fraction, frac_high=fraction, p_rect=0, p_pixels=0, p_rows=1),
    }
    fig, ax = plt.subplots(1, 3, figsize=(10, 3.6))
    for i, (kind, cfg) in enumerate(cfg_for.items()):
        mask = sample_masks(1, grid, cfg, torch.Generator().manual_seed(3))[0][0]
        ax[i].imshow(mask.numpy(), cmap="gray", vmin=-0.6, vmax=1.0, origin="lower")
        ax[i].set(title=f"{KIND_NAMES[kind]}: {100 * (1 - float(mask.mean())):.0f}% hidden", xticks=[], yticks=[])
    fig.tight_layout()
    files.save_figure(fig, out, dpi=110)
    plt.close(fig)
    return out
