"""The world model's architecture, as one typed config (stored in every checkpoint)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from pdejepa import typed_config


@dataclass(frozen=True)
class ModelConfig:
    """Encoder E (ViT on the 21x21x2 field), residual predictor g and action decoder d.

    ``history`` (K) latents and their actions condition g; one latent step is ``stride``
    native solver steps. Histories shorter than K (an episode's start) are left-padded by
    repeating the earliest latent, with ``pad_action`` as the missing actions.
    """

    grid: int = 21
    channels: int = 2
    patch: int = 3
    width: int = 256
    depth: int = 4
    heads: int = 4
    mlp_ratio: float = 4.0
    latent_dim: int = 256
    predictor_hidden: tuple[int, ...] = (512, 512)
    decoder_hidden: int = 128
    history: int = 4
    stride: int = 2
    pad_action: float = 2.0
    field_scale: float = 2.5  # fields are divided by this before encoding
    action_center: float = 2.0  # actions enter the networks as (a - center) / half_range
    action_half_range: float = 2.0

    def __post_init__(self) -> None:
        typed_config.check_range(self, "grid channels patch width depth heads latent_dim decoder_hidden "
                                 "history stride", at_least=1)
        typed_config.check_range(self, "mlp_ratio field_scale action_half_range", above=0)
        if not all(n >= 1 for n in self.predictor_hidden):
            raise ValueError(f"predictor_hidden sizes must be >= 1, got {self.predictor_hidden}")
        if self.grid % self.patch:
            raise ValueError(f"patch {self.patch} does not tile the {self.grid}x{self.grid} grid")
        if self.width % self.heads:
            raise ValueError(f"width {self.width} is not divisible by heads {self.heads}")

    @property
    def n_tokens(self) -> int:
        return (self.grid // self.patch) ** 2

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        """From JSON (a checkpoint's meta.json), every field type-checked: ValueError otherwise."""
        return typed_config.from_dict(cls, d)


MODEL_PRESETS: dict[str, ModelConfig] = {
    # The paper's table: latent 256, patch 3, depth 4, heads 4, predictor [512, 512], K=4, stride 2.
    # The paper does not give the ViT width: 256 (= the latent size) is our choice.
    "paper": ModelConfig(),
    "cpu": ModelConfig(width=64, depth=3, heads=4, mlp_ratio=2.0),
    "tiny": ModelConfig(width=16, depth=1, heads=2, mlp_ratio=2.0, latent_dim=16,
                        predictor_hidden=(32, 32), decoder_hidden=16),
}
