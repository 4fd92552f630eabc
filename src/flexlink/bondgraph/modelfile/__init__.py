"""The declarative TOML model-file format (``format_version = 1``): a small package.

- :mod:`.schema`: the keys each table accepts, value kinds, limits, validated specs;
- :mod:`.source`: the source locator (regular files only, UTF-8, the pre-parse
  guards on key length and nesting, TOML errors with lines, the line index);
- :mod:`.loader`: the validation of a parsed document into the specs;
- :mod:`.builder`: :class:`ModelFile`, which builds the bond graph.


A model file describes a bond graph: typed parameters, derived quantities,
elements, bonds, capsules (reusable sub-models) and their instances (one line
makes a chain of ``N`` copies), outputs and roles. Values are numbers or
restricted expressions (:mod:`flexlink.bondgraph.expr`), so a model file can never
execute code. The loader builds a :class:`~flexlink.bondgraph.graph.BondGraph`
through its public API only: everything a file says can also be written in Python.
The format is documented in ``docs/model-format.md``.

Every problem raises a :class:`~flexlink.errors.ModelError` subclass whose message
names the file and, where it can be found, the line, and the element or parameter.
Loading is atomic: it returns a new object or raises, and changes nothing else.

Examples
--------
>>> text = '''
... format_version = 1
... name = "rc"
... [parameters]
... R = { value = 1000.0, unit = "ohm", gt = 0 }
... C = { value = 1e-6, unit = "F", gt = 0 }
... [[elements]]
... name = "V"
... kind = "Se"
... effort = { input = "V" }
... [[elements]]
... name = "j"
... kind = "1"
... [[elements]]
... name = "R"
... kind = "R"
... R = "R"
... [[elements]]
... name = "Cap"
... kind = "C"
... C = "C"
... [[bonds]]
... from = "V"
... to = "j"
... [[bonds]]
... from = "j"
... to = "R"
... [[bonds]]
... from = "j"
... to = "Cap"
... '''
>>> mf = parse_model_text(text, source="rc.toml")
>>> mf.name, mf.parameters.names()
('rc', ['R', 'C'])
>>> g = mf.build({"R": 2000.0})
>>> sorted(g.params.items())
[('C', 1e-06), ('R', 2000.0)]
>>> parse_model_text(text.replace('kind = "C"', 'kind = "Q"'), source="rc.toml")
... # doctest: +ELLIPSIS
Traceback (most recent call last):
...
flexlink.errors.ModelFileError: rc.toml:20: element 'Cap': unknown element kind 'Q'; ...
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from ...errors import ModelFileError
from .builder import ModelFile
from .loader import Loader
from .schema import FORMAT_VERSION, MAX_BYTES, MAX_COST
from .source import decode, parse_toml, read_source

__all__ = [
    "FORMAT_VERSION",
    "MAX_COST",
    "ModelFile",
    "load_model_file",
    "parse_model_text",
    "parse_model_bytes",
]


def parse_model_text(
    text: str,
    source: str = "<string>",
    overrides: Mapping[str, Any] | None = None,
    *,
    max_elements: int = MAX_COST,
    check: bool = True,
) -> ModelFile:
    """Parse and validate model-file ``text``.

    Parameters
    ----------
    text : str
        TOML text.
    source : str
        The name used in messages (the file path).
    overrides : mapping, optional
        Parameter values (numbers or strings as from ``--set``).
    max_elements : int, default MAX_COST
        Refuse models whose estimated cost -- elements, bonds and field-matrix
        entries after expanding capsules and repeats -- exceeds this.
    check : bool, default True
        Build the graph once with the resolved values, so that connection errors
        (dangling or doubly bonded ports, ...) are raised at load.
    """
    if not isinstance(text, str):
        raise ModelFileError(f"expected text, not {type(text).__name__}", file=source)
    doc = parse_toml(text, source)
    try:
        mf = Loader(text, source, max_elements).load(doc)
    except RecursionError as exc:
        raise ModelFileError("model file nested too deeply", file=source) from exc
    mf.values = mf.resolve(overrides)
    if check:
        mf.check()
    return mf


def parse_model_bytes(
    data: bytes,
    source: str = "<bytes>",
    overrides: Mapping[str, Any] | None = None,
    **kwargs: Any,
) -> ModelFile:
    """Decode UTF-8 ``data`` and :func:`parse_model_text` it."""
    return parse_model_text(decode(data, source), source, overrides, **kwargs)


def load_model_file(
    path: str | os.PathLike[str],
    overrides: Mapping[str, Any] | None = None,
    *,
    max_bytes: int = MAX_BYTES,
    max_elements: int = MAX_COST,
    check: bool = True,
) -> ModelFile:
    """Load a TOML model file.

    Parameters
    ----------
    path : str or path-like
        The ``.toml`` file: a regular file (a named pipe or a device is refused).
    overrides : mapping, optional
        Parameter values (numbers, or strings as given to ``--set``); validated.
    max_bytes : int, default MAX_BYTES
        Refuse larger files.
    max_elements : int, default MAX_COST
        Refuse models whose estimated cost (elements, bonds, field entries) exceeds it.
    check : bool, default True
        Build the graph once so that connection errors are raised at load.

    Returns
    -------
    ModelFile

    Raises
    ------
    ModelFileError, ParameterError, ConnectionError_, ...
        Always a :class:`~flexlink.errors.ModelError` naming the file.
    """
    p = os.fspath(path)
    data = read_source(p, max_bytes)
    return parse_model_bytes(data, p, overrides, max_elements=max_elements, check=check)
