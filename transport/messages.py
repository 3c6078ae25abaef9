"""Every message on the wire, declared once: fields, SI units, ranges, version.

Each class is a frozen dataclass whose fields carry their wire spec (see
transport/schema.py); ``encode(msg)`` checks and packs, ``decode(data, Cls)``
unpacks and checks strictly, raising ``MessageError`` with a reason code.
Every message carries ``stamp`` (sender clock, s) and ``seq`` (uint64, per
sender and stream, +1 per message). Lists are tuples once decoded.

These are wire schemas, not the controller's own types: head_planner keeps its
own ShapeState (numpy arrays); converting is a field-by-field copy because the
names match.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from transport.keys import IDENT_PATTERN, MAX_INDEX, ROBOT_PATTERN
from transport.schema import (
    DEFAULT_MAX_BYTES, MessageError, decode, encode, f_bool, f_counts, f_float, f_floats,
    f_int, f_ints, f_str, f_uint64, message,
)

TWO_PI = 2.0 * math.pi
MAX_WINDOWS = 256
MAX_MODULES = MAX_INDEX + 1
#: Joint limit of the SEA snake (sim_world.params.RobotParams.joint_limit), rad.
JOINT_LIMIT = 1.57
#: A motor command beyond JOINT_LIMIT + this is refused at both ends (safety).
COMMAND_MARGIN = 0.05
COMMAND_LIMIT = JOINT_LIMIT + COMMAND_MARGIN
#: External torque bound: far above the SEA's peak, a value past it is a fault.
TORQUE_LIMIT = 50.0
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1

SHAPE_BASES = ("halfwave", "gaussian", "global", "joint", "cpg")
MODULE_STATUSES = ("ok", "dead_reckoning", "safe_stop", "stale_encoders", "starting")
COMMAND_MODES = ("position", "hold", "limp")


# Shared field declarations (functions: a dataclass field object is per class).
def _robot() -> Any:
    return f_str(pattern=ROBOT_PATTERN.pattern, max_len=32, doc="robot name, as in the key")


def _sender() -> Any:
    return f_str(pattern=IDENT_PATTERN.pattern, max_len=32, doc="process id of the sending head")


def _index() -> Any:
    return f_int(0, MAX_INDEX, doc="module index (0 at the head end); equals the key's index")


def _stamp() -> Any:
    return f_float("s", 0.0, doc="sender clock when sent (monotonic or sim time)")


def _seq() -> Any:
    return f_uint64("per sender and stream, +1 per message")


def _tick() -> Any:
    return f_uint64("world tick this refers to in lockstep; realtime: the encoder tick a command or feedback "
                    "was made from, 0 otherwise")


def _time(doc: str) -> Any:
    return f_float("s", doc=doc)


def _angle(doc: str, limit: float = TWO_PI) -> Any:
    return f_float("rad", -limit, limit, doc=doc)


def _torque(doc: str) -> Any:
    return f_float("N*m", -TORQUE_LIMIT, TORQUE_LIMIT, doc=doc)


def _window_list(unit: str, lo=None, hi=None, *, lo_open=False, doc: str) -> Any:
    return f_floats(unit, lo, hi, min_len=1, max_len=MAX_WINDOWS, lo_open=lo_open, doc=doc)


# -- cross-field rules ----------------------------------------------------------
_WINDOW_FIELDS = ("omega_s", "amplitude", "omega_s_rate", "amplitude_rate")


def _windows_agree(w: Mapping[str, Any]) -> str | None:
    n = len(w["omega_s"])
    if any(len(w[name]) != n for name in _WINDOW_FIELDS):
        return "window lists differ in length: " + ", ".join(f"{k}={len(w[k])}" for k in _WINDOW_FIELDS)
    if len(w["edges"]) != n + 1:
        return f"edges has {len(w['edges'])} values for {n} windows (needs W+1)"
    return None


def _edges_sorted(w: Mapping[str, Any]) -> str | None:
    e = w["edges"]
    if any(b < a for a, b in zip(e, e[1:])):
        return "edges are not non-decreasing"
    return None


def _encoders_agree(w: Mapping[str, Any]) -> str | None:
    n = w["n_modules"]
    if len(w["motor_angle"]) != n or len(w["output_angle"]) != n:
        return f"n_modules={n} but {len(w['motor_angle'])} motor and {len(w['output_angle'])} output angles"
    return None


def _alive_sorted(w: Mapping[str, Any]) -> str | None:
    a = w["alive"]
    if any(b <= a_ for a_, b in zip(a, a[1:])):
        return "alive must be strictly increasing module indices"
    return None


# -- messages -------------------------------------------------------------------
@message("ShapeState", 1, invariants=(_windows_agree, _edges_sorted))
@dataclass(frozen=True)
class ShapeState:
    """The head's shape state (head -> modules): enough to evaluate and dead-reckon the shape."""

    robot: str = _robot()
    sender: str = _sender()
    epoch: int = f_uint64("head epoch: modules obey only the highest seen (fail-over)")
    stamp: float = _stamp()
    seq: int = _seq()
    tick: int = _tick()
    t: float = _time("controller time of this state")
    basis: str = f_str(choices=SHAPE_BASES, doc="shape basis")
    steepness: float = f_float("1/L", 0.0, 1e6, lo_open=True, doc="sigmoid m of eq. (11), per body length L")
    gaussian_width: float = f_float("1", 0.0, 1e3, lo_open=True, doc="psi of eq. (10), fraction of a half-wave")
    temporal_phase: float = f_float("rad", doc="Omega_t")
    phase_rate: float = f_float("rad/s", doc="dOmega_t/dt")
    phase_deviation: float = f_float("rad", doc="Omega_t - omega_T t - initial phase (deviation form of eq. 7)")
    phase_deviation_rate: float = f_float("rad/s", doc="its rate")
    offset: float = _angle("kappa, shape offset")
    offset_rate: float = f_float("rad/s", doc="dkappa/dt")
    first_index: int = f_int(INT64_MIN, INT64_MAX, doc="phase index k of window 0 (may be negative)")
    edges: tuple[float, ...] = f_floats("1", min_len=2, max_len=MAX_WINDOWS + 1,
                                        doc="W+1 window edges in arc length s, non-decreasing")
    omega_s: tuple[float, ...] = _window_list("rad/L", 0.0, 1e3, lo_open=True, doc="omega_s,j per window")
    amplitude: tuple[float, ...] = _window_list("rad", 0.0, math.pi, doc="A_j per window")
    omega_s_rate: tuple[float, ...] = _window_list("rad/L/s", doc="d omega_s,j / dt")
    amplitude_rate: tuple[float, ...] = _window_list("rad/s", doc="dA_j/dt")
    cpg_offset: float = f_float("rad", doc="centralized CPG phase offset epsilon (eq. 13)")
    cpg_offset_rate: float = f_float("rad/s", doc="d epsilon / dt")
    mean_signed_torque: float = _torque("mean_i tau_i sign(theta_i) (eq. 13)")

    @property
    def n_windows(self) -> int:
        return len(self.omega_s)


