"""Messages: bit-exact round trips (property tests) and strict rejection, by reason."""
import math
import struct

import msgpack
import msgspec
import msgspec.inspect as mi
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from transport import rejections as R
from transport.messages import (
    COMMAND_LIMIT, DEFAULT_MAX_BYTES, FLOAT_MAX, MESSAGES, CpgFeedback, EncoderReading, HeadStatus, MessageError,
    ModuleFeedback, MotorCommand, ShapeState, decode, encode, json_schema, pack, replace, to_wire, type_name,
)
from transport.rejections import RejectionCounter

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# -- strategies built from the declarations themselves (msgspec.inspect) ------------------
def _bare(t):
    return t.type if isinstance(t, mi.Metadata) else t


def scalar(t):
    t = _bare(t)
    if isinstance(t, mi.FloatType):
        lo = t.gt if t.gt is not None else t.ge
        lo = -1e12 if lo is None or lo == -FLOAT_MAX else lo
        hi = 1e12 if t.le is None or t.le == FLOAT_MAX else t.le
        return st.floats(lo, hi, allow_nan=False, allow_infinity=False, exclude_min=t.gt is not None,
                         allow_subnormal=True)
    if isinstance(t, mi.IntType):
        return st.integers(t.ge if t.ge is not None else -(2**63), t.le if t.le is not None else 2**64 - 1)
    if isinstance(t, mi.BoolType):
        return st.booleans()
    if isinstance(t, mi.LiteralType):
        return st.sampled_from(t.values)
    if isinstance(t, mi.StrType):
        return st.from_regex(t.pattern, fullmatch=True).filter(lambda x: len(x) <= (t.max_length or 64))
    raise AssertionError(t)


def value(t, size=None):
    t = _bare(t)
    if isinstance(t, mi.VarTupleType):
        n_lo, n_hi = (size, size) if size is not None else (t.min_length or 0, min(t.max_length, 8))
        return st.lists(scalar(t.item_type), min_size=n_lo, max_size=n_hi).map(tuple)
    if isinstance(t, mi.DictType):
        return st.dictionaries(scalar(t.key_type), scalar(t.value_type), max_size=4)
    return scalar(t)


def fields(cls):
    return {f.name: f.type for f in mi.type_info(cls).fields}


@st.composite
def messages(draw, cls):
    sizes = {}
    if cls is ShapeState:
        w = draw(st.integers(1, 6))
        sizes = {n: w for n in ("omega_s", "amplitude", "omega_s_rate", "amplitude_rate")}
        sizes["edges"] = w + 1
    if cls is EncoderReading:
        n = draw(st.integers(1, 20))
        sizes = {"motor_angle": n, "output_angle": n}
    values = {name: draw(value(t, sizes.get(name))) for name, t in fields(cls).items()}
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
    return tuple((name, bits(getattr(msg, name))) for name in msg.__struct_fields__)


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
    msg = ShapeState(robot="sea", sender="h", inc=2**64 - 1, epoch=0, stamp=0.0, seq=0, tick=0, t=-0.0,
                     basis="gaussian", steepness=5e-324, gaussian_width=1e-300, temporal_phase=math.pi,
                     phase_rate=0.1 + 0.2, phase_deviation=-0.0, phase_deviation_rate=1 / 3,
                     offset=0.0, offset_rate=0.0, first_index=-(2**63), edges=(-1e12, 0.1, 0.1),
                     omega_s=(3 * math.pi, 1e-9), amplitude=(math.pi, 0.0), omega_s_rate=(0.0, -0.0),
                     amplitude_rate=(2.5, 1.0))
    assert fingerprint(decode(encode(msg), ShapeState)) == fingerprint(msg)


def test_numpy_values_encode_as_float64():
    np = pytest.importorskip("numpy")
    msg = EncoderReading(robot="sea", inc=np.uint64(7), stamp=np.float64(1.5), seq=np.uint64(3), tick=np.int64(2),
                         t=0.01, n_modules=3, motor_angle=np.array([0.1, -0.2, 1 / 3]),
                         output_angle=np.array([0.0, 0.5, 1e-17], dtype=np.float64))
    back = decode(encode(msg), EncoderReading)
    assert back.motor_angle == (0.1, -0.2, 1 / 3) and back.seq == 3
    assert all(type(v) is float for v in back.output_angle)


