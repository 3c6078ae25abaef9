"""Every message on the wire, declared once as a msgspec Struct: fields, SI units, ranges, version.

A message type is a frozen ``msgspec.Struct`` with unknown fields forbidden;
ranges and lengths are ``Annotated[..., Meta(...)]`` (checked in C by one
``msgspec.msgpack.Decoder`` per type, built once), units sit in each field's
description and ``Meta.extra["unit"]``, cross-field rules in
``__post_init__``. The same declarations give the JSON Schemas of recordings
(:func:`json_schema`) and PROTOCOL.md's field tables (:func:`markdown_table`).

Wire format: a msgpack map ``{"_msg": "<Type>/<version>", <field>: <value>,
...}``. The tag names the type and its version, so a recording is
self-describing. Floats are float64 (bit-exact round trip), lists are arrays
(tuples once decoded), no bin or ext types. ``encode(msg)`` packs and checks
(an out-of-range MotorCommand never leaves its module); ``decode(data, Cls)``
raises :class:`MessageError` with one reason code of
``transport.rejections.REASONS``: msgspec refuses, and only then does
:func:`_classify` read its error (and, for a range error, the offending value)
to name the reason. An int where a float is declared decodes to the equal
float (msgspec's rule; the value is exact in every declared range).

Every message carries ``robot``, ``inc`` (the sender's incarnation: a random
64-bit id drawn once per process start, :data:`INCARNATION`), ``stamp``
(sender clock, s) and ``seq`` (uint64, per sender and stream, +1 per message).
Receivers judge "newer" within one incarnation only (transport.staleness).

These are wire schemas, not the controller's own types: head_planner keeps its
own ShapeState (numpy arrays); converting is a field-by-field copy because the
names match.
"""
from __future__ import annotations

import math
import numbers
import operator
import re
import secrets
from typing import TYPE_CHECKING, Annotated, Any, Literal, Union

import msgspec
from msgspec import Meta

from transport.keys import IDENT_PATTERN, MAX_INDEX, ROBOT_PATTERN
from transport.rejections import (
    BAD_CHOICE, INCONSISTENT, MALFORMED, MISSING_FIELD, NOT_A_MAP, NOT_FINITE, OUT_OF_RANGE, OVERSIZED,
    TRUNCATED, UNKNOWN_FIELD, WRONG_LENGTH, WRONG_MESSAGE, WRONG_TYPE, WRONG_VERSION,
)

TWO_PI = 2.0 * math.pi
MAX_WINDOWS = 256
MAX_MODULES = MAX_INDEX + 1
#: Joint limit of the SEA snake (sim_world.params.RobotParams.joint_limit), rad.
JOINT_LIMIT = 1.57
#: A motor command beyond the joint limit is refused at both ends (safety); modules clamp to it.
COMMAND_LIMIT = JOINT_LIMIT
#: External torque bound: far above the SEA's peak, a value past it is a fault.
TORQUE_LIMIT = 50.0
UINT64_MAX = 2**64 - 1
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1
#: The largest finite float64: bounds of an otherwise unbounded float (NaN and inf are refused).
FLOAT_MAX = 1.7976931348623157e308
#: Default payload cap: a 256-window ShapeState is about 12 KiB.
DEFAULT_MAX_BYTES = 16 * 1024
TAG_FIELD = "_msg"

SHAPE_BASES = ("halfwave", "gaussian", "global", "joint")
MODULE_STATUSES = ("ok", "dead_reckoning", "safe_stop", "stale_encoders", "starting")
COMMAND_MODES = ("position", "hold", "limp")

#: This process's incarnation: a fresh random 64-bit id per process start, in every header it sends.
INCARNATION = secrets.randbits(64)


def new_incarnation() -> int:
    """A fresh incarnation id (a test simulating a restarted sender in one process)."""
    return secrets.randbits(64)


