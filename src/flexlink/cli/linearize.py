"""``flexlink linearize MODEL``: print or write the linear state-space matrices."""

from __future__ import annotations

import argparse
import os

from ..errors import ModelError, ParameterError
from ._common import add_model_arg, add_set_arg, atomic_write, load_from_args, print_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "linearize",
        help="linear state-space matrices A, B, C, D (JSON, .npz or .mat)",
        description="Linearise MODEL and print A, B, C, D with the names of states, inputs "
        "and outputs (SI units) as JSON, or write them to FILE (.npz, sparse for large "
        "models, or .mat).",
    )
    add_model_arg(p)
    add_set_arg(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", metavar="FILE", help="write to FILE (.npz or .mat), atomically")
    add_physics_args(p)
    p.set_defaults(func=run)


def add_physics_args(p: argparse.ArgumentParser) -> None:
    """``--allow-nonphysical`` (shared by ``check`` and ``linearize``)."""
    p.add_argument(
        "--allow-nonphysical",
        action="store_true",
        help="linearise even with a negative inductance, capacitance or resistance "
        "(refused by default)",
    )


def checked_linearize(model, args: argparse.Namespace):
    """``model.linearize()`` after the physics checks of a bond graph.

    A negative R, C or I is refused unless ``--allow-nonphysical``; a two-port whose
    modulus varies with time is linearised at t = 0, and said so on stderr.
    """
    import sys

    graph = getattr(model, "graph", None)
    if graph is not None and hasattr(graph, "flatten"):
        from ..bondgraph.equations import negative_elements

        bad = negative_elements(graph.flatten())
        if bad and not args.allow_nonphysical:
            what = "; ".join(d.message for d in bad[:5]) + ("; ..." if len(bad) > 5 else "")
            raise ParameterError(
                f"{model.name}: {what} (pass --allow-nonphysical to linearise anyway)",
                file=getattr(model, "path", None),
            )
    lin = model.linearize()
    for name in (lin.meta or {}).get("time_varying_moduli", []):
        print(
            f"warning: {name!r} has a time-varying modulus; the linear model uses its "
            "value at t = 0",
            file=sys.stderr,
        )
    return lin


def run(args: argparse.Namespace) -> int:
    if args.out:
        ext = os.path.splitext(args.out)[1].lower()
        if ext not in (".npz", ".mat"):
            raise ModelError(f"--out {args.out!r}: the file must end in .npz or .mat")
    model = load_from_args(args)
    lin = checked_linearize(model, args)
    if args.out:
        write_linear(lin, args.out)
    if args.json or not args.out:
        print_json(lin.to_json_dict())
    return 0


def write_linear(lin, path: str) -> None:
    """Write ``lin`` to ``path`` (.npz: scipy.sparse for sparse models; .mat) atomically."""
    import numpy as np
    import scipy.sparse as sp

    from ..core.linear import as_dense

    ext = os.path.splitext(path)[1].lower()
    names = {
        "states": np.array(lin.states, dtype=object),
        "inputs": np.array(lin.inputs, dtype=object),
        "outputs": np.array(lin.outputs, dtype=object),
    }
    if ext == ".npz":

        def writer(tmp: str) -> None:
            data = {}
            for key in ("A", "B", "C", "D"):
                M = getattr(lin, key)
                if sp.issparse(M):
                    M = sp.csr_matrix(M)
                    data[f"{key}_data"] = M.data
                    data[f"{key}_indices"] = M.indices
                    data[f"{key}_indptr"] = M.indptr
                    data[f"{key}_shape"] = np.array(M.shape)
                else:
                    data[key] = np.asarray(M, float)
            data.update({k: np.array([str(x) for x in v]) for k, v in names.items()})
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **data)

        atomic_write(path, writer, suffix=".npz")
    else:
        from scipy.io import savemat

        def writer(tmp: str) -> None:
            data = {
                k: (getattr(lin, k) if sp.issparse(getattr(lin, k)) else as_dense(getattr(lin, k)))
                for k in "ABCD"
            }
            data.update({k: np.array(v, dtype=object) for k, v in names.items()})
            savemat(tmp, data)

        atomic_write(path, writer, suffix=".mat")
