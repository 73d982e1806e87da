"""Every training hyperparameter in one typed config, with the paper / cpu / tiny presets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from pdejepa import typed_config
from pdejepa.data.config import PRESET_NAMES
from pdejepa.limits import MAX_TRAIN_STEPS
from pdejepa.model.config import MODEL_PRESETS, ModelConfig, problem_fields
from pdejepa.problem import PROBLEMS
from pdejepa.train.masks import MaskConfig


@dataclass(frozen=True)
class BranchStageConfig:
    """The branch stage (:mod:`pdejepa.train.branch_stage`), after the two main stages: the
    predictor alone trained on the planner's windows, some of them branches simulated by the
    problem's plant. ``steps`` 0: no stage."""

    steps: int = 0
    horizon: int = 10  # latent steps of its windows: the planner's horizon
    batch_size: int = 256
    lr: float = 3e-4  # cosine to 0 over the stage
    branch_fraction: float = 0.5  # of each batch: branch windows (the rest corpus windows)
    # branches are simulated and encoded in pools of ``pool``, each drawn from for ``pool_steps``
    # steps (a branch costs the plant's steps and H encodings; a step reads 128 of them)
    pool: int = 20_000
    pool_steps: int = 4_000
    # a branch's future actions: the corpus's latent actions (or, in a share open_loop, the
    # problem's a_ref) plus held noise of a per-window scale ~ U(sigma_min, sigma_max), in units
    # of the action box's half range, clipped to the box
    sigma_min: float = 0.025
    sigma_max: float = 0.2
    open_loop: float = 0.0
    early: float = 0.0  # share of branches at an episode's first plans (the history padded)
    # the per-step field readout over ``horizon``, fitted at the end on the corpus rollouts that
    # ``probe fit`` reads plus this many fresh branch windows, written beside ``latest`` (0: none)
    readout_branches: int = 0

    def __post_init__(self) -> None:
        typed_config.check_range(self, "steps readout_branches", at_least=0)
        typed_config.check_range(self, "steps pool_steps", at_most=MAX_TRAIN_STEPS)
        typed_config.check_range(self, "pool pool_steps", at_least=1)
        typed_config.check_range(self, "pool readout_branches", at_most=200_000)  # simulated and held at once
        typed_config.check_range(self, "horizon", at_least=1, at_most=1_000)
        typed_config.check_range(self, "batch_size", at_least=2, at_most=65_536)
        typed_config.check_range(self, "lr", above=0)
        typed_config.check_range(self, "branch_fraction open_loop early", at_least=0, at_most=1)
        typed_config.check_range(self, "sigma_min sigma_max", at_least=0, at_most=10)
        if self.sigma_max < self.sigma_min:
            raise ValueError(f"sigma_max {self.sigma_max} < sigma_min {self.sigma_min}")


