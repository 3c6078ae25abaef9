"""Messages: bit-exact round trips (property tests) and strict rejection, by reason."""
import math
import struct

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from transport import schema
from transport.messages import (
    COMMAND_LIMIT, MESSAGES, EncoderReading, HeadStatus, ModuleFeedback, MotorCommand, ShapeState,
)
from transport.rejections import RejectionCounter
from transport.schema import MessageError, decode, encode, pack, to_wire

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# -- strategies built from the declarations themselves ------------------------
def scalar(spec, kind):
    if kind in (schema.FLOAT, schema.FLOATS):
        lo = -1e12 if spec.lo is None else spec.lo
        hi = 1e12 if spec.hi is None else spec.hi
        return st.floats(lo, hi, allow_nan=False, allow_infinity=False,
                         exclude_min=spec.lo_open, allow_subnormal=True)
    return st.integers(int(spec.lo), int(spec.hi))


def value(spec, size=None):
    k = spec.kind
    if k in (schema.FLOAT, schema.INT):
        return scalar(spec, k)
    if k == schema.BOOL:
        return st.booleans()
    if k == schema.STR:
        if spec.choices:
            return st.sampled_from(spec.choices)
        return st.from_regex(spec.pattern, fullmatch=True)
    if k in (schema.FLOATS, schema.INTS):
        n_lo, n_hi = (size, size) if size is not None else (spec.min_len, min(spec.max_len, 8))
        return st.lists(scalar(spec, k), min_size=n_lo, max_size=n_hi).map(tuple)
    if k == schema.COUNTS:
        return st.dictionaries(st.from_regex(spec.pattern, fullmatch=True),
                               st.integers(0, 2**64 - 1), max_size=4)
    raise AssertionError(k)


@st.composite
def messages(draw, cls):
    specs = {s.name: s for s in cls.SCHEMA.fields}
    sizes = {}
    if cls is ShapeState:
        w = draw(st.integers(1, 6))
        sizes = {n: w for n in ("omega_s", "amplitude", "omega_s_rate", "amplitude_rate")}
        sizes["edges"] = w + 1
    if cls is EncoderReading:
        n = draw(st.integers(1, 20))
        sizes = {"motor_angle": n, "output_angle": n}
    values = {name: draw(value(s, sizes.get(name))) for name, s in specs.items()}
    if cls is ShapeState:
        values["edges"] = tuple(sorted(values["edges"]))
    if cls is EncoderReading:
        values["n_modules"] = len(values["motor_angle"])
    if cls is HeadStatus:
        values["alive"] = tuple(sorted(set(values["alive"])))
    return cls(**values)


def bits(x):
    """A float-exact fingerprint: 0.0 and -0.0 differ, as do any two distinct doubles."""
    if isinstance(x, float):
        return ("f", struct.pack("<d", x))
    if isinstance(x, (tuple, list)):
        return tuple(bits(v) for v in x)
    if isinstance(x, dict):
        return tuple(sorted((k, bits(v)) for k, v in x.items()))
    return (type(x).__name__, x)


def fingerprint(msg):
    return tuple((s.name, bits(getattr(msg, s.name))) for s in msg.SCHEMA.fields)


@pytest.mark.parametrize("cls", MESSAGES, ids=lambda c: c.__name__)
def test_round_trip_is_bit_exact(cls):
    @FAST
    @given(messages(cls))
    def check(msg):
        back = decode(encode(msg), cls)
        assert type(back) is cls
        assert fingerprint(back) == fingerprint(msg)

    check()


def test_round_trip_keeps_negative_zero_and_tiny_values():
    msg = ShapeState(robot="sea", sender="h", epoch=0, stamp=0.0, seq=0, tick=0, t=-0.0, basis="cpg",
                     steepness=5e-324, gaussian_width=1e-300, temporal_phase=math.pi,
                     phase_rate=0.1 + 0.2, phase_deviation=-0.0, phase_deviation_rate=1 / 3,
                     offset=0.0, offset_rate=0.0, first_index=-(2**63), edges=(-1e12, 0.1, 0.1),
                     omega_s=(3 * math.pi, 1e-9), amplitude=(math.pi, 0.0), omega_s_rate=(0.0, -0.0),
                     amplitude_rate=(2.5, 1.0), cpg_offset=0.0, cpg_offset_rate=0.0,
                     mean_signed_torque=-50.0)
    assert fingerprint(decode(encode(msg), ShapeState)) == fingerprint(msg)


