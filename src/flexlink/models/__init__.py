"""The physical library: motor and gears, beams, parameter sets and the model registry."""

from .base import Model, ModelSpec
from .registry import get_spec, list_models, load_model

__all__ = ["Model", "ModelSpec", "get_spec", "list_models", "load_model"]
