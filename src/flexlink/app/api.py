"""The computations behind ``flexlink app``'s JSON API, without the web server.

Every request body is a JSON object of a sub-command's options (``flexlink step``,
``design``, ``modes``, ``compare``, ``identify``): the long option names with dashes as
underscores, ``model`` for the MODEL positional, ``set`` as ``{NAME: VALUE}``, ``spec``
as ``{NAME: LIMIT}`` and ``kind`` naming the design kind (the controller options that
exclude each other: ``lqr``, ``place``, ``auto``, ...). The object is turned into the
command line it stands for and parsed by that sub-command's own parser
(:func:`flexlink.cli.build_parser`), and the result is computed by the function the CLI
calls, so ``POST /api/step`` returns exactly what ``flexlink step --json`` prints.

Examples
--------
>>> argv_for("step", {"model": "lumped", "kind": "lqr", "Q": "diag(150,1,1,3)", "R": 1})
['lumped', '--lqr', '--Q=diag(150,1,1,3)', '--R=1']
>>> step_json({"model": "lumped", "kind": "lqr", "Q": "diag(150,1,1,3)", "R": "1"})["settling_time"] < 1
True
>>> argv_for("step", {"model": "lumped", "plot": "/etc/passwd"})
Traceback (most recent call last):
...
flexlink.app.api.RequestError: option 'plot' writes or reads a file on the server; the app never touches server files
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import tempfile
import threading
from collections.abc import Mapping
from typing import Any

from ..errors import FlexlinkError

__all__ = [
    "LIMITS",
    "RequestError",
    "LimitError",
    "argv_for",
    "namespace",
    "design_kinds",
    "models_json",
    "step_json",
    "step_run",
    "design_json",
    "modes_json",
    "compare_json",
    "identify_json",
    "curves_csv",
    "cache_info",
    "model_key",
    "MODELS",
    "needs_worker",
    "WORKER_KINDS",
]

#: per-request limits (documented in docs/app.md)
LIMITS: dict[str, float] = {
    "body_bytes": 64 * 1024,  # JSON body of a computation request
    "upload_bytes": 20 * 1024 * 1024,  # a log upload (decoded), base64 body ~ 4/3 of it
    "max_integer_parameter": 200,  # element / mode counts (beam N, thesis-rayleigh N, ...)
    "max_states": 600,  # states of the linearised model
    "max_points": 200_000,  # t_end / dt of a simulation
    "request_seconds": 120.0,  # wall time of a worker computation (--auto)
    "text_chars": 4096,  # one option value
}

#: options that name files on the server: refused
_FILE_OPTIONS = frozenset({"plot", "csv", "design", "calibration", "log", "out"})
#: design kinds whose options are known to belong to them (others: by name or help text)
_KIND_OPTIONS = {
    "lqr": ("Q", "R", "q_integral"),
    "auto": ("seed", "margin"),
    "pid": ("kp", "kd", "ki", "k_alpha", "pid_form", "derivative_filter_hz"),
    "mpc": ("horizon", "alpha_max_deg", "soft_penalty"),
    "smc": ("boundary_layer_deg", "smc_eta"),
}
#: words of an option's help text that name the kind it belongs to
_KIND_WORDS = {"pid": ("PID",), "mpc": ("MPC",), "hinf": ("H-inf",), "h2": ("H2",),
               "smc": ("sliding mode",)}  # fmt: skip
#: options shared by several kinds
_SHARED = {"Q": ("lqr", "mpc", "smc"), "R": ("lqr", "mpc"), "seed": ("auto", "pid"),
           "margin": ("auto", "pid"), "rate_hz": ("pid", "mpc", "hinf", "h2", "smc"),
           "auto": ("pid",), "pid_form": ("pid",)}  # fmt: skip
#: kinds computed in a worker process (seconds, not milliseconds; progress, cancel, limit)
WORKER_KINDS = frozenset({"auto", "mpc", "hinf", "h2", "smc"})


def needs_worker(body: Any) -> bool:
    """Whether a request runs in a worker process (a search or a slow design)."""
    if not isinstance(body, Mapping):
        return False
    return body.get("kind") in WORKER_KINDS or body.get("auto") is True


_ALLOWED_LOG_EXT = (".parquet", ".pq", ".csv", ".txt", ".dat", ".tsv", ".mat")


class RequestError(FlexlinkError, ValueError):
    """A request the app refuses (HTTP 400)."""

    status = 400


class LimitError(RequestError):
    """A request beyond the app's documented limits (HTTP 413)."""

    status = 413


