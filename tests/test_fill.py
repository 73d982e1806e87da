"""Filling hidden measurement points (pdejepa.fill) and the runner's --fill path."""

import numpy as np
import pytest

from pdejepa.corruption import Corruption, Sensor
from pdejepa.eval.controllers import Controller
from pdejepa.eval.runner import run_episodes
from pdejepa.fill import grid_laplacian, harmonic_fill
from pdejepa.problem import get_problem


def test_on_a_1d_grid_the_fill_is_linear_interpolation_with_the_nearest_value_beyond_the_ends():
    rng = np.random.default_rng(0)
    fields = rng.normal(size=(4, 100, 1))
    mask = (rng.random((4, 100)) > 0.3).astype(float)
    mask[0, :3] = mask[1, -5:] = 0  # hidden ends
    mask[2, 40:60] = 0  # a long gap
    out = harmonic_fill(fields * mask[..., None], mask)
    x = np.arange(100)
    for b in range(4):
        seen = mask[b] == 1
        np.testing.assert_allclose(out[b, :, 0], np.interp(x, x[seen], fields[b, seen, 0]), atol=1e-12)


def test_on_a_2d_grid_a_linear_field_is_filled_exactly_and_observed_points_are_kept():
    i, j = np.meshgrid(np.arange(21), np.arange(21), indexing="ij")
    fields = np.stack([1.0 + 0.3 * i - 0.2 * j, -2.0 + 0.5 * j], axis=-1)[None].repeat(2, axis=0)  # (2, 21, 21, 2)
    rng = np.random.default_rng(1)
    mask = np.ones((2, 21, 21))
    mask[:, 1:-1, 1:-1] = rng.random((2, 19, 19)) > 0.25  # interior points hidden: a linear field is harmonic there
    out = harmonic_fill(fields * mask[..., None], mask)
    np.testing.assert_allclose(out, fields, atol=1e-10)
    # a field that is not harmonic: observed points are untouched, hidden ones are their neighbours' mean
    noisy = rng.normal(size=(2, 21, 21, 2))
    out = harmonic_fill(noisy * mask[..., None], mask)
    np.testing.assert_array_equal(out[mask == 1], noisy[mask == 1])
    pad = np.pad(out, ((0, 0), (1, 1), (1, 1), (0, 0)), constant_values=np.nan)
    nbrs = np.stack([pad[:, :-2, 1:-1], pad[:, 2:, 1:-1], pad[:, 1:-1, :-2], pad[:, 1:-1, 2:]])
    np.testing.assert_allclose(out[mask == 0], np.nanmean(nbrs, axis=0)[mask == 0], atol=1e-10)


def test_the_grid_laplacian_links_each_point_to_its_axis_neighbours():
    lap = grid_laplacian((3, 4))
    np.testing.assert_array_equal(lap.sum(axis=1), 0)
    assert lap[0, 0] == 2 and lap[5, 5] == 4 and lap[0, 1] == lap[0, 4] == -1 and lap[3, 4] == 0  # no wrap


def test_bad_inputs_and_nothing_to_fill():
    f = np.ones((2, 10, 1))
    with pytest.raises(ValueError, match="mask"):
        harmonic_fill(f, np.ones((2, 9)))
    with pytest.raises(ValueError, match="no observed point"):
        harmonic_fill(f, np.stack([np.ones(10), np.zeros(10)]))
    np.testing.assert_array_equal(harmonic_fill(f * 3, np.ones((2, 10))), f * 3)


def test_the_runner_hands_the_controller_the_filled_measurement_and_no_mask():
    problem = get_problem("transport1d")
    seen = []

    class Spy(Controller):
        name, stride = "spy", problem.hold

        def __init__(self):
            self.problem = problem

        def act(self, measurement, t, mask=None):
            seen.append((measurement.copy(), mask))
            return np.zeros(self.n_episodes)

    target = problem.make_plant().target("zero")
    corruption, seeds = Corruption(missing=0.25), [3, 4]
    ep = run_episodes(Spy(), target, seeds, corruption, fill=True)
    sensor = Sensor(corruption, seeds, problem.state_shape)
    x = np.arange(problem.state_shape[0])
    for n, (measurement, mask) in enumerate(seen):
        clean = ep.fields[:, n * problem.hold, :, 0]
        seen_at = sensor.mask == 1  # the sensor's fixed masks, one per episode
        assert mask is None
        for b in range(len(seeds)):  # the 1D fill is linear interpolation of the clean observed nodes
            expected = np.interp(x, x[seen_at[b]], clean[b, seen_at[b]])
            np.testing.assert_allclose(measurement[b, :, 0], expected, atol=1e-12)
    seen.clear()
    run_episodes(Spy(), target, seeds, corruption)  # without fill: the zeroed measurement and its mask
    assert seen[0][1] is not None and np.all(seen[0][0][seen[0][1] == 0] == 0)


def test_evaluate_fill_records_it_and_needs_missing(tmp_path, capsys):
    import json

    from pdejepa.cli import main

    base = ["evaluate", "--problem", "transport1d", "--controller", "constant-0", "--seeds", "0-1", "--no-plots"]
    assert main(base + ["--fill", "--out", str(tmp_path / "x")]) == 2
    assert "--fill fills the hidden points of --missing P" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    assert main(base + ["--missing", "25", "--fill", "--out", str(tmp_path / "y")]) == 0
    res = json.loads((tmp_path / "y" / "results.json").read_text())
    assert res["corruption"] == {"noise": 0.0, "missing": 0.25, "fill": True}
