"""Counterfactual branching rollouts: one simulated prefix, several continuations.

A branch row runs in the same batch as its parent; while it is inside the shared prefix its
state (velocity and the pressure warm start) is replaced after every step by its parent's,
so its first ``branch_step`` frames *are* the parent's and its continuation starts from the
parent's exact simulated state, bit for bit.
"""

from __future__ import annotations

import numpy as np
import torch

from pdejepa.problems.ns2d.solver import DEFAULT_CONFIG, NSConfig, NSState, solver


def branching_rollout(fields0: np.ndarray, actions: np.ndarray, parent: np.ndarray, branch_step: np.ndarray,
                      cfg: NSConfig = DEFAULT_CONFIG) -> np.ndarray:
    """Frames (B, T+1, ny, nx, 2) float32 of a batch in which row i with ``branch_step[i] = n
    >= 0`` shares frames 0..n with row ``parent[i]`` (a root of the same batch, ``-1`` means
    none). Computed in float64 on the CPU with the exact Gym scheme, stored as float32."""
    sim = solver(cfg)
    b, steps = actions.shape
    acts = torch.from_numpy(np.ascontiguousarray(actions, np.float64))
    state = sim.initial_state(torch.from_numpy(np.ascontiguousarray(fields0, np.float64)))
    own = torch.arange(b)
    src = torch.from_numpy(np.where(parent >= 0, parent, np.arange(b)))
    step = torch.from_numpy(np.asarray(branch_step))
    out = torch.empty((b, steps + 1) + cfg.field_shape, dtype=torch.float32)
    out[:, 0] = state.fields
    for k in range(steps):
        state = sim.step(state, acts[:, k])
        idx = torch.where(step >= k + 1, src, own)
        state = NSState(*(x[idx] for x in state))
        out[:, k + 1] = state.fields
    return out.numpy()