# --------------------------------------------------------------------------- parsing


def _raise_error(message: str) -> None:
    raise RequestError(message)


_local = threading.local()


def _sub_parser(command: str) -> argparse.ArgumentParser:
    """The ``flexlink COMMAND`` sub-parser (one per thread), raising instead of exiting."""
    cache = getattr(_local, "parsers", None)
    if cache is None:
        from ..cli import build_parser

        parser = build_parser()
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        cache = dict(sub.choices)
        for p in cache.values():
            p.error = _raise_error  # type: ignore[method-assign]
        _local.parsers = cache
    if command not in cache:
        raise RequestError(f"unknown command {command!r}")
    return cache[command]


def _long_flag(action: argparse.Action) -> str:
    longs = [s for s in action.option_strings if s.startswith("--")]
    return longs[0] if longs else action.option_strings[0]


def _text(name: str, value: Any) -> str:
    if isinstance(value, bool):
        raise RequestError(f"option {name!r}: expected a number or text, got {value!r}")
    if isinstance(value, int | float):
        if isinstance(value, float) and not math.isfinite(value):
            raise RequestError(f"option {name!r}: {value!r} is not finite")
        return repr(value)
    if isinstance(value, str):
        if len(value) > LIMITS["text_chars"]:
            raise LimitError(
                f"option {name!r}: {len(value)} characters; the app's limit is "
                f"{int(LIMITS['text_chars'])}"
            )
        return value
    raise RequestError(f"option {name!r}: expected a number or text, got {type(value).__name__}")


def _advanced_kinds() -> tuple[str, ...]:
    """Kinds of the sampled controllers (``--pid``, ``--mpc``, ...) the CLI has, if any."""
    try:
        from ..cli._advanced_args import KINDS
    except ImportError:  # pragma: no cover - an older CLI without them
        return ()
    return tuple(KINDS)


def _controller_group(p: argparse.ArgumentParser) -> list[argparse.Action]:
    """The design kinds: the exclusive controller options, then the sampled controllers."""
    mx = [g for g in p._mutually_exclusive_groups if any(a.dest == "lqr" for a in g._group_actions)]
    out = list(mx[0]._group_actions) if mx else []
    extra = _advanced_kinds()
    out += [a for a in p._actions if a.dest in extra and a.option_strings and a not in out]
    return out


def argv_for(command: str, body: Mapping[str, Any]) -> list[str]:
    """The command line (after ``flexlink COMMAND``) that a JSON request stands for."""
    if not isinstance(body, Mapping):
        raise RequestError("the request body must be a JSON object of options")
    p = _sub_parser(command)
    actions = {a.dest: a for a in p._actions if a.dest != "help" and a.option_strings}
    positionals = [a.dest for a in p._actions if not a.option_strings]
    argv: list[str] = []
    for name in positionals:
        if name == "log":
            continue
        if name not in body:
            if name == "model":
                raise RequestError("missing 'model' (a bundled model name, see /api/models)")
            continue
        if name == "model":
            _check_model_name(body[name])
        argv.append(_text(name, body[name]))
    kind = body.get("kind")
    if kind is not None:
        kinds = {a.dest: a for a in _controller_group(p)}
        if kind not in kinds:
            raise RequestError(f"unknown kind {kind!r}; the design kinds are {', '.join(kinds)}")
        if kind in _FILE_OPTIONS:
            raise RequestError(f"kind {kind!r} reads a file on the server; the app never does")
        a = kinds[kind]
        if a.nargs == 0:
            argv.append(_long_flag(a))
        elif kind not in body:
            raise RequestError(f"kind {kind!r} needs its value: give {kind!r} too")
    for name, value in body.items():
        if name in ("kind", "json", *positionals) or value is None:
            continue
        if name in _FILE_OPTIONS:
            raise RequestError(
                f"option {name!r} writes or reads a file on the server; the app never "
                "touches server files"
            )
        if name not in actions:
            known = ", ".join(sorted(k for k in actions if k not in _FILE_OPTIONS))
            raise RequestError(f"unknown option {name!r} for {command}; known: {known}")
        a = actions[name]
        flag = _long_flag(a)
        if a.nargs == 0:  # store_true / store_false
            if not isinstance(value, bool):
                raise RequestError(f"option {name!r} is a switch: give true or false")
            if value != bool(a.default):
                argv.append(flag)
        elif isinstance(a, argparse._AppendAction):
            if isinstance(value, Mapping):
                items = [f"{k}={_text(name, v)}" for k, v in value.items()]
            elif isinstance(value, list):
                items = [_text(name, v) for v in value]
            else:
                items = [_text(name, value)]
            for it in items:
                argv.append(f"{flag}={it}")
        else:
            argv.append(f"{flag}={_text(name, value)}")
    return argv


