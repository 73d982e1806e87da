"""The JEPA world model: ViT encoder, residual latent predictor, action decoder."""

from pdejepa.model.config import MODEL_PRESETS, ModelConfig
from pdejepa.model.world_model import WorldModel

__all__ = ["MODEL_PRESETS", "ModelConfig", "WorldModel"]
