"""The ``beam`` model as a bond graph, assembled through the engine's numeric path.

Each finite element is a capsule with four external ports — transverse velocity and
rotation rate at its two nodes (``w1, p1, w2, p2``) — holding a four-port I-field (the
element's consistent mass matrix) and a four-port C-field (its stiffness matrix). Node
junctions (1-junctions: common flow) join neighbouring elements. Coordinates are
absolute: a node's transverse displacement includes the rigid rotation ``x theta`` of
the hub, and the element stiffness, which annihilates rigid rotations, sees only the
bending. Node 0 is pinned (a zero flow source, a constraint) and its rotation is the
hub's.

Where two elements meet, both I-fields sit on the same node junctions, so one of them
is in derivative causality there: the engine eliminates it and merges it into the
other (the assembled consistent mass matrix, in bond-graph form). Both C-fields
integrate the same node flow: their ports share one state. The hub inertia and a tip
payload are I elements on the hub and tip junctions (merged the same way).

Drive (``hub = motor``): Se (V) -> 1 (armature: R_m, L_a if > 0) -> GY (k_m) -> 1
(motor shaft) -> TF (speed ratio K_g, 20-sim modulus 1/K_g) -> hub 1-junction with
I (J_hub) and R (R_eq). The efficiencies are a torque loss, not a changed ratio: a
two-port R-field between the armature and the motor shaft puts a loss torque
``(1 - eta_g eta_m) k_t i`` on the shaft (so the hub receives
``eta_g eta_m K_g k_t i``), while the back-EMF stays ``k_m K_g theta_dot``. That
field is non-reciprocal - a linear efficiency is dissipative only while motoring -
and ``check`` says so. ``hub = free``: a torque input ``tau`` on the hub;
``hub = clamped``: a zero flow source on the hub and a force input ``F_tip`` on the
tip. Modal damping (``zeta > 0``) is one multiport R-field on every node junction
with the matrix ``D = M Phi diag(2 zeta omega) Phi^T M`` over the flexible modes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..bondgraph.elements import Input
from ..bondgraph.graph import BondGraph, Capsule
from ..core.linear import LinearModel, as_dense
from . import fe

__all__ = ["element_capsule", "beam_graph", "beam_linear_from_graph"]


def element_capsule(Me: np.ndarray, Ke: np.ndarray) -> Capsule:  # noqa: N803
    """One finite element: a 4-port I-field (mass) and a 4-port C-field (stiffness)."""
    ports = ("w1", "p1", "w2", "p2")
    cap = Capsule("fe-beam-element", ports=ports)
    for p in ports:
        cap.add("1", f"j{p}")
    cap.add("IF", "M", M=np.asarray(Me, float), ports=list(ports))
    cap.add("CF", "C", K=np.asarray(Ke, float), ports=list(ports))
    for p in ports:
        cap.bond(f"j{p}", f"M:{p}")
        cap.bond(f"j{p}", f"C:{p}")
        cap.expose(p, f"j{p}")
    return cap


def _damping_matrix(values: Mapping[str, Any]) -> np.ndarray:
    """Modal damping matrix over the DOFs of :func:`flexlink.models.fe.beam_structure`."""
    st = fe.beam_structure(values)
    return fe.modal_damping_matrix(st.M, st.K, values["zeta"], st.n_rigid)


def beam_graph(values: Mapping[str, Any]) -> BondGraph:
    """The bond graph of the ``beam`` model for resolved parameter ``values``."""
    N = int(values["N"])
    Me, Ke, s = fe.link_element_matrices(values)
    g = BondGraph("beam")
    hub_mode = values["hub"]
    g.add("1", "hub")
    g.add("1", "node0.w")
    g.add("Sf", "pin", flow=0.0)
    g.bond("pin", "node0.w")
    for k in range(1, N + 1):
        g.add("1", f"node{k}.w")
        g.add("1", f"node{k}.phi")
    cap = element_capsule(Me, Ke)
    for k in range(1, N + 1):
        g.add_capsule(cap, f"el.{k}")
        left_phi = "hub" if k == 1 else f"node{k - 1}.phi"
        g.bond(f"node{k - 1}.w", f"el.{k}:w1")
        g.bond(left_phi, f"el.{k}:p1")
        g.bond(f"node{k}.w", f"el.{k}:w2")
        g.bond(f"node{k}.phi", f"el.{k}:p2")
    if values["payload_mass"] > 0:
        g.add("I", "payload.m", I=float(values["payload_mass"]))
        g.bond(f"node{N}.w", "payload.m")
    if values["payload_inertia"] > 0:
        g.add("I", "payload.J", I=float(values["payload_inertia"]))
        g.bond(f"node{N}.phi", "payload.J")
    if hub_mode == "clamped":
        g.add("Sf", "clamp", flow=0.0)
        g.bond("clamp", "hub")
        g.add("Se", "F_tip", effort=Input("F_tip"))
        g.bond("F_tip", f"node{N}.w")
    else:
        if values["J_hub"] > 0:
            g.add("I", "hub.J", I=float(values["J_hub"]))
            g.bond("hub", "hub.J")
        if hub_mode == "free":
            g.add("Se", "tau", effort=Input("tau"))
            g.bond("tau", "hub")
        else:
            eta = float(values["eta_g"] * values["eta_m"])
            g.add("Se", "V", effort=Input("V"))
            g.add("1", "motor.elec")
            g.add("R", "motor.Rm", R=float(values["Rm"]))
            g.bond("V", "motor.elec")
            g.bond("motor.elec", "motor.Rm")
            if values["La"] > 0:
                g.add("I", "motor.La", I=float(values["La"]))
                g.bond("motor.elec", "motor.La")
            # torque constant kt for the torque, km for the back-EMF: the GY carries km,
            # the loss field takes the difference kt - eta kt ... so the shaft gets eta kt i
            g.add("GY", "motor.k", r=float(values["km"]))
            g.add("1", "motor.shaft")
            g.bond("motor.elec", "motor.k:1")
            g.bond("motor.k:2", "motor.shaft")
            loss = float(values["km"]) - eta * float(values["kt"])
            if loss != 0.0:
                g.add("RF", "motor.loss", R=[[0.0, 0.0], [loss, 0.0]], ports=["i", "w"])
                g.bond("motor.elec", "motor.loss:i")
                g.bond("motor.shaft", "motor.loss:w")
            g.add("TF", "gear", n=1.0 / float(values["Kg"]))
            g.bond("motor.shaft", "gear:1")
            g.bond("gear:2", "hub")
            g.add("R", "hub.R", R=float(values["Req"]))
            g.bond("hub", "hub.R")
    if values["zeta"] > 0:
        D = _damping_matrix(values)
        D.flags.writeable = False  # the engine shares a read-only matrix instead of copying it
        if hub_mode == "clamped":
            junctions = [f"node{k}.{c}" for k in range(1, N + 1) for c in ("w", "phi")]
        else:
            junctions = ["hub"] + [f"node{k}.{c}" for k in range(1, N + 1) for c in ("w", "phi")]
        ports = [f"d{i}" for i in range(len(junctions))]
        g.add("RF", "damping", R=D, ports=ports)
        for j, p in zip(junctions, ports, strict=True):
            g.bond(j, f"damping:{p}")
    return g


def beam_linear_from_graph(values: Mapping[str, Any]) -> LinearModel:
    """Linearise :func:`beam_graph` and add the outputs theta, alpha, tip displacement, root strain."""
    N = int(values["N"])
    L = float(values["L"])
    g = beam_graph(values)
    lin = g.linearize()
    states = lin.states
    n = len(states)
    idx = {nm: i for i, nm in enumerate(states)}

    def q_of(k: int, comp: str) -> np.ndarray:
        """Row giving the absolute displacement (w) or rotation (p) of node k."""
        row = np.zeros(n)
        if k == 0:
            if comp == "p" and values["hub"] != "clamped":
                row[idx["el.1.C.q[p1]"]] = 1.0
            return row
        row[idx[f"el.{k}.C.q[{'w2' if comp == 'w' else 'p2'}]"]] = 1.0
        return row

    theta = q_of(0, "p")
    tip = q_of(N, "w")
    rel_tip = tip - L * theta
    Me, Ke, s = fe.link_element_matrices(values)
    u1 = [q_of(0, "w"), q_of(0, "p"), q_of(1, "w"), q_of(1, "p")]
    curvature = -sum(Ke[1, j] * u1[j] for j in range(4)) / s["EI"]
    C = np.vstack([theta, rel_tip / L, rel_tip, 0.5 * values["thickness"] * curvature])
    roles = {"hub_angle_output": "theta", "tip_deflection_output": "alpha"}
    if values["hub"] != "clamped":
        roles["hub_angle"] = "el.1.C.q[p1]"
    A = lin.A
    return LinearModel(
        A if sp.issparse(A) else as_dense(A),
        as_dense(lin.B),
        C,
        np.zeros((4, lin.n_inputs)),
        states=states,
        inputs=lin.inputs,
        outputs=["theta", "alpha", "tip_displacement", "root_strain"],
        name="beam",
        roles=roles,
        meta={
            "assembly": "bondgraph",
            "merged_states": lin.meta.get("merged_states", {}),
            "derivative_causality": lin.meta.get("derivative_causality", []),
            "causality": lin.meta.get("causality"),
            "n_rigid": 0 if values["hub"] == "clamped" else 1,
        },
    )