def namespace(command: str, body: Mapping[str, Any]) -> argparse.Namespace:
    """Parse a JSON request by ``flexlink COMMAND``'s own parser."""
    args = _sub_parser(command).parse_args(argv_for(command, body))
    if hasattr(args, "json"):
        args.json = True
    return args


def _model_names() -> dict[str, str | None]:
    """Models the app serves by name: the registry's, then the bundled example files."""
    from ..models.filemodel import bundled_files
    from ..models.registry import _available

    out: dict[str, str | None] = {name: None for name in _available()}
    for name, path in bundled_files().items():
        out.setdefault(name, path)
    return out


def _check_model_name(model: Any) -> None:
    names = _model_names()
    if not isinstance(model, str) or model not in names:
        raise RequestError(
            f"unknown model {model!r}: the app serves the bundled models and example files "
            f"({', '.join(names)}) by name, never other files"
        )


def _spec(model: str) -> Any:
    """The :class:`ModelSpec` (typed parameters) of a model the app serves."""
    path = _model_names()[model]
    if path is None:
        from ..models.registry import get_spec

        return get_spec(model)
    from ..models.filemodel import file_spec

    return file_spec(path)


def design_kinds(command: str = "step") -> dict[str, Any]:
    """The design kinds and controller options ``flexlink COMMAND`` accepts, for the form.

    Each option carries ``kinds``, the design kinds it belongs to (empty: any kind).
    """
    from ..control.specs import Specs

    p = _sub_parser(command)
    kinds = _controller_group(p)
    group = next(
        (g for g in p._action_groups if any(a.dest == "lqr" for a in g._group_actions)), None
    )
    opts = [a for a in (group._group_actions if group else []) if a not in kinds]
    kind_names = [a.dest for a in kinds if a.dest not in _FILE_OPTIONS]

    def owners(a: argparse.Action) -> list[str]:
        if a.dest in _SHARED:
            return [k for k in _SHARED[a.dest] if k in kind_names]
        out = [k for k, names in _KIND_OPTIONS.items() if a.dest in names and k in kind_names]
        for k in kind_names:
            words = _KIND_WORDS.get(k, ())
            if (
                a.dest.startswith(k + "_")
                or re.search(rf"--{re.escape(k)}\b", a.help or "")
                or any(w in (a.help or "") for w in words)
            ) and k not in out:
                out.append(k)
        return out

    options = [_describe(a) for a in opts if a.dest not in _FILE_OPTIONS]
    by_name = {a.dest: a for a in opts}
    auto = next((a for a in kinds if a.dest == "auto"), None)
    if auto is not None and "pid" in kind_names:  # --pid --auto tunes the PID
        by_name["auto"] = auto
        options.append(_describe(auto) | {"help": "tune the PID against the specs"})
    for o in options:
        ks = owners(by_name[o["name"]])
        o["kinds"] = ks
        o["kind"] = ks[0] if len(ks) == 1 else None
    return {
        "spec_defaults": Specs().to_dict(),
        "kinds": [
            {"kind": a.dest, "flag": _long_flag(a), "takes_value": a.nargs != 0, "help": a.help}
            for a in kinds
            if a.dest in kind_names
        ],
        "options": options,
    }


