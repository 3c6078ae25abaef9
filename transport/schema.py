"""One declarative field spec, one encoder, one strict decoder for every message.

A message type is a frozen dataclass whose fields are declared with the
``f_*`` helpers below (name, kind, unit, range, length), decorated with
``@message(name, version)``. The same spec drives encoding, strict decoding,
the JSON schema (for recordings) and the field tables of PROTOCOL.md, so a
field is described exactly once.

Wire format: a msgpack map ``{"_msg": <type name>, "_v": <version>, <field>:
<value>, ...}``. Floats are float64 (bit-exact round trip), lists are msgpack
arrays, no bin or ext types. Decoding rejects anything that does not match the
declaration and raises :class:`MessageError` with one reason code from
``REASONS``; callers count and drop, they never crash.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
import operator
import re
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import msgpack

# -- reasons ------------------------------------------------------------------
OVERSIZED = "oversized"
TRUNCATED = "truncated"
MALFORMED = "malformed"  # not msgpack, trailing bytes, bin/ext, bad UTF-8, too deep
NOT_A_MAP = "not_a_map"
WRONG_MESSAGE = "wrong_message"  # "_msg" tag of another (or no) type
WRONG_VERSION = "wrong_version"
MISSING_FIELD = "missing_field"
UNKNOWN_FIELD = "unknown_field"
WRONG_TYPE = "wrong_type"
WRONG_LENGTH = "wrong_length"
NOT_FINITE = "not_finite"
OUT_OF_RANGE = "out_of_range"
BAD_CHOICE = "bad_choice"  # a string outside its choices or pattern
INCONSISTENT = "inconsistent"  # cross-field rule (lengths agree, edges sorted)
# Raised by transport.session.Decoder, listed here so every code lives in one table.
WRONG_ROBOT = "wrong_robot"
KEY_MISMATCH = "key_mismatch"  # message's index differs from the key's, or foreign key
REPLAYED = "replayed"  # seq not newer than the last accepted one from that sender

REASONS = (
    OVERSIZED, TRUNCATED, MALFORMED, NOT_A_MAP, WRONG_MESSAGE, WRONG_VERSION,
    MISSING_FIELD, UNKNOWN_FIELD, WRONG_TYPE, WRONG_LENGTH, NOT_FINITE,
    OUT_OF_RANGE, BAD_CHOICE, INCONSISTENT, WRONG_ROBOT, KEY_MISMATCH, REPLAYED,
)

#: Default payload cap: a 256-window ShapeState is about 12 KiB.
DEFAULT_MAX_BYTES = 16 * 1024
UINT64_MAX = 2**64 - 1
TAG_MSG = "_msg"
TAG_VERSION = "_v"

# Hard limits for the msgpack parser itself, so hostile input cannot make it
# allocate much even below the byte cap.
_UNPACK_LIMITS = dict(max_str_len=1024, max_bin_len=0, max_ext_len=0,
                      max_array_len=4096, max_map_len=128)


class MessageError(ValueError):
    """A message that must not be used. ``reason`` is one of ``REASONS``."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


# -- field spec -----------------------------------------------------------------
FLOAT, INT, BOOL, STR, FLOATS, INTS, COUNTS = "float", "int", "bool", "str", "floats", "ints", "counts"
KINDS = (FLOAT, INT, BOOL, STR, FLOATS, INTS, COUNTS)


@dataclass(frozen=True)
class FieldSpec:
    """How one field looks on the wire.

    ``lo``/``hi`` bound numbers and list elements (inclusive unless
    ``lo_open``); ``min_len``/``max_len`` bound lists, strings and maps;
    ``choices`` or ``pattern`` restrict strings (and map keys for ``counts``).
    """

    kind: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    min_len: int = 0
    max_len: int | None = None
    choices: tuple[str, ...] = ()
    pattern: str | None = None
    doc: str = ""
    name: str = ""  # filled in by @message

    def range_text(self) -> str:
        """The value range as PROTOCOL.md shows it."""
        if self.choices:
            return " \\| ".join(self.choices)
        if self.pattern:
            return f"`{self.pattern}`"
        if self.kind == BOOL:
            return "true \\| false"
        if self.lo is None and self.hi is None:
            return "finite" if self.kind in (FLOAT, FLOATS) else "any"
        left = "(" if self.lo_open or self.lo is None else "["
        right = ")" if self.hi is None else "]"
        lo = "-inf" if self.lo is None else _num(self.lo)
        hi = "inf" if self.hi is None else _num(self.hi)
        return f"{left}{lo}, {hi}{right}"

    def length_text(self) -> str:
        if self.kind in (FLOATS, INTS, COUNTS, STR) and self.max_len is not None:
            return f"{self.min_len}..{self.max_len}"
        return ""


