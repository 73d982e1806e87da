"""The transport PDE's plant: the exact affine step map, the Gym's seeded u0 = c, the
stabilisation goal u = 0, the moving profiles track:K and the Gym's TunedReward1D."""

from __future__ import annotations

import hashlib

import numpy as np
import torch

from pdejepa.problems.transport1d import solver as tp
from pdejepa.target import Target
from pdejepa.problems.transport1d.targets import track_index, tracking_target
from pdejepa.problems.gym1d import Gym1DPlant
from pdejepa.problems.transport1d import TRANSPORT1D

SimulatorConfig = tp.TransportConfig


class TransportPlant(Gym1DPlant):
    problem = TRANSPORT1D
    # The Gym's HyperbolicPDEExample notebook, 50 episodes (its PPO and SAC policies are trained
    # there, ours by `pdejepa rl train`): mean episode reward.
    published_returns = {"backstepping": 243.06, "ppo": 189.98, "sac": 179.90}
    published_source = "PDE Control Gym, HyperbolicPDEExample.ipynb (50 episodes; gym_version 2025-01)"

    solver_module, label = tp, "transport"

    def target(self, spec: str) -> Target:
        k = track_index(spec)
        if k is not None:
            return tracking_target(k, self.config)
        if spec not in TRANSPORT1D.targets:
            raise ValueError(f"the transport problem's goal is one of {TRANSPORT1D.targets} or a moving profile "
                             f"track:K (K an integer), got {spec!r}")
        n = TRANSPORT1D.n_steps
        fields, actions = np.zeros((n + 1,) + TRANSPORT1D.state_shape), np.zeros(n)
        fields.setflags(write=False)
        actions.setflags(write=False)
        return Target(spec, actions, fields)

    def candidate_rollout(self, state, candidates, t, stride, dtype):
        u = torch.as_tensor(np.asarray(state, dtype=np.float64))[:, None].expand(*candidates.shape[:2], -1)
        out = []
        for h in range(candidates.shape[2]):
            for k in range(stride):
                u = self.sim.step(u, candidates[..., h], min(t + h * stride + k, self.config.n_steps - 1))
                out.append(u)
        return torch.stack(out, dim=2)[..., None]

    def schedule_returns(self, state, target):
        """The Gym's reward of the 50 boundary values through the exact differentiable step map."""
        u = torch.as_tensor(np.asarray(state, dtype=np.float64))
        return lambda actions: tp.rollout(u, actions, self.config).returns

    def start_schedule(self, state, target):
        """Backstepping's own closed-loop schedule: the reward jumps at the terminal norm limit (the
        bonus needs ||u_T|| < 20), so the search starts inside it."""
        start = tp.rollout(np.asarray(state, dtype=np.float64), tp.backstepping_policy(self.config), self.config)
        return start.actions, start.returns

    def numerics(self):
        """The affine step maps' SHA-256 (matrix powers: their last bits depend on the BLAS) and versions."""
        h = hashlib.sha256()
        for m in tp.step_maps(self.config):
            h.update(np.ascontiguousarray(m).tobytes())
        return {"step_maps_sha256": h.hexdigest(), "numpy": np.__version__, "torch": torch.__version__}

    def draw_chunk(self, cfg, chunk, lay):
        from pdejepa.problems.transport1d import corpus as transport_corpus

        return transport_corpus.draw_chunk(cfg, chunk, lay, self.config)

    def simulate_chunk(self, plan):
        from pdejepa.problems.transport1d import corpus as transport_corpus

        return transport_corpus.simulate_chunk(plan, self.config)

    def native_returns(self, frames, target, actions):
        return tp.step_rewards(frames[..., 0], self.sim.prepare(frames[:, 0, :, 0], actions)[1], self.config)[0].sum(axis=-1)


def make_plant() -> TransportPlant:
    return TransportPlant()

