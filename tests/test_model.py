"""World model shapes, the residual rollout, the mask convention, history padding, and
checkpoint loading errors."""

import json

import pytest
import torch

from pdejepa.checkpoint import save_checkpoint
from pdejepa.model import MODEL_PRESETS, ModelConfig, WorldModel

CFG = MODEL_PRESETS["tiny"]


def _model(seed=0, cfg=CFG):
    torch.manual_seed(seed)
    return WorldModel(cfg).eval()


def test_encode_shapes_and_full_mask_equals_no_mask():
    m = _model()
    f = torch.randn(2, 3, 21, 21, 2)
    z = m.encode(f)
    assert z.shape == (2, 3, CFG.latent_dim)
    assert torch.equal(z, m.encode(f, torch.ones(2, 3, 21, 21)))
    assert torch.equal(z, m.encode(f.double()))  # float64 input (numpy's) is read in the weights' precision
    for bad in (torch.full((2, 3, 21, 21), 255, dtype=torch.uint8), torch.full((2, 3, 21, 21), 0.5)):
        with pytest.raises(ValueError, match=r"0 \(hidden\) and 1 \(observed\) only"):  # it would scale the fields
            m.encode(f, bad)
    with pytest.raises(ValueError, match="floating-point"):
        m.encode(f.to(torch.int64))
    with pytest.raises(TypeError, match="encode reads torch tensors"):  # (a numpy array: an AttributeError)
        m.encode(f.numpy())
    with pytest.raises(ValueError, match="at least one state"):  # (an empty batch: a reshape error)
        m.encode(f[:0])


def test_a_rollout_reads_float64_and_bf16_inputs_in_the_weights_precision():
    """float64 (numpy's) or bf16 histories were a dtype error inside the predictor's first layer."""
    m = _model()
    k, d = CFG.history, CFG.latent_dim
    z, a_hist, actions = torch.randn(2, k, d), torch.rand(2, k - 1) * 4, torch.rand(2, 3) * 4
    want = m.rollout(z, a_hist, actions)
    assert torch.equal(m.rollout(z.double(), a_hist.double(), actions.double()), want)
    assert m.rollout(z.bfloat16(), a_hist, actions).dtype == torch.float32


def test_hidden_pixels_do_not_reach_the_encoder_and_hidden_patches_use_the_mask_token():
    m = _model()
    f = torch.randn(4, 21, 21, 2)
    mask = (torch.rand(4, 21, 21) > 0.5).float()
    g = f.clone()
    g[mask == 0] = 1e3  # change only hidden values
    assert torch.allclose(m.encode(f, mask), m.encode(g, mask))
    g[mask == 0] = float("nan")  # a sensor's NaN where it measured nothing (NaN x 0 would be NaN)
    assert torch.equal(m.encode(f, mask), m.encode(g, mask))
    mask = torch.ones(1, 21, 21)
    mask[0, :3, :3] = 0  # exactly patch 0 hidden
    x, hidden = m.encoder.patches(f[:1] / CFG.field_scale, mask)
    assert hidden[0, 0] and not hidden[0, 1:].any()
    assert not torch.equal(m.encode(f[:1], mask), m.encode(f[:1]))


def test_residual_rollout_matches_manual_steps():
    m = _model()
    b, k, h, d = 3, CFG.history, 5, CFG.latent_dim
    z_hist, a_hist, acts = torch.randn(b, k, d), torch.rand(b, k - 1) * 4, torch.rand(b, h) * 4
    out = m.rollout(z_hist, a_hist, acts)
    assert out.shape == (b, h, d)
    zs, a_all = list(z_hist.unbind(1)), torch.cat([a_hist, acts], 1)
    for i in range(h):
        zh = torch.stack(zs[-k:], 1)
        delta = m.predictor.net(torch.cat([zh.flatten(1), (a_all[:, i:i + k] - 2.0) / 2.0], -1))
        zs.append(zh[:, -1] + delta)
        assert torch.allclose(out[:, i], zs[-1], atol=1e-6)
    for bad in ((z_hist[:, 1:], a_hist, acts), (z_hist[..., 1:], a_hist, acts), (z_hist, a_hist, acts[:, :0])):
        with pytest.raises(ValueError, match="must be"):  # a history, latent width or horizon of no rollout
            m.rollout(*bad)


