"""The one typed configuration of the offline corpus; stored in every file it produces.

Everything that decides a file's content lives here (and in the problem's simulator config,
stored beside it), so a stored config plus the package regenerates the file bit for bit, under
the same arithmetic (BLAS and torch threads, recorded beside it: see ``numerics.py``).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

from pdejepa import typed_config
from pdejepa.problem import DEFAULT, get_problem

SPLITS = ("train", "val")


def _equal(names) -> dict[str, float]:
    return {n: 1.0 for n in names}


@dataclass(frozen=True)
class DataConfig:
    """How many trajectories, which action families and initial conditions, how they split."""

    preset: str = "custom"
    n_trajectories: int = 1000
    n_val: int = 80
    seed: int = 0
    stride: int = 0  # native steps each drawn controller action is held for (0: the problem's hold)
    family_weights: dict[str, float] = field(default_factory=dict)  # empty: equal over the problem's families
    init_weights: dict[str, float] = field(default_factory=dict)  # empty: equal over its initial-state kinds
    near_target_noise: float = 0.1  # the cavity's: std of the i.i.d. noise added to a linear-target frame
    branch_fraction: float = 0.2  # share of training trajectories that are counterfactual branches
    branches_per_parent: int = 3  # continuations split off one simulated prefix
    branch_window: tuple[float, float] = (0.15, 0.85)  # where in the episode a prefix may end
    exclusion_rmse: float = 0.3  # a drawn schedule this close (action RMSE) to a target is redrawn
    exclusion_targets: tuple[str, ...] = ()  # the cavity's named targets (its corpus excludes them)
    chunk_size: int = 512  # trajectories simulated and written together (the unit of resume)
    problem: str = DEFAULT  # whose trajectories (family and init-kind names are the problem's)

    def __post_init__(self) -> None:
        problem = get_problem(self.problem)
        for name, value in (("stride", self.stride or problem.hold),
                            ("family_weights", self.family_weights or _equal(problem.families)),
                            ("init_weights", self.init_weights or _equal(problem.init_kinds))):
            object.__setattr__(self, name, value)
        n_train = self.n_trajectories - self.n_val
        if self.n_trajectories < 1 or not 0 <= self.n_val < self.n_trajectories:
            raise ValueError(f"need 0 <= n_val < n_trajectories, got {self.n_val} and {self.n_trajectories}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0 (NumPy's seeds are non-negative), got {self.seed}")
        if self.stride < 1:
            raise ValueError(f"stride must be >= 1, got {self.stride}")
        for name, weights, keys in (("family_weights", self.family_weights, problem.families),
                                    ("init_weights", self.init_weights, problem.init_kinds)):
            if set(weights) != set(keys) or min(weights.values()) < 0 or sum(weights.values()) <= 0:
                raise ValueError(f"{name} needs non-negative weights for exactly {keys}, got {weights}")
        if not 0 <= self.branch_fraction < 1 or self.branches_per_parent < 1:
            raise ValueError("branch_fraction must be in [0, 1) and branches_per_parent >= 1")
        lo, hi = self.branch_window
        if not 0 < lo <= hi < 1:
            raise ValueError(f"branch_window must satisfy 0 < lo <= hi < 1, got {self.branch_window}")
        if self.chunk_size < self.branches_per_parent + 1:
            raise ValueError("chunk_size must hold at least one parent with all its branches")
        if not set(self.exclusion_targets) <= set(problem.targets) or self.exclusion_rmse < 0:
            raise ValueError(f"exclusion_targets must be among {problem.name}'s targets {problem.targets}, "
                             "exclusion_rmse >= 0")
        if self.n_groups * (self.branches_per_parent + 1) > n_train:
            raise ValueError("too few training trajectories for the requested branches")

    @property
    def n_train(self) -> int:
        return self.n_trajectories - self.n_val

    @property
    def n_groups(self) -> int:
        """Number of simulated prefixes that branch (each parent plus its continuations)."""
        return round(self.branch_fraction * self.n_train / self.branches_per_parent)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "DataConfig":
        """From a stored config, every field present and type-checked (a corpus's attribute is
        user input too)."""
        d = json.loads(text)
        missing = [f.name for f in dataclasses.fields(cls) if not isinstance(d, dict) or f.name not in d]
        if missing:
            raise ValueError(f"the stored config lacks the field {missing[0]}")
        return typed_config.from_dict(cls, d)


PRESET_NAMES = ("paper", "small", "tiny")


def _presets(problem) -> dict[str, DataConfig]:
    return {name: DataConfig(preset=name, problem=problem.name, **problem.corpus[name]) for name in PRESET_NAMES}


def preset(name: str, problem: str = DEFAULT, **overrides) -> DataConfig:
    """Corpus preset ``name`` of ``problem`` (its ``corpus`` settings), with ``overrides``."""
    if name not in PRESET_NAMES:
        raise ValueError(f"unknown data preset {name!r}; expected one of {PRESET_NAMES}")
    return dataclasses.replace(_presets(get_problem(problem))[name], **overrides)