class MessageError(ValueError):
    """A message that must not be used. ``reason`` is one of ``transport.rejections.REASONS``."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


# -- field metadata --------------------------------------------------------------
def _f(unit: str, doc: str, lo: float = -FLOAT_MAX, hi: float = FLOAT_MAX, *, lo_open: bool = False) -> Meta:
    """A float field: finite, in [lo, hi] (or (lo, hi] with ``lo_open``), with its unit."""
    text = f"{doc} [{unit}]" if unit else doc
    if lo_open:
        return Meta(gt=lo, le=hi, description=text, extra={"unit": unit})
    return Meta(ge=lo, le=hi, description=text, extra={"unit": unit})


def _i(doc: str, lo: int = 0, hi: int | None = None, unit: str = "") -> Meta:
    """An int field in [lo, hi]; ``hi`` None: up to msgpack's uint64 limit, 2^64-1."""
    return Meta(ge=lo, description=doc, extra={"unit": unit}) if hi is None else \
        Meta(ge=lo, le=hi, description=doc, extra={"unit": unit})


def _items(unit: str, lo: float = -FLOAT_MAX, hi: float = FLOAT_MAX, *, lo_open: bool = False) -> Meta:
    return Meta(gt=lo, le=hi, extra={"unit": unit}) if lo_open else Meta(ge=lo, le=hi, extra={"unit": unit})


def _list(doc: str, unit: str, min_len: int, max_len: int) -> Meta:
    return Meta(min_length=min_len, max_length=max_len, description=f"{doc} [{unit}]" if unit else doc,
                extra={"unit": unit})


def _text(doc: str) -> Meta:
    return Meta(description=doc)


# -- shared header fields ----------------------------------------------------------------
Robot = Annotated[str, Meta(pattern=f"^{ROBOT_PATTERN.pattern}$", max_length=32, description="robot name, as in the key")]
Sender = Annotated[str, Meta(pattern=f"^{IDENT_PATTERN.pattern}$", max_length=32,
                             description="process id of the sending head")]
Inc = Annotated[int, _i("sender incarnation: random per process start; seq, tick and stamp are compared "
                        "within one incarnation only")]
Index = Annotated[int, _i("module index (0 at the head end); equals the key's index", 0, MAX_INDEX)]
Stamp = Annotated[float, _f("s", "sender clock when sent (monotonic or sim time)", 0.0)]
Seq = Annotated[int, _i("per sender and stream, +1 per message")]
Tick = Annotated[int, _i("world tick this refers to in lockstep; realtime: the encoder tick a command or "
                         "feedback was made from, 0 otherwise")]
Epoch = Annotated[int, _i("head epoch: modules obey the highest heard (fail-over); saturates at 2^64-1")]
Torque = Annotated[float, _f("N*m", "external torque", -TORQUE_LIMIT, TORQUE_LIMIT)]
Angle = Annotated[float, _f("rad", "angle", -TWO_PI, TWO_PI)]
Count = Annotated[int, Meta(ge=0)]
# Choices are Literal types, checked in C by a set lookup; the type checker sees str, so code
# holding a status or mode in a str variable needs no casts (the encoder checks the value).
if TYPE_CHECKING:
    Basis = str
    Status = str
    Mode = str
    ReasonName = str
else:
    Basis = Literal["halfwave", "gaussian", "global", "joint"]
    Status = Literal["ok", "dead_reckoning", "safe_stop", "stale_encoders", "starting"]
    Mode = Literal["position", "hold", "limp"]
    #: HeadStatus.rejected's keys: the reason codes, and the inbox's overflow count.
    ReasonName = Literal["oversized", "truncated", "malformed", "not_a_map", "wrong_message", "wrong_version",
                         "missing_field", "unknown_field", "wrong_type", "wrong_length", "not_finite",
                         "out_of_range", "bad_choice", "inconsistent", "wrong_robot", "key_mismatch", "replayed",
                         "overflow"]


class Message(msgspec.Struct, frozen=True, forbid_unknown_fields=True, tag_field=TAG_FIELD):
    """Base of every message type (configuration only: the fields are declared per type)."""


def _windows_rule(m: "ShapeState") -> str | None:
    n = len(m.omega_s)
    if not len(m.amplitude) == len(m.omega_s_rate) == len(m.amplitude_rate) == n:
        lengths = {"omega_s": n, "amplitude": len(m.amplitude), "omega_s_rate": len(m.omega_s_rate),
                   "amplitude_rate": len(m.amplitude_rate)}
        return "window lists differ in length: " + ", ".join(f"{k}={v}" for k, v in lengths.items())
    if len(m.edges) != n + 1:
        return f"edges has {len(m.edges)} values for {n} windows (needs W+1)"
    e = m.edges
    if not all(map(operator.le, e, e[1:])):
        return "edges are not non-decreasing"
    return None


