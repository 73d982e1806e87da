"""The transport PDE's backstepping baseline: the Gym's kernel feedback U = int q(1 - x) u(x) dx.

A full-state feedback law, so an ordinary controller: it reads the measured state (the clean
one unless the evaluation corrupts it) and nothing else.
"""

from __future__ import annotations

import numpy as np

from pdejepa.problems.transport1d.solver import DEFAULT_CONFIG, TransportConfig, backstepping_gain
from pdejepa.controller import Controller
from pdejepa.problems.transport1d import TRANSPORT1D


class BacksteppingController(Controller):
    name = "backstepping"
    problem = TRANSPORT1D
    stride = TRANSPORT1D.hold

    def __init__(self, config: TransportConfig = DEFAULT_CONFIG) -> None:
        self.gain = backstepping_gain(config)

    def act(self, measurement, t, mask=None):
        u = np.asarray(measurement, dtype=np.float64)[..., 0]
        a = u @ self.gain
        return np.clip(a, self.problem.action_low, self.problem.action_high)