@message("ModuleFeedback", 1)
@dataclass(frozen=True)
class ModuleFeedback:
    """One module's state (module -> head): angles, torque, status, shape used."""

    robot: str = _robot()
    index: int = _index()
    stamp: float = _stamp()
    seq: int = _seq()
    tick: int = _tick()
    t: float = _time("module time of the reading")
    output_angle: float = _angle("joint (output side) angle")
    motor_angle: float = _angle("motor side angle")
    torque: float = _torque("external torque on the joint, from the spring deflection")
    setpoint: float = _angle("joint setpoint computed this tick")
    status: str = f_str(choices=MODULE_STATUSES, doc="module state")
    shape_seq: int = f_uint64("seq of the ShapeState used")
    shape_epoch: int = f_uint64("epoch of the ShapeState used")
    loop_rate_hz: float = f_float("Hz", 0.0, 1e5, doc="measured loop rate")


@message("NeighborPhase", 1)
@dataclass(frozen=True)
class NeighborPhase:
    """A CPG oscillator's phase for its neighbours (module -> modules i-1, i+1)."""

    robot: str = _robot()
    index: int = _index()
    stamp: float = _stamp()
    seq: int = _seq()
    tick: int = _tick()
    t: float = _time("module time")
    phase: float = f_float("rad", doc="oscillator phase phi_i")
    signed_torque: float = _torque("tau_i sign(theta_i)")
    coupling_offset: float = f_float("rad", doc="epsilon_i, lag to oscillator i+1, owned by i (eq. 15)")