def _inconsistent(problem: str | None) -> None:
    if problem:
        raise MessageError(INCONSISTENT, problem)


# -- messages -------------------------------------------------------------------
class ShapeState(Message, tag="ShapeState/1", frozen=True):
    """The head's shape state (head -> modules): enough to evaluate and dead-reckon the shape."""

    robot: Robot
    sender: Sender
    inc: Inc
    epoch: Epoch
    stamp: Stamp
    seq: Seq
    tick: Tick
    t: Annotated[float, _f("s", "controller time of this state")]
    basis: Annotated[Basis, _text("shape basis")]
    steepness: Annotated[float, _f("1/L", "sigmoid m of eq. (11), per body length L", 0.0, 1e6, lo_open=True)]
    gaussian_width: Annotated[float, _f("1", "psi of eq. (10), fraction of a half-wave", 0.0, 1e3, lo_open=True)]
    temporal_phase: Annotated[float, _f("rad", "Omega_t")]
    phase_rate: Annotated[float, _f("rad/s", "dOmega_t/dt")]
    phase_deviation: Annotated[float, _f("rad", "Omega_t - omega_T t - initial phase (deviation form of eq. 7)")]
    phase_deviation_rate: Annotated[float, _f("rad/s", "its rate")]
    offset: Annotated[float, _f("rad", "kappa, shape offset", -TWO_PI, TWO_PI)]
    offset_rate: Annotated[float, _f("rad/s", "dkappa/dt")]
    first_index: Annotated[int, _i("phase index k of window 0 (may be negative)", INT64_MIN, INT64_MAX)]
    edges: Annotated[tuple[Annotated[float, _items("1")], ...],
                     _list("W+1 window edges in arc length s, non-decreasing", "1", 2, MAX_WINDOWS + 1)]
    omega_s: Annotated[tuple[Annotated[float, _items("rad/L", 0.0, 1e3, lo_open=True)], ...],
                       _list("omega_s,j per window", "rad/L", 1, MAX_WINDOWS)]
    amplitude: Annotated[tuple[Annotated[float, _items("rad", 0.0, math.pi)], ...],
                         _list("A_j per window", "rad", 1, MAX_WINDOWS)]
    omega_s_rate: Annotated[tuple[Annotated[float, _items("rad/L/s")], ...],
                            _list("d omega_s,j / dt", "rad/L/s", 1, MAX_WINDOWS)]
    amplitude_rate: Annotated[tuple[Annotated[float, _items("rad/s")], ...],
                              _list("dA_j/dt", "rad/s", 1, MAX_WINDOWS)]

    def __post_init__(self) -> None:
        _inconsistent(_windows_rule(self))

    @property
    def n_windows(self) -> int:
        return len(self.omega_s)


class CpgFeedback(Message, tag="CpgFeedback/1", frozen=True):
    """The centralized CPG's feedback (head -> modules, CPG controllers): eq. (13)'s offset and torque."""

    robot: Robot
    sender: Sender
    inc: Inc
    epoch: Epoch
    stamp: Stamp
    seq: Seq
    tick: Tick
    t: Annotated[float, _f("s", "controller time of this feedback")]
    cpg_offset: Annotated[float, _f("rad", "centralized CPG phase offset epsilon (eq. 13)")]
    cpg_offset_rate: Annotated[float, _f("rad/s", "d epsilon / dt")]
    mean_signed_torque: Annotated[float, _f("N*m", "mean_i tau_i sign(theta_i) (eq. 13)",
                                            -TORQUE_LIMIT, TORQUE_LIMIT)]


class ModuleFeedback(Message, tag="ModuleFeedback/1", frozen=True):
    """One module's state (module -> head): angles, torque, status, shape used."""

    robot: Robot
    inc: Inc
    index: Index
    stamp: Stamp
    seq: Seq
    tick: Tick
    t: Annotated[float, _f("s", "module time of the reading")]
    output_angle: Annotated[float, _f("rad", "joint (output side) angle", -TWO_PI, TWO_PI)]
    motor_angle: Annotated[float, _f("rad", "motor side angle", -TWO_PI, TWO_PI)]
    torque: Annotated[float, _f("N*m", "external torque on the joint, from the spring deflection",
                                -TORQUE_LIMIT, TORQUE_LIMIT)]
    setpoint: Annotated[float, _f("rad", "joint setpoint computed this tick", -TWO_PI, TWO_PI)]
    status: Annotated[Status, _text("module state")]
    shape_seq: Annotated[int, _i("seq of the ShapeState (or CpgFeedback) used")]
    shape_epoch: Annotated[int, _i("epoch of the ShapeState (or CpgFeedback) used")]
    loop_rate_hz: Annotated[float, _f("Hz", "measured loop rate", 0.0, 1e5)]


