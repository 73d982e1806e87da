"""The cavity's own baselines, by name: what evaluation's controller registry adds for it."""

from __future__ import annotations

from pdejepa.problems.ns2d.true_model import TrueModelMPPI


def true_mppi(request):
    """MPPI on the exact solver with the native reward as its cost."""
    return TrueModelMPPI(request.mppi, seed=request.seed)


CONTROLLERS = {"true-mppi": true_mppi}
