"""Models loaded from TOML model files (see ``docs/model-format.md``).

:class:`FileModel` wraps a :class:`~flexlink.bondgraph.modelfile.ModelFile` as a
:class:`~flexlink.models.base.Model`, so that a file path works wherever a bundled
model name does (``flexlink linearize path/to/model.toml``).

Examples
--------
>>> from flexlink.models.filemodel import bundled_file, load_file_model
>>> m = load_file_model(bundled_file("rlc"), {"R": "20"})
>>> m.name, m.values["R"]
('rlc', 20.0)
>>> m.linearize().states
['C.q', 'L.p']
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..bondgraph.modelfile import ModelFile, load_model_file
from ..core.linear import LinearModel
from ..errors import ModelFileError, UnknownModelError
from .base import Model, ModelSpec

__all__ = ["FileModel", "load_file_model", "file_spec", "bundled_file", "bundled_files"]

_DATA = Path(__file__).with_name("data")


class FileModel(Model):
    """A model built from a model file with resolved parameter values.

    Parameters
    ----------
    model_file : ModelFile
        The loaded file.
    values : mapping, optional
        Parameter values or overrides (validated); default: the file's resolved values.
    """

    def __init__(self, model_file: ModelFile, values: Mapping[str, Any] | None = None):
        vals = model_file.resolve({**model_file.values, **dict(values or {})})
        super().__init__(model_file.name, vals, description=model_file.description)
        self.file = model_file
        self.path = model_file.path
        self.graph = model_file.build(vals)  # connection errors surface here, with the file

    def _build_linear(self) -> LinearModel:
        lin = self.file.linearize(self.graph)
        lin.name = self.name
        roles = {}
        known = set(lin.states) | set(lin.outputs)
        for role, (target, line) in self.file._roles.items():
            if target not in known:
                raise ModelFileError(
                    f"role {role!r} names {target!r}, which is neither a state "
                    f"({', '.join(lin.states)}) nor an output ({', '.join(lin.outputs) or 'none'})",
                    file=self.path,
                    line=line,
                )
            roles[role] = target
        lin.roles = {**dict(lin.roles or {}), **roles}
        lin.meta = {**dict(lin.meta or {}), "source_file": self.path}
        return lin


def load_file_model(
    path: str | os.PathLike[str], overrides: Mapping[str, Any] | None = None
) -> FileModel:
    """Load the model file at ``path`` with parameter ``overrides`` as a :class:`FileModel`."""
    mf = load_model_file(path, overrides)
    return FileModel(mf)


def file_spec(path: str | os.PathLike[str]) -> ModelSpec:
    """A :class:`~flexlink.models.base.ModelSpec` for a model file (for listings)."""
    mf = load_model_file(path)
    return ModelSpec(
        name=mf.name,
        description=mf.description,
        parameters=mf.parameters,
        build=lambda values: FileModel(mf, values),
    )


def bundled_files() -> dict[str, str]:
    """Example model files shipped with flexlink: name -> path."""
    return {p.stem: str(p) for p in sorted(_DATA.glob("*.toml"))}


def bundled_file(name: str) -> str:
    """Path of the bundled example model file ``name`` (``rlc``, ``dc_motor``, ...)."""
    files = bundled_files()
    if name not in files:
        raise UnknownModelError(
            f"no bundled model file {name!r}; bundled files: {', '.join(files) or 'none'}"
        )
    return files[name]