def _describe(a: argparse.Action) -> dict[str, Any]:
    if a.nargs == 0:
        typ = "switch"
    elif a.choices:
        typ = "choice"
    elif a.type is int:
        typ = "integer"
    elif a.type is float:
        typ = "number"
    elif isinstance(a, argparse._AppendAction):
        typ = "list"
    else:
        typ = "text"
    d = {"name": a.dest, "flag": _long_flag(a), "type": typ, "help": a.help or ""}
    d["default"] = a.default if not isinstance(a.default, list) else []
    if a.choices:
        d["choices"] = list(a.choices)
    if a.nargs == "?":
        d["const"] = a.const
    return d


# --------------------------------------------------------------------------- models


def models_json() -> dict[str, Any]:
    """What ``flexlink models --json`` prints."""
    from ..cli.models import models_table

    return _plain({"models": models_table()})


def _check_size(model: str, overrides: Mapping[str, str]) -> None:
    spec = _spec(model)
    lim = int(LIMITS["max_integer_parameter"])
    for par in spec.parameters:
        if par.kind != "integer" or par.name not in overrides:
            continue
        try:
            v = float(overrides[par.name])
        except ValueError:
            continue  # the model's own validation names the problem
        if v > lim:
            raise LimitError(
                f"parameter {par.name!r} = {overrides[par.name]}: the app's limit is {lim} "
                f"(the model allows up to {par.high}; use the CLI for larger models)"
            )


class _ModelCache:
    """A thread-safe LRU of dense linear models by (model, sorted ``--set`` items)."""

    def __init__(self, maxsize: int = 32) -> None:
        from collections import OrderedDict

        self.maxsize = maxsize
        self._d: OrderedDict[tuple, Any] = OrderedDict()
        self._lock = threading.Lock()
        self._modes: dict[tuple, list[dict[str, Any]]] = {}
        self.hits = self.misses = 0

    def get(self, key: tuple[str, tuple[tuple[str, str], ...]]) -> Any:
        with self._lock:
            if key in self._d:
                self._d.move_to_end(key)
                self.hits += 1
                return self._d[key]
            self.misses += 1
        lin = _derive(*key)  # outside the lock: two threads may derive the same model once
        self.put(key, lin)
        return lin

    def put(self, key: tuple, lin: Any) -> None:
        with self._lock:
            self._d[key] = lin
            self._d.move_to_end(key)
            while len(self._d) > self.maxsize:
                old, _ = self._d.popitem(last=False)
                self._modes.pop(old, None)

    def modes(self, key: tuple) -> list[dict[str, Any]]:
        import numpy as np

        from ..cli.modes import mode_list

        with self._lock:
            if key in self._modes:
                return self._modes[key]
        m = mode_list(np.linalg.eigvals(np.asarray(self.get(key).A)))
        with self._lock:
            self._modes[key] = m
        return m


def _derive(model: str, items: tuple[tuple[str, str], ...]) -> Any:
    """The dense linear model of ``model`` with ``--set`` items (checked against LIMITS)."""
    from ..models.registry import load_model

    overrides = dict(items)
    _check_size(model, overrides)
    lin = load_model(model, overrides).linearize().dense()
    if lin.n_states > LIMITS["max_states"]:
        raise LimitError(
            f"model {model!r} has {lin.n_states} states; the app's limit is "
            f"{int(LIMITS['max_states'])}"
        )
    return lin


#: the models derived so far (derived once per parameter set)
MODELS = _ModelCache()


def _linear(model: str, items: tuple[tuple[str, str], ...]) -> Any:
    return MODELS.get((model, items))


