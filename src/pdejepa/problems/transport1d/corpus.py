"""The transport PDE's corpus: what each trajectory's policy is, and its batched simulation.

The plant is unstable (x140 over an episode open loop), so most families act through feedback:
step k applies U_k = clip(g_k * (K . u_k) + o_k, -20, 20), K the backstepping gain, with a
per-step gain g_k (0 = open loop) and an open-loop part o_k drawn per family. Every family's
o_k carries i.i.d. exploration noise, so that an action is never a function of the state: a
world model trained on state-determined actions can predict the future without reading them,
and then cannot plan (a first corpus, whose feedback families had little noise, gave such a
model: docs/transport_control.md).

* ``piecewise_constant``: open loop for the first L ~ U{5..15} steps, 1-5 levels ~ U(-20, 20),
  then backstepping (open loop longer grows the state past what the clipped feedback recovers);
* ``ramp``: open loop for the first L ~ U{5..15} steps, linear from a0 to a1 ~ U(-20, 20), then
  backstepping;
* ``noise_burst``: backstepping (g = 1) plus 1-3 bursts of 3-10 steps of N(0, s^2), s ~ U(2, 10);
* ``feedback_gain``: a gain g ~ U(0.3, 1.5) around backstepping;
* ``stabilise_destabilise``: alternating segments, feedback (g ~ U(0.8, 1.2)) for 5-15 steps and
  open loop at a constant ~ U(-10, 10) for 3-8, starting with either;
* ``drift``: open loop at a small level ~ U(-3, 3) for the first L ~ U{6..15} steps, then
  backstepping: the plant's own recirculation growth, which a planner's near-zero candidates
  reach and feedback hides (the second corpus's model predicted decay there:
  docs/transport_control.md);
* ``random_gain``: feedback with a gain drawn afresh each step, g_k ~ U(0, 1.5), so that the
  action's share of the state varies from step to step and the model must read it;

each plus N(0, s0^2) per step, s0 ~ U(1, 5) per trajectory. Initial states: ``gym`` u0 = c,
c ~ U(1, 10) as the Gym draws it; ``profile`` u0 = c + sum of three cosines a_j cos(j pi x +
phi_j), c ~ U(-10, 10), a_j ~ U(-3, 3). Branches share their parent's first ``branch_step``
steps (state and action) bit for bit, then follow a policy of their own family. Like the
cavity's, a chunk depends on (seed, chunk index) alone.
"""

from __future__ import annotations

import numpy as np

from pdejepa.data.config import DataConfig
from pdejepa.data.plan import ChunkDraws, ChunkPlan, Layout
from pdejepa.problems.transport1d import solver as tp
from pdejepa.problems.transport1d import TRANSPORT1D

U_MAX = TRANSPORT1D.action_high