def test_numpy_values_encode_as_float64():
    np = pytest.importorskip("numpy")
    msg = EncoderReading(robot="sea", stamp=np.float64(1.5), seq=np.uint64(3), tick=np.int64(2), t=0.01,
                         n_modules=3, motor_angle=np.array([0.1, -0.2, 1 / 3]),
                         output_angle=np.array([0.0, 0.5, 1e-17], dtype=np.float64))
    back = decode(encode(msg), EncoderReading)
    assert back.motor_angle == (0.1, -0.2, 1 / 3) and back.seq == 3
    assert all(type(v) is float for v in back.output_angle)


# -- rejection -------------------------------------------------------------------
FEEDBACK = ModuleFeedback(robot="sea", index=3, stamp=1.0, seq=7, tick=0, t=0.5, output_angle=0.2,
                          motor_angle=0.25, torque=0.4, setpoint=0.21, status="ok", shape_seq=6,
                          shape_epoch=1, loop_rate_hz=200.0)
SHAPE = ShapeState(robot="sea", sender="head-a", epoch=1, stamp=2.0, seq=9, tick=0, t=1.0, basis="halfwave",
                   steepness=40.0, gaussian_width=0.5, temporal_phase=1.0, phase_rate=3.0,
                   phase_deviation=0.0, phase_deviation_rate=0.0, offset=0.0, offset_rate=0.0,
                   first_index=-1, edges=(-0.1, 0.2, 0.5), omega_s=(9.4, 9.4), amplitude=(0.78, 0.78),
                   omega_s_rate=(0.0, 0.0), amplitude_rate=(0.0, 0.0), cpg_offset=0.0,
                   cpg_offset_rate=0.0, mean_signed_torque=0.0)


def mutated(msg, **changes):
    wire = to_wire(msg)
    for k, v in changes.items():
        if v is DELETE:
            del wire[k]
        else:
            wire[k] = v
    return pack(wire)


DELETE = object()

