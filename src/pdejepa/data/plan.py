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


def _initial_fields(kind: str, cfg: DataConfig, ns: NSConfig, rng: np.random.Generator) -> np.ndarray:
    if kind == "zero":
        return np.zeros(ns.field_shape)
    if kind == "random_constant":  # the Gym's draw; its constant pressure offset is inert
        return gym_initial_condition(int(rng.integers(2**31)), ns)[0]
    frames = named_target("linear", ns).fields
    return frames[rng.integers(len(frames))] + cfg.near_target_noise * rng.standard_normal(ns.field_shape)


def draw_chunk(cfg: DataConfig, chunk: int, lay: Layout | None = None, ns: NSConfig = DEFAULT_CONFIG) -> ChunkPlan:
    """Draw chunk ``chunk``: families, schedules (with the exclusion rule), initial fields and
    branch points, in trajectory order from the stream (seed, chunk)."""
    lay = lay or layout(cfg)
    start, stop = lay.chunks[chunk]
    rng = np.random.default_rng([cfg.seed, _CHUNK_STREAM, chunk])
    t = families.decision_times(cfg.stride, ns.n_steps, ns.dt)
    fam_p = np.array([cfg.family_weights[f] for f in FAMILIES], float)
    init_p = np.array([cfg.init_weights[k] for k in INIT_KINDS], float)
    n = stop - start
    fields0 = np.empty((n,) + ns.field_shape)
    actions = np.empty((n, ns.n_steps))
    family, init_kind, redraws = (np.zeros(n, np.int64) for _ in range(3))
    branch_step = np.full(n, -1, np.int64)
    parent = lay.parent[start:stop]
    lo, hi = cfg.branch_window
    group_step: dict[int, int] = {}
    for i in range(n):
        family[i] = rng.choice(len(FAMILIES), p=fam_p / fam_p.sum())
        p = parent[i] - start
        if parent[i] < 0:
            init_kind[i] = rng.choice(len(INIT_KINDS), p=init_p / init_p.sum())
            fields0[i] = _initial_fields(INIT_KINDS[init_kind[i]], cfg, ns, rng)
            prefix = 0
        else:
            init_kind[i], fields0[i] = init_kind[p], fields0[p]
            if p not in group_step:  # one split point per group, on a decision boundary
                group_step[p] = cfg.stride * int(rng.integers(round(lo * len(t)), round(hi * len(t)) + 1))
            prefix = branch_step[i] = group_step[p]
        for attempt in range(MAX_REDRAWS):
            a = families.hold(families.draw(FAMILIES[family[i]], t, rng), cfg.stride, ns.n_steps)
            if prefix:
                a[:prefix] = actions[p, :prefix]
            if _min_target_rmse(a, cfg, ns) >= cfg.exclusion_rmse:
                break
        else:
            raise ValueError(f"family {FAMILIES[family[i]]} keeps drawing schedules within "
                             f"exclusion_rmse={cfg.exclusion_rmse} of a target; lower the threshold")
        actions[i], redraws[i] = a, attempt
    return ChunkPlan(start, fields0, actions, family, init_kind, parent.copy(), branch_step, redraws)
