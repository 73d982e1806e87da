"""What a PDE problem is, and which ones pdejepa knows: the interface every stage reads instead of
constants of its own.

A :class:`Problem` is data: the shape of one state, its native step, how long an action is
held, the action box and reference action, the world model's input scale and patch, its
observables, its corpus's action families and its plant. Everything else in the pipeline takes
a problem by name (``--problem ns2d``, the default, ``transport1d`` or ``reaction_diffusion1d``) and reads
these fields instead of constants of its own.

The plant (:class:`pdejepa.plant.Plant`: the exact batched simulator, the
benchmark's seeded initial states, its targets and native reward) is named by module path and
imported only by those who run the simulator: evaluation, data generation and ``simulate``.
The world model and the planner import this package, never a plant, so they cannot peek at
the true state. Adding a problem: docs/problems.md.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from types import ModuleType
from typing import Callable, Iterator, Mapping

import numpy as np

Observable = Callable[[object], object]  # frames (..., *state_shape) -> (...), NumPy or torch


@dataclass(frozen=True)
class QuickstartRow:
    """One row of a problem's quickstart table: an ordinary evaluation of ``controller``."""

    controller: str
    label: str
    checkpoint: str | None = None  # a committed checkpoint's folder (None: the quickstart's --checkpoint)
    reference: tuple[float | None, ...] = ()  # the published values beside ours, one per table column


@dataclass(frozen=True)
class Quickstart:
    """A problem's main job: ``rows`` on ``target`` over ``seeds``, ours beside ``reference_name``'s
    published values. ``columns`` are (summary key, heading, number format); the first is the
    reward, shown with its 95% CI (and so is the reference's when ``reference_ci`` says it has one)."""

    seeds: str
    target: str
    checkpoint: str  # the committed checkpoint the rows plan with unless a row names its own
    rows: tuple[QuickstartRow, ...]
    columns: tuple[tuple[str, str, str], ...] = (("native_reward", "reward", ".3f"),)
    reference_name: str = "published"
    reference_ci: bool = False  # the reference's first value is followed by its 95% CI in ``reference``
    note: str = ""
    solver: str = "mppi"  # the latent rows' sampler preset (plan.operating_point.SOLVERS), the one that wins here


@dataclass(frozen=True)
class OptimalSpec:
    """How the optimal open-loop schedule is searched for on a problem (:mod:`pdejepa.eval.optimal`):
    Adam's step size and iterations, a constant start ``init`` (None: the plant's ``start_schedule``),
    and whether the best schedule seen is kept (a reward with jumps can make a later step worse)."""

    iterations: int
    lr: float
    init: float | None = None
    keep_best: bool = False


@dataclass(frozen=True)
class RLEnv:
    """How the Gym's RL agents meet a problem: its gymnasium id, the native steps one env step
    holds (None: the problem's hold), whether its raw box is rescaled to [-1, 1], the initial-state
    protocols it has, and the Gym examples' training budget."""

    env_id: str
    entry_point: str  # ``module:Class`` (registered with gymnasium on ``import pdejepa``)
    timesteps: int
    env_step_hold: int | None = None
    rescale: bool = False
    initials: tuple[str, ...] = ("gym-seeded",)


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
    target_forms: str  # the other goals its plant makes, in words (``--target``'s help)
    regulation_target: str  # the default goal of a regulation (a fixed goal), e.g. the cavity's constant:2.5
    goal_family: str  # the prefix of its seeded unseen goals (random:, track:): members K >= 100 are held out
    plant: Callable[[], ModuleType]  # imports the plant's module (``make_plant() -> Plant``, ``SimulatorConfig``):
    # called only where the simulator runs
    families: tuple[str, ...]  # the corpus's action families (drawn by the plant)
    init_kinds: tuple[str, ...]  # the corpus's kinds of initial state (drawn by the plant)
    observables: Mapping[str, Observable] = field(default_factory=dict)  # what probes read, costs track
    tracked: str = ""  # the observable results follow frame by frame (their figure, late RMSE, regulation)
    tracked_label: str = ""  # its name in figures
    action_label: str = "action"  # the action's name in figures
    skip_frames: int = 0  # frames the tracked-observable figure leaves out (an off-scale transient)
    corpus: Mapping[str, Mapping] = field(default_factory=dict)  # data preset -> its DataConfig settings
    field_transform: str = "linear"  # then "symlog": sign(x) log(1 + |x|), for states spanning decades
    tracked_key: str = ""  # the per-frame record of ``tracked`` in results.json (default: its name)
    # --- what the generic stages do with it (its policy, kept here rather than in their code)
    points: Mapping[str, Mapping] = field(default_factory=dict)  # operating point -> OperatingPoint settings
    baselines: tuple[str, ...] = ()  # its baseline controllers, as evaluation lists them (constant-X: any X)
    controllers: Callable[[], Mapping[str, Callable]] | None = None  # imports its own controllers' factories
    true_model_point: str | None = None  # the point whose cost true-model MPPI plans with (None: the reward)
    true_model_horizon: int | None = None  # that planner's horizon in native steps
    true_model_dtype: str = "float64"  # the precision its candidates are rolled out in
    true_model_chunk: int | None = None  # episodes planned at a time (None: all; bounds the candidates' memory)
    optimal: OptimalSpec | None = None  # the optimal schedule's search (None: the plant has no differentiable return)
    reward_action_weight: float | None = None  # lambda of a quadratic reward -|U-U*|^2/2 - lambda/2 (a-a_ref)^2
    rl: RLEnv | None = None
    train_presets: Mapping[str, Mapping] = field(default_factory=dict)  # name -> {"base": a generic preset, overrides}
    schedule_audit: Callable[[], ModuleType] | None = None  # imports ``data audit``'s module (named schedules)
    reproduce: Callable[[], Mapping[str, tuple]] | None = None  # imports its ``pdejepa reproduce`` sections
    quickstart: Quickstart | None = None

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
        if self.true_model_point is not None and self.true_model_point not in self.points:
            raise ValueError(f"problem {self.name}: true_model_point {self.true_model_point!r} is not one of its points")

    @property
    def record_key(self) -> str:
        """The name results.json gives the tracked observable's per-frame record."""
        return self.tracked_key or self.tracked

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
        return self.plant().make_plant()


