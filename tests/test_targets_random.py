"""The random:K family of unseen goals: seeded by K alone, inside its documented ranges, the
documented formula sampled as A, B, C are, refused when malformed, usable wherever a target
is (``resolve_target``, ``pdejepa data audit``), and audited as a range without figures."""

import json

import h5py
import math

import numpy as np
import pytest

from pdejepa.cli import main
from pdejepa.problems.ns2d.audit import audit, expand_schedules
from pdejepa.problems.ns2d import targets
from pdejepa.problems.ns2d.targets import (PULSES, RANDOM_FAMILY_SEED, load_target, pulse_signal, random_pulses,
                                  schedule)
from pdejepa.eval.cli import resolve_target

T_FRAMES = np.arange(200) * 1e-3  # t_j = j dt: a(t_0) is the initial lid, a_k = a(t_{k+1})
KS = range(200)


def _plain(a0, pulses, t):
    out = np.full_like(t, a0)
    for c, mu, s in pulses:
        out = out + c * np.exp(-0.5 * ((t - mu) / s) ** 2)
    return np.clip(out, 0.0, 4.0)


def _redraw(k):
    """The documented draw, written out independently: a0, n, signs, |c|, mu, sigma."""
    rng = np.random.default_rng([RANDOM_FAMILY_SEED, k])
    a0 = rng.uniform(2.0, 2.8)
    n = rng.integers(2, 5)
    c = rng.choice([-1.0, 1.0], n) * rng.uniform(0.6, 1.4, n)
    mu, sigma = rng.uniform(0.02, 0.18, n), rng.uniform(0.006, 0.020, n)
    return a0, sorted(zip(c, mu, sigma), key=lambda p: p[1])


def test_same_k_same_schedule_whatever_the_global_state_or_call_order():
    first = schedule("random:123")
    np.random.seed(0)
    np.random.uniform(size=10)
    [random_pulses(k) for k in (5, 122, 124)]
    np.random.seed(99)
    again = schedule("random:123")
    assert first[0] == again[0] and np.array_equal(first[1], again[1])
    assert random_pulses(123) == random_pulses(123)
    # pinned: the family was fixed before any result and must never drift
    a0, pulses = random_pulses(100)
    assert a0 == pytest.approx(2.337623499343038, abs=1e-15) and len(pulses) == 2
    assert pulses[0] == pytest.approx((1.151236518530712, 0.07447920484175065, 0.017326849561928287), abs=1e-15)


def test_different_k_differ_and_stay_in_the_action_range():
    acts = np.stack([schedule(f"random:{k}")[1] for k in KS])
    assert acts.shape == (200, 199)
    assert len(np.unique(acts, axis=0)) == len(KS)
    assert acts.min() >= 0.0 and acts.max() <= 4.0
    unclipped = np.stack([pulse_signal(random_pulses(k), T_FRAMES) for k in KS])
    assert (unclipped > 4.0).any()  # the clip is part of the family, and it matters for some K


def test_parameters_within_the_documented_ranges():
    counts = set()
    signs = set()
    for k in KS:
        a0, pulses = random_pulses(k)
        assert 2.0 <= a0 <= 2.8
        assert len(pulses) in (2, 3, 4)
        counts.add(len(pulses))
        for c, mu, s in pulses:
            assert 0.6 <= abs(c) <= 1.4 and 0.02 <= mu <= 0.18 and 0.006 <= s <= 0.020
            signs.add(np.sign(c))
        assert [p[1] for p in pulses] == sorted(p[1] for p in pulses)
    assert counts == {2, 3, 4} and signs == {-1.0, 1.0}
    # the constants the docstring names are the ones drawn from
    assert (targets.RANDOM_BASELINE, targets.RANDOM_N_PULSES, targets.RANDOM_AMPLITUDE, targets.RANDOM_CENTRE,
            targets.RANDOM_WIDTH) == ((2.0, 2.8), (2, 4), (0.6, 1.4), (0.02, 0.18), (0.006, 0.020))