def test_pad_history_rule():
    m = _model()
    z = torch.randn(2, 1, CFG.latent_dim)
    zh, ah = m.pad_history(z, torch.zeros(2, 0))
    assert zh.shape == (2, CFG.history, CFG.latent_dim) and torch.equal(zh[:, 0], z[:, 0])
    assert (zh == z).all() and (ah == CFG.pad_action).all()
    z6, a6 = torch.randn(2, 6, CFG.latent_dim), torch.rand(2, 5)
    zh, ah = m.pad_history(z6, a6)
    assert torch.equal(zh, z6[:, -4:]) and torch.equal(ah, a6[:, -3:])


def test_the_symlog_input_is_the_formula_and_the_cavity_reads_its_fields_linearly():
    """symlog: sign(x) log(1 + |x|) of x = u / field_scale (the transport problem's); the default
    (the cavity's, and every checkpoint written before the field existed) divides only."""
    import math

    from pdejepa.model.config import problem_fields

    t = ModelConfig(**problem_fields("transport1d"))
    assert (t.field_transform, t.field_scale) == ("symlog", 1.0)
    u = torch.tensor([-300.0, -1.0, -1e-3, 0.0, 0.02, 2.0, 50.0]).repeat(100 // 7 + 1)[:100, None]
    got = WorldModel(t).scale_fields(u)[:7, 0].tolist()
    want = [math.copysign(math.log(1 + abs(v)), v) for v in (-300.0, -1.0, -1e-3, 0.0, 0.02, 2.0, 50.0)]
    assert got == pytest.approx(want, rel=1e-6, abs=1e-9)
    assert CFG.field_transform == "linear"
    f = torch.randn(2, 21, 21, 2)
    assert torch.equal(_model().scale_fields(f), f / CFG.field_scale)
    old = {k: v for k, v in CFG.to_dict().items() if k != "field_transform"}  # a checkpoint before the field
    assert ModelConfig(**old).field_transform == "linear"
    with pytest.raises(ValueError, match="field_transform must be one of"):
        ModelConfig(**{**CFG.to_dict(), "field_transform": "log"})


def test_without_the_final_norm_the_latent_keeps_a_states_amplitude():
    """With the tokens' final LayerNorm a state and its multiples encode alike once the state
    dominates the patch embedding's constant (LN(W u + c) -> LN(W u)); without it the latent's
    distance from the zero state's grows in proportion. Checkpoints without the field have the norm."""
    from pdejepa.model.config import problem_fields

    torch.manual_seed(0)
    u = torch.randn(100, 1)
    for final_norm, lo, hi in ((True, 0.9, 1.1), (False, 1.9, 2.1)):
        cfg = ModelConfig(**{**problem_fields("transport1d"), "field_transform": "linear", "final_norm": final_norm})
        m = WorldModel(cfg).eval()
        with torch.no_grad():
            z = m.encode(torch.stack([0 * u, 1e3 * u, 2e3 * u]))
        ratio = float((z[2] - z[0]).norm() / (z[1] - z[0]).norm())
        assert lo < ratio < hi, (final_norm, ratio)
    assert isinstance(WorldModel(CFG).encoder.norm, torch.nn.LayerNorm)
    old = {k: v for k, v in CFG.to_dict().items() if k != "final_norm"}
    assert ModelConfig(**old).final_norm is True


def test_concat_pooling_lets_the_latent_span_more_than_the_width_and_mean_pooling_cannot():
    """The paper's mean pooling makes the latent an affine image of one width-dim mean: latents
    of many states span at most width dims. ``pool="concat"`` reads every token in order: they
    span all latent_dim dims. Checkpoints without the field pool by the mean."""
    from pdejepa.model.config import problem_fields

    torch.manual_seed(0)
    u = torch.randn(300, 100, 1)
    ranks = {}
    for pool in ("mean", "concat"):
        cfg = ModelConfig(**{**problem_fields("transport1d"), "field_transform": "linear", "pool": pool,
                             "width": 16, "heads": 2, "depth": 1, "latent_dim": 64})
        m = WorldModel(cfg).eval()
        with torch.no_grad():
            z = m.encode(u)
        ranks[pool] = int(torch.linalg.matrix_rank((z - z.mean(0)).double(), rtol=1e-6))
    assert ranks["mean"] <= 16 < ranks["concat"] == 64, ranks
    assert WorldModel(CFG).encoder.head.in_features == CFG.width
    old = {k: v for k, v in CFG.to_dict().items() if k != "pool"}
    assert ModelConfig(**old).pool == "mean"
    with pytest.raises(ValueError, match="pool must be one of"):
        ModelConfig(**{**CFG.to_dict(), "pool": "max"})


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        WorldModel.load(tmp_path / "missing")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "meta.json").write_text(json.dumps({"hello": 1}))
    with pytest.raises(ValueError, match="not a pdejepa checkpoint"):
        WorldModel.load(tmp_path / "foreign")
    m = _model()
    path = save_checkpoint(tmp_path / "ok", m.state_dict(), {"model_config": CFG.to_dict()})
    torch.manual_seed(5)
    state = torch.get_rng_state()
    loaded = WorldModel.load(path)
    assert torch.equal(torch.get_rng_state(), state)  # the caller's torch RNG: not advanced by the initial weights
    f = torch.randn(1, 21, 21, 2)
    assert torch.equal(loaded.encode(f), m.encode(f)) and loaded.checkpoint_id
    other = ModelConfig(**{**CFG.to_dict(), "latent_dim": 8, "predictor_hidden": (32, 32)})
    bad = save_checkpoint(tmp_path / "other", m.state_dict(), {"model_config": other.to_dict()})
    with pytest.raises(ValueError, match="does not match this model config"):
        WorldModel.load(bad)
    (path / "model.safetensors").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="corrupt"):
        WorldModel.load(path)


