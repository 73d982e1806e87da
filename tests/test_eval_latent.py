"""The latent-MPPI controller's bookkeeping: history, once-per-episode target encoding, goal
times, determinism."""

import numpy as np
import pytest
import torch

from pdejepa.envs.targets import load_target
from pdejepa.eval.latent import LatentMPPIController
from pdejepa.model import MODEL_PRESETS, WorldModel
from pdejepa.plan.costs import OPERATING_POINTS
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.plan.probe import LinearProbe, ProbeInfo

TARGET = load_target("linear")


class SpyModel(WorldModel):
    def __init__(self):
        torch.manual_seed(0)
        super().__init__(MODEL_PRESETS["tiny"])
        self.eval()
        self.encoded, self.histories = [], []

    def encode(self, fields, mask=None):
        self.encoded.append(tuple(fields.shape))
        return super().encode(fields, mask)

    def pad_history(self, z_seen, a_seen):
        self.histories.append((z_seen.clone(), a_seen.clone()))
        return super().pad_history(z_seen, a_seen)


def controller(name="latent-reward", model=None, seed=0):
    model = model or SpyModel()
    d = model.config.latent_dim
    probe = LinearProbe(torch.ones(d) / d, torch.zeros(()), ProbeInfo("ke", "x", 0.0, 0.0))
    return LatentMPPIController(model, OPERATING_POINTS[name], name, probe, mppi=MPPIConfig(n_samples=32), seed=seed)


def run(ctrl, n_steps=6, b=2):
    ctrl.reset(TARGET, b)
    rng = np.random.default_rng(0)
    meas = [rng.normal(size=(b, 21, 21, 2)) for _ in range(n_steps)]
    acts = [ctrl.act(m, 2 * i) for i, m in enumerate(meas)]
    return meas, acts


def test_history_holds_the_last_k_measurements_and_executed_actions():
    ctrl = controller()
    meas, acts = run(ctrl)
    model = ctrl.model
    z_seen, a_seen = model.histories[-1]
    with torch.inference_mode():
        expected = torch.stack([WorldModel.encode(model, torch.tensor(m, dtype=torch.float32)) for m in meas[-4:]], 1)
    torch.testing.assert_close(z_seen, expected)
    np.testing.assert_allclose(a_seen.numpy(), np.stack(acts[-4:-1], 1), rtol=1e-6)
    assert [h[0].shape[1] for h in model.histories] == [1, 2, 3, 4, 4, 4]  # padded by the model at the start


def test_target_is_encoded_once_per_episode_and_goals_are_two_native_steps_apart():
    ctrl = controller()
    run(ctrl, n_steps=2)
    assert ctrl.model.encoded.count((200, 21, 21, 2)) == 1 and len(ctrl.model.encoded) == 3
    with torch.inference_mode():
        z_star = WorldModel.encode(ctrl.model, torch.tensor(TARGET.fields, dtype=torch.float32))
    torch.testing.assert_close(ctrl._cost(10).goal, z_star[[12, 14, 16, 18, 20]])
    torch.testing.assert_close(ctrl._cost(196).goal, z_star[[198, 199, 199, 199, 199]])


def test_observable_goals_and_the_setpoint():
    ctrl = controller("ke-reward")
    ctrl.reset(TARGET, 1)
    ke = (TARGET.fields ** 2).sum(axis=(1, 2, 3)) / (2 * 21 * 21)
    np.testing.assert_allclose(ctrl._cost(0).goal.numpy(), ke[[2, 4, 6, 8, 10]], rtol=1e-6)
    reg = controller("ke-regulate")
    reg.reset(TARGET, 1)
    assert reg._cost(40).goal.item() == pytest.approx(0.232)


def test_deterministic_under_a_seed_and_observable_costs_need_a_probe():
    a1, a2, a3 = (run(controller(seed=s))[1] for s in (5, 5, 6))
    np.testing.assert_array_equal(np.stack(a1), np.stack(a2))
    assert not np.array_equal(np.stack(a1), np.stack(a3))
    with pytest.raises(ValueError, match="needs a probe"):
        LatentMPPIController(SpyModel(), OPERATING_POINTS["ke-reward"], "ke-reward")


def test_a_per_step_probe_must_match_the_planner_horizon():
    model = SpyModel()
    d = model.config.latent_dim
    probe = LinearProbe(torch.ones(3, d) / d, torch.zeros(3), ProbeInfo("ke", "x", [0.0] * 3, 0.0, per_step=True))
    with pytest.raises(ValueError, match="fitted per step for H = 3"):
        LatentMPPIController(model, OPERATING_POINTS["ke-reward"], "ke-reward", probe, mppi=MPPIConfig(horizon=5))
    ctrl = LatentMPPIController(model, OPERATING_POINTS["ke-reward"], "ke-reward", probe,
                                mppi=MPPIConfig(n_samples=8, horizon=3))
    _, acts = run(ctrl, n_steps=2)
    assert all(np.isfinite(a).all() for a in acts)
