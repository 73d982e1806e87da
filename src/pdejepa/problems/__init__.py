"""The PDE problems pdejepa knows: one folder each (``ns2d``, ``transport1d``, ``reaction_diffusion1d``), registered by one
line in :data:`pdejepa.problem.PACKAGES`. A problem's folder holds all of that PDE's code: its
simulator and plant, targets, corpus, gymnasium env, baselines, operating points and reproduce
sections. The interface every stage reads is :mod:`pdejepa.problem` (re-exported here for
scripts). Adding one: docs/problems.md.
"""

from pdejepa.problem import DEFAULT, PROBLEMS, Observable, Problem, get_problem, problem_table

__all__ = ["DEFAULT", "PROBLEMS", "Observable", "Problem", "get_problem", "problem_table"]