@dataclass(frozen=True)
class TrainConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    mask: MaskConfig = field(default_factory=MaskConfig)
    branch: BranchStageConfig = field(default_factory=BranchStageConfig)
    data_preset: str = "paper"  # the corpus generated when no --data file is given
    # optimisation: stage 1 warm-up + cosine; stage 2 a continuation from a lower peak, cosine to 0
    steps: int = 50_000
    continuation_steps: int = 50_000
    batch_size: int = 128
    lr: float = 3e-4
    continuation_lr: float = 6e-5
    min_lr: float = 0.0
    warmup_steps: int = 2_000
    weight_decay: float = 1e-2
    grad_clip: float = 0.0  # 0 = off (the paper states none)
    # windows: K history frames (model.history) and H future frames at model.stride
    horizon: int = 12
    pad_prob: float = 0.1  # share of windows whose history is padded as at an episode start
    # losses
    w_var: float = 1.0
    w_cov: float = 1.0
    w_str: float = 0.1
    w_act: float = 10.0
    gamma: float = 0.4
    vicreg_eps: float = 1e-4
    cos_eps: float = 1e-8
    # run
    precision: str = "fp32"  # fp32 | bf16 (autocast)
    # the attention kernel on the CPU: torch's default (fused flash) or its plain math one, which
    # is faster on short token sequences (benchmarks/train_throughput.py); the two round
    # differently, so it is a setting of the run (resumes keep it), not a timing of the machine
    attention: str = "default"  # default | math
    seed: int = 0
    log_every: int = 100  # a metrics record every log_every steps, at each validation and at the end
    val_every: int = 1_000
    val_windows: int = 512
    ckpt_every: int = 10_000
    keep_periodic: int = 3

    def __post_init__(self) -> None:
        if self.precision not in ("fp32", "bf16"):
            raise ValueError(f"precision must be fp32 or bf16, got {self.precision!r}")
        if self.attention not in ("default", "math"):
            raise ValueError(f"attention must be default or math, got {self.attention!r}")
        if self.data_preset not in PRESET_NAMES:
            raise ValueError(f"data_preset must be one of {', '.join(PRESET_NAMES)}, got {self.data_preset!r}")
        typed_config.check_range(self, "batch_size val_windows", at_least=2)  # VICReg, the latent std need a batch
        typed_config.check_range(self, "batch_size val_windows", at_most=65_536)  # windows per step, in memory
        if self.horizon < 2:
            raise ValueError("horizon must be >= 2 (straightening needs three latents)")
        typed_config.check_range(self, "horizon", at_most=1_000)
        typed_config.check_range(self, "steps continuation_steps warmup_steps", at_least=0, at_most=MAX_TRAIN_STEPS)
        typed_config.check_range(self, "seed", at_least=0, at_most=2**63 - 1)  # torch's seed range
        typed_config.check_range(self, "log_every val_every ckpt_every keep_periodic", at_least=1)
        typed_config.check_range(self, "lr gamma vicreg_eps cos_eps", above=0)
        typed_config.check_range(self, "continuation_lr min_lr weight_decay grad_clip w_var w_cov w_str w_act",
                                 at_least=0)
        typed_config.check_range(self, "pad_prob", at_least=0, at_most=1)
        if self.min_lr > self.lr:
            raise ValueError(f"min_lr {self.min_lr:g} must be <= lr {self.lr:g}: stage 1's cosine decays from lr "
                             "to min_lr")
        if self.steps and self.warmup_steps > self.steps:
            raise ValueError(f"warmup_steps {self.warmup_steps} must be <= steps {self.steps}: stage 1 warms up "
                             "within its steps, then decays")
        if self.main_steps < 1:
            raise ValueError("steps + continuation_steps must be >= 1")

    @property
    def main_steps(self) -> int:
        """Steps of the two main stages (the branch stage follows them)."""
        return self.steps + self.continuation_steps

    @property
    def total_steps(self) -> int:
        return self.main_steps + self.branch.steps

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        """From JSON (``--set`` overrides, a checkpoint's meta.json), every field type-checked."""
        return typed_config.from_dict(cls, d)


TRAIN_PRESETS: dict[str, TrainConfig] = {
    "paper": TrainConfig(model=MODEL_PRESETS["paper"]),
    # Our CPU preset (<= 60 min on 2 cores): a narrower, shallower ViT, shorter windows,
    # stronger VICReg weights (the paper's L_roll sums over the 256 coordinates while the
    # VICReg terms average over them, so at weights 1 the variance target is never met in a
    # short run), gradient clipping, and the paper corpus.
    "cpu": TrainConfig(
        model=MODEL_PRESETS["cpu"], data_preset="paper", steps=5_600,
        continuation_steps=1_400, batch_size=48, horizon=8, warmup_steps=500, grad_clip=1.0,
        w_var=25.0, w_cov=25.0, log_every=50, val_every=500, val_windows=256, ckpt_every=1_000),
    "tiny": TrainConfig(
        model=MODEL_PRESETS["tiny"], data_preset="tiny", steps=12, continuation_steps=4,
        batch_size=8, horizon=3, warmup_steps=4, log_every=4, val_every=8, val_windows=16,
        ckpt_every=8, keep_periodic=2),
}


def _problem_presets() -> dict[str, TrainConfig]:
    """Each problem's own presets (its ``train_presets``): a generic preset with the problem's
    model fields and the overrides it names."""
    out = {}
    for problem in PROBLEMS.values():
        for name, spec in problem.train_presets.items():
            spec = dict(spec)
            base = TRAIN_PRESETS[spec.pop("base")]
            model = dataclasses.replace(base.model, **{**problem_fields(problem), **spec.pop("model", {})})
            branch = BranchStageConfig(**spec.pop("branch", {}))
            out[name] = dataclasses.replace(base, model=model, branch=branch, **spec)
    return out


TRAIN_PRESETS.update(_problem_presets())


def train_preset(name: str, problem: str | None = None) -> TrainConfig:
    """A training preset, for ``problem`` (None: the preset's own) with its model's
    problem-decided fields replaced."""
    if name not in TRAIN_PRESETS:
        raise ValueError(f"unknown training preset {name!r}; expected one of {tuple(TRAIN_PRESETS)}")
    cfg = TRAIN_PRESETS[name]
    if problem is None or problem == cfg.model.problem:  # (a problem's own preset keeps its model fields)
        return cfg
    return dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, **problem_fields(problem)))