_INT_NAMES = {2**64 - 1: "2^64-1", 2**63 - 1: "2^63-1", -(2**63): "-2^63"}


def _num(x: float) -> str:
    if type(x) is int:
        return _INT_NAMES.get(x, str(x))
    return f"{x:.6g}"


def _spec(**kw) -> Any:
    return dataclasses.field(metadata={"spec": FieldSpec(**kw)})


def f_float(unit: str, lo: float | None = None, hi: float | None = None, *,
            lo_open: bool = False, doc: str = "") -> Any:
    return _spec(kind=FLOAT, unit=unit, lo=lo, hi=hi, lo_open=lo_open, doc=doc)


def f_int(lo: int, hi: int, *, unit: str = "", doc: str = "") -> Any:
    return _spec(kind=INT, unit=unit, lo=lo, hi=hi, doc=doc)


def f_uint64(doc: str = "") -> Any:
    return f_int(0, UINT64_MAX, doc=doc)


def f_bool(doc: str = "") -> Any:
    return _spec(kind=BOOL, doc=doc)


def f_str(*, choices: tuple[str, ...] = (), pattern: str | None = None,
          max_len: int = 64, doc: str = "") -> Any:
    return _spec(kind=STR, choices=tuple(choices), pattern=pattern, max_len=max_len, doc=doc)


def f_floats(unit: str, lo: float | None = None, hi: float | None = None, *,
             min_len: int = 0, max_len: int, lo_open: bool = False, doc: str = "") -> Any:
    return _spec(kind=FLOATS, unit=unit, lo=lo, hi=hi, lo_open=lo_open,
                 min_len=min_len, max_len=max_len, doc=doc)


def f_ints(lo: int, hi: int, *, max_len: int, doc: str = "") -> Any:
    return _spec(kind=INTS, lo=lo, hi=hi, max_len=max_len, doc=doc)


def f_counts(*, max_len: int = 64, pattern: str = r"[a-z0-9_]{1,32}", doc: str = "") -> Any:
    """A map str -> count (int 0..2^64-1), keys matching ``pattern``."""
    return _spec(kind=COUNTS, lo=0, hi=UINT64_MAX, max_len=max_len, pattern=pattern, doc=doc)


# -- schema ---------------------------------------------------------------------
Invariant = Callable[[Mapping[str, Any]], "str | None"]


@dataclass(frozen=True)
class Schema:
    """A message type's wire declaration: name, version, fields, cross-field rules."""

    name: str
    version: int
    fields: tuple[FieldSpec, ...]
    invariants: tuple[Invariant, ...]
    cls: type
    doc: str = ""
    field_names: frozenset[str] = frozenset()
    checkers: tuple = ()  # (name, spec, fast_ok) per field, see _compile
    #: all fields' quick tests in one function (_compile)
    fast: Callable[[dict], bool] = dataclasses.field(init=False, repr=False, compare=False)
    #: the message of a checked wire map
    build: Callable[[dict], Any] = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "field_names", frozenset(f.name for f in self.fields))
        checkers, fast, build = _compile(self)
        object.__setattr__(self, "checkers", checkers)
        object.__setattr__(self, "fast", fast)
        object.__setattr__(self, "build", build)


def _frozen_dataclass(cls: Any) -> bool:
    return isinstance(cls, type) and dataclasses.is_dataclass(cls) and getattr(cls, "__dataclass_params__").frozen