class NeighborPhase(Message, tag="NeighborPhase/1", frozen=True):
    """A CPG oscillator's phase for its neighbours (module -> modules i-1, i+1)."""

    robot: Robot
    inc: Inc
    index: Index
    stamp: Stamp
    seq: Seq
    tick: Tick
    t: Annotated[float, _f("s", "module time")]
    phase: Annotated[float, _f("rad", "oscillator phase phi_i")]
    signed_torque: Annotated[float, _f("N*m", "tau_i sign(theta_i)", -TORQUE_LIMIT, TORQUE_LIMIT)]
    coupling_offset: Annotated[float, _f("rad", "epsilon_i, lag to oscillator i+1, owned by i (eq. 15)")]


class EncoderReading(Message, tag="EncoderReading/1", frozen=True):
    """Every module's encoders at one world tick (world -> all modules, one message per tick).

    One frame per tick, not one message per module: one publish for the world,
    and every module sees the same tick atomically; module i reads element i.
    """

    robot: Robot
    inc: Inc
    stamp: Stamp
    seq: Seq
    tick: Annotated[int, _i("world tick")]
    t: Annotated[float, _f("s", "simulated time of the reading")]
    n_modules: Annotated[int, _i("number of modules; both lists have this length", 1, MAX_MODULES)]
    motor_angle: Annotated[tuple[Annotated[float, _items("rad", -TWO_PI, TWO_PI)], ...],
                           _list("motor side encoder, per module", "rad", 1, MAX_MODULES)]
    output_angle: Annotated[tuple[Annotated[float, _items("rad", -TWO_PI, TWO_PI)], ...],
                            _list("output side encoder, per module", "rad", 1, MAX_MODULES)]

    def __post_init__(self) -> None:
        n = self.n_modules
        if len(self.motor_angle) != n or len(self.output_angle) != n:
            _inconsistent(f"n_modules={n} but {len(self.motor_angle)} motor and "
                          f"{len(self.output_angle)} output angles")


class MotorCommand(Message, tag="MotorCommand/1", frozen=True):
    """A module's motor command (module -> world / motor driver); refused past the joint limit."""

    robot: Robot
    inc: Inc
    index: Index
    stamp: Stamp
    seq: Seq
    tick: Tick
    t: Annotated[float, _f("s", "module time of the command")]
    motor_angle: Annotated[float, _f("rad", "motor position target, within the joint limit",
                                     -COMMAND_LIMIT, COMMAND_LIMIT)]
    mode: Annotated[Mode, _text("position: track motor_angle; hold: keep; limp: no torque")]


class ClockTick(Message, tag="ClockTick/1", frozen=True):
    """The world's lockstep clock (world -> all): tick k starts at t."""

    robot: Robot
    inc: Inc
    stamp: Stamp
    seq: Seq
    tick: Annotated[int, _i("world tick")]
    t: Annotated[float, _f("s", "simulated time at this tick")]
    dt: Annotated[float, _f("s", "tick length", 0.0, 1.0, lo_open=True)]


class HeadStatus(Message, tag="HeadStatus/1", frozen=True):
    """The head's view of the robot (head -> tools, standby heads), about 10 Hz."""

    robot: Robot
    sender: Sender
    inc: Inc
    epoch: Epoch
    active: Annotated[bool, _text("true for the head in charge, false for a standby")]
    stamp: Stamp
    seq: Seq
    t: Annotated[float, _f("s", "controller time")]
    alive: Annotated[tuple[Annotated[int, Meta(ge=0, le=MAX_INDEX)], ...],
                     Meta(max_length=MAX_MODULES, description="indices of modules alive and fresh, increasing")]
    degraded: Annotated[bool, _text("some module is missing or stale")]
    n_windows: Annotated[int, _i("activation windows now", 0, MAX_WINDOWS + 1)]
    rejected: Annotated[dict[ReasonName, Count],
                        Meta(max_length=64, description="messages rejected so far, by reason")]

    def __post_init__(self) -> None:
        a = self.alive
        if not all(map(operator.lt, a, a[1:])):
            _inconsistent("alive must be strictly increasing module indices")