CASES = [
    ("wrong_version", FEEDBACK, dict(_v=2), schema.WRONG_VERSION),
    ("version_as_float", FEEDBACK, dict(_v=1.0), schema.WRONG_VERSION),
    ("no_version", FEEDBACK, dict(_v=DELETE), schema.WRONG_VERSION),
    ("other_message_tag", FEEDBACK, dict(_msg="ShapeState"), schema.WRONG_MESSAGE),
    ("missing_field", FEEDBACK, dict(torque=DELETE), schema.MISSING_FIELD),
    ("extra_field", FEEDBACK, dict(force=1.0), schema.UNKNOWN_FIELD),
    ("int_for_float", FEEDBACK, dict(torque=1), schema.WRONG_TYPE),
    ("str_for_float", FEEDBACK, dict(torque="1.0"), schema.WRONG_TYPE),
    ("float_for_int", FEEDBACK, dict(index=3.0), schema.WRONG_TYPE),
    ("bool_for_int", FEEDBACK, dict(index=True), schema.WRONG_TYPE),
    ("list_for_str", FEEDBACK, dict(status=["ok"]), schema.WRONG_TYPE),
    ("nan", FEEDBACK, dict(torque=float("nan")), schema.NOT_FINITE),
    ("inf", FEEDBACK, dict(output_angle=float("inf")), schema.NOT_FINITE),
    ("neg_inf_stamp", FEEDBACK, dict(stamp=float("-inf")), schema.NOT_FINITE),
    ("torque_out_of_range", FEEDBACK, dict(torque=50.01), schema.OUT_OF_RANGE),
    ("index_out_of_range", FEEDBACK, dict(index=256), schema.OUT_OF_RANGE),
    ("negative_seq", FEEDBACK, dict(seq=-1), schema.OUT_OF_RANGE),
    ("bad_status", FEEDBACK, dict(status="fine"), schema.BAD_CHOICE),
    ("bad_robot_name", FEEDBACK, dict(robot="Sea/1"), schema.BAD_CHOICE),
    ("long_string", FEEDBACK, dict(status="x" * 65), schema.WRONG_LENGTH),
    ("nan_in_list", SHAPE, dict(omega_s=[9.4, float("nan")]), schema.NOT_FINITE),
    ("int_in_list", SHAPE, dict(amplitude=[0.7, 1]), schema.WRONG_TYPE),
    ("tuple_field_not_list", SHAPE, dict(edges={"a": 1}), schema.WRONG_TYPE),
    ("zero_omega", SHAPE, dict(omega_s=[9.4, 0.0]), schema.OUT_OF_RANGE),
    ("amplitude_over_pi", SHAPE, dict(amplitude=[0.7, 3.2]), schema.OUT_OF_RANGE),
    ("zero_steepness", SHAPE, dict(steepness=0.0), schema.OUT_OF_RANGE),
    ("empty_windows", SHAPE, dict(omega_s=[]), schema.WRONG_LENGTH),
    ("too_many_windows", SHAPE, dict(amplitude=[0.1] * 257), schema.WRONG_LENGTH),
    ("window_lengths_differ", SHAPE, dict(amplitude=[0.1, 0.1, 0.1]), schema.INCONSISTENT),
    ("edges_not_w_plus_1", SHAPE, dict(edges=[0.0, 0.5]), schema.INCONSISTENT),
    ("edges_unsorted", SHAPE, dict(edges=[0.0, 0.6, 0.5]), schema.INCONSISTENT),
    ("bad_basis", SHAPE, dict(basis="sine"), schema.BAD_CHOICE),
]


@pytest.mark.parametrize("name,msg,changes,reason", CASES, ids=[c[0] for c in CASES])
def test_rejected_with_reason(name, msg, changes, reason):
    with pytest.raises(MessageError) as err:
        decode(mutated(msg, **changes), type(msg))
    assert err.value.reason == reason, str(err.value)


def test_the_unmutated_bases_are_valid():
    assert decode(encode(FEEDBACK), ModuleFeedback) == FEEDBACK
    assert decode(encode(SHAPE), ShapeState) == SHAPE