@pytest.mark.parametrize("k", [0, 7, 100, 2**31 - 1])
def test_signal_is_the_documented_formula_sampled_like_a_b_c(k):
    a0, pulses = _redraw(k)
    got_a0, got = random_pulses(k)
    assert got_a0 == a0 and got == [tuple(float(v) for v in q) for q in pulses]
    lid, acts = schedule(f"random:{k}")
    plain = _plain(a0, pulses, T_FRAMES)
    assert lid == pytest.approx(plain[0], abs=1e-12)
    np.testing.assert_allclose(acts, plain[1:], rtol=0, atol=1e-12)


def test_pulse_signal_is_the_gaussian_pulse_sum_of_its_parameters():
    for a0, pulses in PULSES.values():
        plain = [a0 + sum(c * math.exp(-0.5 * ((t - mu) / s) ** 2) for c, mu, s in pulses) for t in T_FRAMES]
        np.testing.assert_allclose(pulse_signal((a0, pulses), T_FRAMES), plain, rtol=0, atol=1e-13)


@pytest.mark.parametrize("spec", ["random:", "random:x", "random:-1", "random:1.5", "random: 3", "random:+3",
                                  "random:2147483648", "random:1-3"])
def test_bad_specs_name_the_expected_form(spec):
    with pytest.raises(ValueError, match=r"expected random:K with K an integer in 0\.\.2\*\*31-1"):
        load_target(spec)
    with pytest.raises(ValueError, match="random:K"):
        schedule(spec)


@pytest.mark.parametrize("k", [-1, 2**31, 1.0, True])
def test_random_pulses_refuses_bad_indices(k):
    with pytest.raises(ValueError, match="0..2"):
        random_pulses(k)


def test_resolve_target_accepts_random_k():
    target = resolve_target("random:100")
    lid, acts = schedule("random:100")
    assert target.name == "random:100" and target.initial_lid == lid
    assert np.array_equal(target.actions, acts) and target.fields.shape == (200, 21, 21, 2)
    assert np.allclose(target.fields[0, -1, 1:-1, 0], lid) and np.isfinite(target.fields).all()
    assert load_target("random:0100") is target  # one cached target per K


def _train_actions(path):
    with h5py.File(path, "r") as f:
        return f["actions"][:][f["split"][:] == 0].astype(np.float64)


def test_audit_range_writes_one_json_and_no_figure(tiny_corpus, tmp_path, capsys):
    assert expand_schedules("random:100-102") == ["random:100", "random:101", "random:102"]
    assert expand_schedules("random:100") is None and expand_schedules("A") is None
    assert main(["data", "audit", str(tiny_corpus), "--schedule", "random:100-109", "--out", str(tmp_path)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["audit_random-100-109.json"]
    assert json.loads((tmp_path / "audit_random-100-109.json").read_text()) == printed
    train = _train_actions(tiny_corpus)
    specs = [f"random:{k}" for k in range(100, 110)]
    assert list(printed["results"]) == specs and printed["n_train_traces"] == len(train)
    assert printed["schedules"] == "random:100-109" and printed["n_schedules"] == 10
    plain = {s: np.sqrt(((train - schedule(s)[1]) ** 2).mean(axis=1)).min() for s in specs}
    for s in specs:
        assert printed["results"][s]["nn_rmse"] == pytest.approx(plain[s], abs=1e-9)
        assert isinstance(printed["results"][s]["nn_family"], str)
    assert printed["nn_rmse_min"] == pytest.approx(min(plain.values()), abs=1e-9)
    named = audit(tiny_corpus, "A", tmp_path)  # a named schedule's distance by the same rule
    assert named["nn_rmse"] == pytest.approx(np.sqrt(((train - schedule("A")[1]) ** 2).mean(axis=1)).min(), abs=1e-9)

    assert main(["data", "audit", str(tiny_corpus), "--schedule", "random:9-3", "--out", str(tmp_path)]) == 2
    assert "expected random:LO-HI with 0 <= LO <= HI" in capsys.readouterr().err


def test_audit_of_one_member_writes_files_without_a_colon(tiny_corpus, tmp_path):
    summary = audit(tiny_corpus, "random:7", tmp_path)
    assert summary["schedule"] == "random:7"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["audit_random-7.json", "audit_random-7.png",
                                                          "audit_random-7.txt"]
    train = _train_actions(tiny_corpus)
    assert summary["nn_rmse"] == pytest.approx(np.sqrt(((train - schedule("random:7")[1]) ** 2).mean(axis=1)).min(),
                                               abs=1e-9)
