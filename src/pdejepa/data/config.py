"""The one typed configuration of the offline corpus; stored in every file it produces.

Everything that decides a file's content lives here (and in the problem's simulator config,
stored beside it), so a stored config plus the package regenerates the file bit for bit, under
the same arithmetic (BLAS and torch threads, recorded beside it: see ``numerics.py``).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

from pdejepa.problems import DEFAULT, get_problem
from pdejepa.problems.ns2d import NS2D

FAMILIES = NS2D.families  # the cavity's (its corpus modules: families, plan, audit, describe)
INIT_KINDS = NS2D.init_kinds
SPLITS = ("train", "val")
TARGET_NAMES = ("linear", "A", "B", "C")


def _equal(names) -> dict[str, float]:
    return {n: 1.0 for n in names}


@dataclass(frozen=True)
class DataConfig:
    """How many trajectories, which action families and initial conditions, how they split."""

    preset: str = "custom"
    n_trajectories: int = 6930
    n_val: int = 624
    seed: int = 0
    stride: int = 2  # native steps each drawn controller action is held for
    family_weights: dict[str, float] = field(default_factory=lambda: _equal(FAMILIES))
    init_weights: dict[str, float] = field(
        default_factory=lambda: {"zero": 0.2, "random_constant": 0.5, "near_target": 0.3})
    near_target_noise: float = 0.1  # std of the i.i.d. noise added to a linear-target frame
    branch_fraction: float = 0.2  # share of training trajectories that are counterfactual branches
    branches_per_parent: int = 3  # continuations split off one simulated prefix
    branch_window: tuple[float, float] = (0.15, 0.85)  # where in the episode a prefix may end
    exclusion_rmse: float = 0.3  # a drawn schedule this close (action RMSE) to a target is redrawn
    exclusion_targets: tuple[str, ...] = TARGET_NAMES
    chunk_size: int = 512  # trajectories simulated and written together (the unit of resume)
    problem: str = DEFAULT  # whose trajectories (family and init-kind names are the problem's)

    def __post_init__(self) -> None:
        problem = get_problem(self.problem)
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
        if (self.exclusion_targets and problem.name != "ns2d") or not set(self.exclusion_targets) <= set(TARGET_NAMES) \
                or self.exclusion_rmse < 0:
            raise ValueError(f"exclusion_targets must be among {TARGET_NAMES}, exclusion_rmse >= 0")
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
        d = json.loads(text)
        d["branch_window"] = tuple(d["branch_window"])
        d["exclusion_targets"] = tuple(d["exclusion_targets"])
        return cls(**d)


# The transport corpus: mostly feedback around backstepping (the states closed loops visit),
# with open-loop signals that let the unstable plant grow (docs/problems.md).
_TRANSPORT = dict(problem="transport1d", stride=1, exclusion_targets=(),
                  family_weights={"piecewise_constant": 1.0, "ramp": 1.0, "noise_burst": 2.0, "feedback_gain": 2.0,
                                  "stabilise_destabilise": 2.0},
                  init_weights={"gym": 0.6, "profile": 0.4})
TRANSPORT_PRESETS: dict[str, DataConfig] = {
    "paper": DataConfig(preset="paper", n_trajectories=10_000, n_val=800, **_TRANSPORT),
    "small": DataConfig(preset="small", n_trajectories=1000, n_val=80, **_TRANSPORT),
    "tiny": DataConfig(preset="tiny", n_trajectories=14, n_val=2, branch_fraction=0.5, branches_per_parent=2,
                       chunk_size=6, **_TRANSPORT),
}

PRESETS: dict[str, DataConfig] = {
    # the paper's corpus: 6,930 trajectories, 6,306 train / 624 validation
    "paper": DataConfig(preset="paper"),
    # the same mix at about 1/7 of the size, for CPU work
    "small": DataConfig(preset="small", n_trajectories=1000, n_val=80),
    # a handful, several chunks and branch groups, for tests (about a second to generate)
    "tiny": DataConfig(preset="tiny", n_trajectories=14, n_val=2, branch_fraction=0.5,
                       branches_per_parent=2, chunk_size=6),
}


def preset(name: str, problem: str = DEFAULT, **overrides) -> DataConfig:
    presets = TRANSPORT_PRESETS if get_problem(problem).name == "transport1d" else PRESETS
    if name not in presets:
        raise ValueError(f"unknown data preset {name!r}; expected one of {tuple(presets)}")
    return dataclasses.replace(presets[name], **overrides)
