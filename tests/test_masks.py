"""Mask statistics over many draws against the paper's protocol."""

import numpy as np
import torch

from pdejepa.train.masks import FULL, PIXELS, RECT, ROWS, MaskConfig, sample_masks


def test_mask_protocol_statistics():
    n = 20000
    mask, kind, frac = sample_masks(n, 21, MaskConfig(), torch.Generator().manual_seed(0))
    kind, frac = kind.numpy(), frac.numpy()
    hidden = 1 - mask.numpy().reshape(n, -1).mean(1)
    p_full = (kind == FULL).mean()
    assert abs(p_full - 0.15) < 0.01
    masked = kind != FULL
    for k, p in ((RECT, 0.5), (PIXELS, 0.3), (ROWS, 0.2)):
        assert abs((kind[masked] == k).mean() - p) < 0.015
    assert (hidden[~masked] == 0).all()
    assert frac.min() >= 0.3 and frac.max() <= 0.9
    assert abs(frac[masked].mean() - 0.6) < 0.01  # U[0.3, 0.9]
    # each pattern hides (close to) the fraction asked for
    for k, tol in ((PIXELS, 0.5 / 441 + 1e-9), (ROWS, 0.5 / 21 + 1e-9), (RECT, 0.06)):
        sel = kind == k
        assert np.abs(hidden[sel] - frac[sel]).max() <= tol if k != RECT else \
            np.abs(hidden[sel] - frac[sel]).mean() <= tol
    # shapes: rows hide whole rows, rectangles are one contiguous box
    m = mask.numpy()
    rows = m[kind == ROWS][:200]
    assert all(np.isin(r.mean(1), (0.0, 1.0)).all() for r in rows)
    for r in m[kind == RECT][:200]:
        ys, xs = np.nonzero(r == 0)
        assert (ys.max() - ys.min() + 1) * (xs.max() - xs.min() + 1) == ys.size


def test_masks_are_deterministic_under_a_seed():
    a = sample_masks(64, 21, MaskConfig(), torch.Generator().manual_seed(5))[0]
    b = sample_masks(64, 21, MaskConfig(), torch.Generator().manual_seed(5))[0]
    c = sample_masks(64, 21, MaskConfig(), torch.Generator().manual_seed(6))[0]
    assert torch.equal(a, b) and not torch.equal(a, c)
