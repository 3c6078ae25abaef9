"""Pure time logic driven by a hand-advanced clock: staleness, sequence gate, presence table, Decoder."""
import math

import pytest

from transport import keys, rejections as schema
from transport.liveliness import alive_ids, alive_modules, apply_event
from transport.messages import ModuleFeedback, ShapeState, encode, pack, to_wire
from transport.session import Decoder, RawSample
from transport.staleness import GATE_QUIET, DelayBaseline, NewerGate, Staleness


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


A, B = 0xA, 0xB  # two incarnations of one sender


def test_gate_newer_within_one_incarnation_only():
    g = NewerGate(quiet=0.25)
    assert g.accepts(A, 10, 0.0)
    g = g.accept(A, 10, 0.0)
    assert not g.accepts(A, 10, 0.1) and not g.accepts(A, 3, 0.1) and g.accepts(A, 11, 0.1)
    assert not g.accepts(B, 11, 0.1) and not g.accepts(B, 0, 0.1)  # another incarnation while A streams
    assert g.is_duplicate(A, 10) and not g.is_duplicate(B, 10)
    assert g.reset().accepts(B, 0, 0.1)


def drive(g, stream, now):
    """Feed (inc, value) at ``now``; returns the new gate and whether it was accepted."""
    inc, value = stream
    if g.accepts(inc, value, now):
        return g.accept(inc, value, now), True
    return g.refuse(), False


def test_gate_an_extreme_value_holds_it_at_most_quiet_against_the_steady_stream():
    g, _ = drive(NewerGate(), (A, 100), 0.0)
    g, ok = drive(g, (A, 2**64 - 1), 0.001)  # one forged message with the real incarnation
    assert ok
    first_back = None
    for k in range(1, 200):  # the real stream at 200 Hz, seq 101, 102, ...
        now = 0.001 + k * 0.005
        g, ok = drive(g, (A, 100 + k), now)
        if ok and first_back is None:
            first_back = now
        if first_back is not None:
            assert ok, now  # once back, it stays back
    assert first_back is not None and first_back - 0.001 <= GATE_QUIET + 0.005
    assert g.refused > 0


def test_gate_a_restarted_sender_is_followed_within_half_a_second():
    g = NewerGate()
    now = 0.0
    for k in range(50):
        now = k * 0.005
        g, ok = drive(g, (A, 1000 + k), now)
        assert ok
    died = now
    for k in range(200):  # restarted 10 ms later: new incarnation, seq from 0
        now = died + 0.01 + k * 0.005
        g, ok = drive(g, (B, k), now)
        if ok:
            break
    assert ok and now - died <= 0.5 and g.inc == B
    g, ok = drive(g, (A, 1100), now + 0.005)  # the old incarnation's late sample: refused
    assert not ok


def test_gate_a_burst_of_foreign_incarnations_never_takes_a_live_stream():
    g = NewerGate()
    for k in range(400):
        now = k * 0.0025
        if k % 2:
            g, ok = drive(g, (1000 + k, 2**64 - 1), now)  # a new random incarnation every message
            assert not ok or k == 1
        else:
            g, ok = drive(g, (A, k), now)
            assert ok
    assert g.inc == A


def test_gate_resync_skips_an_exact_duplicate():
    g = NewerGate(quiet=0.25).accept(A, 7, 0.0)
    assert not g.accepts(A, 7, 1.0)  # lockstep: the world resending tick 7 after a long wait
    assert g.accepts(A, 3, 1.0)  # anything else re-syncs after the quiet time


def test_delay_baseline_ignores_one_stamp_far_in_the_future():
    b = DelayBaseline()
    now = 0.0
    for k in range(100):
        now = k * 0.005
        b = b.seen(now + 50.0 - 0.0005, now)  # sender clock 50 s ahead, 0.5 ms delay
    b = b.seen(1e9, now + 0.001)  # forged stamp
    assert b.excess(1e9, now + 0.001) == 0.0  # the forged one is not "late"
    for k in range(1, 200):
        t = now + 0.001 + k * 0.005
        stamp = t + 50.0 - 0.0005
        b = b.seen(stamp, t)
        assert b.excess(stamp, t) < 0.001, t  # the real ones never look late


def test_delay_baseline_adopts_a_confirmed_lower_delay():
    b = DelayBaseline(confirm=0.25).seen(0.0, 2.0)  # the first message came 2 s late (a backlog)
    t = 2.0
    for k in range(1, 100):
        t = 2.0 + k * 0.005
        b = b.seen(t - 0.001, t)
    assert b.baseline == pytest.approx(0.001, abs=1e-9)  # adopted after 0.25 s of agreeing samples
    assert b.excess(t - 0.001, t) == pytest.approx(0.0, abs=1e-9)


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


def fb(index=3, seq=1, robot="sea", inc=A):
    return ModuleFeedback(robot=robot, inc=inc, index=index, stamp=1.0, seq=seq, tick=0, t=0.5, output_angle=0.2,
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
        (RawSample(KEY3, pack({**to_wire(fb(seq=9)), "_msg": "ModuleFeedback/99"})), schema.WRONG_VERSION),
        (RawSample(KEY3, encode(fb(seq=10, inc=B))), schema.REPLAYED),  # another incarnation while A streams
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
    assert d.decode(RawSample(KEY3, encode(fb(seq=0, inc=B))), 1.0) is not None  # silent > GATE_QUIET


def test_decoder_refuses_extreme_seq_for_at_most_the_quiet_time_and_counts_it():
    d = Decoder("sea", ModuleFeedback)
    key4 = keys.module_command("sea", 4)
    d = Decoder("sea", ModuleFeedback)
    assert d.decode(RawSample(KEY3, encode(fb(seq=1))), 0.0) is not None
    assert d.decode(RawSample(KEY3, encode(fb(seq=2**64 - 1, inc=0xF0))), 0.001) is None  # foreign: refused
    assert d.decode(RawSample(KEY3, encode(fb(seq=2**64 - 1))), 0.002) is not None  # forged with A: taken
    back = None
    for k in range(2, 200):
        now = 0.002 + k * 0.005
        if d.decode(RawSample(KEY3, encode(fb(seq=k))), now) is not None:
            back = now
            break
    assert back is not None and back - 0.002 <= GATE_QUIET + 0.005
    assert d.counter.counts[(KEY3, schema.REPLAYED)] >= 2 and d.refused_live >= 2
    assert key4 not in d.counter.by_key()


def shape(epoch, seq, sender="h1"):
    return ShapeState(robot="sea", sender=sender, inc=hash(sender) & 0xFFFF, epoch=epoch, stamp=0.0, seq=seq, tick=0, t=0.0,
                      basis="joint", steepness=40.0, gaussian_width=0.5, temporal_phase=0.0, phase_rate=0.0,
                      phase_deviation=0.0, phase_deviation_rate=0.0, offset=0.0, offset_rate=0.0,
                      first_index=0, edges=(0.0, 1.0), omega_s=(9.4,), amplitude=(0.7,), omega_s_rate=(0.0,),
                      amplitude_rate=(0.0,))


def test_decoder_gates_per_head():
    d = Decoder("sea", ShapeState)
    key = keys.head_shape("sea")
    assert d.decode(RawSample(key, encode(shape(1, 100))), 0.0) is not None
    assert d.decode(RawSample(key, encode(shape(2, 0, "h2"))), 0.01) is not None  # new head starts at 0
    assert d.decode(RawSample(key, encode(shape(1, 101))), 0.02) is not None  # old head still counted apart
    assert d.decode(RawSample(key, encode(shape(1, 50))), 0.03) is None
