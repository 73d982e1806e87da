"""What a PDE problem is, and the problems pdejepa knows.

A :class:`Problem` is data: the shape of one state, its native step, how long an action is
held, the action box and reference action, the world model's input scale and patch, its
observables, its corpus's action families and its plant. Everything else in the pipeline takes
a problem by name (``--problem ns2d``, the default, or ``--problem transport1d``) and reads
these fields instead of constants of its own.

The plant (:class:`pdejepa.problems.plant.Plant`: the exact batched simulator, the
benchmark's seeded initial states, its targets and native reward) is named by module path and
imported only by those who run the simulator: evaluation, data generation and ``simulate``.
The world model and the planner import this package, never a plant, so they cannot peek at
the true state. Adding a problem: docs/problems.md.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

Observable = Callable[[object], object]  # frames (..., *state_shape) -> (...), NumPy or torch


@dataclass(frozen=True)
class Problem:
    """Everything the pipeline needs to know of a PDE control problem, but its simulator."""

    name: str
    summary: str
    state_shape: tuple[int, ...]  # one frame: spatial axes then channels (channels last)
    channels: tuple[str, ...]
    dt: float  # seconds per native step (the step the corpus stores and the runner simulates)
    n_steps: int  # native steps per episode (n_steps + 1 frames)
    hold: int  # native steps each controller action is held (corpus and closed loop)
    stride: int  # native steps per latent step of the world model (its default)
    action_low: float
    action_high: float
    a_ref: float  # the reference action: plan start, history padding, the action cost's centre
    field_scale: float  # states are divided by this before encoding (a typical magnitude)
    patch: int  # encoder patch side along every spatial axis (must tile the grid)
    targets: tuple[str, ...]  # its named goals (the plant makes them); the first is the default ``--target``
    regulation_target: str  # the default goal of a regulation (a fixed goal), e.g. the cavity's constant:2.5
    plant: str  # module with ``make_plant() -> Plant``: imported only where the simulator runs
    families: tuple[str, ...]  # the corpus's action families (drawn by the plant)
    init_kinds: tuple[str, ...]  # the corpus's kinds of initial state (drawn by the plant)
    observables: Mapping[str, Observable] = field(default_factory=dict)  # what probes read, costs track
    tracked: str = ""  # the observable results follow frame by frame (their figure, late RMSE, regulation)
    tracked_label: str = ""  # its name in figures
    action_label: str = "action"  # the action's name in figures
    skip_frames: int = 0  # frames the tracked-observable figure leaves out (an off-scale transient)
    corpus: Mapping[str, Mapping] = field(default_factory=dict)  # data preset -> its DataConfig settings
    field_transform: str = "linear"  # then "symlog": sign(x) log(1 + |x|), for states spanning decades

    def __post_init__(self) -> None:
        if len(self.channels) != self.state_shape[-1] or len(self.state_shape) not in (2, 3):
            raise ValueError(f"problem {self.name}: a state is (n, C) or (ny, nx, C) with C = len(channels), "
                             f"got {self.state_shape} for channels {self.channels}")
        if not self.action_low <= self.a_ref <= self.action_high:
            raise ValueError(f"problem {self.name}: a_ref {self.a_ref} outside [{self.action_low}, {self.action_high}]")
        if any(n % self.patch for n in self.grid):
            raise ValueError(f"problem {self.name}: patch {self.patch} does not tile the grid {self.grid}")
        if self.tracked not in self.observables:
            raise ValueError(f"problem {self.name}: the tracked observable {self.tracked!r} is not one of its observables")

    @property
    def default_target(self) -> str:
        return self.targets[0]

    @property
    def grid(self) -> tuple[int, ...]:
        """The spatial axes of a state."""
        return self.state_shape[:-1]

    @property
    def action_half_range(self) -> float:
        return (self.action_high - self.action_low) / 2

    @property
    def action_center(self) -> float:
        return (self.action_high + self.action_low) / 2

    def check_actions(self, actions, what: str = "actions") -> np.ndarray:
        """``actions`` as a float64 array, or a ValueError when one is not finite or leaves the box."""
        a = np.asarray(actions, dtype=np.float64)
        if not np.isfinite(a).all() or (a.size and (a.min() < self.action_low or a.max() > self.action_high)):
            raise ValueError(f"{what} must be finite and in [{self.action_low:g}, {self.action_high:g}] "
                             f"for {self.name}, got {a!r}")
        return a

    def observable(self, name: str) -> Observable:
        try:
            return self.observables[name]
        except KeyError:
            raise ValueError(f"unknown observable {name!r} of {self.name}; known: {sorted(self.observables)}") from None

    def make_plant(self):
        """The simulator side (imports the simulator: evaluation, data and ``simulate`` only)."""
        return importlib.import_module(self.plant).make_plant()


def _registry() -> dict[str, Problem]:
    from pdejepa.problems.ns2d import NS2D
    from pdejepa.problems.transport1d import TRANSPORT1D

    return {p.name: p for p in (NS2D, TRANSPORT1D)}


PROBLEMS: dict[str, Problem] = _registry()
DEFAULT = "ns2d"


def get_problem(name: str | Problem) -> Problem:
    """A problem by name (a Problem passes through); a ValueError naming the known ones."""
    if isinstance(name, Problem):
        return name
    try:
        return PROBLEMS[name]
    except KeyError:
        raise ValueError(f"unknown problem {name!r}; known: {', '.join(PROBLEMS)}") from None
