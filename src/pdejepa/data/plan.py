"""What each trajectory of a corpus is, before anything is simulated.

``layout(config)`` fixes the file's structure (split, branch parents, chunks) from the config
alone; ``draw_chunk(config, c)`` draws chunk ``c``'s actions and initial fields from a random
stream keyed by (seed, chunk index) only, so any chunk can be (re)made in isolation and a
resumed generation is bit-identical to an uninterrupted one. Both are cheap (no simulation),
which lets tests audit a full ``paper`` corpus's actions in well under a second.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from pdejepa.data import families
from pdejepa.data.config import FAMILIES, INIT_KINDS, DataConfig
from pdejepa.envs.initial_conditions import gym_initial_condition
from pdejepa.envs.ns2d import DEFAULT_CONFIG, NSConfig
from pdejepa.envs.targets import named_target, schedule

_LAYOUT_STREAM, _CHUNK_STREAM = 1, 2
MAX_REDRAWS = 1000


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


@functools.lru_cache(maxsize=8)
def _target_actions(names: tuple[str, ...], ns: NSConfig) -> np.ndarray:
    return np.stack([schedule(n, ns)[1] for n in names])


def _min_target_rmse(actions: np.ndarray, cfg: DataConfig, ns: NSConfig) -> float:
    targets = _target_actions(tuple(cfg.exclusion_targets), ns)
    return float(np.sqrt(((targets - actions) ** 2).mean(axis=1)).min()) if len(targets) else np.inf


def _initial_fields(kind: str, rng: np.random.Generator, cfg: DataConfig, ns: NSConfig) -> np.ndarray:
    if kind == "zero":
        return np.zeros(ns.field_shape)
    if kind == "random_constant":  # the Gym's draw; its constant pressure offset is inert
        return gym_initial_condition(int(rng.integers(2**31)), ns)[0]
    frames = named_target("linear", ns).fields
    return frames[rng.integers(len(frames))] + cfg.near_target_noise * rng.standard_normal(ns.field_shape)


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


def draw_chunk(cfg: DataConfig, chunk: int, lay: Layout | None = None, ns: NSConfig = DEFAULT_CONFIG) -> ChunkPlan:
    """Draw chunk ``chunk`` of the cavity's corpus: families, schedules (with the exclusion
    rule), initial fields and branch points, in trajectory order from the stream (seed, chunk)."""
    lay = lay or layout(cfg)
    draws = ChunkDraws(cfg, chunk, lay, ns.field_shape)
    t = families.decision_times(cfg.stride, ns.n_steps, ns.dt)
    actions = np.empty((len(draws.parent), ns.n_steps))
    redraws = np.zeros(len(draws.parent), np.int64)
    initial = functools.partial(_initial_fields, cfg=cfg, ns=ns)
    for i, p, prefix in draws.members(FAMILIES, INIT_KINDS, initial, len(t), cfg.stride):
        family = FAMILIES[draws.family[i]]
        for attempt in range(MAX_REDRAWS):
            a = families.hold(families.draw(family, t, draws.rng), cfg.stride, ns.n_steps)
            if prefix:
                a[:prefix] = actions[p, :prefix]
            if _min_target_rmse(a, cfg, ns) >= cfg.exclusion_rmse:
                break
        else:
            raise ValueError(f"family {family} keeps drawing schedules within "
                             f"exclusion_rmse={cfg.exclusion_rmse} of a target; lower the threshold")
        actions[i], redraws[i] = a, attempt
    return ChunkPlan(draws.start, draws.fields0, actions, draws.family, draws.init_kind, draws.parent,
                     draws.branch_step, redraws)
