"""Element kinds of the bond-graph engine and their parameters.

Sign conventions (used in every equation the engine writes): each element port is
read in *power-in* orientation, ``phi = s * f`` where ``s = +1`` when the bond's
half-arrow points into the element and ``-1`` when it points out, so that the power
into the port is ``e * phi``. With the usual drawing (bond into port 1, out of port 2)
the two-ports follow the 20-sim conventions:

========  ==========================================================
kind      constitutive law (in the usual drawing)
========  ==========================================================
Se        ``e = u`` (constant, function of time, or external input)
Sf        ``f = u``
R         ``e = R f`` (either causality)
C         ``e = q / C = K q``, ``dq/dt = f``
I         ``f = p / I``, ``dp/dt = e``
TF        ``e1 = n e2``, ``f2 = n f1``
GY        ``e1 = r f2``, ``e2 = r f1``
MTF/MGY   as TF/GY with a modulus that is a function of time ``n(t)`` or an
          expression of states, inputs and ``t`` (``"-L*sin(q1)"``)
MSe, MSf  controlled sources: an expression of states, inputs and ``t``
0, 1      junctions of any degree (common effort / common flow)
CF        multiport C-field: ``e = K q`` (``K`` symmetric) or ``q = C e``
IF        multiport I-field: ``p = M f`` (``M`` symmetric positive definite)
RF        multiport R-field: ``e = R f``
De, Df    effort / flow detectors attached to a 0- / 1-junction (no power)
========  ==========================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["KINDS", "Input", "ElementSpec", "FIELDS"]


@dataclass(frozen=True)
class Input:
    """Marks a source value as an external input named ``name`` (e.g. the motor voltage)."""

    name: str


@dataclass(frozen=True)
class ElementSpec:
    kind: str
    description: str
    ports: tuple[str, ...]  # fixed port names; () for junctions (any number)
    params: tuple[str, ...]  # accepted parameter names
    required: tuple[tuple[str, ...], ...] = field(default_factory=tuple)  # one-of groups


KINDS: dict[str, ElementSpec] = {
    "Se": ElementSpec("Se", "effort source", ("",), ("effort",), (("effort",),)),
    "Sf": ElementSpec("Sf", "flow source", ("",), ("flow",), (("flow",),)),
    "MSe": ElementSpec("MSe", "controlled effort source", ("",), ("effort",), (("effort",),)),
    "MSf": ElementSpec("MSf", "controlled flow source", ("",), ("flow",), (("flow",),)),
    "R": ElementSpec("R", "resistor", ("",), ("R", "law"), (("R", "law"),)),
    "C": ElementSpec("C", "capacitor / spring", ("",), ("C", "K", "law"), (("C", "K", "law"),)),
    "I": ElementSpec("I", "inertia / inductor", ("",), ("I", "law"), (("I", "law"),)),
    "TF": ElementSpec("TF", "transformer", ("1", "2"), ("n",), (("n",),)),
    "GY": ElementSpec("GY", "gyrator", ("1", "2"), ("r",), (("r",),)),
    "MTF": ElementSpec("MTF", "modulated transformer", ("1", "2"), ("n",), (("n",),)),
    "MGY": ElementSpec("MGY", "modulated gyrator", ("1", "2"), ("r",), (("r",),)),
    "0": ElementSpec("0", "0-junction (common effort)", (), ()),
    "1": ElementSpec("1", "1-junction (common flow)", (), ()),
    "CF": ElementSpec("CF", "multiport C-field", (), ("K", "C", "ports"), (("K", "C"),)),
    "IF": ElementSpec("IF", "multiport I-field", (), ("M", "ports"), (("M",),)),
    "RF": ElementSpec("RF", "multiport R-field", (), ("R", "ports"), (("R",),)),
    "De": ElementSpec("De", "effort detector", ("",), ()),
    "Df": ElementSpec("Df", "flow detector", ("",), ()),
}

FIELDS = ("CF", "IF", "RF")
