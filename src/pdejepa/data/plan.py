"""What each trajectory of a corpus is, before anything is simulated.

``layout(config)`` fixes the file's structure (split, branch parents, chunks) from the config
alone; a problem's plant draws chunk ``c``'s actions and initial fields (``Plant.draw_chunk``,
through :class:`ChunkDraws`) from a random stream keyed by (seed, chunk index) only, so any chunk can be (re)made in isolation and a
resumed generation is bit-identical to an uninterrupted one. Both are cheap (no simulation),
which lets tests audit a full ``paper`` corpus's actions in well under a second.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pdejepa.data.config import DataConfig

_LAYOUT_STREAM, _CHUNK_STREAM = 1, 2


@dataclass(frozen=True)
class Layout:
    """Per trajectory: ``split`` (0 train, 1 val) and ``parent`` (-1 for a root); and the
    half-open trajectory ranges of the chunks. A parent always shares its branches' chunk."""

    split: np.ndarray
    parent: np.ndarray
    chunks: tuple[tuple[int, int], ...]


@dataclass(frozen=True)
class ChunkPlan:
    """Everything about a chunk's trajectories except their simulated frames 1..T."""

    start: int
    fields0: np.ndarray  # (n, *state_shape) float64
    actions: np.ndarray  # (n, T) float64, per native step: the schedule (with feedback: its open-loop part)
    family: np.ndarray  # (n,) index into the problem's families (a branch: its continuation's family)
    init_kind: np.ndarray  # (n,) index into the problem's init kinds (a branch: its parent's)
    parent: np.ndarray  # (n,) global index, -1 for roots
    branch_step: np.ndarray  # (n,) native steps shared with the parent, -1 for roots
    redraws: np.ndarray  # (n,) schedules rejected by the exclusion rule before this one
    feedback: np.ndarray | None = None  # (n, T) gain on a feedback law per step (a problem that has one)


def layout(cfg: DataConfig) -> Layout:
    """Units (a parent with its branches, or a single root, train or val) in a seeded random
    order, packed greedily into chunks of at most ``chunk_size`` trajectories."""
    m = cfg.branches_per_parent
    kinds = np.array([0] * cfg.n_groups + [1] * (cfg.n_train - cfg.n_groups * (m + 1)) + [2] * cfg.n_val)
    kinds = kinds[np.random.default_rng([cfg.seed, _LAYOUT_STREAM]).permutation(len(kinds))]
    split, parent, chunks = [], [], []
    chunk_start = 0
    for kind in kinds:
        size = m + 1 if kind == 0 else 1
        if len(split) + size - chunk_start > cfg.chunk_size:
            chunks.append((chunk_start, len(split)))
            chunk_start = len(split)
        root = len(split)
        split += [int(kind == 2)] * size
        parent += [-1] + [root] * (size - 1)
    chunks.append((chunk_start, len(split)))
    return Layout(np.array(split, np.int8), np.array(parent, np.int64), tuple(chunks))


class ChunkDraws:
    """The draws every corpus makes per trajectory, in trajectory order from the stream (seed,
    chunk): its family, and for a root its initial-state kind and state, for a branch its
    parent's and the group's split step. :meth:`members` yields each trajectory once these are
    drawn, so the caller draws its actions next from the same stream."""

    def __init__(self, cfg: DataConfig, chunk: int, lay: Layout, state_shape: tuple[int, ...]) -> None:
        self.cfg = cfg
        self.start, stop = lay.chunks[chunk]
        self.rng = np.random.default_rng([cfg.seed, _CHUNK_STREAM, chunk])
        n = stop - self.start
        self.fields0 = np.empty((n,) + tuple(state_shape))
        self.family, self.init_kind = np.zeros(n, np.int64), np.zeros(n, np.int64)
        self.branch_step = np.full(n, -1, np.int64)
        self.parent = lay.parent[self.start:stop].copy()

    def members(self, families_: tuple[str, ...], kinds: tuple[str, ...], initial, decisions: int, unit: int):
        """Yield (i, its parent's index in the chunk or -1, native steps shared with it) per
        trajectory; ``initial(kind, rng)`` draws a root's state, a branch splits after one of
        the ``decisions`` decisions of ``unit`` native steps in ``branch_window``."""
        cfg, rng = self.cfg, self.rng
        fam_p = np.array([cfg.family_weights[f] for f in families_], float)
        init_p = np.array([cfg.init_weights[k] for k in kinds], float)
        lo, hi = cfg.branch_window
        group_step: dict[int, int] = {}
        for i in range(len(self.parent)):
            self.family[i] = rng.choice(len(families_), p=fam_p / fam_p.sum())
            p = self.parent[i] - self.start
            if self.parent[i] < 0:
                self.init_kind[i] = rng.choice(len(kinds), p=init_p / init_p.sum())
                self.fields0[i] = initial(kinds[self.init_kind[i]], rng)
                yield i, -1, 0
            else:
                self.init_kind[i], self.fields0[i] = self.init_kind[p], self.fields0[p]
                if p not in group_step:  # one split point per group, on a decision boundary
                    group_step[p] = unit * int(rng.integers(round(lo * decisions), round(hi * decisions) + 1))
                self.branch_step[i] = group_step[p]
                yield i, p, group_step[p]
