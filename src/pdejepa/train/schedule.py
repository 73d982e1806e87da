"""The two-stage learning-rate schedule of the paper, as a pure function of the global step."""

from __future__ import annotations

import math

from pdejepa.train.config import TrainConfig


def _cosine(progress: float, peak: float, floor: float) -> float:
    return floor + 0.5 * (peak - floor) * (1 + math.cos(math.pi * min(max(progress, 0.0), 1.0)))


def learning_rate(step: int, cfg: TrainConfig) -> float:
    """Stage 1: linear warm-up to ``lr`` then cosine to ``min_lr`` at ``steps``; stage 2: cosine
    from ``continuation_lr`` to zero over ``continuation_steps``."""
    if step < cfg.steps:
        if step < cfg.warmup_steps:
            return cfg.lr * (step + 1) / cfg.warmup_steps
        return _cosine((step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps), cfg.lr, cfg.min_lr)
    return _cosine((step - cfg.steps) / max(1, cfg.continuation_steps), cfg.continuation_lr, 0.0)
