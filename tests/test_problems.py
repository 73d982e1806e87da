"""The problem interface: the registry, the walls, each plant against its simulator, the 1D
encoder, and the transport corpus (branches, policies, reading it back)."""

import json
import re
import h5py
import numpy as np
import pytest
import torch

from pdejepa.cli import main
from pdejepa.data.config import DataConfig, preset
from pdejepa.data.dataset import TrajectoryDataset
from pdejepa.data.generate import generate
from pdejepa.problems.transport1d import solver as tp
from pdejepa.eval.registry import build_controller
from pdejepa.eval.runner import run_episodes
from pdejepa.model import WorldModel
from pdejepa.model.config import MODEL_PRESETS, ModelConfig, model_preset
from pdejepa.problem import PROBLEMS, get_problem

TRANSPORT = get_problem("transport1d")


def test_the_registry_names_every_problem_and_refuses_others():
    assert set(PROBLEMS) == {"ns2d", "transport1d", "reaction_diffusion1d"}
    assert get_problem("ns2d").state_shape == (21, 21, 2) and TRANSPORT.state_shape == (100, 1)
    with pytest.raises(ValueError, match="unknown problem 'heat'; known: ns2d, transport1d, reaction_diffusion1d"):
        get_problem("heat")


def test_the_cavity_presets_are_the_problem_built_ones_and_old_checkpoint_configs_load():
    for name in MODEL_PRESETS:
        assert model_preset(name, "ns2d") == MODEL_PRESETS[name]
    legacy = {k: v for k, v in MODEL_PRESETS["cpu"].to_dict().items() if k not in ("problem", "dims")}
    assert ModelConfig.from_dict(legacy) == MODEL_PRESETS["cpu"]
    with pytest.raises(ValueError, match="a model of problem transport1d takes states"):
        ModelConfig.from_dict({**legacy, "problem": "transport1d"})


def test_the_1d_encoder_patches_along_x_and_a_hidden_patch_is_the_mask_token():
    torch.manual_seed(0)
    model = WorldModel(model_preset("tiny", "transport1d")).eval()
    cfg = model.config
    assert (cfg.dims, cfg.grid, cfg.patch, cfg.n_tokens, cfg.stride) == (1, 100, 5, 20, 2)
    u = torch.randn(3, 100, 1)
    x, hidden = model.encoder.patches(u, torch.ones(3, 100))
    np.testing.assert_array_equal(x[:, 2, 0::2].numpy(), u[:, 10:15, 0].numpy())  # patch 2 holds nodes 10..14
    mask = torch.ones(3, 100)
    mask[:, 10:15] = 0
    other = u.clone()
    other[:, 10:15] = 99.0  # values under a hidden patch never reach the network
    assert torch.equal(model.encode(u, mask), model.encode(other, mask))
    assert model.encoder.patches(u, mask)[1][:, 2].all()


def test_transport_backstepping_through_the_runner_is_the_batched_rollout():
    plant = TRANSPORT.make_plant()
    target = plant.target("zero")
    seeds = list(range(8))
    ep = run_episodes(build_controller("backstepping", problem=TRANSPORT), target, seeds)
    ref = tp.rollout(tp.gym_initial_states(seeds), tp.backstepping_policy())
    np.testing.assert_array_equal(ep.returns, ref.returns)
    np.testing.assert_array_equal(ep.fields[..., 0], ref.states)


def test_transport_constant_controller_is_bounded_by_the_problem_box():
    with pytest.raises(ValueError, match=r"constant action must be in \[-20, 20\] for transport1d"):
        build_controller("constant-25", problem=TRANSPORT)
    with pytest.raises(ValueError, match="unknown controller 'ke-tracking' for transport1d"):
        build_controller("ke-tracking", problem=TRANSPORT)  # the cavity's