# -- rejection -------------------------------------------------------------------
FEEDBACK = ModuleFeedback(robot="sea", inc=11, index=3, stamp=1.0, seq=7, tick=0, t=0.5, output_angle=0.2,
                          motor_angle=0.25, torque=0.4, setpoint=0.21, status="ok", shape_seq=6,
                          shape_epoch=1, loop_rate_hz=200.0)
SHAPE = ShapeState(robot="sea", sender="head-a", inc=12, epoch=1, stamp=2.0, seq=9, tick=0, t=1.0,
                   basis="halfwave", steepness=40.0, gaussian_width=0.5, temporal_phase=1.0, phase_rate=3.0,
                   phase_deviation=0.0, phase_deviation_rate=0.0, offset=0.0, offset_rate=0.0,
                   first_index=-1, edges=(-0.1, 0.2, 0.5), omega_s=(9.4, 9.4), amplitude=(0.78, 0.78),
                   omega_s_rate=(0.0, 0.0), amplitude_rate=(0.0, 0.0))


def mutated(msg, **changes):
    wire = to_wire(msg)
    for k, v in changes.items():
        if v is DELETE:
            del wire[k]
        else:
            wire[k] = v
    return msgpack.packb(wire, use_bin_type=True)


DELETE = object()

CASES = [
    ("wrong_version", FEEDBACK, dict(_msg="ModuleFeedback/2"), R.WRONG_VERSION),
    ("no_tag", FEEDBACK, dict(_msg=DELETE), R.WRONG_MESSAGE),
    ("tag_without_version", FEEDBACK, dict(_msg="ModuleFeedback"), R.WRONG_MESSAGE),
    ("other_message_tag", FEEDBACK, dict(_msg="ShapeState/1"), R.WRONG_MESSAGE),
    ("tag_not_a_string", FEEDBACK, dict(_msg=1), R.WRONG_MESSAGE),
    ("missing_field", FEEDBACK, dict(torque=DELETE), R.MISSING_FIELD),
    ("missing_incarnation", FEEDBACK, dict(inc=DELETE), R.MISSING_FIELD),
    ("extra_field", FEEDBACK, dict(force=1.0), R.UNKNOWN_FIELD),
    ("old_version_field", FEEDBACK, dict(_v=1), R.UNKNOWN_FIELD),
    ("str_for_float", FEEDBACK, dict(torque="1.0"), R.WRONG_TYPE),
    ("bool_for_float", FEEDBACK, dict(torque=True), R.WRONG_TYPE),
    ("float_for_int", FEEDBACK, dict(index=3.0), R.WRONG_TYPE),
    ("bool_for_int", FEEDBACK, dict(index=True), R.WRONG_TYPE),
    ("list_for_str", FEEDBACK, dict(status=["ok"]), R.WRONG_TYPE),
    ("nan", FEEDBACK, dict(torque=float("nan")), R.NOT_FINITE),
    ("inf", FEEDBACK, dict(output_angle=float("inf")), R.NOT_FINITE),
    ("inf_unbounded", FEEDBACK, dict(t=float("inf")), R.NOT_FINITE),
    ("neg_inf_stamp", FEEDBACK, dict(stamp=float("-inf")), R.NOT_FINITE),
    ("torque_out_of_range", FEEDBACK, dict(torque=50.01), R.OUT_OF_RANGE),
    ("index_out_of_range", FEEDBACK, dict(index=256), R.OUT_OF_RANGE),
    ("negative_seq", FEEDBACK, dict(seq=-1), R.OUT_OF_RANGE),
    ("negative_incarnation", FEEDBACK, dict(inc=-1), R.OUT_OF_RANGE),
    ("bad_status", FEEDBACK, dict(status="fine"), R.BAD_CHOICE),
    ("long_status", FEEDBACK, dict(status="x" * 65), R.BAD_CHOICE),
    ("bad_robot_name", FEEDBACK, dict(robot="Sea/1"), R.BAD_CHOICE),
    ("long_robot_name", FEEDBACK, dict(robot="x" * 33), R.WRONG_LENGTH),
    ("nan_in_list", SHAPE, dict(omega_s=[9.4, float("nan")]), R.NOT_FINITE),
    ("str_in_list", SHAPE, dict(amplitude=[0.7, "1"]), R.WRONG_TYPE),
    ("tuple_field_not_list", SHAPE, dict(edges={"a": 1}), R.WRONG_TYPE),
    ("zero_omega", SHAPE, dict(omega_s=[9.4, 0.0]), R.OUT_OF_RANGE),
    ("amplitude_over_pi", SHAPE, dict(amplitude=[0.7, 3.2]), R.OUT_OF_RANGE),
    ("zero_steepness", SHAPE, dict(steepness=0.0), R.OUT_OF_RANGE),
    ("empty_windows", SHAPE, dict(omega_s=[]), R.WRONG_LENGTH),
    ("too_many_windows", SHAPE, dict(amplitude=[0.1] * 257), R.WRONG_LENGTH),
    ("window_lengths_differ", SHAPE, dict(amplitude=[0.1, 0.1, 0.1]), R.INCONSISTENT),
    ("edges_not_w_plus_1", SHAPE, dict(edges=[0.0, 0.5]), R.INCONSISTENT),
    ("edges_unsorted", SHAPE, dict(edges=[0.0, 0.6, 0.5]), R.INCONSISTENT),
    ("bad_basis", SHAPE, dict(basis="sine"), R.BAD_CHOICE),
    ("cpg_is_no_shape_basis", SHAPE, dict(basis="cpg"), R.BAD_CHOICE),
    ("epoch_past_uint64", SHAPE, dict(epoch=2**64 - 1), None),
]


