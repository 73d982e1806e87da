"""The cavity's own baselines, by name: what evaluation's controller registry adds for it (its
true-model MPPI and optimal schedule are the generic ones, over its plant)."""

CONTROLLERS: dict = {}
