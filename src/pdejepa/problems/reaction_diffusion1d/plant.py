"""The reaction-diffusion PDE's plant: the exact affine step map, the Gym's seeded u0 = c, the
stabilisation goal u = 0, the moving profiles track:K and the Gym's TunedReward1D."""

from __future__ import annotations

import hashlib
from typing import ClassVar

import numpy as np
import torch

from pdejepa.controller import hold
from pdejepa.problems.gym1d import Gym1DPlant
from pdejepa.problems.reaction_diffusion1d import REACTION_DIFFUSION1D
from pdejepa.problems.reaction_diffusion1d import solver as rd
from pdejepa.problems.reaction_diffusion1d.backstepping import feedback_returns
from pdejepa.problems.reaction_diffusion1d.targets import track_index, tracking_target
from pdejepa.target import Target

SimulatorConfig = rd.ReactionDiffusionConfig
P = REACTION_DIFFUSION1D


class ReactionDiffusionPlant(Gym1DPlant):
    problem = P
    # The Gym's ParabolicPDEExample notebook, 50 unseeded episodes (its PPO and SAC policies are
    # trained there): mean episode reward.
    published_returns: ClassVar[dict[str, float]] = {"backstepping": 298.9836057573114, "ppo": 293.1945725610494, "sac": 233.1117089444494}
    published_source = "PDE Control Gym, ParabolicPDEExample.ipynb (50 unseeded episodes)"

    solver_module, label = rd, "reaction-diffusion"

    def target(self, spec: str) -> Target:
        k = track_index(spec)
        if k is not None:
            return tracking_target(k, self.config)
        if spec not in P.targets:
            raise ValueError(f"the reaction-diffusion problem's goal is one of {P.targets} or a moving profile "
                             f"track:K (K an integer), got {spec!r}")
        fields, actions = np.zeros((P.n_steps + 1,) + P.state_shape), np.zeros(P.n_steps)
        fields.setflags(write=False)
        actions.setflags(write=False)
        return Target(spec, actions, fields)

    def candidate_rollout(self, state, candidates, t, stride, dtype):
        """Every native step of each candidate (B, N, H), each value held ``stride`` steps: one
        product per native step for all B N candidates."""
        u = torch.as_tensor(np.asarray(state, dtype=np.float64), dtype=dtype)[:, None].expand(*candidates.shape[:2], -1)
        out = []
        for a in candidates.to(dtype).unbind(-1):
            for _ in range(stride):
                u = self.sim.step(u, a)
                out.append(u)
        return torch.stack(out, dim=2)[..., None]

    def schedule_returns(self, state, target):
        """The Gym's reward of the 50 held boundary values (each held ``hold`` steps) through the
        exact differentiable step map."""
        u = torch.as_tensor(np.asarray(state, dtype=np.float64))
        return lambda actions: rd.rollout(u, hold(actions, P.hold, P.n_steps), self.config).returns

    def start_schedule(self, state, target):
        """Backstepping decided every ``hold`` steps (its reward is the per-millisecond one's, within
        0.9: docs/reaction_diffusion1d.md): the reward jumps at the terminal norm limit (the bonus
        needs ||u_T|| < 20), so the search starts inside it."""
        n = len(state)
        actions, returns = feedback_returns(state, np.ones((n, P.n_steps)), np.zeros((n, P.n_steps)), P.hold,
                                            self.config)
        return actions[:, ::P.hold], returns

    def numerics(self):
        """The affine step map's SHA-256 (matrix powers: their last bits depend on the BLAS) and versions."""
        h = hashlib.sha256()
        for m in rd.affine_map(self.config):
            h.update(np.ascontiguousarray(m).tobytes())
        return {"step_map_sha256": h.hexdigest(), "numpy": np.__version__, "torch": torch.__version__}

    def draw_chunk(self, cfg, chunk, lay):
        from pdejepa.problems.reaction_diffusion1d import corpus

        return corpus.draw_chunk(cfg, chunk, lay, self.config)

    def simulate_chunk(self, plan):
        from pdejepa.problems.reaction_diffusion1d import corpus

        return corpus.simulate_chunk(plan, self.config)

    def native_returns(self, frames, target, actions):
        return rd.step_rewards(frames[..., 0], self.sim.prepare(frames[:, 0, :, 0], actions)[1], self.config)[0].sum(axis=-1)


def make_plant() -> ReactionDiffusionPlant:
    return ReactionDiffusionPlant()
