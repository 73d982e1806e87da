"""The reaction-diffusion PDE's corpus: the transport PDE's action families, one decision per held
action (20 ms), and their batched simulation.

Each trajectory is 50 decisions, as a transport episode is 50 steps, so the transport's draws
(:func:`pdejepa.problems.transport1d.corpus.draw_policy`: per decision a gain g on the
backstepping feedback and an open-loop part o, with i.i.d. exploration noise) apply as they
are: decision j applies U = clip(g_j (K . u) + o_j, -20, 20) from the state at its start and
holds it 20 native steps. The open-loop prefixes last 5-15 decisions (0.1-0.3 s), in which the
plant grows at most e^{0.85 * 0.3} = 1.3x. Initial states are the transport's kinds on this
grid: ``gym`` u0 = c, c ~ U(1, 10) as the Gym draws it; ``profile`` c ~ U(-10, 10) plus three
random cosines. Branches share their parent's first ``branch_step`` native steps (a whole number
of decisions) bit for bit. Like the others, a chunk depends on (seed, chunk index) alone.
"""

from __future__ import annotations

import numpy as np

from pdejepa.data.config import DataConfig
from pdejepa.data.plan import ChunkDraws, ChunkPlan, Layout
from pdejepa.problems.reaction_diffusion1d import REACTION_DIFFUSION1D
from pdejepa.problems.reaction_diffusion1d.backstepping import feedback_rollout
from pdejepa.problems.reaction_diffusion1d.solver import ReactionDiffusionConfig
from pdejepa.problems.transport1d.corpus import draw_policy, initial_state

P = REACTION_DIFFUSION1D


def draw_chunk(cfg: DataConfig, chunk: int, lay: Layout, config: ReactionDiffusionConfig) -> ChunkPlan:
    if cfg.stride != P.hold:
        raise ValueError(f"the reaction-diffusion corpus decides every {P.hold} steps (its families are drawn "
                         f"in 50 decisions), got stride {cfg.stride}")
    if cfg.exclusion_targets:
        raise ValueError("the reaction-diffusion corpus has no target schedules to exclude: exclusion_targets must be ()")
    draws = ChunkDraws(cfg, chunk, lay, P.state_shape)
    decisions = P.n_steps // P.hold
    gains, opens = np.empty((len(draws.parent), P.n_steps)), np.empty((len(draws.parent), P.n_steps))

    def initial(kind, rng):
        return initial_state(kind, config, rng)[:, None]

    for i, _, _ in draws.members(P.families, P.init_kinds, initial, decisions, P.hold):
        g, o = draw_policy(P.families[draws.family[i]], decisions, draws.rng)
        gains[i], opens[i] = np.repeat(g, P.hold), np.repeat(o, P.hold)
    return ChunkPlan(draws.start, draws.fields0, opens, draws.family, draws.init_kind, draws.parent,
                     draws.branch_step, np.zeros(len(draws.parent), np.int32), feedback=gains)


def simulate_chunk(plan: ChunkPlan, config: ReactionDiffusionConfig) -> tuple[np.ndarray, np.ndarray]:
    """Frames (n, T+1, nx, 1) float32 and applied boundary values (n, T) (float32-rounded, as the
    Gym stores them) of a chunk: the exact affine step map in float64, the whole chunk at once."""
    src = np.where(plan.parent >= 0, plan.parent - plan.start, np.arange(len(plan.parent)))
    states, actions = feedback_rollout(plan.fields0[..., 0], plan.feedback, plan.actions, P.hold, config,
                                       parent=src, shared=plan.branch_step, dtype=np.float32)
    return states[..., None], actions