def test_simulate_prints_backstepping_beside_the_notebook(capsys):
    assert main(["simulate", "--problem", "transport1d", "--controller", "backstepping", "--seeds", "0-4"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["published"] == {"backstepping": 243.06, "ppo": 189.98, "sac": 179.90}
    from pdejepa.problems.transport1d import solver as tp

    ref = tp.rollout(tp.gym_initial_states(range(5)), tp.backstepping_policy())
    assert res["controller"] == "backstepping" and res["reward_mean"] == pytest.approx(ref.returns.mean(), rel=1e-12)


@pytest.fixture(scope="module")
def transport_corpus(tiny_transport_corpus):
    return tiny_transport_corpus


def test_the_transport_corpus_branches_share_their_prefix_and_actions_follow_the_policies(transport_corpus):
    cfg = preset("tiny", "transport1d")
    with h5py.File(transport_corpus, "r") as f:
        frames, actions, parent, step = f["fields"][()], f["actions"][()], f["parent"][()], f["branch_step"][()]
        assert frames.shape == (14, 51, 100, 1) and actions.shape == (14, 50)
    branches = np.where(parent >= 0)[0]
    assert len(branches) == cfg.n_groups * cfg.branches_per_parent
    for i in branches:
        n = step[i]
        np.testing.assert_array_equal(frames[i, :n + 1], frames[parent[i], :n + 1])
        np.testing.assert_array_equal(actions[i, :n], actions[parent[i], :n])
    assert np.abs(actions).max() <= 20
    # every stored step is the affine map of the stored state and action (float32 storage aside)
    sim = tp.solver()
    u = frames[:, :-1, :, 0].astype(np.float64).reshape(-1, 100)
    nxt = sim.step(u, actions.reshape(-1).astype(np.float64)).reshape(14, 50, 100)
    np.testing.assert_allclose(nxt, frames[:, 1:, :, 0], rtol=1e-5, atol=1e-4)


def test_the_drift_and_random_gain_families_act_as_documented():
    """drift: a small open-loop level, then backstepping; random_gain: a fresh gain every step."""
    from pdejepa.problems.transport1d.corpus import draw_policy

    for seed in range(20):
        g, o = draw_policy("drift", 50, np.random.default_rng(seed))
        length = int(np.argmax(g > 0))
        assert 6 <= length <= 15 and (g[:length] == 0).all() and (g[length:] == 1).all()
        # the level is one value in [-3, 3]; the rest is the per-trajectory exploration noise (s0 <= 5)
        assert abs(np.median(o[:length])) < 3 + 5 * 3
        g, o = draw_policy("random_gain", 50, np.random.default_rng(seed))
        assert (g >= 0).all() and (g <= 1.5).all() and len(np.unique(g)) == 50
    levels = [np.mean(draw_policy("drift", 50, np.random.default_rng(s))[1][:6]) for s in range(400)]
    assert abs(np.mean(levels)) < 0.5 and np.max(np.abs(levels)) < 3 + 5 * 2  # centred, small


def test_the_transport_corpus_reads_back_with_its_problem(transport_corpus):
    ds = TrajectoryDataset(transport_corpus)
    assert ds.config.problem == "transport1d"


def test_a_corpus_config_with_another_problems_families_is_refused(tmp_path):
    with pytest.raises(ValueError, match="family_weights needs non-negative weights for exactly"):
        DataConfig(problem="transport1d", family_weights=preset("tiny").family_weights)
    with pytest.raises(ValueError, match=r"exclusion_targets must be among transport1d's targets \('zero',\)"):
        DataConfig(problem="transport1d", exclusion_targets=("linear",))
    assert DataConfig(problem="transport1d").family_weights == {f: 1.0 for f in TRANSPORT.families}
    with pytest.raises(ValueError, match=r"the transport corpus acts every step \(stride 1\), got stride 2"):
        generate(preset("tiny", "transport1d", stride=2), tmp_path / "t.h5", progress=False)
    assert not (tmp_path / "t.h5").exists()


@pytest.mark.parametrize("config, change, needle", [
    ("ns2d", dict(dt=0.0), "the cavity's dt must be a finite number > 0"),
    ("ns2d", dict(density=-1.0), "density must be"),  # (it simulated as +1)
    ("ns2d", dict(viscosity=float("nan"), dx=0.0), "dx, viscosity must be finite numbers > 0"),
    ("transport1d", dict(dt=0.0), "the TransportConfig's dt must be"),
    ("transport1d", dict(c_low=5.0, c_high=1.0), "c_low <= c_high"),
    ("reaction_diffusion1d", dict(control_sample_rate=1e-6), "dt <= control_sample_rate <= T"),
    ("reaction_diffusion1d", dict(T=float("inf")), "T must be"),
])
def test_a_simulator_config_refuses_a_step_grid_or_constant_that_cannot_simulate(config, change, needle):
    """A zero step or viscosity was a ZeroDivisionError, a NaN one simulated NaN, a negative density
    ran as a positive one."""
    from pdejepa.problems.ns2d.solver import NSConfig
    from pdejepa.problems.reaction_diffusion1d.solver import ReactionDiffusionConfig
    from pdejepa.problems.transport1d.solver import TransportConfig

    kind = {"ns2d": NSConfig, "transport1d": TransportConfig, "reaction_diffusion1d": ReactionDiffusionConfig}[config]
    kind()  # the Gym's own settings
    with pytest.raises(ValueError, match=re.escape(needle)):
        kind(**change)
