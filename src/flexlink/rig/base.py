"""The rig interface: sensors, motor voltage, a fixed-rate loop with safety and logging.

A backend (a real data-acquisition card, or the emulated :class:`~flexlink.rig.virtual.VirtualRig`)
subclasses :class:`Rig` and implements four methods: :meth:`Rig.open`, :meth:`Rig.close`,
:meth:`Rig.read` and :meth:`Rig.write`. The loop itself (:meth:`Rig.run`) and every safety
check live here, in the base class, so that no controller or backend can skip them.

Software limits do not replace a hardware emergency stop.

Examples
--------
>>> lim = SafetyLimits()
>>> lim.v_max, lim.tip_trip_deg, lim.watchdog_samples
(10.0, 30.0, 5)
>>> cal = Calibration()
>>> round(float(cal.counts_to_rad(1024)), 6)  # a quarter turn
1.570796
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import IO, Any

import numpy as np

from ..errors import DataError, RigError
from ..sim.controller import Controller

__all__ = [
    "Calibration",
    "SafetyLimits",
    "SensorReading",
    "Trip",
    "RunResult",
    "CsvLogger",
    "Rig",
    "LOG_COLUMNS",
    "VoltageProgram",
    "JointLimits",
    "JointReading",
    "MultiJointRig",
    "joint_log_columns",
]

#: columns of every rig log, in order (SI units; flags are 0/1)
LOG_COLUMNS: tuple[str, ...] = (
    "t",
    "encoder_counts",
    "sg_volts",
    "tach_volts",
    "theta",
    "alpha",
    "reference",
    "command",
    "applied_voltage",
    "clamped",
    "trip_tip",
    "trip_hub",
    "trip_watchdog",
    "trip_estop",
    "deadline_miss",
)

#: an open-loop voltage program (or a hand-written loop):
#: (t, theta, alpha, reading) -> volts, or None when it has no command yet
VoltageProgram = Callable[[float, float, float, "SensorReading"], "float | None"]


class _ControllerDriver:
    """Runs a :class:`flexlink.sim.controller.Controller` on the rig's sensors.

    The controller's inputs named ``"theta"`` and ``"alpha"`` get the calibrated encoder
    and strain-gauge angles; an input the rig does not measure must be unused (a
    :class:`~flexlink.sim.closed_loop.LinearController` with a zero column there), else
    :class:`RigError`. The reference is ``reference(t)`` on every reference channel.
    """

    def __init__(
        self, controller: Controller, dt: float, reference: Callable[[float], float] | None
    ):
        from ..sim.closed_loop import LinearController

        c = controller
        if c.dt is not None and abs(c.dt - dt) > 1e-9 * dt:
            raise RigError(f"controller runs every {c.dt} s; the rig samples every {dt} s")
        if len(c.outputs) != 1:
            raise RigError(f"the rig has one motor input; the controller drives {len(c.outputs)}")
        if isinstance(c, LinearController) and c.n_c and c.dt is None:
            c = c.discretize(dt)
        used = np.ones(len(c.inputs), bool)
        if isinstance(c, LinearController):
            blk = np.vstack([np.hstack([c.B_x, c.B_y]), np.hstack([c.D_x, c.D_y]), c.x0_y])
            used = np.any(blk != 0, axis=0)
        self.idx: list[tuple[int, int]] = []
        for j, nm in enumerate(c.inputs):
            if nm in ("theta", "alpha"):
                self.idx.append((j, 0 if nm == "theta" else 1))
            elif used[j]:
                raise RigError(
                    f"controller input {nm!r} cannot be measured on the rig: it measures the hub "
                    "angle (theta) and the tip deflection (alpha)"
                )
        self.c = c
        self.n_in = len(c.inputs)
        self.n_ref = len(c.references)
        self.reference = reference
        self.started = False

    def __call__(self, t: float, theta: float, alpha: float, reading: SensorReading) -> float:
        y = np.zeros(self.n_in)
        for j, k in self.idx:
            y[j] = theta if k == 0 else alpha
        r = np.full(self.n_ref, float(self.reference(t)) if self.reference is not None else 0.0)
        if not self.started:
            self.c.reset(y, r)
            self.started = True
        return float(np.asarray(self.c.step(t, y, r)).reshape(-1)[0])


@dataclass(frozen=True)
class Calibration:
    """Sensor calibration: encoder direction and resolution, strain-gauge offset and gain.

    ``theta = encoder_sign * counts * 2 pi / counts_per_rev``;
    ``alpha = sg_gain * (volts - sg_offset)`` (the thesis's gain is 1/16.5 rad/V).
    """

    counts_per_rev: float = 4096.0
    encoder_sign: int = 1
    sg_offset: float = 0.0
    sg_gain: float = 1.0 / 16.5

    def counts_to_rad(self, counts: Any) -> Any:
        """Encoder counts to hub angle (rad)."""
        return (
            self.encoder_sign
            * np.asarray(counts, dtype=float)
            * (2 * math.pi / self.counts_per_rev)
        )

    def volts_to_rad(self, volts: Any) -> Any:
        """Strain-gauge volts to tip deflection (rad)."""
        return self.sg_gain * (volts - self.sg_offset)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, source: str = "calibration") -> Calibration:
        """Build from a dict (a calibration JSON file), checking every value.

        Raises
        ------
        DataError
            Naming the file (``source``) and the key that is missing or bad.
        """
        vals: dict[str, Any] = {}
        for key in ("counts_per_rev", "encoder_sign", "sg_offset", "sg_gain"):
            if key not in d:
                raise DataError(f"{source}: missing key {key!r}")
            v = d[key]
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                raise DataError(f"{source}: key {key!r} = {v!r} is not a finite number")
            vals[key] = v
        if vals["encoder_sign"] not in (1, -1):
            raise DataError(f"{source}: encoder_sign must be 1 or -1, got {vals['encoder_sign']}")
        vals["encoder_sign"] = int(vals["encoder_sign"])
        if vals["counts_per_rev"] <= 0 or vals["sg_gain"] == 0:
            raise DataError(f"{source}: counts_per_rev must be > 0 and sg_gain non-zero")
        return cls(**vals)

    @classmethod
    def load(cls, path: str) -> Calibration:
        """Read a calibration JSON written by ``flexlink calibrate``."""
        try:
            with open(path, encoding="utf-8") as f:
                d = json.load(f)
        except FileNotFoundError as exc:
            raise DataError(f"{path}: calibration file not found") from exc
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DataError(f"{path}: not a JSON calibration file ({exc})") from exc
        if not isinstance(d, dict):
            raise DataError(f"{path}: calibration file must hold a JSON object")
        return cls.from_dict(d.get("calibration", d), source=path)


@dataclass(frozen=True)
class SafetyLimits:
    """Limits enforced inside the loop.

    Parameters
    ----------
    v_max : float
        Voltage clamp (V, Table 5.1): larger requests are clamped and flagged, not refused.
    tip_trip_deg : float
        Trip when the measured |tip deflection| exceeds this (degrees).
    hub_min_deg, hub_max_deg : float
        Trip when the measured hub angle leaves this range (degrees).
    watchdog_samples : int
        Trip when the controller has produced no command for this many samples.
    """

    v_max: float = 10.0
    tip_trip_deg: float = 30.0
    hub_min_deg: float = -180.0
    hub_max_deg: float = 180.0
    watchdog_samples: int = 5

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class SensorReading:
    """One sample of the sensors (raw units: counts, volts)."""

    encoder_counts: int
    sg_volts: float
    tach_volts: float | None = None


@dataclass(frozen=True)
class Trip:
    """Which limit tripped, when (s, sample index) and with what value (SI) against which limit."""

    limit: str
    time: float
    sample: int
    value: float
    threshold: float
    joint: int | None = None  #: joint or link number of a multi-joint rig's trip (1-based)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if self.joint is None:
            del d["joint"]
        return d

    def __str__(self) -> str:
        where = "" if self.joint is None else f" (joint/link {self.joint})"
        return (
            f"{self.limit}{where} trip at t={self.time:.4f} s (sample {self.sample}): "
            f"value {self.value:.6g}, limit {self.threshold:.6g}"
        )


@dataclass
class RunResult:
    """What a run did: samples, trip (or None), clamping and timing accounts."""

    n_samples: int
    duration: float
    trip: Trip | None
    n_clamped: int
    deadline_misses: int
    worst_lateness: float
    wall_time: float
    columns: dict[str, np.ndarray] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "n_samples": self.n_samples,
            "duration": self.duration,
            "trip": None if self.trip is None else self.trip.to_dict(),
            "n_clamped": self.n_clamped,
            "deadline_misses": self.deadline_misses,
            "worst_lateness": self.worst_lateness,
            "wall_time": self.wall_time,
        }


class CsvLogger:
    """Write log rows to CSV as they come, flushing every ``flush_every`` rows.

    The file is readable at any moment: a trip or crash leaves every sample up to the
    last flush (every row by default).
    """

    def __init__(self, path: str, *, flush_every: int = 1, columns: tuple[str, ...] = LOG_COLUMNS):
        self.path = path
        self.flush_every = max(1, int(flush_every))
        self.columns = tuple(columns)
        self._f: IO[str] | None = open(path, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._w = csv.writer(self._f)
        self._w.writerow(self.columns)
        self._f.flush()
        self._n = 0

    def write(self, row: tuple[Any, ...]) -> None:
        if self._f is None:
            raise RigError(f"{self.path}: log already closed")
        self._w.writerow(
            ["" if v is None else (repr(v) if isinstance(v, float) else v) for v in row]
        )
        self._n += 1
        if self._n % self.flush_every == 0:
            self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._f.close()
            self._f = None


class Rig(ABC):
    """A rotary flexible-link rig driven at a fixed rate.

    Subclasses implement :meth:`open`, :meth:`close`, :meth:`read` and :meth:`write`,
    and may override :meth:`wait_next_sample` (the default paces the loop to real time
    with ``time.perf_counter``).

    Parameters
    ----------
    rate_hz : float
        Loop rate (default 1 kHz, as the thesis's rig).
    limits : SafetyLimits
    calibration : Calibration
    """

    name = "rig"

    def __init__(
        self,
        *,
        rate_hz: float = 1000.0,
        limits: SafetyLimits | None = None,
        calibration: Calibration | None = None,
    ):
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise RigError(f"rate_hz must be a positive number, got {rate_hz}")
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.limits = limits or SafetyLimits()
        self.calibration = calibration or Calibration()
        self._estop = False
        self._running = False
        self._t0 = 0.0
        self._k = 0

    # -- backend hooks ------------------------------------------------------------------
    @abstractmethod
    def open(self) -> None:
        """Connect to the hardware (or set up the emulation); motor at 0 V."""

    @abstractmethod
    def close(self) -> None:
        """Put 0 V on the motor and release the hardware. Must not raise if not open."""

    @abstractmethod
    def read(self) -> SensorReading:
        """Sample the sensors now."""

    @abstractmethod
    def write(self, volts: float) -> None:
        """Put ``volts`` on the amplifier input (already clamped by the loop)."""

    @property
    def paced(self) -> bool:
        """Whether the loop waits for real time (True for hardware)."""
        return True

    def wait_next_sample(self, k: int) -> float:
        """Wait until sample ``k + 1`` is due; return the lateness (s, > 0 is a miss)."""
        deadline = self._t0 + (k + 1) * self.dt
        now = time.perf_counter()
        late = now - deadline
        if late < 0:
            time.sleep(max(0.0, -late - 2e-4))
            while time.perf_counter() < deadline:  # spin the last fraction of a millisecond
                pass
        return late

    def metadata(self) -> dict[str, Any]:
        """Describe the rig for meta.json (subclasses add their parameters)."""
        return {
            "rig": self.name,
            "rate_hz": self.rate_hz,
            "limits": self.limits.to_dict(),
            "calibration": self.calibration.to_dict(),
        }

    # -- control ------------------------------------------------------------------------
    def emergency_stop(self) -> None:
        """Request an emergency stop: the loop puts 0 V on the motor and stops at the next sample.

        Safe to call from another thread or from the controller.
        """
        self._estop = True

    def run(
        self,
        controller: Controller | VoltageProgram,
        t_end: float,
        *,
        logger: CsvLogger | None = None,
        reference: Callable[[float], float] | None = None,
    ) -> RunResult:
        """Run the fixed-rate loop for ``t_end`` seconds (inclusive of t = 0).

        Each sample: read the sensors, convert through the calibration, check the trip
        limits, ask the controller, apply the watchdog and the voltage clamp, write the
        voltage, log the row, and wait for the next sample. On a trip, an emergency stop
        or an exception the motor gets 0 V, the row is logged and the run stops.

        ``controller`` is a :class:`flexlink.sim.controller.Controller` (its
        :meth:`~flexlink.sim.controller.Controller.step` runs every sample on the
        measured ``theta`` and ``alpha``, with ``reference(t)`` as its reference; e.g.
        :func:`flexlink.rig.experiment.rig_controller`) or a voltage program
        ``(t, theta, alpha, reading) -> volts``.
        """
        if not (t_end > 0 and math.isfinite(t_end)):
            raise RigError(f"t_end must be a positive number of seconds, got {t_end}")
        if isinstance(controller, Controller):
            controller = _ControllerDriver(controller, self.dt, reference)
        lim = self.limits
        cal = self.calibration
        n = int(round(t_end * self.rate_hz)) + 1
        cols = {c: np.full(n, np.nan) for c in LOG_COLUMNS}
        tip_lim = math.radians(lim.tip_trip_deg)
        hub_lo, hub_hi = math.radians(lim.hub_min_deg), math.radians(lim.hub_max_deg)
        trip: Trip | None = None
        n_clamped = 0
        misses = 0
        worst = 0.0
        missing = 0
        last_cmd = 0.0
        self._estop = False
        wall0 = time.perf_counter()
        self.open()
        self._running = True
        self._t0 = time.perf_counter()
        k = 0
        try:
            for k in range(n):
                t = k * self.dt
                r = self.read()
                theta = float(cal.counts_to_rad(r.encoder_counts))
                alpha = float(cal.volts_to_rad(r.sg_volts))
                ref = float(reference(t)) if reference is not None else math.nan
                flags = {"tip": 0, "hub": 0, "watchdog": 0, "estop": 0}
                cmd = controller(t, theta, alpha, r)
                if cmd is None:
                    missing += 1
                else:
                    cmd = float(cmd)
                    if not math.isfinite(cmd):
                        raise RigError(f"controller returned {cmd} at t={t:.4f} s")
                    missing = 0
                    last_cmd = cmd
                if self._estop:
                    trip = Trip("estop", t, k, 1.0, 1.0)
                    flags["estop"] = 1
                elif abs(alpha) > tip_lim:
                    trip = Trip("tip_deflection", t, k, alpha, math.copysign(tip_lim, alpha))
                    flags["tip"] = 1
                elif not hub_lo <= theta <= hub_hi:
                    trip = Trip("hub_angle", t, k, theta, hub_hi if theta > hub_hi else hub_lo)
                    flags["hub"] = 1
                elif missing >= lim.watchdog_samples:
                    trip = Trip("watchdog", t, k, float(missing), float(lim.watchdog_samples))
                    flags["watchdog"] = 1
                want = last_cmd if trip is None else 0.0
                applied = min(max(want, -lim.v_max), lim.v_max)
                clamped = int(applied != want)
                n_clamped += clamped
                self.write(applied)
                row = (
                    t,
                    int(r.encoder_counts),
                    float(r.sg_volts),
                    r.tach_volts,
                    theta,
                    alpha,
                    ref,
                    None if cmd is None else cmd,
                    applied,
                    clamped,
                    flags["tip"],
                    flags["hub"],
                    flags["watchdog"],
                    flags["estop"],
                    0,
                )
                if trip is not None:
                    self._store(cols, k, row)
                    if logger is not None:
                        logger.write(row)
                    break
                late = self.wait_next_sample(k) if k < n - 1 else 0.0
                if late > 0:
                    misses += 1
                    worst = max(worst, late)
                    row = row[:-1] + (1,)
                self._store(cols, k, row)
                if logger is not None:
                    logger.write(row)
        finally:
            try:
                self.write(0.0)
            finally:
                self._running = False
                self.close()
                if logger is not None:
                    logger.close()
        m = k + 1
        return RunResult(
            n_samples=m,
            duration=(m - 1) * self.dt,
            trip=trip,
            n_clamped=n_clamped,
            deadline_misses=misses,
            worst_lateness=worst,
            wall_time=time.perf_counter() - wall0,
            columns={c: v[:m] for c, v in cols.items()},
        )

    @staticmethod
    def _store(cols: dict[str, np.ndarray], k: int, row: tuple[Any, ...]) -> None:
        for c, v in zip(LOG_COLUMNS, row, strict=True):
            cols[c][k] = np.nan if v is None else v


# -- multi-joint rigs (the serial arm) ----------------------------------------------------
#: per-joint columns of a multi-joint log, in order, each suffixed ``_k``
JOINT_COLUMNS: tuple[str, ...] = (
    "encoder_counts",
    "sg_volts",
    "theta",
    "alpha",
    "reference",
    "command",
    "current",
    "clamped",
    "trip_tip",
    "trip_hub",
)


def joint_log_columns(n: int, input_name: str = "current") -> tuple[str, ...]:
    """Columns of a multi-joint rig log: ``t``, the per-joint block for joint 1 ... n
    (``theta_k``, ``alpha_k``, ``reference_k``, ``command_k`` (requested),
    ``current_k`` (applied; ``input_name``: ``torque`` or ``voltage`` for those drives),
    ...), then ``trip_watchdog``, ``trip_estop``, ``deadline_miss``.

    Examples
    --------
    >>> joint_log_columns(2)[:5]
    ('t', 'encoder_counts_1', 'sg_volts_1', 'theta_1', 'alpha_1')
    """
    per = [c if c != "current" else input_name for c in JOINT_COLUMNS]
    cols = ["t"] + [f"{c}_{k}" for k in range(1, n + 1) for c in per]
    return tuple(cols + ["trip_watchdog", "trip_estop", "deadline_miss"])


@dataclass(frozen=True)
class JointLimits:
    """The safety limits of one joint and its link on a multi-joint rig.

    Parameters
    ----------
    u_max : float
        Command clamp in the joint's input unit (A for a current-commanded servo).
    tip_trip_deg : float
        Trip when link k's measured |tip deflection| exceeds this (degrees).
    hub_min_deg, hub_max_deg : float
        Trip when joint k's measured angle leaves this range (degrees).
    """

    u_max: float = 1.0
    tip_trip_deg: float = 30.0
    hub_min_deg: float = -180.0
    hub_max_deg: float = 180.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class JointReading:
    """One sample of every joint's sensors (raw units: counts, volts), joint 1 first."""

    encoder_counts: tuple[int, ...]
    sg_volts: tuple[float, ...]


#: a multi-joint program: (t, theta, alpha, reading) -> commands (one per joint) or None
JointProgram = Callable[[float, np.ndarray, np.ndarray, "JointReading"], "np.ndarray | None"]


class MultiJointRig(ABC):
    """A serial multi-joint rig (e.g. the 2-DOF serial flexible link) at a fixed rate.

    The loop and its safety live here, as for :class:`Rig`, applied per joint: every
    sample the sensors are read and calibrated (``theta_k`` from encoder k, ``alpha_k``
    from strain gauge k), the trips checked — emergency stop, link k's tip deflection
    beyond ``limits[k].tip_trip_deg``, joint k's angle outside its hub range, the
    watchdog (``watchdog_samples`` samples with no command) — then every command is
    clamped to its joint's ``u_max`` and written; on a trip every joint gets 0, the row
    is logged and the run stops. A backend implements :meth:`open`, :meth:`close`,
    :meth:`read`, :meth:`write` (and :meth:`wait_next_sample` when emulated).

    Parameters
    ----------
    n_joints : int
    rate_hz : float
        Loop rate (the 2DSFL runs at 500 Hz).
    limits : sequence of JointLimits
        One per joint.
    watchdog_samples : int
    counts_per_rev, encoder_sign, sg_gain, sg_offset : sequence of float
        Per-joint calibration: ``theta_k = sign_k counts_k 2 pi / counts_per_rev_k``,
        ``alpha_k = sg_gain_k (volts_k - sg_offset_k)``.
    input_name : str
        What the commands are (``current``, ``torque`` or ``voltage``): the log's column.
    """

    name = "multi-joint rig"

    def __init__(
        self,
        n_joints: int,
        *,
        rate_hz: float = 500.0,
        limits: Any = None,
        watchdog_samples: int = 5,
        counts_per_rev: Any = None,
        encoder_sign: Any = None,
        sg_gain: Any = None,
        sg_offset: Any = None,
        input_name: str = "current",
    ):
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise RigError(f"rate_hz must be a positive number, got {rate_hz}")
        n = int(n_joints)
        self.n_joints = n
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.limits = (
            tuple(limits) if limits is not None else tuple(JointLimits() for _ in range(n))
        )
        if len(self.limits) != n:
            raise RigError(f"limits: {len(self.limits)} given for {n} joints")
        self.watchdog_samples = int(watchdog_samples)

        def per(v: Any, default: float) -> np.ndarray:
            a = np.full(n, default, float) if v is None else np.asarray(v, float).reshape(-1)
            if a.size != n:
                raise RigError(f"a per-joint calibration has {a.size} values for {n} joints")
            return a

        self.counts_per_rev = per(counts_per_rev, 4096.0)
        self.encoder_sign = per(encoder_sign, 1.0)
        self.sg_gain = per(sg_gain, 1.0 / 16.5)
        self.sg_offset = per(sg_offset, 0.0)
        self.input_name = input_name
        self.columns = joint_log_columns(n, input_name)
        self._estop = False
        self._t0 = 0.0

    @abstractmethod
    def open(self) -> None:
        """Connect (or set up the emulation); every command at 0."""

    @abstractmethod
    def close(self) -> None:
        """Put 0 on every joint and release the hardware. Must not raise if not open."""

    @abstractmethod
    def read(self) -> JointReading:
        """Sample every joint's sensors now."""

    @abstractmethod
    def write(self, commands: np.ndarray) -> None:
        """Put the (already clamped) commands on the amplifiers, joint 1 first."""

    @property
    def paced(self) -> bool:
        return True

    def wait_next_sample(self, k: int) -> float:
        """Wait until sample ``k + 1`` is due; return the lateness (s, > 0 is a miss)."""
        deadline = self._t0 + (k + 1) * self.dt
        late = time.perf_counter() - deadline
        if late < 0:
            time.sleep(max(0.0, -late - 2e-4))
            while time.perf_counter() < deadline:
                pass
        return late

    def emergency_stop(self) -> None:
        """Request an emergency stop (0 on every joint at the next sample)."""
        self._estop = True

    def calibrate(self, r: JointReading) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles and tip deflections (rad) from a raw reading."""
        theta = (
            self.encoder_sign
            * np.asarray(r.encoder_counts, float)
            * (2 * math.pi / self.counts_per_rev)
        )
        alpha = self.sg_gain * (np.asarray(r.sg_volts, float) - self.sg_offset)
        return theta, alpha

    def metadata(self) -> dict[str, Any]:
        """Describe the rig for meta.json."""
        return {
            "rig": self.name,
            "rate_hz": self.rate_hz,
            "n_joints": self.n_joints,
            "input_kind": self.input_name,
            "limits": [lim.to_dict() for lim in self.limits],
            "watchdog_samples": self.watchdog_samples,
            "calibration": {
                "counts_per_rev": self.counts_per_rev.tolist(),
                "encoder_sign": self.encoder_sign.tolist(),
                "sg_gain": self.sg_gain.tolist(),
                "sg_offset": self.sg_offset.tolist(),
            },
        }

    def _check(self, t: float, k: int, theta: np.ndarray, alpha: np.ndarray, missing: int):  # noqa: ANN202
        """The first trip of this sample (or None) and the per-joint trip flags."""
        n = self.n_joints
        tip = np.zeros(n, int)
        hub = np.zeros(n, int)
        if self._estop:
            return Trip("estop", t, k, 1.0, 1.0), tip, hub, 0, 1
        for j, lim in enumerate(self.limits):
            a_lim = math.radians(lim.tip_trip_deg)
            if abs(alpha[j]) > a_lim:
                tip[j] = 1
                return (Trip("tip_deflection", t, k, float(alpha[j]),
                             math.copysign(a_lim, alpha[j]), j + 1), tip, hub, 0, 0)  # fmt: skip
        for j, lim in enumerate(self.limits):
            lo, hi = math.radians(lim.hub_min_deg), math.radians(lim.hub_max_deg)
            if not lo <= theta[j] <= hi:
                hub[j] = 1
                return (Trip("hub_angle", t, k, float(theta[j]), hi if theta[j] > hi else lo,
                             j + 1), tip, hub, 0, 0)  # fmt: skip
        if missing >= self.watchdog_samples:
            return (Trip("watchdog", t, k, float(missing), float(self.watchdog_samples)),
                    tip, hub, 1, 0)  # fmt: skip
        return None, tip, hub, 0, 0

    def run(
        self,
        controller: JointProgram,
        t_end: float,
        *,
        logger: CsvLogger | None = None,
        reference: Callable[[float], np.ndarray] | None = None,
    ) -> RunResult:
        """Run the fixed-rate loop for ``t_end`` seconds (inclusive of t = 0); see the class.

        ``controller(t, theta, alpha, reading)`` returns one command per joint (in the
        joints' input unit) or None (no command yet: the last one is held, and the watchdog
        counts). ``reference(t)`` gives the per-joint references logged as
        ``reference_k`` (rad).
        """
        if not (t_end > 0 and math.isfinite(t_end)):
            raise RigError(f"t_end must be a positive number of seconds, got {t_end}")
        n = self.n_joints
        m_rows = int(round(t_end * self.rate_hz)) + 1
        cols = {c: np.full(m_rows, np.nan) for c in self.columns}
        u_max = np.array([lim.u_max for lim in self.limits], float)
        trip: Trip | None = None
        n_clamped = misses = missing = 0
        worst = 0.0
        last = np.zeros(n)
        self._estop = False
        wall0 = time.perf_counter()
        self.open()
        self._t0 = time.perf_counter()
        k = 0
        try:
            for k in range(m_rows):
                t = k * self.dt
                r = self.read()
                theta, alpha = self.calibrate(r)
                ref = (np.asarray(reference(t), float).reshape(n) if reference is not None
                       else np.full(n, np.nan))  # fmt: skip
                cmd = controller(t, theta, alpha, r)
                if cmd is None:
                    missing += 1
                else:
                    cmd = np.asarray(cmd, float).reshape(-1)
                    if cmd.size != n:
                        raise RigError(f"controller returned {cmd.size} commands for {n} joints")
                    if not np.all(np.isfinite(cmd)):
                        raise RigError(f"controller returned {cmd.tolist()} at t={t:.4f} s")
                    missing = 0
                    last = cmd
                trip, tip, hub, wd, es = self._check(t, k, theta, alpha, missing)
                want = last if trip is None else np.zeros(n)
                applied = np.clip(want, -u_max, u_max)
                clamped = (applied != want).astype(int)
                n_clamped += int(clamped.any())
                self.write(applied)
                row: list[Any] = [t]
                for j in range(n):
                    row += [int(r.encoder_counts[j]), float(r.sg_volts[j]), float(theta[j]),
                            float(alpha[j]), float(ref[j]),
                            None if cmd is None else float(cmd[j]), float(applied[j]),
                            int(clamped[j]), int(tip[j]), int(hub[j])]  # fmt: skip
                row += [wd, es, 0]
                if trip is None:
                    late = self.wait_next_sample(k) if k < m_rows - 1 else 0.0
                    if late > 0:
                        misses += 1
                        worst = max(worst, late)
                        row[-1] = 1
                for c, v in zip(self.columns, row, strict=True):
                    cols[c][k] = np.nan if v is None else v
                if logger is not None:
                    logger.write(tuple(row))
                if trip is not None:
                    break
        finally:
            try:
                self.write(np.zeros(n))
            finally:
                self.close()
                if logger is not None:
                    logger.close()
        m = k + 1
        return RunResult(
            n_samples=m,
            duration=(m - 1) * self.dt,
            trip=trip,
            n_clamped=n_clamped,
            deadline_misses=misses,
            worst_lateness=worst,
            wall_time=time.perf_counter() - wall0,
            columns={c: v[:m] for c, v in cols.items()},
        )
