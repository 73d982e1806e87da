"""Closed-loop evaluation on the exact simulator: controllers, the episode runner, measurement
corruptions, privileged baselines (true-model MPPI, optimal control) and reports."""