MESSAGES: tuple[type[Message], ...] = (ShapeState, CpgFeedback, ModuleFeedback, NeighborPhase, EncoderReading,
                                       MotorCommand, ClockTick, HeadStatus)


# -- encode / decode ------------------------------------------------------------
class _Untagged(Message, tag="\x00", frozen=True):
    """Never sent: with it in the decoded union the ``_msg`` tag is required (a lone tagged Struct allows none)."""


def _tag_name(cls: type) -> str:
    return str(cls.__struct_config__.tag)  # type: ignore[attr-defined]


def type_name(cls: type) -> str:
    """``ShapeState`` of ``ShapeState/1``."""
    return _tag_name(cls).split("/")[0]


def version(cls: type) -> int:
    return int(_tag_name(cls).split("/")[1])


_DECODERS: dict[type, msgspec.msgpack.Decoder] = {
    cls: msgspec.msgpack.Decoder(Union[cls, _Untagged]) for cls in MESSAGES
}
_ANY = msgspec.msgpack.Decoder()


def _enc_hook(x: Any) -> Any:
    """numpy scalars and arrays (and other numbers) as plain ints, floats and lists; no silent text."""
    if hasattr(x, "tolist") and not isinstance(x, (str, bytes)):
        return x.tolist()
    if isinstance(x, numbers.Integral) and not isinstance(x, bool):
        return int(x)
    if isinstance(x, numbers.Real):
        return float(x)
    raise TypeError(f"cannot encode {type(x).__name__}")


_ENCODER = msgspec.msgpack.Encoder(enc_hook=_enc_hook)


def encode(msg: Message) -> bytes:
    """Pack a message and check it as a receiver would; raise MessageError rather than send a bad one.

    Checking at the sender matters for safety: an out-of-range MotorCommand never leaves the module.
    """
    try:
        data = _ENCODER.encode(msg)
    except OverflowError as exc:
        raise MessageError(OUT_OF_RANGE, str(exc)) from None
    except (TypeError, ValueError) as exc:
        raise MessageError(WRONG_TYPE, str(exc)) from None
    # Constructing a Struct checks no type or range (only __post_init__ runs), so the bytes are
    # decoded as a receiver would; the common case calls the type's Decoder directly.
    cls = type(msg)
    decoder = _DECODERS.get(cls)
    if decoder is not None:
        try:
            if type(decoder.decode(data)) is cls:
                return data
        except Exception:  # noqa: BLE001 - decode below names the reason
            pass
    decode(data, cls, max_bytes=len(data))
    return data


