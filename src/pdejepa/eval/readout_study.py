"""How well the field readout reads the fields, and every observable, from rollout latents.

A field readout makes every observable computable twice: by the observable's own scalar probe,
and as the observable of the decoded field. :func:`observable_errors` measures both on the same
held-out rollouts; :func:`plot_decoded_fields` draws decoded fields beside the true ones.
"""

from __future__ import annotations

from typing import Mapping

from pathlib import Path

import numpy as np
import torch

from pdejepa import files
from pdejepa.problem import Observable
from pdejepa.plan.probe import LinearProbe


def _by_step(err: torch.Tensor) -> dict:
    return {"bias_by_step": err.mean(dim=0).tolist(), "rmse_by_step": err.square().mean(dim=0).sqrt().tolist()}


def observable_errors(field_probe: LinearProbe, observables: Mapping[str, Observable],
                      z_fit, f_fit, z_val, f_val, z_test, f_test) -> dict:
    """Per observable, on the test rollouts (z (n, H, D), true fields (n, H, *state_shape)): the
    error by rollout step of a per-step scalar probe fitted on (z_fit, f_fit) (ridge chosen on
    the val rollouts, as ``probe fit`` does) and of the observable of the decoded field."""
    decoded = field_probe(z_test.float()).reshape(f_test.shape).double()
    out = {}
    for name, observable in observables.items():
        truth = observable(f_test.double())
        probe = LinearProbe.fit(z_fit, observable(f_fit.double()), z_val, observable(f_val.double()), name,
                                field_probe.info.checkpoint_id, per_step=True)
        out[name] = {"truth_std": float(truth.std()),
                     "scalar_probe": _by_step(probe(z_test.float()).double() - truth),
                     "decoded_field": _by_step(observable(decoded) - truth)}
    return out


def figure_frames(n_frames: int, stride: int, fractions, longest: int) -> list[int]:
    """The frames nearest ``fractions`` of an episode of ``n_frames`` that a latent step ends on (a
    multiple of the stride: the decoded prediction is of that frame), at least ``longest`` steps in."""
    return [stride * max(int(round(f * n_frames / stride)), longest) for f in fractions]


def plot_decoded_fields(model, field_probe: LinearProbe, target_fields: np.ndarray, fields: np.ndarray,
                        actions: np.ndarray, out: Path, fractions=(0.1, 0.3, 0.6), horizons=(1, 5)) -> Path:
    """The state's magnitude |U| (the norm over channels) at a few native frames (``fractions``
    of the episode, late enough for the longest horizon): the target's field, the true field of
    one episode (fields (T+1, *grid, C) under native actions (T,)), and that field read from the
    predictor's rollout latents h control steps earlier for each h in ``horizons``, with the
    readout's error at the longest h. A 2D grid is drawn as images, a 1D one as profiles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pdejepa.plan.probe_data import identity, rollout_latents

    stride = model.config.stride
    horizon = field_probe.steps or max(horizons)
    horizons = tuple(sorted({min(h, horizon) for h in horizons}))  # (a per-step readout of fewer steps reads those)
    z, y = rollout_latents(model, torch.as_tensor(fields)[None], torch.as_tensor(actions)[None], identity, horizon)
    decoded = field_probe(z.float()).reshape(y.shape).numpy()  # (starts, H, *grid, C)
    magnitude = lambda f: np.sqrt((np.asarray(f) ** 2).sum(axis=-1))  # noqa: E731
    frames = figure_frames(len(fields), stride, fractions, max(horizons))
    image = fields.ndim == 4  # (T+1, ny, nx, C)
    cols = 3 + len(horizons) if image else 2
    fig, axes = plt.subplots(len(frames), cols, figsize=(2.1 * cols if image else 4.2 * cols, 2.2 * len(frames)),
                             squeeze=False)
    vmax = float(magnitude(fields[frames]).max())
    for row, frame in zip(axes, frames):
        j, truth = frame // stride, fields[frame]  # j: the frame's latent step
        panels = [(magnitude(target_fields[frame]), f"target, frame {frame}"), (magnitude(truth), "true")]
        panels += [(magnitude(decoded[j - h, h - 1]), f"decoded, h = {h}") for h in horizons]
        err = decoded[j - horizons[-1], horizons[-1] - 1] - truth
        error = (magnitude(err), f"|error|, h = {horizons[-1]}\nRMSE {np.sqrt(np.mean(err ** 2)):.4f}")
        if image:
            for ax, (img, title), cmap, hi in zip(row, panels + [error], ["viridis"] * len(panels) + ["magma"],
                                                  [vmax] * len(panels) + [0.05]):
                ax.imshow(img, origin="lower", cmap=cmap, vmin=0, vmax=hi)
                ax.set_title(title, fontsize=8)
                ax.set_xticks([])
                ax.set_yticks([])
        else:
            for values, title in panels:
                row[0].plot(values, label=title)
            row[0].legend(fontsize=6)
            row[1].plot(error[0], color="C3")
            row[1].set_title(error[1], fontsize=8)
    fig.suptitle("field readout of predictor-rollout latents: |U| per grid point", fontsize=9)
    fig.tight_layout()
    path = files.save_figure(fig, Path(out), dpi=110)
    plt.close(fig)
    return path