RAW_CASES = [
    ("garbage", b"\xc1\xc1\xc1\xc1", schema.MALFORMED),
    ("reserved_byte_inside", b"\x82\xa1a\xc1\xa1b\x00", schema.MALFORMED),
    ("ext_type", msgpack.packb(msgpack.ExtType(1, b"x")), schema.MALFORMED),
    ("trailing_bytes", encode(FEEDBACK) + b"\x00", schema.MALFORMED),
    ("bad_utf8", b"\x81\xa4_msg\xa2\xff\xfe", schema.MALFORMED),
    ("bin_type", msgpack.packb({"_msg": b"ModuleFeedback"}, use_bin_type=True), schema.MALFORMED),
    ("deep_nesting", b"\x91" * 5000 + b"\x00", schema.MALFORMED),
    ("truncated", encode(FEEDBACK)[:-3], schema.TRUNCATED),
    ("truncated_half", encode(SHAPE)[: len(encode(SHAPE)) // 2], schema.TRUNCATED),
    ("empty", b"", schema.TRUNCATED),
    ("not_a_map", msgpack.packb([1.0, 2.0]), schema.NOT_A_MAP),
    ("int_map_key", msgpack.packb({1: 2}), schema.MALFORMED),
    ("oversized", b"\x00" * (schema.DEFAULT_MAX_BYTES + 1), schema.OVERSIZED),
    ("not_bytes", "a string", schema.WRONG_TYPE),
]


@pytest.mark.parametrize("name,data,reason", RAW_CASES, ids=[c[0] for c in RAW_CASES])
def test_raw_payload_rejected_with_reason(name, data, reason):
    with pytest.raises(MessageError) as err:
        decode(data, ModuleFeedback)
    assert err.value.reason == reason, str(err.value)


def test_oversize_limit_is_configurable():
    data = encode(SHAPE)
    assert decode(data, ShapeState, max_bytes=len(data)) == SHAPE
    with pytest.raises(MessageError, match="oversized"):
        decode(data, ShapeState, max_bytes=len(data) - 1)


@FAST
@given(st.binary(max_size=300))
def test_arbitrary_bytes_never_escape_as_other_exceptions(data):
    for cls in MESSAGES:
        try:
            decode(data, cls)
        except MessageError as exc:
            assert exc.reason in schema.REASONS


@FAST
@given(messages(ShapeState), st.data())
def test_every_truncation_is_rejected(msg, data):
    payload = encode(msg)
    cut = data.draw(st.integers(0, len(payload) - 1))
    with pytest.raises(MessageError) as err:
        decode(payload[:cut], ShapeState)
    assert err.value.reason in (schema.TRUNCATED, schema.NOT_A_MAP, schema.WRONG_MESSAGE)


def test_encoder_refuses_unsafe_motor_command():
    ok = MotorCommand(robot="sea", index=0, stamp=0.0, seq=0, tick=0, t=0.0, motor_angle=COMMAND_LIMIT,
                      mode="position")
    encode(ok)
    for bad in (COMMAND_LIMIT + 1e-9, -COMMAND_LIMIT - 1e-9, float("nan"), 3.0):
        with pytest.raises(MessageError):
            encode(MotorCommand(**{**ok.__dict__, "motor_angle": bad}))
    with pytest.raises(MessageError, match="out_of_range"):
        decode(mutated(ok, motor_angle=1.7), MotorCommand)


def test_encoder_refuses_inconsistent_messages():
    with pytest.raises(MessageError, match="inconsistent"):
        encode(EncoderReading(robot="sea", stamp=0.0, seq=0, tick=0, t=0.0, n_modules=3,
                              motor_angle=(0.0, 0.0), output_angle=(0.0, 0.0)))
    with pytest.raises(MessageError, match="inconsistent"):
        encode(HeadStatus(robot="sea", sender="h", epoch=0, active=True, stamp=0.0, seq=0, t=0.0,
                          alive=(3, 1), degraded=False, n_windows=1, rejected={}))
    with pytest.raises(MessageError):
        encode(HeadStatus(robot="sea", sender="h", epoch=0, active=True, stamp=0.0, seq=0, t=0.0,
                          alive=(), degraded=False, n_windows=1, rejected={"Bad Key": 1}))


def test_strict_map_values_in_counts():
    status = HeadStatus(robot="sea", sender="h", epoch=2, active=True, stamp=0.0, seq=0, t=0.0,
                        alive=(0, 1), degraded=True, n_windows=3, rejected={"oversized": 2})
    assert decode(encode(status), HeadStatus) == status
    for bad, reason in [({"oversized": -1}, schema.OUT_OF_RANGE), ({"oversized": 1.0}, schema.WRONG_TYPE),
                        ({f"r{i}": 1 for i in range(65)}, schema.WRONG_LENGTH), ([1], schema.WRONG_TYPE)]:
        with pytest.raises(MessageError) as err:
            decode(mutated(status, rejected=bad), HeadStatus)
        assert err.value.reason == reason


def test_rejection_counter_counts_by_key_and_reason_and_rate_limits_logs(caplog):
    counter = RejectionCounter(log_interval=1.0)
    logged = []
    for i, (data, t) in enumerate([(b"\xc1", 0.0), (b"", 0.1), (b"\xc1", 0.2), (b"\xc1", 1.5)]):
        try:
            decode(data, ModuleFeedback)
        except MessageError as exc:
            logged.append(counter.reject("k1", exc.reason, t, exc.detail))
    counter.reject("k2", schema.OVERSIZED, 0.3)
    assert logged == [True, False, False, True]
    assert counter.counts[("k1", schema.MALFORMED)] == 3
    assert counter.counts[("k1", schema.TRUNCATED)] == 1
    assert counter.by_reason() == {schema.MALFORMED: 3, schema.TRUNCATED: 1, schema.OVERSIZED: 1}
    assert counter.by_key() == {"k1": 4, "k2": 1} and counter.total() == 5
    lines = [r.getMessage() for r in caplog.records if r.name == "transport.rejected"]
    assert len(lines) == 3 and "malformed=2" in lines[1] and "truncated=1" in lines[1]


def test_declaration_rules():
    from dataclasses import dataclass

    with pytest.raises(TypeError, match="stamp and seq"):
        @schema.message("NoStamp", 1)
        @dataclass(frozen=True)
        class NoStamp:
            x: float = schema.f_float("m")

    with pytest.raises(TypeError, match="frozen"):
        @schema.message("Loose", 1)
        @dataclass
        class Loose:
            stamp: float = schema.f_float("s")
            seq: int = schema.f_uint64()


def test_every_message_has_version_stamp_seq_and_json_schema():
    names = set()
    for cls in MESSAGES:
        sch = cls.SCHEMA
        assert cls.VERSION == sch.version >= 1
        assert {"stamp", "seq", "robot"} <= sch.field_names
        names.add(sch.name)
        js = schema.json_schema(cls)
        assert set(js["required"]) == sch.field_names | {"_msg", "_v"}
    assert len(names) == len(MESSAGES)


def test_shape_state_field_names_match_the_brief():
    expected = {"robot", "epoch", "t", "basis", "steepness", "gaussian_width", "temporal_phase",
                "phase_rate", "phase_deviation", "phase_deviation_rate", "offset", "first_index", "edges",
                "omega_s", "amplitude", "omega_s_rate", "amplitude_rate", "cpg_offset", "cpg_offset_rate",
                "mean_signed_torque", "stamp", "seq"}
    assert expected <= ShapeState.SCHEMA.field_names


ANY_VALUE = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**64), 2**64) | st.floats() | st.text(max_size=40)
    | st.sampled_from(["ok", "halfwave", "sea", "position", float("nan"), -0.0, 5e-324, 2**64 - 1]),
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
    max_leaves=12,
)
ALL_SPECS = [spec for cls in MESSAGES for spec in cls.SCHEMA.fields]


