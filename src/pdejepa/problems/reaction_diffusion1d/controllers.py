"""The reaction-diffusion PDE's own baselines, by name: what evaluation's controller registry adds for it."""

from __future__ import annotations

from pdejepa.problems.reaction_diffusion1d.backstepping import BacksteppingController


def backstepping(request):
    """The Gym example's kernel feedback law (full state, every 1 ms)."""
    return BacksteppingController()


CONTROLLERS = {"backstepping": backstepping}