@pytest.mark.parametrize("name,msg,changes,reason", CASES, ids=[c[0] for c in CASES])
def test_rejected_with_reason(name, msg, changes, reason):
    if reason is None:  # the edge of a range is valid
        decode(mutated(msg, **changes), type(msg))
        return
    with pytest.raises(MessageError) as err:
        decode(mutated(msg, **changes), type(msg))
    assert err.value.reason == reason, str(err.value)


def test_an_int_for_a_float_decodes_to_the_equal_float():
    back = decode(mutated(FEEDBACK, torque=1, t=-3), ModuleFeedback)
    assert type(back.torque) is float and back.torque == 1.0 and back.t == -3.0
    assert decode(mutated(SHAPE, amplitude=[0.7, 1]), ShapeState).amplitude == (0.7, 1.0)


def test_the_unmutated_bases_are_valid():
    assert decode(encode(FEEDBACK), ModuleFeedback) == FEEDBACK
    assert decode(encode(SHAPE), ShapeState) == SHAPE


RAW_CASES = [
    ("garbage", b"\xc1\xc1\xc1\xc1", R.MALFORMED),
    ("reserved_byte_inside", b"\x82\xa1a\xc1\xa1b\x00", R.MALFORMED),
    ("ext_type", msgpack.packb(msgpack.ExtType(1, b"x")), R.MALFORMED),
    ("trailing_bytes", encode(FEEDBACK) + b"\x00", R.MALFORMED),
    ("bad_utf8", b"\x81\xa4_msg\xa2\xff\xfe", R.MALFORMED),
    ("bin_type", msgpack.packb({"_msg": b"ModuleFeedback/1"}, use_bin_type=True), R.MALFORMED),
    ("deep_nesting", b"\x91" * 5000 + b"\x00", R.NOT_A_MAP),
    ("truncated", encode(FEEDBACK)[:-3], R.TRUNCATED),
    ("truncated_half", encode(SHAPE)[: len(encode(SHAPE)) // 2], R.TRUNCATED),
    ("empty", b"", R.TRUNCATED),
    ("not_a_map", msgpack.packb([1.0, 2.0]), R.NOT_A_MAP),
    ("int_map_key", msgpack.packb({1: 2}), R.MALFORMED),
    ("oversized", b"\x00" * (DEFAULT_MAX_BYTES + 1), R.OVERSIZED),
    ("not_bytes", "a string", R.WRONG_TYPE),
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
            assert exc.reason in R.REASONS


ANY_VALUE = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**64), 2**64) | st.floats() | st.text(max_size=40)
    | st.sampled_from(["ok", "halfwave", "sea", "position", float("nan"), -0.0, 5e-324, 2**64 - 1]),
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
    max_leaves=12,
)