def message(name: str, version: int, invariants: tuple[Invariant, ...] = ()):
    """Class decorator: turn a frozen dataclass of ``f_*`` fields into a message type.

    Adds ``SCHEMA`` (the :class:`Schema`) and ``VERSION`` class attributes.
    Every message must have ``stamp`` (s) and ``seq`` (uint64), as PX4's
    generator refuses a message without a timestamp.
    """
    if type(version) is not int or version < 1:
        raise ValueError("version must be an int >= 1")

    def wrap(cls: Any) -> Any:
        if not _frozen_dataclass(cls):
            raise TypeError(f"{cls.__name__} must be a frozen dataclass")
        specs = []
        for f in dataclasses.fields(cls):
            spec = f.metadata.get("spec")
            if spec is None:
                raise TypeError(f"{cls.__name__}.{f.name} has no field spec")
            if f.name.startswith("_"):
                raise TypeError(f"{cls.__name__}.{f.name}: names starting with _ are reserved")
            specs.append(dataclasses.replace(spec, name=f.name))
        names = {s.name for s in specs}
        if not {"stamp", "seq"} <= names:
            raise TypeError(f"{cls.__name__} needs stamp and seq fields")
        schema = Schema(name, version, tuple(specs), tuple(invariants), cls,
                        (cls.__doc__ or "").strip().split("\n")[0])
        cls.SCHEMA = schema
        cls.VERSION = version
        return cls

    return wrap


# -- checking (shared by encode and decode) -------------------------------------
def _fail(reason: str, spec: FieldSpec, detail: str) -> MessageError:
    return MessageError(reason, f"{spec.name}: {detail}")


def _check_number(spec: FieldSpec, x: Any, where: str) -> None:
    if spec.kind in (FLOAT, FLOATS):
        if type(x) is not float:
            raise _fail(WRONG_TYPE, spec, f"{where}expected float, got {type(x).__name__}")
        if not math.isfinite(x):
            raise _fail(NOT_FINITE, spec, f"{where}{x!r}")
    elif type(x) is not int:
        raise _fail(WRONG_TYPE, spec, f"{where}expected int, got {type(x).__name__}")
    if spec.lo is not None and (x < spec.lo or (spec.lo_open and x == spec.lo)):
        raise _fail(OUT_OF_RANGE, spec, f"{where}{x!r} below {spec.range_text()}")
    if spec.hi is not None and x > spec.hi:
        raise _fail(OUT_OF_RANGE, spec, f"{where}{x!r} above {spec.range_text()}")


def _check_text(spec: FieldSpec, x: Any, where: str = "") -> None:
    if type(x) is not str:
        raise _fail(WRONG_TYPE, spec, f"{where}expected str, got {type(x).__name__}")
    if spec.max_len is not None and len(x) > spec.max_len:
        raise _fail(WRONG_LENGTH, spec, f"{where}string longer than {spec.max_len}")
    if spec.choices and x not in spec.choices:
        raise _fail(BAD_CHOICE, spec, f"{where}{x[:40]!r} not in {spec.choices}")
    if spec.pattern and not re.fullmatch(spec.pattern, x):
        raise _fail(BAD_CHOICE, spec, f"{where}{x[:40]!r} does not match {spec.pattern}")


def _check_items(spec: FieldSpec, x: list) -> None:
    """Vectorised happy path over a list; on a failure find the item to name."""
    want = float if spec.kind == FLOATS else int
    ok = all(type(v) is want for v in x)
    if ok and want is float:
        ok = all(map(math.isfinite, x))
    if ok and x:
        ok = (spec.lo is None or (min(x) > spec.lo if spec.lo_open else min(x) >= spec.lo)) and (
            spec.hi is None or max(x) <= spec.hi)
    if not ok:
        for i, item in enumerate(x):
            _check_number(spec, item, f"[{i}] ")


def _check_length(spec: FieldSpec, n: int) -> None:
    if n < spec.min_len or (spec.max_len is not None and n > spec.max_len):
        raise _fail(WRONG_LENGTH, spec, f"length {n} outside {spec.length_text()}")


def check_value(spec: FieldSpec, x: Any) -> None:
    """Raise MessageError unless ``x`` is a valid wire value for ``spec``."""
    kind = spec.kind
    if kind in (FLOAT, INT):
        _check_number(spec, x, "")
    elif kind == BOOL:
        if type(x) is not bool:
            raise _fail(WRONG_TYPE, spec, f"expected bool, got {type(x).__name__}")
    elif kind == STR:
        _check_text(spec, x)
    elif kind in (FLOATS, INTS):
        if type(x) is not list:
            raise _fail(WRONG_TYPE, spec, f"expected list, got {type(x).__name__}")
        _check_length(spec, len(x))
        _check_items(spec, x)
    elif kind == COUNTS:
        if type(x) is not dict:
            raise _fail(WRONG_TYPE, spec, f"expected map, got {type(x).__name__}")
        _check_length(spec, len(x))
        for k, v in x.items():
            _check_text(spec, k, "key ")
            _check_number(spec, v, f"[{k}] ")
    else:  # pragma: no cover - guarded by FieldSpec construction in f_* helpers
        raise _fail(WRONG_TYPE, spec, f"unknown kind {kind}")