def _open_loop_modes(model: str, items: tuple[tuple[str, str], ...]) -> list[dict[str, Any]]:
    return MODELS.modes((model, items))


def model_key(body: Mapping[str, Any], command: str = "step") -> tuple:
    """The model-cache key of a request (model and its ``--set`` items)."""
    args = namespace(command, body)
    _check_model_name(args.model)
    return _key(args)


def _key(args: argparse.Namespace) -> tuple[str, tuple[tuple[str, str], ...]]:
    from ..bondgraph.params import parse_assignments

    return args.model, tuple(sorted(parse_assignments(getattr(args, "set", [])).items()))


def linear_of(args: argparse.Namespace) -> Any:
    """The cached dense linear model an argument namespace names."""
    _check_model_name(args.model)
    return _linear(*_key(args))


def cache_info() -> dict[str, Any]:
    """Hits and misses of the model cache."""
    return {
        "hits": MODELS.hits,
        "misses": MODELS.misses,
        "size": len(MODELS._d),
        "maxsize": MODELS.maxsize,
    }


def _check_points(args: argparse.Namespace) -> None:
    t_end, dt = getattr(args, "t_end", None), getattr(args, "dt", None)
    if t_end is None or dt is None:
        return
    if not (math.isfinite(t_end) and math.isfinite(dt)) or dt <= 0 or t_end <= 0:
        raise RequestError(f"t_end and dt must be finite and positive (got {t_end}, {dt})")
    n = t_end / dt
    if n > LIMITS["max_points"]:
        raise LimitError(
            f"t_end / dt = {n:.3g} samples; the app's limit is {int(LIMITS['max_points'])}"
        )


def _plain(obj: Any) -> Any:
    """What ``print_json`` prints, read back (so API answers equal the CLI's bytes)."""
    from .._io import to_jsonable

    return json.loads(json.dumps(to_jsonable(obj), allow_nan=False))


# --------------------------------------------------------------------------- computations


def step_json(body: Mapping[str, Any]) -> dict[str, Any]:
    """The object ``flexlink step --json`` prints for these options."""
    return step_run(body, curves=False)["step"]


def step_run(body: Mapping[str, Any], *, curves: bool = True) -> dict[str, Any]:
    """``step --json``'s object plus what the page draws: curves, design, poles and modes."""
    import numpy as np

    from ..cli.modes import mode_list
    from ..cli.step import step_result
    from ..control.simulate import deflection_output, hub_output

    args = namespace("step", body)
    _check_points(args)
    if _arm_targets(args):
        return _arm_run(args, curves=curves)
    lin = linear_of(args)
    out, res, lin, target, c = step_result(args, lin)
    payload: dict[str, Any] = {"step": _plain(out)}
    if not curves:
        return payload
    th = np.rad2deg(res.output(hub_output(lin)))
    a = deflection_output(lin)
    al = np.rad2deg(res.output(a)) if a else np.zeros_like(th)
    stride = max(1, int(math.ceil(len(res.t) / 2000)))
    payload["curves"] = {
        "t": _round(res.t[::stride]),
        "theta_deg": _round(th[::stride]),
        "alpha_deg": _round(al[::stride]),
        "V": _round(res.u[::stride, 0]),
        "target_deg": float(np.rad2deg(target)),
        "stride": stride,
    }
    payload["modes"] = _open_loop_modes(*_key(args))
    payload["model"] = {
        "name": lin.name,
        "n_states": lin.n_states,
        "L": _link_length(args),
    }
    if c is not None:
        payload["controller_kind"] = getattr(c, "kind", None)
    if c is not None and hasattr(c, "closed_loop_eigenvalues"):
        # the page shows poles and modes; the full design (design --json: PBH margins,
        # controller structure) is /api/design, asked for when exported
        ev = c.closed_loop_eigenvalues(lin)
        payload["closed_loop_poles"] = [[float(e.real), float(e.imag)] for e in ev]
        payload["closed_loop_modes"] = mode_list(ev)
    return payload


