"""The transport PDE's own baselines, by name: what evaluation's controller registry adds for it."""

from __future__ import annotations

from pdejepa.problems.transport1d.backstepping import BacksteppingController
from pdejepa.problems.transport1d.true_model import ExactMPPI


def backstepping(request):
    """The Gym's kernel feedback law (full state)."""
    return BacksteppingController()


def true_mppi(request):
    """MPPI on the exact plant with the point's cost string."""
    return ExactMPPI(request.point, request.mppi, request.seed)


CONTROLLERS = {"backstepping": backstepping, "true-mppi": true_mppi}
