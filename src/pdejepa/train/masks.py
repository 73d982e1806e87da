"""The paper's training masks: fully observed with probability 0.15, else a fraction
~ U[0.3, 0.9] hidden by one pattern: contiguous rectangle (0.5), random pixels (0.3) or
row strips (0.2). Vectorised over the batch and driven by a torch.Generator.

On a 1D state (our choice; the paper's problem is 2D) the rectangle is one contiguous interval
and, a line having no rows, the row-strip share hides random points like the pixel pattern."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from pdejepa import typed_config

FULL, RECT, PIXELS, ROWS = -1, 0, 1, 2
KIND_NAMES = {FULL: "full", RECT: "rectangle", PIXELS: "pixels", ROWS: "rows"}


@dataclass(frozen=True)
class MaskConfig:
    p_full: float = 0.15
    frac_low: float = 0.3
    frac_high: float = 0.9
    p_rect: float = 0.5
    p_pixels: float = 0.3
    p_rows: float = 0.2

    def __post_init__(self) -> None:
        typed_config.check_range(self, "p_full frac_low frac_high", at_least=0, at_most=1)
        typed_config.check_range(self, "p_rect p_pixels p_rows", at_least=0, at_most=1e6)  # relative weights: their
        # sum stays finite (an inf sum drew every mask as rows)
        if self.frac_low > self.frac_high:
            raise ValueError(f"frac_low {self.frac_low} is above frac_high {self.frac_high}")
        if self.p_rect + self.p_pixels + self.p_rows <= 0:
            raise ValueError("p_rect, p_pixels and p_rows are all 0: no pattern to draw")


def _rank(scores: torch.Tensor) -> torch.Tensor:
    """Rank of each entry along the last axis (0 = smallest): a uniform random subset picker."""
    return scores.argsort(dim=-1).argsort(dim=-1)


def sample_masks(n: int, grid: int, cfg: MaskConfig, gen: torch.Generator, device="cpu", dims: int = 2):
    """(mask (n, grid[, grid]) float, 1 = observed; kind (n,) int; hidden fraction asked (n,)) for
    states of ``dims`` (1 or 2) axes of ``grid`` points."""
    u = torch.rand(n, 3, generator=gen, device=device)
    frac = cfg.frac_low + (cfg.frac_high - cfg.frac_low) * u[:, 0]
    cum = torch.tensor([cfg.p_rect, cfg.p_rect + cfg.p_pixels], device=device)
    kind = torch.bucketize(u[:, 1] * (cfg.p_rect + cfg.p_pixels + cfg.p_rows), cum, right=True)
    kind = torch.where(u[:, 2] < cfg.p_full, torch.full_like(kind, FULL), kind)
    if dims == 1:
        return (~_line_hidden(n, grid, kind, frac, gen, device)).float(), kind, frac
    g2 = grid * grid

    # random pixels: hide the round(frac * g^2) lowest-scored pixels
    n_pix = torch.round(frac * g2).long()
    pix_hidden = _rank(torch.rand(n, g2, generator=gen, device=device)) < n_pix[:, None]
    pix_hidden = pix_hidden.reshape(n, grid, grid)

    # row strips: hide round(frac * g) whole rows
    n_rows = torch.round(frac * grid).long().clamp(min=1)
    row_hidden = _rank(torch.rand(n, grid, generator=gen, device=device)) < n_rows[:, None]
    row_hidden = row_hidden[:, :, None].expand(n, grid, grid)

    # one contiguous rectangle of area ~ frac * g^2 with a random aspect ratio
    r = torch.rand(n, 3, generator=gen, device=device)
    area = frac * g2
    h_min = torch.ceil(area / grid)
    h = (h_min + torch.floor(r[:, 0] * (grid - h_min + 1))).clamp(max=grid)
    w = torch.round(area / h).clamp(1, grid)
    top = torch.floor(r[:, 1] * (grid - h + 1))
    left = torch.floor(r[:, 2] * (grid - w + 1))
    idx = torch.arange(grid, device=device, dtype=h.dtype)
    in_rows = (idx[None] >= top[:, None]) & (idx[None] < (top + h)[:, None])
    in_cols = (idx[None] >= left[:, None]) & (idx[None] < (left + w)[:, None])
    rect_hidden = in_rows[:, :, None] & in_cols[:, None, :]

    k = kind[:, None, None]
    hidden = torch.where(k == RECT, rect_hidden, torch.where(k == PIXELS, pix_hidden,
                         torch.where(k == ROWS, row_hidden, torch.zeros_like(pix_hidden))))
    return (~hidden).float(), kind, frac


def _line_hidden(n: int, grid: int, kind: torch.Tensor, frac: torch.Tensor, gen: torch.Generator, device):
    """(n, grid) hidden flags on a line: one interval of round(frac * grid) points (RECT), or
    that many random points (PIXELS and ROWS)."""
    count = torch.round(frac * grid).long().clamp(1, grid)
    points = _rank(torch.rand(n, grid, generator=gen, device=device)) < count[:, None]
    left = torch.floor(torch.rand(n, generator=gen, device=device) * (grid - count + 1))
    idx = torch.arange(grid, device=device)
    interval = (idx[None] >= left[:, None]) & (idx[None] < (left + count)[:, None])
    k = kind[:, None]
    return torch.where(k == RECT, interval, torch.where(k == FULL, torch.zeros_like(points), points))
