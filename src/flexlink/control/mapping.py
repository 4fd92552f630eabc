"""Apply gains designed on one model to another (Sections 5.2-5.3).

The thesis designs on the single-element Rayleigh model and applies the gains to the
seven-element one: the hub gain on the hub angle, the deflection gain on every
element's port-2 rotation, momentum gains likewise by role. :func:`map_gains` takes
an explicit mapping spec (source state name → list of target state names);
:func:`thesis_mapping_spec` builds the thesis's rule from state names and roles.

Examples
--------
>>> import numpy as np
>>> K = np.array([[1.0, 2.0, 3.0]])
>>> src = ["hub.J.p", "beam.1.C.q[1]", "beam.1.C.q[2]"]
>>> tgt = ["hub.J.p", "beam.1.C.q[1]", "beam.1.C.q[2]", "beam.2.C.q[2]"]
>>> spec = thesis_mapping_spec(src, tgt, source_roles={"hub_angle": "beam.1.C.q[1]"},
...                            target_roles={"hub_angle": "beam.1.C.q[1]"})
>>> spec["beam.1.C.q[2]"]
['beam.1.C.q[2]', 'beam.2.C.q[2]']
>>> map_gains(K, src, tgt, spec).K.tolist()
[[1.0, 2.0, 3.0, 3.0]]
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.linear import LinearModel
from ..errors import DesignError

__all__ = ["GainMapping", "map_gains", "thesis_mapping_spec", "map_controller"]

_ELEMENT = re.compile(r"^(?P<prefix>.*?)\.(?P<index>\d+)\.(?P<rest>.+)$")


@dataclass
class GainMapping:
    """Mapped gain and the bookkeeping of what went where.

    Attributes
    ----------
    K : ndarray, shape (m, n_target)
    target_states : list of str
    spec : dict of str to list of str
        The mapping used.
    unmapped : list of str
        Target states that received no gain (their gain is ``fill``).
    """

    K: np.ndarray
    target_states: list[str]
    spec: dict[str, list[str]] = field(default_factory=dict)
    unmapped: list[str] = field(default_factory=list)


def _names(x: Any) -> list[str]:
    if isinstance(x, LinearModel):
        return list(x.states)
    return [str(s) for s in x]


def map_gains(
    K: Any,
    source: LinearModel | Sequence[str],
    target: LinearModel | Sequence[str],
    spec: Mapping[str, Sequence[str]],
    *,
    fill: float = 0.0,
) -> GainMapping:
    """Map the gain ``K`` (m x n_source) onto the target's states.

    Parameters
    ----------
    K : array_like, shape (m, n_source)
    source, target : LinearModel or sequence of state names
    spec : mapping
        Source state name → list of target state names that receive its gain. A target
        named twice is an error (its gain would be ambiguous).
    fill : float, default 0
        Gain of target states nobody maps to.
    """
    src = _names(source)
    tgt = _names(target)
    Km = np.atleast_2d(np.asarray(K, dtype=float))
    if Km.shape[1] != len(src):
        raise DesignError(f"gain has {Km.shape[1]} columns but the source has {len(src)} states")
    out = np.full((Km.shape[0], len(tgt)), float(fill))
    seen: dict[str, str] = {}
    for s, targets in spec.items():
        if s not in src:
            raise DesignError(f"mapping: source state {s!r} is not among {src}")
        j = src.index(s)
        for t in targets:
            if t not in tgt:
                raise DesignError(f"mapping: target state {t!r} (from {s!r}) is not among {tgt}")
            if t in seen:
                raise DesignError(
                    f"mapping: target state {t!r} is mapped from both {seen[t]!r} and {s!r}"
                )
            seen[t] = s
            out[:, tgt.index(t)] = Km[:, j]
    unmapped = [t for t in tgt if t not in seen]
    return GainMapping(out, tgt, {k: list(v) for k, v in spec.items()}, unmapped)


def thesis_mapping_spec(
    source: LinearModel | Sequence[str],
    target: LinearModel | Sequence[str],
    *,
    source_roles: Mapping[str, str] | None = None,
    target_roles: Mapping[str, str] | None = None,
) -> dict[str, list[str]]:
    """The thesis's rule as a mapping spec.

    1. The source's ``hub_angle`` state maps to the target's ``hub_angle`` state.
    2. A state of an indexed element, ``<prefix>.<k>.<rest>`` (e.g. ``beam.1.C.q[2]``,
       ``beam.1.J2.p``), maps to the same ``<prefix>.<j>.<rest>`` of *every* element j of
       the target: the deflection gain on every element's port-2 rotation, the tip
       momentum gain on every element's port-2 momentum.
    3. Any other state maps to the target state of the same name (``hub.J.p``,
       ``motor.La.p``).

    Target states already claimed by a role are not claimed again by rule 2.
    """
    src = _names(source)
    tgt = _names(target)
    sr = dict(source_roles if source_roles is not None else getattr(source, "roles", {}) or {})
    tr = dict(target_roles if target_roles is not None else getattr(target, "roles", {}) or {})
    spec: dict[str, list[str]] = {}
    claimed: set[str] = set()
    s, t = sr.get("hub_angle"), tr.get("hub_angle")
    if s in src and t in tgt:
        spec[s] = [t]
        claimed.add(t)
    for s in src:
        if s in spec:
            continue
        m = _ELEMENT.match(s)
        targets: list[str] = []
        if m:
            pat = re.compile(
                rf"^{re.escape(m.group('prefix'))}\.\d+\.{re.escape(m.group('rest'))}$"
            )
            targets = [t for t in tgt if pat.match(t) and t not in claimed]
        elif s in tgt and s not in claimed:
            targets = [s]
        if targets:
            spec[s] = targets
            claimed.update(targets)
    return spec


def map_controller(
    controller: Any, target: LinearModel, spec: Mapping[str, Sequence[str]] | None = None
) -> Any:
    """A :class:`~flexlink.control.controller.StateFeedback` for ``target`` (thesis rule by
    default); the reference goes to the target's hub-angle state."""
    from dataclasses import replace

    from ._util import hub_index

    if spec is None:
        spec = thesis_mapping_spec(
            controller.states, target, source_roles={"hub_angle": controller.ref_state}
        )
    gm = map_gains(controller.K, controller.states, target, spec)
    return replace(
        controller,
        K=gm.K,
        states=list(target.states),
        ref_state=target.states[hub_index(target)],
        info={**controller.info, "mapped_from": list(controller.states), "unmapped": gm.unmapped},
    )