@FAST
@given(st.sampled_from(MESSAGES), st.data(), ANY_VALUE)
def test_any_field_replaced_by_any_value_is_refused_with_a_reason_or_valid(cls, data, x):
    """The fuzz: msgspec's refusal always maps to one reason; what passes is valid by the declaration."""
    valid = {ModuleFeedback: FEEDBACK, ShapeState: SHAPE}.get(cls) or data.draw(messages(cls))
    wire = to_wire(valid)
    name = data.draw(st.sampled_from(sorted(wire)))
    wire[name] = x
    try:
        payload = msgpack.packb(wire, use_bin_type=True)
    except (OverflowError, ValueError, TypeError):
        return
    try:
        back = decode(payload, cls)
    except MessageError as exc:
        assert exc.reason in R.REASONS
        return
    assert decode(encode(back), cls) == back  # accepted means it re-encodes and re-checks


@FAST
@given(messages(ShapeState), st.data())
def test_every_truncation_is_rejected(msg, data):
    payload = encode(msg)
    cut = data.draw(st.integers(0, len(payload) - 1))
    with pytest.raises(MessageError) as err:
        decode(payload[:cut], ShapeState)
    assert err.value.reason in (R.TRUNCATED, R.NOT_A_MAP, R.WRONG_MESSAGE)


def test_encoder_refuses_unsafe_motor_command():
    ok = MotorCommand(robot="sea", inc=1, index=0, stamp=0.0, seq=0, tick=0, t=0.0, motor_angle=COMMAND_LIMIT,
                      mode="position")
    assert COMMAND_LIMIT == 1.57  # the joint limit itself: the module clamps, the schema refuses beyond
    encode(ok)
    encode(replace(ok, motor_angle=-1.57))
    for bad in (COMMAND_LIMIT + 1e-9, -COMMAND_LIMIT - 1e-9, 1.6, float("nan"), 3.0):
        with pytest.raises(MessageError):
            encode(replace(ok, motor_angle=bad))
    with pytest.raises(MessageError, match="out_of_range"):
        decode(mutated(ok, motor_angle=1.58), MotorCommand)


def test_inconsistent_messages_cannot_be_built_or_decoded():
    with pytest.raises(MessageError, match="inconsistent"):
        EncoderReading(robot="sea", inc=1, stamp=0.0, seq=0, tick=0, t=0.0, n_modules=3,
                       motor_angle=(0.0, 0.0), output_angle=(0.0, 0.0))
    with pytest.raises(MessageError, match="inconsistent"):
        HeadStatus(robot="sea", sender="h", inc=1, epoch=0, active=True, stamp=0.0, seq=0, t=0.0,
                   alive=(3, 1), degraded=False, n_windows=1, rejected={})
    with pytest.raises(MessageError):
        encode(HeadStatus(robot="sea", sender="h", inc=1, epoch=0, active=True, stamp=0.0, seq=0, t=0.0,
                          alive=(), degraded=False, n_windows=1, rejected={"Bad Key": 1}))
    reading = EncoderReading(robot="sea", inc=1, stamp=0.0, seq=0, tick=0, t=0.0, n_modules=2,
                             motor_angle=(0.0, 0.0), output_angle=(0.0, 0.0))
    with pytest.raises(MessageError) as err:
        decode(mutated(reading, n_modules=3), EncoderReading)
    assert err.value.reason == R.INCONSISTENT