def _arm_run(args: argparse.Namespace, *, curves: bool) -> dict[str, Any]:
    """The arm's joint-target step (``flexlink step arm --target theta_k=...``): the MIMO
    loop on the nonlinear arm, with every joint's and link's curves for the page."""
    import numpy as np

    from ..cli.step import arm_args

    out, run = _arm_step(args)
    sets = arm_args(args)[0]
    payload: dict[str, Any] = {"step": _plain(out)}
    if not curves:
        return payload
    n = len(out["links"])
    stride = max(1, int(math.ceil(len(run.t) / 2000)))
    arm: dict[str, Any] = {"n": n, "L": [], "u_names": list(out["inputs"])}
    for k in range(1, n + 1):
        for nm in (f"theta_{k}", f"alpha_{k}", f"w_tip_{k}"):
            if nm in run.outputs:
                y = run.outputs[nm]
                arm[nm] = _round((np.rad2deg(y) if nm[0] != "w" else y)[::stride])
    for j, nm in enumerate(out["inputs"]):
        arm[nm] = _round(run.u[::stride, j])
    arm["L"] = _arm_lengths(sets, n)
    payload["curves"] = {
        "t": _round(run.t[::stride]),
        "theta_deg": arm.get("theta_1", []),
        "alpha_deg": arm.get("alpha_1", []),
        "V": arm.get(next(iter(out["inputs"]), ""), []),
        "target_deg": float(next(iter(out["targets_deg"].values()), 0.0)),
        "targets_deg": out["targets_deg"],
        "stride": stride,
        "arm": arm,
    }
    payload["modes"] = []
    n_states = len(out.get("states") or out["controller"].get("states") or [])
    payload["model"] = {"name": "arm", "n_states": n_states, "L": sum(arm["L"])}
    payload["controller_kind"] = out["kind"]
    return payload


def _arm_step(args: argparse.Namespace) -> tuple[dict[str, Any], Any]:
    """``arm_step`` for the options, with the checks of ``flexlink step arm``'s ``_run_arm``."""
    from ..cli._control_args import specs_from_args
    from ..cli.step import arm_args
    from ..control.arm import arm_step

    for opt in ("voltage", "vmax", "sample_rate", "plot", "csv"):
        if getattr(args, opt, None) is not None:
            raise RequestError(f"{opt} is not available for the arm yet")
    if getattr(args, "delay", None):
        raise RequestError("delay is not available for the arm yet")
    sets, targets, kind, opts = arm_args(args)
    if not kind:
        raise RequestError("give a controller for the arm: kind lqr or pid (joint PD)")
    return arm_step(sets, targets, kind, t_end=float(args.t_end), dt=float(args.dt),
                    specs=specs_from_args(args), **opts)  # fmt: skip


def _arm_lengths(sets: Mapping[str, Any], n: int) -> list[float]:
    from ..models.arm_params import resolve_arm

    try:
        return [float(lk.L) for lk in resolve_arm(sets).links][:n]
    except Exception:  # noqa: BLE001 - the drawing falls back to equal links
        return [0.42] * n


def _round(x: Any) -> list[float]:
    import numpy as np

    return [float(v) for v in np.round(np.asarray(x, float), 6)]


def _link_length(args: argparse.Namespace) -> float:
    from ..bondgraph.params import parse_assignments

    over = parse_assignments(getattr(args, "set", []))
    spec = _spec(args.model)
    for par in spec.parameters:
        if par.name == "L":
            try:
                return float(over.get("L", par.default))
            except (TypeError, ValueError):
                break
    return 0.42


def curves_csv(body: Mapping[str, Any]) -> str:
    """The time histories ``flexlink step --csv`` writes, as text."""
    from ..cli.step import step_result

    args = namespace("step", body)
    _check_points(args)
    if _arm_targets(args):
        return _arm_csv(args)
    _, res, _, _, _ = step_result(args, linear_of(args))
    return res.to_dataframe().to_csv(index=False, float_format="%.17g")


def _arm_targets(args: argparse.Namespace) -> bool:
    """Whether the options are the arm's joint targets (``--target theta_k=ANGLE``)."""
    return args.model == "arm" and any("=" in str(t) for t in getattr(args, "target", []) or [])