@FAST
@given(st.sampled_from(ALL_SPECS), ANY_VALUE)
def test_fast_path_never_accepts_what_the_full_check_rejects(spec, x):
    fast_ok = dict((n, f) for n, _, f in spec_owner(spec).SCHEMA.checkers)[spec.name]
    if fast_ok(x):
        schema.check_value(spec, x)  # must not raise


VALID = {ModuleFeedback: FEEDBACK, ShapeState: SHAPE}


@FAST
@given(st.sampled_from(sorted(VALID, key=lambda c: c.__name__)), st.data(), ANY_VALUE)
def test_the_compiled_check_of_a_whole_message_agrees_with_the_field_checks(cls, data, x):
    wire = to_wire(VALID[cls])
    assert cls.SCHEMA.fast(wire)  # a valid message takes the fast path
    name = data.draw(st.sampled_from(sorted(cls.SCHEMA.field_names)))
    wire[name] = x
    spec = next(s for s in cls.SCHEMA.fields if s.name == name)
    try:
        schema.check_value(spec, x)
        accepted = True
    except MessageError:
        accepted = False
    assert cls.SCHEMA.fast(wire) <= accepted  # never passes what a field's full check rejects
    built = cls.SCHEMA.build(to_wire(VALID[cls]))
    assert type(built) is cls and built == VALID[cls]


def spec_owner(spec):
    return next(cls for cls in MESSAGES if spec in cls.SCHEMA.fields)


def test_encoder_does_not_coerce_text_or_bools_into_numbers():
    for field, bad in [("torque", "0.4"), ("torque", True), ("index", 3.0), ("index", "3"), ("status", 1)]:
        with pytest.raises(MessageError) as err:
            encode(ModuleFeedback(**{**FEEDBACK.__dict__, field: bad}))
        assert err.value.reason == schema.WRONG_TYPE, (field, bad)
    with pytest.raises(MessageError):
        encode(ShapeState(**{**SHAPE.__dict__, "amplitude": "ab"}))