def _plain_candidate_rollout(m, z_hist, a_hist, acts):
    """The reference: ``rollout`` on the history repeated for every candidate."""
    b, n, h = acts.shape
    plain = m.rollout(z_hist.repeat_interleave(n, 0), a_hist.repeat_interleave(n, 0), acts.reshape(b * n, h))
    return plain.reshape(b, n, h, -1)


@pytest.mark.parametrize("h", [1, 3, 5, 9])  # shorter than, equal to and beyond the history window
def test_candidate_rollout_equals_rollout_on_repeated_history(h):
    m = _model(cfg=ModelConfig(**{**CFG.to_dict(), "predictor_hidden": (32, 32)}))
    b, n, k, d = 2, 7, CFG.history, CFG.latent_dim
    z_hist, a_hist = torch.randn(b, k, d), torch.rand(b, k - 1) * 4
    roll = m.candidate_rollout(z_hist, a_hist)
    for acts in (torch.rand(b, n, h) * 4, torch.rand(b, n + 2, h) * 4):  # one preparation, many calls
        fast = roll(acts)
        assert fast.shape == acts.shape + (d,) and not fast.requires_grad  # planning only: no graph kept
        assert torch.allclose(fast, _plain_candidate_rollout(m, z_hist, a_hist, acts), atol=1e-5)
    with pytest.raises(ValueError, match=r"actions must be \(2, N, H\)"):
        roll(torch.rand(3, n, h))


def _plan_and_gradient(rollout, z_hist, a_hist, acts, weight):
    """A rollout's latents of plans ``acts`` and the gradient of sum(weight * latents) by autograd."""
    x = acts.clone().requires_grad_(True)
    z = rollout(z_hist, a_hist, x)
    (g,) = torch.autograd.grad((weight * z).sum(), x)
    return z.detach(), g


