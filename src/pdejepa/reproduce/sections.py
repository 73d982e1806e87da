"""The sections of ``pdejepa reproduce``, in order: the training curves, then each problem's own
(``Problem.reproduce``: the paper's for the cavity, the Gym's task for the transport PDE)."""

from __future__ import annotations

from pdejepa.problem import PROBLEMS
from pdejepa.reproduce.report import Row, Section, Settings, build_training, plan_training, table


def _sections() -> dict:
    out = {"training": (plan_training, build_training)}
    for problem in PROBLEMS.values():
        if problem.reproduce is not None:
            out.update(problem.reproduce())
    return out


SECTIONS = _sections()

__all__ = ["SECTIONS", "Row", "Section", "Settings", "table"]
