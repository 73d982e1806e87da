"""The world model's architecture, as one typed config (stored in every checkpoint)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from pdejepa import typed_config
from pdejepa.limits import check_fits
from pdejepa.problem import DEFAULT, Problem, get_problem


def problem_fields(problem: str | Problem) -> dict:
    """The fields of a ModelConfig that its problem decides: the input's shape (a square grid of
    ``grid`` points along each of ``dims`` axes, ``channels`` per point), the patch, the latent
    stride, the action scaling and padding, and the field scale."""
    p = get_problem(problem)
    return dict(problem=p.name, grid=p.grid[0], dims=len(p.grid), channels=p.state_shape[-1], patch=p.patch,
                stride=p.stride, pad_action=p.a_ref, field_scale=p.field_scale, field_transform=p.field_transform,
                action_center=p.action_center, action_half_range=p.action_half_range)


_DEFAULT = problem_fields(DEFAULT)
FIELD_TRANSFORMS = ("linear", "symlog")
POOLS = ("mean", "concat")
MAX_SIZE = 65_536  # the most units a layer may have


@dataclass(frozen=True)
class ModelConfig:
    """Encoder E (a ViT on one state of ``problem``), residual predictor g and action decoder d.

    ``history`` (K) latents and their actions condition g; one latent step is ``stride``
    native solver steps. Histories shorter than K (an episode's start) are left-padded by
    repeating the earliest latent, with ``pad_action`` as the missing actions. The problem's
    fields default to the default problem's (:func:`problem_fields`; checkpoints written before
    problems existed lack ``problem`` and ``dims`` and are the cavity's).
    """

    grid: int = _DEFAULT["grid"]
    channels: int = _DEFAULT["channels"]
    patch: int = _DEFAULT["patch"]
    width: int = 256
    depth: int = 4
    heads: int = 4
    mlp_ratio: float = 4.0
    latent_dim: int = 256
    predictor_hidden: tuple[int, ...] = (512, 512)
    decoder_hidden: int = 128
    history: int = 4
    stride: int = _DEFAULT["stride"]
    pad_action: float = _DEFAULT["pad_action"]
    field_scale: float = _DEFAULT["field_scale"]  # fields are divided by this before encoding
    field_transform: str = _DEFAULT["field_transform"]  # then "linear" (as they are) or "symlog" (see scale_fields)
    action_center: float = _DEFAULT["action_center"]  # actions enter the networks as (a - center) / half_range
    action_half_range: float = _DEFAULT["action_half_range"]
    problem: str = _DEFAULT["problem"]
    dims: int = _DEFAULT["dims"]  # spatial axes of a state (1 or 2)
    # LayerNorm on the tokens before pooling (the paper's ViT). Per-token normalisation hides a
    # state's amplitude (LN(W u + c) -> LN(W u) as u grows); False pools the tokens as they are
    # (on the transport PDE: a far better field readout, no better control; docs/transport_control.md).
    final_norm: bool = True
    # How the tokens become the latent: "mean" pools them (the paper's ViT), so the latent is an
    # affine image of a width-dim mean and has rank <= width whatever latent_dim is; "concat" maps
    # all tokens, in order, through the head (n_tokens * width inputs), so a latent can hold as
    # many independent numbers as it has dims and says where along the grid a feature sits.
    pool: str = "mean"

    def __post_init__(self) -> None:
        typed_config.check_range(self, "grid channels patch width depth heads latent_dim decoder_hidden "
                                 "history stride", at_least=1)
        typed_config.check_range(self, "width latent_dim decoder_hidden grid", at_most=MAX_SIZE)
        typed_config.check_range(self, "depth heads history channels stride", at_most=1_024)
        typed_config.check_range(self, "mlp_ratio field_scale action_half_range", above=0)
        typed_config.check_range(self, "mlp_ratio", at_most=64)
        if not all(n >= 1 for n in self.predictor_hidden):
            raise ValueError(f"predictor_hidden sizes must be >= 1, got {self.predictor_hidden}")
        if not all(n <= MAX_SIZE for n in self.predictor_hidden) or len(self.predictor_hidden) > 64:
            raise ValueError(f"predictor_hidden must be at most 64 sizes of at most {MAX_SIZE}, got {self.predictor_hidden}")
        if self.pool not in POOLS:
            raise ValueError(f"pool must be one of {POOLS}, got {self.pool!r}")
        if self.field_transform not in FIELD_TRANSFORMS:
            raise ValueError(f"field_transform must be one of {FIELD_TRANSFORMS}, got {self.field_transform!r}")
        if self.dims not in (1, 2):
            raise ValueError(f"dims must be 1 or 2, got {self.dims}")
        if self.grid % self.patch:
            raise ValueError(f"patch {self.patch} does not tile the grid of {self.grid} points per axis")
        if self.width % self.heads:
            raise ValueError(f"width {self.width} is not divisible by heads {self.heads}")
        problem = get_problem(self.problem)
        if not problem.action_low <= self.pad_action <= problem.action_high:  # (NaN fails too)
            raise ValueError(f"pad_action {self.pad_action!r} must lie in {problem.name}'s action box "
                             f"[{problem.action_low:g}, {problem.action_high:g}]: the action an episode's start is "
                             "padded with")
        shape = problem.state_shape
        if self.state_shape != shape:
            raise ValueError(f"a model of problem {self.problem} takes states {shape}, this config {self.state_shape} "
                             "(a checkpoint or config of another problem?)")
        # weights, gradients and Adam's two moments, before any of them is allocated
        check_fits(16 * self.approx_parameters(), "the model's size (width, depth, latent_dim, predictor_hidden)")

    def approx_parameters(self) -> int:
        """About how many weights the model has: the encoder's blocks and head, the predictor's
        layers and the decoder (the largest matrices; biases and norms left out)."""
        tokens = (self.grid // self.patch) ** self.dims
        head = (tokens if self.pool == "concat" else 1) * self.width * self.latent_dim
        encoder = self.depth * (4 + 2 * self.mlp_ratio) * self.width**2 + head
        sizes = (self.history * (self.latent_dim + 1), *self.predictor_hidden, self.latent_dim)
        predictor = sum(a * b for a, b in zip(sizes, sizes[1:]))
        return int(encoder + predictor + 2 * self.latent_dim * self.decoder_hidden)

    @property
    def state_shape(self) -> tuple[int, ...]:
        return (self.grid,) * self.dims + (self.channels,)

    @property
    def n_tokens(self) -> int:
        return (self.grid // self.patch) ** self.dims

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        """From JSON (a checkpoint's meta.json), every field type-checked: ValueError otherwise."""
        return typed_config.from_dict(cls, d)


def model_preset(name: str, problem: str | Problem = DEFAULT) -> ModelConfig:
    """A size preset for ``problem``: the preset's widths and depths, the problem's fields."""
    if name not in MODEL_PRESETS:
        raise ValueError(f"unknown model preset {name!r}; expected one of {tuple(MODEL_PRESETS)}")
    return dataclasses.replace(MODEL_PRESETS[name], **problem_fields(problem))


MODEL_PRESETS: dict[str, ModelConfig] = {
    # The paper's table: latent 256, patch 3, depth 4, heads 4, predictor [512, 512], K=4, stride 2.
    # The paper does not give the ViT width: 256 (= the latent size) is our choice.
    "paper": ModelConfig(),
    "cpu": ModelConfig(width=64, depth=3, heads=4, mlp_ratio=2.0),
    "tiny": ModelConfig(width=16, depth=1, heads=2, mlp_ratio=2.0, latent_dim=16,
                        predictor_hidden=(32, 32), decoder_hidden=16),
}