def _arm_csv(args: argparse.Namespace) -> str:
    """The arm's joint-target step as CSV (``step arm --target`` has no ``--csv``): ``t``,
    every output of the nonlinear arm (SI: rad, m) and the joint inputs, every sample."""
    import pandas as pd

    out, run = _arm_step(args)
    cols = {"t": run.t, **run.outputs}
    for j, nm in enumerate(out["inputs"]):
        cols[nm] = run.u[:, j]
    return pd.DataFrame(cols).to_csv(index=False, float_format="%.17g")


def design_json(body: Mapping[str, Any]) -> dict[str, Any]:
    """The object ``flexlink design --json`` prints (the file ``--design`` reads)."""
    from ..cli._control_args import controller_from_args, has_controller
    from ..cli.design import design_dict
    from ..control.analysis import controllability, observability

    args = namespace("design", body)
    if _arm_targets(args):  # `flexlink design arm --target theta_k=...`: the MIMO design
        from ..cli.step import arm_args
        from ..control.arm import arm_design

        sets, targets, kind, opts = arm_args(args)
        if not kind:
            raise RequestError("give a controller for the arm: kind lqr or pid (joint PD)")
        return _plain(arm_design(sets, targets, kind, **opts))
    lin = linear_of(args)
    if not has_controller(args):
        return _plain(
            {
                "states": lin.states,
                "controllability": controllability(lin).to_dict(),
                "observability": observability(lin).to_dict(),
            }
        )
    return _plain(design_dict(lin, controller_from_args(args, lin)))


def modes_json(body: Mapping[str, Any]) -> dict[str, Any]:
    """The object ``flexlink modes --json`` prints."""
    import numpy as np

    from ..cli.modes import mode_list

    args = namespace("modes", body)
    if not (args.zero_tol >= 0 and math.isfinite(args.zero_tol)):
        raise RequestError(f"zero_tol must be a finite number >= 0, got {args.zero_tol!r}")
    lin = linear_of(args)
    return _plain({"modes": mode_list(np.linalg.eigvals(lin.A), zero_tol=args.zero_tol)})


# --------------------------------------------------------------------------- uploads


def _upload_name(name: Any) -> str:
    if not isinstance(name, str) or not name:
        raise RequestError("log.name: give the uploaded file's name (e.g. 'log.parquet')")
    if "/" in name or "\\" in name or name in (".", "..") or "\x00" in name:
        raise RequestError(f"log.name {name!r}: a file name, not a path")
    ext = os.path.splitext(name)[1].lower()
    if ext not in _ALLOWED_LOG_EXT:
        raise RequestError(f"log.name {name!r}: expected one of {', '.join(_ALLOWED_LOG_EXT)}")
    return ext


