"""Planning in a frozen world model's latent space: MPPI, goal costs, observables and probes.

Tensors in, actions out: nothing here imports the simulator (``pdejepa.envs``), so a planner
can only know the world through the model it is handed.
"""

from pdejepa.plan.costs import TERMS, Goal, Objective, Readouts, parse_cost
from pdejepa.plan.mppi import MPPIConfig, MPPIResult, initial_plan, shift, solve, weights
from pdejepa.plan.observables import OBSERVABLES
from pdejepa.plan.operating_point import OperatingPoint, operating_points
from pdejepa.plan.probe import LinearProbe, ProbeInfo

__all__ = [
    "OBSERVABLES", "TERMS", "Goal", "LinearProbe", "MPPIConfig", "MPPIResult", "Objective",
    "OperatingPoint", "ProbeInfo", "Readouts", "initial_plan", "operating_points", "parse_cost", "shift", "solve",
    "weights",
]
