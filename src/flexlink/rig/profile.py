"""Import profiles: how a lab's files map to flexlink's log columns (TOML, ``format_version = 1``).

A profile is a TOML file with these tables (every one optional except ``format_version``):

``format_version``
    ``1``.
``name``, ``description``
    Strings.
``[rig]``
    Rig metadata copied into the log: ``joints``, ``sample_rate_hz``, ``input_kind``
    (``voltage``, ``current`` or ``torque``), ``closed_loop`` (bool), ``vmax`` (V), ``imax`` (A).
``[columns]``
    ``COLUMN = "SOURCE"`` or ``COLUMN = ["SOURCE", ...]`` (the first present is used); a
    SOURCE is a variable address of :mod:`flexlink.rig.sources`, optionally qualified by
    the file's stem (``theta/ans:1``). Columns whose sources are all absent are skipped and
    reported.
``[units]``, ``[signs]``
    ``COLUMN = "deg"`` (``rad|deg|counts|V|A|s|ms``); ``COLUMN = -1`` flips a column.
``[calibration]``
    ``counts_per_rev``, ``encoder_sign``, ``sg_offset``, ``sg_gain`` (as a calibration JSON).
``[parameters]``
    ``NAME = "VARIABLE"``: setup variables (scalars, matrices) copied into the log's metadata.
``[controller]``
    The controller the file records: ``kind``, ``input`` and ``[[controller.stages]]`` with
    ``joint``, ``K`` (a variable name or a list of numbers), ``states``, ``ref_state``.

Bundled profiles (``flexlink data`` lists them): ``2dsfl`` and ``rfl``.

Examples
--------
>>> p = load_profile("2dsfl")
>>> p.rig["input_kind"], p.columns["theta_2"]
('current', ['stage2_X2_sim:0'])
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from typing import Any

from ..errors import DataError

__all__ = ["Profile", "load_profile", "bundled_profiles", "profile_dir", "FORMAT_VERSION"]

FORMAT_VERSION = 1
_TABLES = ("rig", "columns", "units", "signs", "calibration", "parameters", "controller")
_KEYS = {"format_version", "name", "description", *_TABLES}
_RIG_KEYS = {"joints", "sample_rate_hz", "input_kind", "closed_loop", "vmax", "imax", "notes"}
INPUT_KINDS = ("voltage", "current", "torque")


def profile_dir() -> str:
    """Folder of the bundled profiles."""
    return os.path.join(os.path.dirname(__file__), "data", "profiles")


def bundled_profiles() -> dict[str, str]:
    """Bundled profile name -> file."""
    d = profile_dir()
    return {
        f[:-5]: os.path.join(d, f) for f in sorted(os.listdir(d)) if f.endswith(".toml")
    }  # fmt: skip


@dataclass
class Profile:
    """A parsed import profile (see the module docstring for the format)."""

    name: str
    path: str
    description: str = ""
    rig: dict[str, Any] = field(default_factory=dict)
    columns: dict[str, list[str]] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    signs: dict[str, float] = field(default_factory=dict)
    calibration: dict[str, Any] | None = None
    parameters: dict[str, str] = field(default_factory=dict)
    controller: dict[str, Any] | None = None


def load_profile(name_or_path: str) -> Profile:
    """A bundled profile by name, or a profile file (``.toml``).

    Raises
    ------
    DataError
        Unknown name, unreadable file, bad TOML (with its line), an unknown key, or a
        value of the wrong type, naming the file and key.
    """
    bundled = bundled_profiles()
    if name_or_path in bundled:
        path = bundled[name_or_path]
    elif os.path.exists(name_or_path):
        path = name_or_path
    else:
        raise DataError(
            f"unknown profile {name_or_path!r}: not a bundled profile "
            f"({', '.join(bundled)}) and not an existing file"
        )
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except OSError as exc:
        raise DataError(f"{path}: cannot read profile ({exc})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise DataError(f"{path}: not a valid TOML profile ({exc})") from exc
    return _parse(doc, path)


def _parse(doc: dict[str, Any], path: str) -> Profile:
    unknown = sorted(set(doc) - _KEYS)
    if unknown:
        raise DataError(f"{path}: unknown key {unknown[0]!r} (known: {', '.join(sorted(_KEYS))})")
    if doc.get("format_version") != FORMAT_VERSION:
        raise DataError(
            f"{path}: format_version must be {FORMAT_VERSION}, got {doc.get('format_version')!r}"
        )
    for t in _TABLES:
        if t in doc and not isinstance(doc[t], dict):
            raise DataError(f"{path}: {t!r} must be a table")
    rig = dict(doc.get("rig", {}))
    bad = sorted(set(rig) - _RIG_KEYS)
    if bad:
        raise DataError(
            f"{path}: [rig] unknown key {bad[0]!r} (known: {', '.join(sorted(_RIG_KEYS))})"
        )
    if "input_kind" in rig and rig["input_kind"] not in INPUT_KINDS:
        raise DataError(
            f"{path}: [rig] input_kind must be one of {', '.join(INPUT_KINDS)}, got {rig['input_kind']!r}"
        )
    cols: dict[str, list[str]] = {}
    for k, v in doc.get("columns", {}).items():
        alts = [v] if isinstance(v, str) else v
        if not isinstance(alts, list) or not alts or not all(isinstance(a, str) for a in alts):
            raise DataError(f"{path}: [columns] {k!r} must be a string or a list of strings")
        cols[k] = list(alts)
    units = {}
    for k, v in doc.get("units", {}).items():
        if not isinstance(v, str):
            raise DataError(f"{path}: [units] {k!r} must be a string such as 'deg'")
        units[k] = v
    signs = {}
    for k, v in doc.get("signs", {}).items():
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v == 0:
            raise DataError(f"{path}: [signs] {k!r} must be a non-zero number (1 or -1)")
        signs[k] = float(v)
    params = {}
    for k, v in doc.get("parameters", {}).items():
        if not isinstance(v, str):
            raise DataError(f"{path}: [parameters] {k!r} must name a variable of the file")
        params[k] = v
    ctl = doc.get("controller")
    if ctl is not None:
        for i, st in enumerate(ctl.get("stages", [])):
            if not isinstance(st, dict) or "K" not in st or "states" not in st:
                raise DataError(f"{path}: [[controller.stages]] #{i + 1} needs 'K' and 'states'")
    return Profile(
        name=str(doc.get("name", os.path.splitext(os.path.basename(path))[0])),
        path=path,
        description=str(doc.get("description", "")),
        rig=rig,
        columns=cols,
        units=units,
        signs=signs,
        calibration=dict(doc["calibration"]) if "calibration" in doc else None,
        parameters=params,
        controller=dict(ctl) if ctl is not None else None,
    )