@message("EncoderReading", 1, invariants=(_encoders_agree,))
@dataclass(frozen=True)
class EncoderReading:
    """Every module's encoders at one world tick (world -> all modules, one message per tick).

    One frame per tick, not one message per module: one publish for the world,
    and every module sees the same tick atomically; module i reads element i.
    """

    robot: str = _robot()
    stamp: float = _stamp()
    seq: int = _seq()
    tick: int = f_uint64("world tick")
    t: float = _time("simulated time of the reading")
    n_modules: int = f_int(1, MAX_MODULES, doc="number of modules; both lists have this length")
    motor_angle: tuple[float, ...] = f_floats("rad", -TWO_PI, TWO_PI, min_len=1, max_len=MAX_MODULES,
                                              doc="motor side encoder, per module")
    output_angle: tuple[float, ...] = f_floats("rad", -TWO_PI, TWO_PI, min_len=1, max_len=MAX_MODULES,
                                               doc="output side encoder, per module")


@message("MotorCommand", 1)
@dataclass(frozen=True)
class MotorCommand:
    """A module's motor command (module -> world / motor driver); range-checked for safety."""

    robot: str = _robot()
    index: int = _index()
    stamp: float = _stamp()
    seq: int = _seq()
    tick: int = _tick()
    t: float = _time("module time of the command")
    motor_angle: float = _angle("motor position target; refused past the joint limit + margin",
                                COMMAND_LIMIT)
    mode: str = f_str(choices=COMMAND_MODES, doc="position: track motor_angle; hold: keep; limp: no torque")


@message("ClockTick", 1)
@dataclass(frozen=True)
class ClockTick:
    """The world's lockstep clock (world -> all): tick k starts at t."""

    robot: str = _robot()
    stamp: float = _stamp()
    seq: int = _seq()
    tick: int = f_uint64("world tick")
    t: float = _time("simulated time at this tick")
    dt: float = f_float("s", 0.0, 1.0, lo_open=True, doc="tick length")


@message("HeadStatus", 1, invariants=(_alive_sorted,))
@dataclass(frozen=True)
class HeadStatus:
    """The head's view of the robot (head -> tools, standby heads), about 10 Hz."""

    robot: str = _robot()
    sender: str = _sender()
    epoch: int = f_uint64("head epoch")
    active: bool = f_bool("true for the head in charge, false for a standby")
    stamp: float = _stamp()
    seq: int = _seq()
    t: float = _time("controller time")
    alive: tuple[int, ...] = f_ints(0, MAX_INDEX, max_len=MAX_MODULES,
                                    doc="indices of modules alive and fresh, increasing")
    degraded: bool = f_bool("some module is missing or stale")
    n_windows: int = f_int(0, MAX_WINDOWS + 1, doc="activation windows now")
    rejected: dict = f_counts(doc="messages rejected so far, by reason")


MESSAGES = (ShapeState, ModuleFeedback, NeighborPhase, EncoderReading, MotorCommand, ClockTick, HeadStatus)

__all__ = [
    "ClockTick", "EncoderReading", "HeadStatus", "MESSAGES", "MessageError", "ModuleFeedback",
    "MotorCommand", "NeighborPhase", "ShapeState", "DEFAULT_MAX_BYTES", "decode", "encode",
    "COMMAND_LIMIT", "JOINT_LIMIT", "TORQUE_LIMIT", "SHAPE_BASES", "MODULE_STATUSES", "COMMAND_MODES",
]