def test_strict_map_values_in_counts():
    status = HeadStatus(robot="sea", sender="h", inc=1, epoch=2, active=True, stamp=0.0, seq=0, t=0.0,
                        alive=(0, 1), degraded=True, n_windows=3, rejected={"oversized": 2, "overflow": 1})
    assert decode(encode(status), HeadStatus) == status
    for bad, reason in [({"oversized": -1}, R.OUT_OF_RANGE), ({"oversized": 1.0}, R.WRONG_TYPE),
                        ({"bogus": 1}, R.BAD_CHOICE), ([1], R.WRONG_TYPE)]:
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
    counter.reject("k2", R.OVERSIZED, 0.3)
    assert logged == [True, False, False, True]
    assert counter.counts[("k1", R.MALFORMED)] == 3
    assert counter.counts[("k1", R.TRUNCATED)] == 1
    assert counter.by_reason() == {R.MALFORMED: 3, R.TRUNCATED: 1, R.OVERSIZED: 1}
    assert counter.by_key() == {"k1": 4, "k2": 1} and counter.total() == 5
    lines = [r.getMessage() for r in caplog.records if r.name == "transport.rejected"]
    assert len(lines) == 3 and "malformed=2" in lines[1] and "truncated=1" in lines[1]


def test_every_message_is_a_frozen_strict_tagged_struct_with_a_header_and_json_schema():
    names = set()
    for cls in MESSAGES:
        assert issubclass(cls, msgspec.Struct)
        info = mi.type_info(cls)
        assert info.forbid_unknown_fields and cls.__struct_config__.frozen
        assert info.tag == f"{type_name(cls)}/1" and info.tag_field == "_msg"
        assert {"robot", "inc", "stamp", "seq"} <= set(cls.__struct_fields__)
        names.add(type_name(cls))
        js = json_schema(cls)
        assert set(js["required"]) == set(cls.__struct_fields__) | {"_msg"}
        assert js["properties"]["_msg"] == {"enum": [info.tag]} and js["additionalProperties"] is False
        with pytest.raises(AttributeError):
            setattr(next(iter([FEEDBACK, SHAPE])), "seq", 1)
    assert len(names) == len(MESSAGES)


def test_cpg_feedback_is_its_own_message():
    fb = CpgFeedback(robot="sea", sender="h", inc=3, epoch=1, stamp=0.5, seq=1, tick=0, t=0.5, cpg_offset=1.0,
                     cpg_offset_rate=0.0, mean_signed_torque=-0.2)
    assert decode(encode(fb), CpgFeedback) == fb
    with pytest.raises(MessageError) as err:
        decode(encode(fb), ShapeState)
    assert err.value.reason == R.WRONG_MESSAGE


def test_shape_state_field_names_match_the_brief():
    expected = {"robot", "epoch", "t", "basis", "steepness", "gaussian_width", "temporal_phase",
                "phase_rate", "phase_deviation", "phase_deviation_rate", "offset", "first_index", "edges",
                "omega_s", "amplitude", "omega_s_rate", "amplitude_rate", "stamp", "seq", "inc"}
    assert expected <= set(ShapeState.__struct_fields__)


def test_encoder_does_not_coerce_text_or_bools_into_numbers():
    for field, bad in [("torque", "0.4"), ("torque", True), ("index", 3.0), ("index", "3"), ("status", 1)]:
        with pytest.raises(MessageError) as err:
            encode(replace(FEEDBACK, **{field: bad}))
        assert err.value.reason == R.WRONG_TYPE, (field, bad)
    with pytest.raises(MessageError):
        encode(replace(SHAPE, amplitude="ab"))
    with pytest.raises(MessageError) as err:
        encode(replace(FEEDBACK, seq=2**64))
    assert err.value.reason == R.OUT_OF_RANGE


def test_pack_and_unpack_round_trip_the_wire_map():
    assert msgspec.msgpack.decode(pack(to_wire(SHAPE))) == to_wire(SHAPE)