_INF = math.inf


def _literal(value: float, ns: dict) -> str:
    """Source text of a bound: the exact literal, or a name in ``ns`` for infinities."""
    if value == _INF or value == -_INF:
        name = "_INF" if value > 0 else "_NINF"
        ns[name] = value
        return name
    return repr(value)


def _fast_expr(spec: FieldSpec, ns: dict) -> str:
    """Source of a quick test of ``x`` that is True only for values check_value accepts.

    Only an accelerator: when it is False, check_value decides (and names the
    reason). Comparisons are False for NaN, and ``-inf < x < inf`` rejects
    infinities, so one chained comparison covers type-checked floats. Objects
    it needs (patterns, type sets) go into ``ns`` under names unique to the field.
    """
    kind, tag = spec.kind, spec.name
    lo = _literal(-_INF if spec.lo is None else spec.lo, ns)
    hi = _literal(_INF if spec.hi is None else spec.hi, ns)
    lo_op = "<" if spec.lo is None or spec.lo_open else "<="
    hi_op = "<" if spec.hi is None else "<="
    if kind == FLOAT:
        return f"type(x) is float and {lo} {lo_op} x {hi_op} {hi}"
    if kind == INT:
        return f"type(x) is int and {lo} <= x <= {hi}"
    if kind == BOOL:
        return "type(x) is bool"
    if kind == STR:
        n = spec.max_len if spec.max_len is not None else _INF
        if spec.choices:
            ns[f"_choices_{tag}"] = frozenset(spec.choices)
            return f"type(x) is str and x in _choices_{tag}"
        test = f"type(x) is str and len(x) <= {_literal(n, ns)}"
        if spec.pattern:
            ns[f"_match_{tag}"] = re.compile(spec.pattern).fullmatch
            test += f" and _match_{tag}(x) is not None"
        return test
    if kind in (FLOATS, INTS):
        n_hi = _literal(spec.max_len if spec.max_len is not None else _INF, ns)
        ns["_FLOAT_ONLY"], ns["_INT_ONLY"], ns["_isfinite"] = frozenset({float}), frozenset({int}), math.isfinite
        items = "{*map(type, x)} <= " + ("_FLOAT_ONLY" if kind == FLOATS else "_INT_ONLY")
        if kind == FLOATS:
            items += " and _isfinite(sum(x))"  # any NaN or inf (or an overflow: then the full check)
        if spec.lo is not None or kind == INTS:  # finite floats need no test against -inf or inf
            items += f" and {lo} {lo_op} min(x)"
        if spec.hi is not None or kind == INTS:
            items += f" and max(x) {hi_op} {hi}"
        return f"type(x) is list and {spec.min_len} <= len(x) <= {n_hi} and (not x or ({items}))"
    return "False"  # COUNTS: always the full check


def _compile(schema: "Schema") -> tuple[tuple, Callable[[dict], bool], Callable[[dict], Any]]:
    """Generated code of a message type from its field specs, each quick test written once:

    ((name, spec, quick test) per field, all quick tests of a wire map in one call,
    build the message of a checked wire map). One function per message type instead of
    a call per field: decoding is on every control loop's path, and a ShapeState has 24 fields.
    """
    ns: dict = {"_new": object.__new__, "_cls": schema.cls}
    tests = [_fast_expr(spec, ns) for spec in schema.fields]
    checkers = tuple((spec.name, spec, eval(f"lambda x: {test}", ns)) for spec, test in zip(schema.fields, tests))
    lines = ["def fast(w):"]
    for spec, test in zip(schema.fields, tests):
        lines += [f"    x = w[{spec.name!r}]", f"    if not ({test}): return False"]
    lines += ["    return True", "def build(w):", "    m = _new(_cls)", "    m.__dict__.update({"]
    for spec in schema.fields:
        value = f"w[{spec.name!r}]"
        lines.append(f"        {spec.name!r}: {f'tuple({value})' if spec.kind in (FLOATS, INTS) else value},")
    lines += ["    })", "    return m"]
    exec("\n".join(lines), ns)
    return checkers, ns["fast"], ns["build"]


