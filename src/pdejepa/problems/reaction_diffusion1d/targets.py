"""Moving targets for the reaction-diffusion PDE (its tracking task): ``track:K``, a seeded family of
profile trajectories, the transport PDE's (problems/transport1d/targets.py) on this PDE's clock.

Member K is the closed loop of backstepping (every 1 ms) plus the transport's pulse train K,
its times scaled by T / 5 s (centres 0.3-0.9 s, widths 0.03-0.1 s), from u0 = 0:

    U_k = clip(K_bs . u_k + s(t_{k+1}), -20, 20),

drawn from ``np.random.default_rng([TRACK_FAMILY_SEED, K])`` alone. The target's actions are
the executed U_k (its schedule: what ``replay`` plays), its frames the profiles. K < 100 may be
used for tuning, K >= 100 is held out for reporting (the cavity's convention).
"""

from __future__ import annotations

import functools

import numpy as np

from pdejepa.problems.reaction_diffusion1d import REACTION_DIFFUSION1D
from pdejepa.problems.reaction_diffusion1d.backstepping import feedback_rollout
from pdejepa.problems.reaction_diffusion1d.solver import (
    DEFAULT_CONFIG,
    ReactionDiffusionConfig,
)
from pdejepa.problems.transport1d.targets import TRACK_PREFIX, track_index, track_pulses
from pdejepa.target import Target, pulse_signal

__all__ = ["TRACK_PREFIX", "track_index", "tracking_target"]
TRANSPORT_EPISODE = 5.0  # seconds: the clock the transport's pulse trains are drawn on


@functools.lru_cache(maxsize=16)
def tracking_target(k: int, config: ReactionDiffusionConfig = DEFAULT_CONFIG) -> Target:
    """Member K of ``track:K``: backstepping plus its pulse train, from u0 = 0, exactly."""
    scale = config.T / TRANSPORT_EPISODE
    b, pulses = track_pulses(k)
    t = np.arange(1, config.n_steps + 1) * REACTION_DIFFUSION1D.dt
    signal = pulse_signal((b, [(c, mu * scale, w * scale) for c, mu, w in pulses]), t)
    states, actions = feedback_rollout(np.zeros((1, config.nx)), np.ones((1, config.n_steps)), signal[None],
                                       cfg=config)
    fields, acts = states[0, ..., None], actions[0]
    fields.setflags(write=False)
    acts.setflags(write=False)
    return Target(f"{TRACK_PREFIX}{k}", acts, fields)
