"""The registry of bundled models, and loading by name or file path.

Examples
--------
>>> from flexlink.models.registry import list_models
>>> "lumped" in [s.name for s in list_models()]
True
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import os
from collections.abc import Mapping
from typing import Any

from ..errors import UnknownModelError
from .base import Model, ModelSpec

__all__ = ["list_models", "get_spec", "load_model", "BUNDLED"]

#: bundled model name -> module defining ``SPEC``
BUNDLED: dict[str, str] = {
    "lumped": "flexlink.models.lumped",
    "thesis-rayleigh": "flexlink.models.thesis_rayleigh",
    "beam": "flexlink.models.beam",
    "assumed-modes": "flexlink.models.assumed_modes",
    "arm": "flexlink.models.arm",
}


@functools.lru_cache(maxsize=1)
def _available() -> dict[str, str]:
    # cached: a find_spec per load_model call cost 0.4 ms (a Monte Carlo loads 10,000 models)
    out = {}
    for name, mod in BUNDLED.items():
        if importlib.util.find_spec(mod) is not None:
            out[name] = mod
    return out


def get_spec(name: str) -> ModelSpec:
    """The :class:`ModelSpec` of a bundled model."""
    avail = _available()
    if name not in avail:
        raise UnknownModelError(
            f"unknown model {name!r}: not a bundled model ({', '.join(avail)}) "
            "and not an existing file"
        )
    return importlib.import_module(avail[name]).SPEC


def list_models() -> list[ModelSpec]:
    """Specs of every bundled model, in registry order."""
    return [get_spec(n) for n in _available()]


def load_model(model: str, overrides: Mapping[str, Any] | None = None) -> Model:
    """Load a bundled model by name, or a model file by path, with parameter overrides.

    Parameters
    ----------
    model : str
        A bundled model name (``flexlink models`` lists them), the name of a bundled
        example model file (``"rlc"``, ``"dc_motor"``, ...) or a path to a ``.toml``
        model file.
    overrides : mapping, optional
        Parameter values (numbers or strings as given to ``--set``).
    """
    if model in _available():
        return get_spec(model).load(dict(overrides or {}))
    if os.path.exists(model) or model.endswith(".toml"):
        from .filemodel import load_file_model

        return load_file_model(model, overrides=dict(overrides or {}))
    from .filemodel import bundled_files, load_file_model

    files = bundled_files()  # the example model files, loadable by name ("rlc")
    if model in files:
        return load_file_model(files[model], overrides=dict(overrides or {}))
    raise UnknownModelError(
        f"unknown model {model!r}: not a bundled model ({', '.join(_available())}), "
        f"not a bundled model file ({', '.join(files)}) and not an existing file"
    )