def check_wire(schema: Schema, wire: Any) -> None:
    """Raise MessageError unless ``wire`` (an unpacked map) is a valid ``schema`` message."""
    if type(wire) is not dict:
        raise MessageError(NOT_A_MAP, f"expected map, got {type(wire).__name__}")
    tag = wire.get(TAG_MSG)
    if tag != schema.name:
        raise MessageError(WRONG_MESSAGE, f"expected {schema.name}, got {str(tag)[:40]!r}")
    version = wire.get(TAG_VERSION)
    if type(version) is not int or version != schema.version:
        raise MessageError(WRONG_VERSION, f"{schema.name} expects v{schema.version}, got {str(version)[:20]!r}")
    names = schema.field_names
    if len(wire) != len(names) + 2 or not names <= wire.keys():
        extra = sorted(str(k)[:40] for k in wire.keys() - names - {TAG_MSG, TAG_VERSION})
        if extra:
            raise MessageError(UNKNOWN_FIELD, ", ".join(extra[:5]))
        raise MessageError(MISSING_FIELD, ", ".join(sorted(names - wire.keys())))
    if not schema.fast(wire):  # some field is bad or unusual: the full check of those that fail their quick test
        for name, spec, fast_ok in schema.checkers:
            x = wire[name]
            if not fast_ok(x):
                check_value(spec, x)  # the authoritative check: raises with the reason
    for rule in schema.invariants:
        problem = rule(wire)
        if problem:
            raise MessageError(INCONSISTENT, problem)


# -- encode / decode ------------------------------------------------------------
def _as_float(x: Any) -> float:
    """float64 of a real number (numpy scalars included); no strings, no bools."""
    if type(x) is float:
        return x
    if isinstance(x, (bool, str, bytes)) or not isinstance(x, numbers.Real):
        raise TypeError(f"expected a real number, got {type(x).__name__}")
    return float(x)


def _to_wire_value(spec: FieldSpec, x: Any) -> Any:
    kind = spec.kind
    if kind == FLOAT:
        return _as_float(x)
    if kind == INT:
        return operator.index(x)
    if kind == FLOATS:
        if isinstance(x, (str, bytes, dict)):
            raise TypeError(f"expected a sequence of numbers, got {type(x).__name__}")
        return [_as_float(v) for v in x]
    if kind == INTS:
        return [operator.index(v) for v in x]
    if kind == COUNTS:
        return {k: operator.index(v) for k, v in x.items()}
    return x  # BOOL and STR are checked as they are: no silent coercion


def to_wire(msg: Any) -> dict[str, Any]:
    """The msgpack-ready map of a message (not checked; see :func:`encode`).

    Numbers are coerced to float64 / int (numpy scalars and arrays are fine);
    fault injectors mutate this map to build malformed payloads.
    """
    schema: Schema = msg.SCHEMA
    wire: dict[str, Any] = {TAG_MSG: schema.name, TAG_VERSION: schema.version}
    for spec in schema.fields:
        try:
            wire[spec.name] = _to_wire_value(spec, getattr(msg, spec.name))
        except (TypeError, ValueError) as exc:
            raise _fail(WRONG_TYPE, spec, str(exc)) from None
    return wire


def pack(wire: Any) -> bytes:
    """msgpack bytes of a wire map (floats stay float64)."""
    return msgpack.packb(wire, use_bin_type=True, use_single_float=False)


def encode(msg: Any) -> bytes:
    """Check and pack a message; raise MessageError rather than send a bad one.

    Checking at the sender matters for safety: an out-of-range MotorCommand
    never leaves the module.
    """
    wire = to_wire(msg)
    check_wire(msg.SCHEMA, wire)
    return pack(wire)