def draw_policy(family: str, k: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(gain g (k,), open-loop part o (k,)) of one trajectory of ``family``."""
    g, o = np.zeros(k), np.zeros(k)
    if family in ("piecewise_constant", "ramp"):
        length = int(rng.integers(5, 16))  # open loop for the first `length` steps (growth <= ~e^1.5)
        if family == "piecewise_constant":
            n = int(rng.integers(1, 6))
            switches = np.sort(rng.choice(np.arange(1, length), min(n - 1, length - 1), replace=False))
            o[:length] = rng.uniform(-U_MAX, U_MAX, n)[np.searchsorted(switches, np.arange(length), side="right")]
        else:
            a0, a1 = rng.uniform(-U_MAX, U_MAX, 2)
            o[:length] = np.linspace(a0, a1, length)
        g[length:] = 1.0
    elif family == "noise_burst":
        g[:] = 1.0
        for _ in range(int(rng.integers(1, 4))):
            length = int(rng.integers(3, 11))
            start = int(rng.integers(0, k - length + 1))
            o[start:start + length] += rng.uniform(2, 10) * rng.standard_normal(length)
    elif family == "feedback_gain":
        g[:] = rng.uniform(0.3, 1.5)
    elif family == "drift":
        length = int(rng.integers(6, 16))
        o[:length] = rng.uniform(-3, 3)
        g[length:] = 1.0
    elif family == "random_gain":
        g[:] = rng.uniform(0, 1.5, k)
    elif family == "stabilise_destabilise":
        first = int(rng.integers(2))
        closed = (np.arange(k) + first) % 2 == 0  # segment j is closed loop when closed[j]
        lengths = np.where(closed, rng.integers(5, 16, k), rng.integers(3, 9, k))
        seg = np.searchsorted(np.cumsum(lengths), np.arange(k), side="right")
        gains, levels = rng.uniform(0.8, 1.2, k), rng.uniform(-10, 10, k)
        g = np.where(closed[seg], gains[seg], 0.0)
        o = np.where(closed[seg], 0.0, levels[seg])
    else:
        raise ValueError(f"unknown transport family {family!r}; known: {TRANSPORT1D.families}")
    return g, o + rng.uniform(1, 5) * rng.standard_normal(k)  # exploration: the action is never the state's


def initial_state(kind: str, config: tp.TransportConfig, rng: np.random.Generator) -> np.ndarray:
    x = np.linspace(0, 1, config.nx)
    if kind == "gym":
        return np.full(config.nx, rng.uniform(config.c_low, config.c_high))
    if kind == "profile":
        a, phi = rng.uniform(-3, 3, 3), rng.uniform(0, 2 * np.pi, 3)
        return rng.uniform(-10, 10) + sum(a[j] * np.cos((j + 1) * np.pi * x + phi[j]) for j in range(3))
    raise ValueError(f"unknown transport initial state {kind!r}; known: {TRANSPORT1D.init_kinds}")


def draw_chunk(cfg: DataConfig, chunk: int, lay: Layout, config: tp.TransportConfig) -> ChunkPlan:
    if cfg.stride != TRANSPORT1D.hold:
        raise ValueError(f"the transport corpus acts every step (stride {TRANSPORT1D.hold}), got stride {cfg.stride}")
    if cfg.exclusion_targets:
        raise ValueError("the transport corpus has no target schedules to exclude: exclusion_targets must be ()")
    draws = ChunkDraws(cfg, chunk, lay, TRANSPORT1D.state_shape)
    k = TRANSPORT1D.n_steps
    gains, opens = np.empty((len(draws.parent), k)), np.empty((len(draws.parent), k))

    def initial(kind, rng):
        return initial_state(kind, config, rng)[:, None]

    for i, _, _ in draws.members(TRANSPORT1D.families, TRANSPORT1D.init_kinds, initial, k, 1):
        gains[i], opens[i] = draw_policy(TRANSPORT1D.families[draws.family[i]], k, draws.rng)
    return ChunkPlan(draws.start, draws.fields0, opens, draws.family, draws.init_kind, draws.parent,
                     draws.branch_step, np.zeros(len(draws.parent), np.int32), feedback=gains)


def simulate_chunk(plan: ChunkPlan, config: tp.TransportConfig) -> tuple[np.ndarray, np.ndarray]:
    """Frames (n, T+1, nx, 1) float32 and applied boundary values (n, T) (float32-rounded, as the
    Gym stores them) of a chunk: the exact affine step map in float64, the whole chunk at once."""
    sim = tp.solver(config)
    gain = tp.backstepping_gain(config)
    n, k = plan.actions.shape
    own = np.arange(n)
    src = np.where(plan.parent >= 0, plan.parent - plan.start, own)
    u = np.ascontiguousarray(plan.fields0[..., 0], dtype=np.float64)
    frames = np.empty((n, k + 1, config.nx, 1), np.float32)
    actions = np.empty((n, k))
    frames[:, 0, :, 0] = u
    for j in range(k):
        a = np.clip(plan.feedback[:, j] * (u @ gain) + plan.actions[:, j], -U_MAX, U_MAX)
        shared = plan.branch_step >= j + 1
        a = np.where(shared, a[src], a)
        _, a = sim.prepare(u, a)
        u = sim.step(u, a, j)
        u = np.where(shared[:, None], u[src], u)
        frames[:, j + 1, :, 0] = u
        actions[:, j] = a
    return frames, actions