def _decode_upload(up: Any) -> tuple[str, bytes, Any]:
    import base64
    import binascii

    if not isinstance(up, Mapping):
        raise RequestError("'log' must be an object {name, data (base64), meta (optional)}")
    ext = _upload_name(up.get("name"))
    data = up.get("data")
    if not isinstance(data, str):
        raise RequestError("log.data: the file's bytes, base64-encoded")
    if len(data) * 3 / 4 > LIMITS["upload_bytes"]:
        raise LimitError(f"log upload larger than {int(LIMITS['upload_bytes'])} bytes")
    try:
        raw = base64.b64decode(data, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise RequestError(f"log.data is not base64: {exc}") from exc
    meta = up.get("meta")
    if meta is not None and not isinstance(meta, Mapping):
        raise RequestError("log.meta: the run's meta.json as a JSON object")
    return ext, raw, meta


def _with_log(body: Mapping[str, Any], command: str, fn: Any) -> dict[str, Any]:
    """Run ``fn(args)`` on the uploaded log, held in a private in-memory directory.

    ``load_log`` (the CLI's import) reads paths, so the bytes go to a directory of a
    random name on tmpfs (``/dev/shm``: RAM) as ``log<ext>`` (never a client-given name)
    with the uploaded ``meta.json``, and the directory is removed afterwards.
    """
    if not isinstance(body, Mapping):
        raise RequestError("the request body must be a JSON object of options")
    ext, raw, meta = _decode_upload(body.get("log"))
    prof = body.get("profile")
    if prof is not None:
        from ..rig.profile import bundled_profiles

        if prof not in bundled_profiles():
            raise RequestError(
                f"profile {prof!r}: the app takes the bundled import profiles "
                f"({', '.join(bundled_profiles())}) by name, never files"
            )
    shm = "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None
    d = tempfile.mkdtemp(prefix="flexlink-upload-", dir=shm)
    try:
        path = os.path.join(d, "log" + ext)
        with open(path, "wb") as fh:
            fh.write(raw)
        if meta is not None:
            with open(os.path.join(d, "meta.json"), "w", encoding="utf-8") as fh:
                json.dump(meta, fh)
        rest = {k: v for k, v in body.items() if k != "log"}
        args = _sub_parser(command).parse_args([path, *argv_for(command, rest)])
        name = str(body["log"]["name"])
        try:
            out = fn(args)
        except RequestError as exc:
            raise type(exc)(_rename(str(exc), path, name)) from exc
        except FlexlinkError as exc:  # the importer names the file: the uploaded name
            raise UploadError(_rename(str(exc), path, name)) from exc
        return _plain(_rename(out, path, name))
    finally:
        shutil.rmtree(d, ignore_errors=True)


class UploadError(RequestError):
    """An uploaded log the CLI's import refuses (HTTP 422, the importer's message)."""

    status = 422


def _rename(obj: Any, path: str, name: str) -> Any:
    if isinstance(obj, str):
        return obj.replace(path, name).replace(os.path.dirname(path), "(upload)")
    if isinstance(obj, dict):
        return {k: _rename(v, path, name) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_rename(v, path, name) for v in obj]
    return obj


def compare_json(body: Mapping[str, Any], *, traces: bool = True) -> dict[str, Any]:
    """``{"compare": <what flexlink compare LOG MODEL --json prints>, "traces": {...}}``."""

    def run(args: argparse.Namespace) -> dict[str, Any]:
        import numpy as np

        from ..cli.compare import compare_result

        r, log = compare_result(args, linear_of(args))
        pub = {k: v for k, v in r.items() if not k.startswith("_")}
        if not traces:
            return pub
        t = np.asarray(r["_t"])
        stride = max(1, int(math.ceil(len(t) / 2000)))
        sim = r["_sim"]

        def col(name: str) -> Any:
            v = log.columns.get(name)
            return np.zeros_like(t) if v is None else np.asarray(v)

        u = "current" if r.get("input_kind") == "current" else "applied_voltage"
        return {
            "compare": pub,
            "traces": {
                "t": _round(t[::stride]),
                "experiment": {
                    "theta_deg": _round(np.rad2deg(col("theta"))[::stride]),
                    "alpha_deg": _round(np.rad2deg(col("alpha"))[::stride]),
                    "V": _round(col(u)[::stride]),
                },
                "model": {
                    "theta_deg": _round(np.rad2deg(sim["theta"])[::stride]),
                    "alpha_deg": _round(np.rad2deg(sim["alpha"])[::stride]),
                    "V": _round(np.asarray(sim["V"])[::stride]),
                },
            },
        }

    return _with_log(body, "compare", run)


def identify_json(body: Mapping[str, Any]) -> dict[str, Any]:
    """What ``flexlink identify LOG --json`` prints (422 "not identifiable: ..." if not)."""

    def run(args: argparse.Namespace) -> dict[str, Any]:
        from ..cli.identify import identify_result
        from ..rig.identify import NotIdentifiable

        try:
            return identify_result(args)[0]
        except NotIdentifiable as exc:
            raise NotIdentifiableRequest(f"not identifiable: {exc.reason}") from exc

    return _with_log(body, "identify", run)


class NotIdentifiableRequest(RequestError):
    """The log does not identify what was asked (the CLI's exit 3; HTTP 422)."""

    status = 422