def unpack(data: Any, max_bytes: int = DEFAULT_MAX_BYTES) -> Any:
    """Parse msgpack bytes into primitives, mapping every failure to a reason."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MessageError(WRONG_TYPE, f"payload must be bytes, got {type(data).__name__}")
    if len(data) > max_bytes:
        raise MessageError(OVERSIZED, f"{len(data)} bytes > {max_bytes}")
    try:
        return msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True,
                               **_UNPACK_LIMITS)
    except msgpack.ExtraData:
        raise MessageError(MALFORMED, "trailing bytes after the message") from None
    except ValueError as exc:  # FormatError, StackError, UnicodeDecodeError are ValueErrors
        text = str(exc)
        if "incomplete input" in text:
            raise MessageError(TRUNCATED, "payload ends inside a value") from None
        raise MessageError(MALFORMED, text[:80] or type(exc).__name__) from None
    except Exception as exc:  # anything else msgpack may raise must not escape
        raise MessageError(MALFORMED, f"{type(exc).__name__}: {str(exc)[:60]}") from None


def from_wire(schema: Schema, wire: Any) -> Any:
    """Check an unpacked map and build the message (lists become tuples)."""
    check_wire(schema, wire)
    return schema.build(wire)  # fields are checked: skip the frozen __init__'s setattr calls


def schema_of(cls: type) -> Schema:
    """The wire declaration of a message type (set by :func:`message`)."""
    schema = getattr(cls, "SCHEMA", None)
    if not isinstance(schema, Schema):
        raise TypeError(f"{cls.__name__} is not a message type (no @message)")
    return schema


def decode(data: Any, cls: type, max_bytes: int = DEFAULT_MAX_BYTES) -> Any:
    """Strictly decode bytes into a ``cls`` message or raise MessageError."""
    return from_wire(schema_of(cls), unpack(data, max_bytes))


# -- descriptions ---------------------------------------------------------------
_JSON_TYPES = {FLOAT: "number", INT: "integer", BOOL: "boolean", STR: "string"}


def json_schema(cls: type) -> dict[str, Any]:
    """A JSON Schema of the wire map (for MCAP channels and Foxglove)."""
    schema = schema_of(cls)
    props: dict[str, Any] = {
        TAG_MSG: {"const": schema.name},
        TAG_VERSION: {"const": schema.version},
    }
    for spec in schema.fields:
        props[spec.name] = _json_field(spec)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": schema.name,
        "description": schema.doc,
        "type": "object",
        "properties": props,
        "required": [TAG_MSG, TAG_VERSION] + [s.name for s in schema.fields],
        "additionalProperties": False,
    }


def _json_field(spec: FieldSpec) -> dict[str, Any]:
    if spec.kind in (FLOATS, INTS):
        item = _json_scalar(spec, FLOAT if spec.kind == FLOATS else INT)
        out = {"type": "array", "items": item, "minItems": spec.min_len}
        if spec.max_len is not None:
            out["maxItems"] = spec.max_len
    elif spec.kind == COUNTS:
        out = {"type": "object", "additionalProperties": {"type": "integer", "minimum": 0},
               "maxProperties": spec.max_len}
        if spec.pattern:
            out["propertyNames"] = {"pattern": f"^{spec.pattern}$"}
    else:
        out = _json_scalar(spec, spec.kind)
    if spec.unit:
        out["description"] = f"{spec.doc} [{spec.unit}]".strip()
    elif spec.doc:
        out["description"] = spec.doc
    return out


def _json_scalar(spec: FieldSpec, kind: str) -> dict[str, Any]:
    out: dict[str, Any] = {"type": _JSON_TYPES[kind]}
    if spec.lo is not None:
        out["exclusiveMinimum" if spec.lo_open else "minimum"] = spec.lo
    if spec.hi is not None:
        out["maximum"] = spec.hi
    if kind == STR:
        if spec.choices:
            out["enum"] = list(spec.choices)
        if spec.pattern:
            out["pattern"] = f"^{spec.pattern}$"
        if spec.max_len is not None:
            out["maxLength"] = spec.max_len
    return out


def markdown_table(cls: type) -> str:
    """The field table PROTOCOL.md shows for ``cls`` (a test keeps them in sync)."""
    schema = schema_of(cls)
    rows = [f"`{schema.name}` version {schema.version}", "",
            "| field | kind | unit | range | length | meaning |",
            "|---|---|---|---|---|---|"]
    for s in schema.fields:
        rows.append(f"| {s.name} | {s.kind} | {s.unit} | {s.range_text()} | {s.length_text()} | {s.doc} |")
    return "\n".join(rows)