def decode(data: Any, cls: type, max_bytes: int = DEFAULT_MAX_BYTES) -> Any:
    """Strictly decode bytes into a ``cls`` message or raise MessageError."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MessageError(WRONG_TYPE, f"payload must be bytes, got {type(data).__name__}")
    if len(data) > max_bytes:
        raise MessageError(OVERSIZED, f"{len(data)} bytes > {max_bytes}")
    try:
        msg = _DECODERS[cls].decode(data)
    except MessageError:
        raise
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        reason, detail = _classify(exc, data, cls)
        raise MessageError(reason, detail) from None
    except Exception as exc:  # noqa: BLE001 - nothing a payload causes may escape as another type
        raise MessageError(MALFORMED, f"{type(exc).__name__}: {str(exc)[:60]}") from None
    if type(msg) is not cls:
        raise MessageError(WRONG_MESSAGE, f"expected {type_name(cls)}, got an untagged map")
    return msg


_PATH = re.compile(r"at `\$((?:\.\w+|\[\d+\])*)")


def _classify(exc: Exception, data: Any, cls: type) -> tuple[str, str]:
    """The reason code of a payload msgspec refused (slow path: rejected messages only)."""
    text = str(exc)
    detail = text[:120]
    if not isinstance(exc, msgspec.ValidationError):  # a DecodeError that is not a ValidationError: bad msgpack
        return (TRUNCATED if "truncated" in text else MALFORMED), detail
    if text.startswith("inconsistent"):
        return INCONSISTENT, text.split(": ", 1)[-1][:160]
    if f"`$.{TAG_FIELD}`" in text or f"field `{TAG_FIELD}`" in text:
        return _tag_reason(data, cls), detail
    if "got `ext`" in text or "got `bytes`" in text:
        return MALFORMED, detail
    if "at `key` in `$`" in text:
        return MALFORMED, detail  # a map key that is not a string
    if text.startswith("Invalid enum value") and "at `key` in" in text:
        return BAD_CHOICE, detail
    if text.startswith("Object missing required field"):
        return MISSING_FIELD, detail
    if text.startswith("Object contains unknown field"):
        return UNKNOWN_FIELD, detail
    if text.startswith("Expected `object`, got") and " - at " not in text:
        return NOT_A_MAP, detail
    if " of length " in text:
        return WRONG_LENGTH, detail
    if "matching regex" in text or text.startswith("Invalid enum value"):
        return BAD_CHOICE, detail
    if re.match(r"Expected `\w+` (>=|<=|>|<) ", text):
        value = _value_at(data, text)
        if isinstance(value, float) and not math.isfinite(value):
            return NOT_FINITE, detail
        return OUT_OF_RANGE, detail
    if text.startswith("Expected `"):
        return WRONG_TYPE, detail
    return MALFORMED, detail


def _tag_reason(data: Any, cls: type) -> str:
    try:
        wire = _ANY.decode(data)
    except msgspec.DecodeError as exc:  # the tag was read before the payload turned out cut or bad
        return TRUNCATED if "truncated" in str(exc) else MALFORMED
    tag = wire.get(TAG_FIELD) if isinstance(wire, dict) else None
    if isinstance(tag, bytes):
        return MALFORMED
    if isinstance(tag, str) and "/" in tag and tag.split("/")[0] == type_name(cls):
        return WRONG_VERSION
    return WRONG_MESSAGE


def _value_at(data: Any, text: str) -> Any:
    """The value at the path of a msgspec error (``$.field`` or ``$.field[i]``), or None."""
    m = _PATH.search(text)
    if m is None:
        return None
    try:
        value = _ANY.decode(data)
        for part in re.findall(r"\.(\w+)|\[(\d+)\]", m.group(1)):
            value = value[part[0]] if part[0] else value[int(part[1])]
        return value
    except Exception:  # noqa: BLE001
        return None


def to_wire(msg: Message) -> dict[str, Any]:
    """The wire map of a message (unchecked; fault injectors and tests mutate it to build bad payloads)."""
    wire = _ANY.decode(_ENCODER.encode(msg))  # exactly what goes on the wire: lists, not tuples
    assert isinstance(wire, dict)
    return wire


def pack(wire: Any) -> bytes:
    """msgpack bytes of any wire value (floats stay float64), unchecked."""
    return msgspec.msgpack.encode(wire)


def unpack(data: Any, max_bytes: int = DEFAULT_MAX_BYTES) -> Any:
    """Parse msgpack bytes into builtins (for a recorder), every failure a MessageError with a reason."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MessageError(WRONG_TYPE, f"payload must be bytes, got {type(data).__name__}")
    if len(data) > max_bytes:
        raise MessageError(OVERSIZED, f"{len(data)} bytes > {max_bytes}")
    try:
        return _ANY.decode(data)
    except msgspec.DecodeError as exc:
        raise MessageError(TRUNCATED if "truncated" in str(exc) else MALFORMED, str(exc)[:80]) from None


def replace(msg: Any, **changes: Any) -> Any:
    """A copy of a message with some fields changed (``msgspec.structs.replace``; __post_init__ runs)."""
    return msgspec.structs.replace(msg, **changes)


# -- descriptions ---------------------------------------------------------------
def json_schema(cls: type) -> dict[str, Any]:
    """The JSON Schema of a message type's wire map (MCAP channels, Foxglove), from its declaration."""
    schema = msgspec.json.schema(cls)
    body = dict(schema["$defs"][cls.__name__])
    body["title"] = type_name(cls)
    body.setdefault("description", (cls.__doc__ or "").strip().split("\n")[0])
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **body}


