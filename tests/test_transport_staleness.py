"""Pure time logic driven by a hand-advanced clock: staleness, sequence gate, presence table, Decoder."""
import math

import pytest

from transport import keys, schema
from transport.liveliness import alive_ids, alive_modules, apply_event
from transport.messages import ModuleFeedback, ShapeState
from transport.schema import encode, pack, to_wire
from transport.session import Decoder, RawSample
from transport.staleness import SequenceGate, Staleness


def test_no_data_is_stale_with_infinite_age():
    s = Staleness(timeout=0.1)
    assert s.is_stale(0.0) and s.age(5.0) == math.inf


# Times are multiples of 1/64 s so that the float arithmetic is exact.
def test_goes_stale_exactly_past_the_deadline():
    s = Staleness(timeout=0.125).seen(1.0)
    assert s.age(1.0625) == 0.0625
    assert s.is_fresh(1.125) and s.is_stale(1.125 + 2**-20)
    assert s.age(0.5) == 0.0  # a clock read before the data: never negative


def test_recovery_needs_continuous_fresh_data():
    s = Staleness(timeout=0.125, recover_after=0.25).seen(0.0)
    assert s.is_stale(0.0)  # first data: still recovering
    for t in (0.0625, 0.125, 0.1875):
        s = s.seen(t)
        assert s.is_stale(t)
    s = s.seen(0.25)
    assert s.is_fresh(0.25)
    s = s.seen(0.5)  # a gap longer than the timeout restarts recovery
    assert s.fresh_since == 0.5 and s.is_stale(0.5)
    for t in (0.5625, 0.625, 0.6875):
        s = s.seen(t)
        assert s.is_stale(t)
    assert s.seen(0.75).is_fresh(0.75)
    assert s.is_stale(0.6875 + 0.125 + 2**-20)  # and stale again once data stops


def test_staleness_is_immutable_and_validated():
    s = Staleness(timeout=1.0)
    s.seen(3.0)
    assert s.last_seen is None
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            Staleness(timeout=bad)


def test_sequence_gate_drops_replays_and_forgets_after_silence():
    g = SequenceGate(reset_after=0.5)
    assert g.accepts(10, 0.0)
    g = g.accept(10, 0.0)
    assert not g.accepts(10, 0.1) and not g.accepts(3, 0.1) and g.accepts(11, 0.1)
    assert g.accepts(0, 0.6)  # restarted sender, after silence
    assert g.reset().accepts(0, 0.1)


def test_presence_table():
    t = apply_event({}, "module", "3", True, 1.0)
    t = apply_event(t, "module", "1", True, 1.5)
    t = apply_event(t, "head", "a", True, 1.6)
    t2 = apply_event(t, "module", "3", True, 2.0)  # repeat keeps the first time
    assert t2[("module", "3")].since == 1.0
    assert alive_modules(t2) == (1, 3) and alive_ids(t2, "head") == {"a"}
    t3 = apply_event(t2, "module", "3", False, 2.5)
    assert alive_modules(t3) == (1,) and t3[("module", "3")].since == 2.5
    assert alive_modules(t2) == (1, 3)  # inputs untouched


def fb(index=3, seq=1, robot="sea"):
    return ModuleFeedback(robot=robot, index=index, stamp=1.0, seq=seq, tick=0, t=0.5, output_angle=0.2,
                          motor_angle=0.25, torque=0.4, setpoint=0.21, status="ok", shape_seq=6,
                          shape_epoch=1, loop_rate_hz=200.0)


KEY3 = keys.module_feedback("sea", 3)


def test_decoder_accepts_valid_and_counts_each_reason():
    d = Decoder("sea", ModuleFeedback)
    assert d.decode(RawSample(KEY3, encode(fb())), 0.0) == fb()
    cases = [
        (RawSample(KEY3, encode(fb(seq=1))), schema.REPLAYED),
        (RawSample(KEY3, encode(fb(index=4, seq=2))), schema.KEY_MISMATCH),
        (RawSample(KEY3, encode(fb(robot="other", seq=3))), schema.WRONG_ROBOT),
        (RawSample(keys.module_feedback("other", 3), encode(fb(robot="other"))), schema.WRONG_ROBOT),
        (RawSample(keys.module_command("sea", 3), encode(fb())), schema.KEY_MISMATCH),
        (RawSample("snake/sea/module/x/feedback", encode(fb())), schema.KEY_MISMATCH),
        (RawSample(KEY3, b"", oversize=10**6), schema.OVERSIZED),
        (RawSample(KEY3, pack({**to_wire(fb(seq=9)), "_v": 99})), schema.WRONG_VERSION),
        (RawSample(KEY3, encode(fb())[:5]), schema.TRUNCATED),
    ]
    for raw, reason in cases:
        before = d.counter.counts[(raw.key, reason)]
        assert d.decode(raw, 0.1) is None, reason
        assert d.counter.counts[(raw.key, reason)] == before + 1, reason
    assert d.decode(RawSample(KEY3, encode(fb(seq=2))), 0.2) == fb(seq=2)


def test_decoder_by_key_type_and_restart():
    d = Decoder("sea")  # any message type, chosen from the key
    assert d.decode(RawSample(KEY3, encode(fb(seq=5))), 0.0).seq == 5
    assert d.decode(RawSample(keys.head_shape("sea"), encode(fb())), 0.0) is None
    assert d.counter.counts[(keys.head_shape("sea"), schema.WRONG_MESSAGE)] == 1
    assert d.decode(RawSample(KEY3, encode(fb(seq=0))), 0.1) is None  # replay while alive
    d.forget(KEY3)  # its liveliness token came back: a restarted process
    assert d.decode(RawSample(KEY3, encode(fb(seq=0))), 0.2) is not None
    assert d.decode(RawSample(KEY3, encode(fb(seq=0))), 1.0) is not None  # silent > 0.5 s


def shape(epoch, seq, sender="h1"):
    return ShapeState(robot="sea", sender=sender, epoch=epoch, stamp=0.0, seq=seq, tick=0, t=0.0,
                      basis="joint", steepness=40.0, gaussian_width=0.5, temporal_phase=0.0, phase_rate=0.0,
                      phase_deviation=0.0, phase_deviation_rate=0.0, offset=0.0, offset_rate=0.0,
                      first_index=0, edges=(0.0, 1.0), omega_s=(9.4,), amplitude=(0.7,), omega_s_rate=(0.0,),
                      amplitude_rate=(0.0,), cpg_offset=0.0, cpg_offset_rate=0.0, mean_signed_torque=0.0)


def test_decoder_gates_per_head_and_epoch():
    d = Decoder("sea", ShapeState)
    key = keys.head_shape("sea")
    assert d.decode(RawSample(key, encode(shape(1, 100))), 0.0) is not None
    assert d.decode(RawSample(key, encode(shape(2, 0, "h2"))), 0.01) is not None  # new head starts at 0
    assert d.decode(RawSample(key, encode(shape(1, 101))), 0.02) is not None  # old head still counted apart
    assert d.decode(RawSample(key, encode(shape(1, 50))), 0.03) is None
