"""The cavity's corpus draws: per chunk, each trajectory's family, schedule (with the exclusion
rule against the named targets), initial field and branch point, from the stream (seed, chunk)
alone (:class:`pdejepa.data.plan.ChunkDraws`)."""

from __future__ import annotations

import functools

import numpy as np

from pdejepa.data.config import DataConfig
from pdejepa.data.plan import ChunkDraws, ChunkPlan, Layout, layout
from pdejepa.problems.ns2d import NS2D, families
from pdejepa.problems.ns2d.initial_conditions import gym_initial_condition
from pdejepa.problems.ns2d.solver import DEFAULT_CONFIG, NSConfig
from pdejepa.problems.ns2d.targets import named_target, schedule

MAX_REDRAWS = 1000
FAMILIES, INIT_KINDS = NS2D.families, NS2D.init_kinds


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