_INT_NAMES = {UINT64_MAX: "2^64-1", INT64_MAX: "2^63-1", INT64_MIN: "-2^63"}


def _num(x: float) -> str:
    if type(x) is int:
        return _INT_NAMES.get(x, str(x))
    return f"{x:.6g}"


def _range(t: Any) -> str:
    """PROTOCOL.md's range text of an inspected scalar type."""
    mi = msgspec.inspect
    if isinstance(t, mi.Metadata):
        t = t.type
    if isinstance(t, mi.LiteralType):
        return " \\| ".join(map(str, t.values))
    if isinstance(t, mi.StrType):
        return f"`{t.pattern.strip('^$')}`" if t.pattern else "any"
    if isinstance(t, mi.BoolType):
        return "true \\| false"
    if isinstance(t, (mi.FloatType, mi.IntType)):
        lo = t.gt if t.gt is not None else t.ge
        hi = t.le
        if isinstance(t, mi.IntType) and hi is None:
            hi = UINT64_MAX if lo is not None and lo >= 0 else INT64_MAX
        if isinstance(t, mi.FloatType) and lo == -FLOAT_MAX and hi == FLOAT_MAX:
            return "finite"
        left = "(" if t.gt is not None or lo is None or lo == -FLOAT_MAX else "["
        right = ")" if hi is None or hi == FLOAT_MAX else "]"
        lo_s = "-inf" if lo is None or lo == -FLOAT_MAX else _num(lo)
        hi_s = "inf" if hi is None or hi == FLOAT_MAX else _num(hi)
        return f"{left}{lo_s}, {hi_s}{right}"
    if isinstance(t, mi.DictType):
        return f"keys {_range(t.key_type)}, counts {_range(t.value_type)}"
    return "any"


def _row(field: Any) -> str:
    mi = msgspec.inspect
    t, unit, doc = field.type, "", ""
    if isinstance(t, mi.Metadata):
        unit = (t.extra or {}).get("unit", "")
        doc = (t.extra_json_schema or {}).get("description", "")
        t = t.type
    if unit and doc.endswith(f" [{unit}]"):
        doc = doc[: -len(unit) - 3]
    kind, length, rng = "", "", _range(t)
    if isinstance(t, mi.VarTupleType):
        item = t.item_type.type if isinstance(t.item_type, mi.Metadata) else t.item_type
        kind = "floats" if isinstance(item, mi.FloatType) else "ints"
        if isinstance(t.item_type, mi.Metadata):
            unit = unit or (t.item_type.extra or {}).get("unit", "")
        rng, length = _range(item), f"{t.min_length or 0}..{t.max_length}"
    elif isinstance(t, mi.DictType):
        kind, length = "counts", f"0..{t.max_length}"
    elif isinstance(t, mi.FloatType):
        kind = "float"
    elif isinstance(t, mi.IntType):
        kind = "int"
    elif isinstance(t, mi.BoolType):
        kind = "bool"
    else:
        kind = "str"
        if isinstance(t, mi.StrType) and t.max_length is not None:
            length = f"0..{t.max_length}"
    return f"| {field.name} | {kind} | {unit} | {rng} | {length} | {doc} |"


def markdown_table(cls: type) -> str:
    """The field table PROTOCOL.md shows for ``cls`` (a test keeps them in sync)."""
    info = msgspec.inspect.type_info(cls)
    rows = [f"`{type_name(cls)}` version {version(cls)} (tag `{_tag_name(cls)}`)", "",
            "| field | kind | unit | range | length | meaning |",
            "|---|---|---|---|---|---|"]
    rows += [_row(f) for f in info.fields]  # type: ignore[attr-defined]
    return "\n".join(rows)


__all__ = [
    "ClockTick", "CpgFeedback", "EncoderReading", "HeadStatus", "MESSAGES", "Message", "MessageError",
    "ModuleFeedback", "MotorCommand", "NeighborPhase", "ShapeState", "DEFAULT_MAX_BYTES", "INCARNATION",
    "decode", "encode", "to_wire", "pack", "unpack", "replace", "json_schema", "markdown_table",
    "COMMAND_LIMIT", "JOINT_LIMIT", "TORQUE_LIMIT", "SHAPE_BASES", "MODULE_STATUSES", "COMMAND_MODES",
]