@pytest.mark.parametrize("h", [1, 3, 5, 9])  # shorter than, equal to and beyond the history window
@pytest.mark.parametrize("history", [1, 4])
def test_plan_rollout_and_its_gradient_equal_autograd_through_rollout(h, history):
    """The reference is autograd through the plain ``rollout``: the hand-written reverse pass must
    give its gradient (for a loss that weighs every latent of every step differently)."""
    m = _model(cfg=ModelConfig(**{**CFG.to_dict(), "predictor_hidden": (32, 24), "history": history}))
    b, k, d = 3, history, CFG.latent_dim
    z_hist, a_hist = torch.randn(b, k, d), torch.rand(b, k - 1) * 4
    roll = m.plan_rollout(z_hist, a_hist)
    for acts in (torch.rand(b, h) * 4, torch.rand(b, h) * 4):  # one preparation, many calls
        weight = torch.randn(b, h, d)
        z_ref, g_ref = _plan_and_gradient(m.rollout, z_hist, a_hist, acts, weight)
        z, g = _plan_and_gradient(lambda _z, _a, x: roll(x), z_hist, a_hist, acts, weight)
        torch.testing.assert_close(z, z_ref, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(g, g_ref, rtol=1e-4, atol=1e-5)
        assert g.abs().max() > 0
        with torch.no_grad():  # without autograd: the latents alone, no graph
            plain = roll(acts)
        assert not plain.requires_grad and torch.equal(plain, z)
    with pytest.raises(ValueError, match=r"actions must be \(3, H\)"):
        roll(torch.rand(2, h))


@pytest.mark.parametrize("h", [1, 3, 5, 9])  # shorter than, equal to and beyond the history window
@pytest.mark.parametrize("history", [1, 4])
def test_plan_linearisation_is_the_rollout_and_its_jacobian_by_autograd(h, history):
    """The reference is torch.func.jacfwd through the plain ``rollout``, episode by episode: the
    hand-carried tangents must give its Jacobian (every latent by every action)."""
    m = _model(cfg=ModelConfig(**{**CFG.to_dict(), "predictor_hidden": (32, 24), "history": history}))
    b, k, d = 3, history, CFG.latent_dim
    z_hist, a_hist = torch.randn(b, k, d), torch.rand(b, k - 1) * 4
    lin = m.plan_linearisation(z_hist, a_hist)
    for acts in (torch.rand(b, h) * 4, torch.rand(b, h) * 4):  # one preparation, many calls
        one = lambda z, a, x: m.rollout(z[None], a[None], x[None])[0]  # noqa: E731
        jac_ref = torch.func.vmap(torch.func.jacfwd(one, argnums=2))(z_hist, a_hist, acts)  # (B, H, D, H)
        z, jac = lin(acts)
        torch.testing.assert_close(z, m.rollout(z_hist, a_hist, acts), rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(jac, jac_ref, rtol=1e-4, atol=1e-6)
        assert jac.abs().max() > 0 and torch.count_nonzero(jac[:, 0, :, 1:]) == 0  # none on a later action
        alone, none = lin(acts, jacobian=False)
        assert none is None  # the latents alone: GEMMs of fewer rows, the same values up to rounding
        torch.testing.assert_close(alone, z, rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match=r"actions must be \(3, H\)"):
        lin(torch.rand(2, h))
    z, jac = m.plan_linearisation(z_hist, a_hist, torch.bfloat16)(acts)  # bf16 layers, fp32 latents
    assert z.dtype == jac.dtype == torch.float32 and not torch.equal(jac, jac_ref)
    assert torch.nn.functional.cosine_similarity(jac.flatten(), jac_ref.flatten(), dim=0) > 0.99


def test_plan_rollout_in_bf16_follows_the_fp32_gradient():
    m = _model(cfg=ModelConfig(**{**CFG.to_dict(), "predictor_hidden": (32, 32)}))
    b, k, d = 2, CFG.history, CFG.latent_dim
    z_hist, a_hist, acts, weight = torch.randn(b, k, d), torch.rand(b, k - 1) * 4, torch.rand(b, 5) * 4, torch.randn(b, 5, d)
    z_ref, g_ref = _plan_and_gradient(m.rollout, z_hist, a_hist, acts, weight)
    roll = m.plan_rollout(z_hist, a_hist, torch.bfloat16)
    z, g = _plan_and_gradient(lambda _z, _a, x: roll(x), z_hist, a_hist, acts, weight)
    assert z.dtype == g.dtype == torch.float32 and not torch.equal(z, z_ref)  # bf16 did run
    assert torch.allclose(z, z_ref, atol=0.05 * z_ref.abs().max().item())
    assert torch.nn.functional.cosine_similarity(g.flatten(), g_ref.flatten(), dim=0) > 0.99


def test_candidate_rollout_in_bf16_matches_the_plain_rollout():
    m = _model(cfg=ModelConfig(**{**CFG.to_dict(), "predictor_hidden": (32, 32)}))
    b, n, k, d = 2, 5, CFG.history, CFG.latent_dim
    z_hist, a_hist, acts = torch.randn(b, k, d), torch.rand(b, k - 1) * 4, torch.rand(b, n, 5) * 4
    ref = _plain_candidate_rollout(m, z_hist, a_hist, acts)
    low = m.candidate_rollout(z_hist, a_hist, torch.bfloat16)(acts)
    assert low.shape == ref.shape and low.dtype == torch.float32  # written into the fp32 buffer
    assert torch.allclose(low, ref, atol=0.05 * ref.abs().max().item())
    assert not torch.equal(low, ref)  # bf16 did run


def test_a_checkpoint_has_the_permissions_mkdir_and_open_give(tmp_path):
    """save_checkpoint writes into a temporary folder (mkdtemp: owner-only) and renames it: the
    checkpoint is readable by whoever a folder and files made under the umask are."""
    import os

    umask = os.umask(0o022)
    try:
        path = save_checkpoint(tmp_path / "ckpt", WorldModel(CFG).state_dict(), {"model_config": CFG.to_dict()})
        (tmp_path / "plain").mkdir()
    finally:
        os.umask(umask)
    assert path.stat().st_mode & 0o777 == (tmp_path / "plain").stat().st_mode & 0o777 == 0o755
    # its files as open() makes them: the weights too (safetensors writes them owner-only)
    assert {f.name: f.stat().st_mode & 0o777 for f in path.iterdir()} == {"model.safetensors": 0o644,
                                                                         "meta.json": 0o644}
