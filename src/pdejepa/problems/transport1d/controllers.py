"""The transport PDE's own baselines, by name: what evaluation's controller registry adds for it."""

from __future__ import annotations

from pdejepa.problems.transport1d.backstepping import BacksteppingController


def backstepping(request):
    """The Gym's kernel feedback law (full state)."""
    return BacksteppingController()


CONTROLLERS = {"backstepping": backstepping}
