"""What ``pdejepa reproduce`` is made of: the settings of a reproduction, its sections and rows
(ours beside the published number), and the helpers every section's tables use.

Each problem contributes its own sections (``Problem.reproduce``); the training curves are every
checkpoint's. Every interval is a 95% Student's t interval over episodes; paired comparisons are
on matched seeds (:mod:`pdejepa.stats`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pdejepa.plan.mppi import MPPIConfig
from pdejepa.stats import paired, t_interval


@dataclass(frozen=True)
class Settings:
    """What a reproduction runs: the default problem's checkpoint, the RL policies' directory, the
    corpus (the action-space audit's training traces) and the scale (``quick``: 2 seeds, 64
    candidates, short optimiser)."""

    checkpoint: str
    policies: Path
    data: Path | None
    quick: bool = False
    precision: str = "auto"

    def seeds(self, n: int) -> tuple[int, ...]:
        return tuple(range(2 if self.quick else n))

    @property
    def mppi(self) -> MPPIConfig:
        return MPPIConfig(n_samples=64 if self.quick else MPPIConfig.n_samples)

    @property
    def true_mppi(self) -> MPPIConfig:
        """True-model MPPI's solver: with ``quick``, 16 candidates (each is a simulation)."""
        return MPPIConfig(n_samples=16) if self.quick else self.mppi

    @property
    def optimal_iterations(self) -> int | None:
        """The optimal schedule's optimiser steps: with ``quick``, 3; else the problem's."""
        return 3 if self.quick else None

    def sized(self, point, true_model: bool = False):
        """``point`` at this scale: with ``quick``, the quick candidates (``true_model``: true-model
        MPPI's) and the same share of them carried as elites (a tuned point may carry more elites
        than the quick run has candidates)."""
        if not self.quick:
            return point
        n = (self.true_mppi if true_model else self.mppi).n_samples
        elites = point.elites and min(n, round(point.elites * n / (point.samples or MPPIConfig.n_samples)))
        return replace(point, samples=n, elites=elites)


@dataclass
class Row:
    """One number the paper reports, beside ours."""

    section: str
    quantity: str
    paper: float
    ours: float | None
    higher_is_better: bool | None

    @property
    def at_least_as_good(self) -> bool | None:
        if self.ours is None or self.higher_is_better is None:
            return None
        return self.ours >= self.paper if self.higher_is_better else self.ours <= self.paper


@dataclass
class Section:
    key: str
    title: str
    lines: list[str] = field(default_factory=list)  # Markdown
    figures: list[str] = field(default_factory=list)  # paths relative to the report
    rows: list[Row] = field(default_factory=list)


# ---------------------------------------------------------------------------- helpers
def shown(path: Path) -> str:
    """A path as the report prints it: relative to the working directory when inside it."""
    p = Path(path).resolve()
    return os.path.relpath(p) if p.is_relative_to(Path.cwd()) else str(p)


def values(res: dict, key: str) -> np.ndarray:
    return np.array([e[key] for e in res["episodes"]], dtype=np.float64)


def fmt(x: np.ndarray | None, digits: int = 3) -> str:
    """mean ± t half-width (the half-width left out for one episode; — for no values)."""
    if x is None:
        return "—"
    m, ci = t_interval(x)
    return f"{m:.{digits}f}" if ci is None else f"{m:.{digits}f} ± {ci:.{digits}f}"


def mean(x) -> float:
    return float(np.mean(x))


def table(head: list[str], body: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in body]


def paired_line(a: dict, b: dict, key: str, higher: bool, label: str, digits: int = 3,
                names: tuple[str, str] = ("KE", "latent")) -> str:
    """A - B on the seeds both ran (``names``: what A and B are)."""
    ea, eb = ({e["seed"]: e[key] for e in r["episodes"]} for r in (a, b))
    seeds = sorted(set(ea) & set(eb))
    p = paired([ea[s] for s in seeds], [eb[s] for s in seeds], higher)
    ci = "" if p.ci95 is None else f" ± {p.ci95:.{digits}f}"
    pv = "n/a" if p.p_value is None else f"{p.p_value:.2g}"
    return (f"- {label}: {p.mean:+.{digits}f}{ci} (95% t CI, paired, {p.n} episodes), paired t test p = {pv}; "
            f"{names[0]} better in {p.a_wins}, {names[1]} in {p.b_wins}, ties {p.ties}")


# ---------------------------------------------------------------------------- training
def plan_training(s: Settings) -> list:
    return []


def build_training(s: Settings, runs: dict, fig_dir: Path) -> Section:
    from pdejepa.model.world_model import resolve_checkpoint
    from pdejepa.train.plots import plot_masks, plot_training, read_metrics

    sec = Section("training", "1. Training curves and the masking protocol")
    ckpt = resolve_checkpoint(s.checkpoint)
    logs = [d for d in (ckpt, ckpt.parent) if (d / "metrics.jsonl").is_file()]
    if logs:
        plot_training(logs[0], str(fig_dir / "training.png"))
        recs = read_metrics(logs[0])
        val = [r for r in recs if "val/roll" in r]
        sec.figures.append("figures/training.png")
        last = val[-1] if val else {}
        sec.lines += table(["logged steps", "last val rollout loss", "last val effective rank", "last val latent std"],
                           [[str(recs[-1]["step"]), f"{last.get('val/roll', float('nan')):.4f}",
                             f"{last.get('val/effective_rank', float('nan')):.1f}",
                             f"{last.get('val/latent_std', float('nan')):.3f}"]])
        sec.lines.append(f"\nFrom `{shown(logs[0] / 'metrics.jsonl')}`.")
    else:
        sec.lines.append(f"No training log (metrics.jsonl) beside {ckpt}: the curves cannot be drawn.")
    plot_masks(fig_dir / "masks.png")
    sec.figures.append("figures/masks.png")
    return sec