def lazy(module: str, name: str | None = None) -> Callable[[], object]:
    """A function that imports ``module`` (and returns its ``name``) when called: how a problem's
    definition names the parts of its folder that use the stages (its plant, sections, ...)
    without importing them while the registry loads it."""
    def load():
        loaded = importlib.import_module(module)
        return loaded if name is None else getattr(loaded, name)

    return load


# The problems, one line each: name -> the package of its folder, imported when first asked for (so
# that this interface imports no problem's code, and a problem's code may use every stage's).
PACKAGES = {"ns2d": "pdejepa.problems.ns2d", "transport1d": "pdejepa.problems.transport1d",
            "reaction_diffusion1d": "pdejepa.problems.reaction_diffusion1d"}
DEFAULT = "ns2d"


class _Problems(Mapping):
    """name -> :class:`Problem` (the ``PROBLEM`` of its package), in registration order."""

    def __getitem__(self, name: str) -> Problem:
        if name not in PACKAGES:
            raise KeyError(name)
        return importlib.import_module(PACKAGES[name]).PROBLEM

    def __iter__(self) -> Iterator[str]:
        return iter(PACKAGES)

    def __len__(self) -> int:
        return len(PACKAGES)


PROBLEMS: Mapping[str, Problem] = _Problems()


def get_problem(name: str | Problem) -> Problem:
    """A problem by name (a Problem passes through); a ValueError naming the known ones."""
    if isinstance(name, Problem):
        return name
    try:
        return PROBLEMS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown problem {name!r}; known: {', '.join(PROBLEMS)}") from None


def problem_table() -> str:
    """The Markdown table of what each problem sets (docs/problems.md holds it; a test compares)."""
    def box(p):
        return f"[{p.action_low:g}, {p.action_high:g}], a_ref {p.a_ref:g}"

    rows = [
        ("`state_shape`, `channels`", lambda p: f"{p.state_shape}: {', '.join(p.channels)}"),
        ("`dt`, `n_steps`", lambda p: f"{p.dt:g} s, {p.n_steps}"),
        ("`hold`, `stride`", lambda p: f"{p.hold}, {p.stride}"),
        ("action box, `a_ref`", box),
        ("`field_scale`, `field_transform`, `patch`", lambda p: f"{p.field_scale:g}, {p.field_transform}, {p.patch}"),
        ("`targets` (`goal_family`)", lambda p: f"{', '.join(p.targets)} ({p.goal_family}K)"),
        ("`observables` (`tracked`)", lambda p: f"{', '.join(p.observables)} ({p.tracked})"),
        ("`families`", lambda p: ", ".join(p.families)),
        ("`init_kinds`", lambda p: ", ".join(p.init_kinds)),
        ("`corpus` presets", lambda p: ", ".join(p.corpus)),
        ("`points`", lambda p: ", ".join(p.points)),
        ("`baselines`", lambda p: ", ".join(p.baselines)),
        ("true-model MPPI's cost", lambda p: f"{p.true_model_point}, {p.true_model_horizon} steps"
         if p.true_model_point else "the native reward"),
        ("optimal schedule", lambda p: "—" if p.optimal is None else f"{p.optimal.iterations} Adam steps, lr {p.optimal.lr:g}, "
         + ("from a constant " + format(p.optimal.init, "g") if p.optimal.init is not None else "from the plant's start")
         + (", best kept" if p.optimal.keep_best else "")),
        ("`reward` cost term", lambda p: "—" if p.reward_action_weight is None else f"λ_a = {p.reward_action_weight:g}"),
        ("RL env, budget", lambda p: "—" if p.rl is None else f"{p.rl.env_id}, {p.rl.timesteps:.0e}"),
        ("`train_presets`", lambda p: ", ".join(p.train_presets) or "—"),
        ("quickstart rows", lambda p: "—" if p.quickstart is None else ", ".join(r.controller for r in p.quickstart.rows)),
    ]
    problems = list(PROBLEMS.values())
    lines = ["| field | " + " | ".join(f"`{p.name}`" for p in problems) + " |",
             "|---|" + "---|" * len(problems)]
    lines += ["| " + " | ".join([name] + [value(p) for p in problems]) + " |" for name, value in rows]
    return "\n".join(lines)
