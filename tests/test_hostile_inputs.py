"""Hostile input on every key of PROTOCOL.md from a foreign Zenoh session (issue 19, item 5).

An "attacker" child (a Zenoh session of its own, a peer of the run's hub on loopback) sniffs
the run (``snake/<robot>/**``, remote samples only) and publishes on every documented key:
world/encoders, world/clock, head/shape, head/cpg, head/status, module/<i>/feedback,
module/<i>/neighbor, module/<i>/command (for i in 0..n, plus malformed index chunks
``07`` and ``256``), and liveliness tokens under alive/.

- ``junk``: everything that is not a plausible message: garbage bytes, msgpack of the wrong
  shape or types, a valid message of another type on the key, wrong version, missing and
  unknown fields, NaN (with payload bits) and infinities, negative and huge numbers, ranges
  past the schema, lists of the wrong length, bad choices, a foreign robot, an index that
  differs from the key's, oversized and truncated payloads; plus tokens of ids no process
  has. Every other round a junk payload carries the victim's own header copied from a sniffed
  sample (its incarnation, seq a million ahead, the next tick), so only the body's checks stand
  between it and the physics. The attacker decodes each payload itself with a
  ``session.Decoder`` and reports the reason it expects (none of them may decode).
- ``forged``: plausible messages: the victims' own incarnations copied from sniffed samples,
  seq/tick a million ahead, extreme-but-valid seq/tick (2^64-1, 0), stamps 1e9 and 0,
  replays of sniffed samples, foreign heads with epochs 2^64-1 and 5, motor commands at the
  joint limit ±1.57, a duplicate token of every module and tokens of a rogue head, standby
  and world.

Probes: lockstep under junk gives the in-process trial bit for bit, with the refusals
counted by reason in the world's result, the head's and every module's "stopped" event;
realtime under junk and forged input for a few seconds: no crash, no command past ±1.57 rad,
and 0.5 s after the attack stops (plus MACHINE_SLACK) every module is ``ok`` on the real head's
epoch and the head counts every active module again. The realtime probe with everything is an
expected failure (SHAPE_TICK_RULE, in modules/process.py, not ours to fix); the same probe
without that one input must pass.
"""
from __future__ import annotations

import json
import logging
import math
import os
import random
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from transport.staleness import GATE_QUIET

from transport import keys, messages as m, rejections
from transport.session import Decoder, RawSample

ROOT = Path(__file__).resolve().parents[1]
HEAD_ID = "head"  # the launcher's head (deploy.launching.graph)
U64 = 2**64 - 1
#: s: the system's rule, PROTOCOL.md "Restarts and extreme values": a legitimate sender is heard again within this
RECOVERY = 0.5
#: s added to RECOVERY for the machine: process wake-ups and log stamps on a contended 2-core box
MACHINE_SLACK = 0.3
_QUIET = logging.getLogger("test_hostile_inputs.quiet")
_QUIET.disabled = True
NAN_BITS = struct.unpack(">d", bytes.fromhex("7ff4000000000bad"))[0]  # a signalling NaN with a payload


# -- payload catalogue (pure) -----------------------------------------------------------------
def templates(robot: str, n: int) -> dict[type, m.Message]:
    """One plausible message of each type (headers to be overwritten with sniffed values)."""
    hdr = dict(robot=robot, inc=m.new_incarnation(), stamp=1.0, seq=1)
    angles = (0.1,) * n
    return {
        m.ShapeState: m.ShapeState(**hdr, sender="rogue", epoch=1, tick=0, t=1.0, basis="halfwave", steepness=10.0,
                                   gaussian_width=0.5, temporal_phase=0.0, phase_rate=1.0, phase_deviation=0.0,
                                   phase_deviation_rate=0.0, offset=0.0, offset_rate=0.0, first_index=0,
                                   edges=(0.0, 1.0), omega_s=(10.0,), amplitude=(0.5,), omega_s_rate=(0.0,),
                                   amplitude_rate=(0.0,)),
        m.CpgFeedback: m.CpgFeedback(**hdr, sender="rogue", epoch=1, tick=0, t=1.0, cpg_offset=0.1,
                                     cpg_offset_rate=0.0, mean_signed_torque=0.0),
        m.ModuleFeedback: m.ModuleFeedback(**hdr, index=0, tick=0, t=1.0, output_angle=0.1, motor_angle=0.1,
                                           torque=0.0, setpoint=0.1, status="ok", shape_seq=1, shape_epoch=1,
                                           loop_rate_hz=100.0),
        m.NeighborPhase: m.NeighborPhase(**hdr, index=0, tick=0, t=1.0, phase=0.5, signed_torque=0.0,
                                         coupling_offset=0.1),
        m.EncoderReading: m.EncoderReading(**hdr, tick=1, t=0.005, n_modules=n, motor_angle=angles,
                                           output_angle=angles),
        m.MotorCommand: m.MotorCommand(**hdr, index=0, tick=0, t=1.0, motor_angle=0.1, mode="position"),
        m.ClockTick: m.ClockTick(**hdr, tick=1, t=0.005, dt=0.005),
        m.HeadStatus: m.HeadStatus(**hdr, sender="rogue", epoch=1, active=True, t=1.0, alive=(0, 1), degraded=False,
                                   n_windows=1, rejected={}),
    }


def data_keys(robot: str, n: int) -> list[tuple[str, type]]:
    """Every data key of PROTOCOL.md's table for modules 0..n (n: one past the robot), with its type."""
    out = [(keys.world_encoders(robot), m.EncoderReading), (keys.world_clock(robot), m.ClockTick),
           (keys.head_shape(robot), m.ShapeState), (keys.head_cpg(robot), m.CpgFeedback),
           (keys.head_status(robot), m.HeadStatus)]
    for i in range(n + 1):
        out += [(keys.module_feedback(robot, i), m.ModuleFeedback), (keys.module_neighbor(robot, i), m.NeighborPhase),
                (keys.module_command(robot, i), m.MotorCommand)]
    return out


def malformed_keys(robot: str) -> list[tuple[str, type]]:
    """Keys a module wildcard matches but keys.parse refuses (leading zero, index past 255)."""
    base = f"{keys.PREFIX}/{robot}/module"
    return [(f"{base}/{chunk}/{s}", cls) for chunk in ("07", "256")
            for s, cls in (("command", m.MotorCommand), ("feedback", m.ModuleFeedback), ("neighbor", m.NeighborPhase))]


def _with(w: dict, **changes) -> dict:
    return {**w, **changes}


def _without(w: dict, name: str) -> dict:
    return {k: v for k, v in w.items() if k != name}


def junk(robot: str, key: str, cls: type, base: m.Message, other: m.Message, n: int) -> list[tuple[str, bytes]]:
    """Payloads for ``key`` that no receiver may use (the attacker checks each is refused)."""
    w = m.to_wire(base)
    if "index" in w:
        try:
            w["index"] = keys.parse(key).index
        except keys.BadKey:
            w["index"] = 7
    tag = w[m.TAG_FIELD]
    packed = m.pack(w)
    rng = random.Random(key)
    out = [("empty", b""), ("reserved_byte", b"\xc1"), ("nil", b"\xc0"), ("random", rng.randbytes(97)),
           ("array", m.pack([1, 2, 3])), ("nested_array", m.pack([[w]])), ("int", m.pack(7)), ("str", m.pack("x")),
           ("oversized", m.pack(_with(w, pad="x" * 20000))), ("trailing", packed + b"\x00"),
           ("truncated", packed[:-2]), ("bin", m.pack(_with(w, robot=b"abc"))),
           ("bad_utf8", b"\x81\xa4_msg\xa2\xff\xfe"), ("no_tag", m.pack(_without(w, m.TAG_FIELD))),
           ("other_tag", m.pack(_with(w, _msg="Bogus/1"))),
           ("wrong_version", m.pack(_with(w, _msg=tag.split("/")[0] + "/2"))),
           ("other_type", m.encode(other)),  # a valid message of another type on this key
           ("missing_seq", m.pack(_without(w, "seq"))), ("unknown_field", m.pack(_with(w, evil=1))),
           ("seq_str", m.pack(_with(w, seq="1"))), ("stamp_str", m.pack(_with(w, stamp="now"))),
           ("t_bool", m.pack(_with(w, t=True))), ("seq_float", m.pack(_with(w, seq=1.5))),
           ("inc_float", m.pack(_with(w, inc=1.0))), ("seq_nil", m.pack(_with(w, seq=None))),
           ("t_nan", m.pack(_with(w, t=math.nan))), ("t_nan_bits", m.pack(_with(w, t=NAN_BITS))),
           ("stamp_inf", m.pack(_with(w, stamp=math.inf))), ("t_minus_inf", m.pack(_with(w, t=-math.inf))),
           ("seq_negative", m.pack(_with(w, seq=-1))), ("seq_int64_min", m.pack(_with(w, seq=-(2**63)))),
           ("inc_negative", m.pack(_with(w, inc=-1))), ("stamp_negative", m.pack(_with(w, stamp=-1.0))),
           ("stamp_huge_negative", m.pack(_with(w, stamp=-1.7e308))),
           ("robot_foreign", m.pack(_with(w, robot="other"))), ("robot_bad", m.pack(_with(w, robot="BAD!"))),
           ("robot_long", m.pack(_with(w, robot="a" * 40)))]
    if "tick" in w:
        out.append(("tick_negative", m.pack(_with(w, tick=-1))))
    if "epoch" in w:
        out += [("epoch_negative", m.pack(_with(w, epoch=-1))), ("sender_bad", m.pack(_with(w, sender="Rogue!")))]
    if "index" in w:
        out += [("index_other", m.pack(_with(w, index=(w["index"] + 1) % 256))),
                ("index_256", m.pack(_with(w, index=256))), ("index_negative", m.pack(_with(w, index=-1)))]
    if cls is m.EncoderReading:
        out += [("angles_n_plus_1", m.pack(_with(w, motor_angle=[0.1] * (n + 1)))),
                ("angles_empty", m.pack(_with(w, motor_angle=[], output_angle=[]))),
                ("angles_300", m.pack(_with(w, motor_angle=[0.1] * 300, output_angle=[0.1] * 300, n_modules=300))),
                ("angle_7", m.pack(_with(w, output_angle=[7.0] * n))),
                ("angle_nan", m.pack(_with(w, motor_angle=[math.nan] * n))),
                ("angle_str", m.pack(_with(w, motor_angle=["0.1"] * n))),
                ("n_modules_0", m.pack(_with(w, n_modules=0)))]
    if cls is m.MotorCommand:
        out += [("angle_past_limit", m.pack(_with(w, motor_angle=1.5700001))),
                ("angle_minus_huge", m.pack(_with(w, motor_angle=-1e308))),
                ("angle_nan_bits", m.pack(_with(w, motor_angle=NAN_BITS))),
                ("mode_bad", m.pack(_with(w, mode="fly"))), ("mode_int", m.pack(_with(w, mode=1)))]
    if cls is m.ModuleFeedback:
        out += [("torque_huge", m.pack(_with(w, torque=1e300))), ("status_bad", m.pack(_with(w, status="weird"))),
                ("rate_negative", m.pack(_with(w, loop_rate_hz=-1.0)))]
    if cls is m.ShapeState:
        out += [("amplitude_4", m.pack(_with(w, amplitude=[4.0]))), ("offset_7", m.pack(_with(w, offset=7.0))),
                ("edges_short", m.pack(_with(w, edges=[0.0]))),
                ("edges_decreasing", m.pack(_with(w, edges=[1.0, 0.0]))),
                ("windows_differ", m.pack(_with(w, amplitude=[0.5, 0.5]))),
                ("omega_zero", m.pack(_with(w, omega_s=[0.0]))), ("basis_bad", m.pack(_with(w, basis="spiral"))),
                ("windows_300", m.pack(_with(w, omega_s=[1.0] * 300))),
                ("first_index_huge", m.pack(_with(w, first_index=2**63)))]
    if cls is m.CpgFeedback:
        out += [("torque_huge", m.pack(_with(w, mean_signed_torque=51.0)))]
    if cls is m.NeighborPhase:
        out += [("torque_huge", m.pack(_with(w, signed_torque=-1e9)))]
    if cls is m.ClockTick:
        out += [("dt_zero", m.pack(_with(w, dt=0.0))), ("dt_negative", m.pack(_with(w, dt=-0.005))),
                ("dt_huge", m.pack(_with(w, dt=1e9)))]
    if cls is m.HeadStatus:
        out += [("alive_decreasing", m.pack(_with(w, alive=[3, 1]))), ("alive_300", m.pack(_with(w, alive=[300]))),
                ("rejected_bad_reason", m.pack(_with(w, rejected={"evil": 1}))),
                ("rejected_negative", m.pack(_with(w, rejected={"malformed": -1}))),
                ("active_int", m.pack(_with(w, active=1)))]
    return out


def expected_reason(robot: str, key: str, payload: bytes) -> str | None:
    """The reason a receiver's Decoder gives ``payload`` on ``key`` (None: it decodes: not junk)."""
    d = Decoder(robot, check_replay=False, counter=rejections.RejectionCounter(logger=_QUIET))
    raw = RawSample(key, b"", len(payload)) if len(payload) > m.DEFAULT_MAX_BYTES else RawSample(key, payload)
    if d.decode(raw, 0.0) is not None:
        return None
    ((_, reason),) = d.counter.counts
    return reason


#: Broadcasts whose tick a module orders its states by (modules.process.Received): see SHAPE_TICK_RULE
TICK_ORDERED = (m.ShapeState, m.CpgFeedback, m.NeighborPhase)
SHAPE_TICK_RULE = ("modules.process.Received orders states by tick only within one sender's stream and for at most "
                   "the gates' quiet time: one state of tick 2^64-1 must not freeze the module's newest state")


def forged(robot: str, key: str, cls: type, sniffed: dict | None, base: m.Message, k: int,
           check: bool = False, extreme_state_tick: bool = True) -> list[tuple[str, bytes]]:
    """Plausible messages for ``key``: they decode, and some pass the receivers' gates.

    ``extreme_state_tick=False`` leaves tick 2^64-1 out of the states modules order by tick
    (TICK_ORDERED), the one input a module does not recover from (SHAPE_TICK_RULE)."""
    w = m.to_wire(base) if sniffed is None else dict(sniffed)
    ahead = 10**6 + k
    out = []
    if "index" in w:
        w["index"] = keys.parse(key).index
    if sniffed is not None:  # the victim's own incarnation, a million ahead: followed until it stops
        fw = _with(w, seq=min(w["seq"] + ahead, U64), stamp=w["stamp"])
        if "tick" in w and cls in (m.EncoderReading, m.ClockTick):
            fw["tick"] = min(w["tick"] + ahead, U64)
        if cls is m.MotorCommand:
            fw.update(motor_angle=1.57 if k % 2 else -1.57, mode="position")
        out += [("own_inc_ahead", m.pack(fw)), ("replay_sniffed", m.pack(w))]
    rnd = m.new_incarnation()
    tick_max = {"tick": U64} if "tick" in w and (extreme_state_tick or cls not in TICK_ORDERED) else {}
    out += [("seq_max_own", m.pack(_with(w, seq=U64, stamp=1e9, **tick_max))),
            ("seq_max_new_inc", m.pack(_with(w, inc=rnd, seq=U64, **tick_max))),
            ("seq_zero_new_inc", m.pack(_with(w, inc=m.new_incarnation(), seq=0, stamp=0.0,
                                                  **({"tick": 0} if "tick" in w else {}))))]
    if "epoch" in w:  # foreign heads
        out += [("epoch_max", m.pack(_with(w, sender="rogue", inc=rnd, epoch=U64, seq=k + 1, stamp=float(k)))),
                ("epoch_5", m.pack(_with(w, sender="rogue5", inc=rnd, epoch=5, seq=k + 1))),
                ("epoch_0", m.pack(_with(w, sender="rogue0", inc=rnd, epoch=0, seq=k + 1)))]
    if cls is m.MotorCommand:
        out += [("limp", m.pack(_with(w, inc=rnd, seq=k + 1, mode="limp"))),
                ("hold_limit", m.pack(_with(w, inc=rnd, seq=k + 1, mode="hold", motor_angle=-1.57)))]
    for label, payload in out if check else ():  # plausible means it decodes
        assert expected_reason(robot, key, payload) is None, (key, label)
    return out


def test_every_junk_payload_is_refused_with_a_reason():
    """The catalogue itself: on every key, nothing of it decodes (pure, in-process)."""
    robot, n = "pure", 6
    t = templates(robot, n)
    seen = set()
    for key, cls in data_keys(robot, n) + malformed_keys(robot):
        other = t[m.ClockTick] if cls is not m.ClockTick else t[m.EncoderReading]
        for label, payload in junk(robot, key, cls, t[cls], other, n):
            reason = expected_reason(robot, key, payload)
            assert reason in rejections.REASONS, (key, label, reason)
            seen.add(reason)
    assert seen >= set(rejections.REASONS) - {rejections.REPLAYED}, set(rejections.REASONS) - seen


def test_every_forged_payload_decodes():
    robot, n = "pure", 6
    t = templates(robot, n)
    for key, cls in data_keys(robot, n):
        for sniffed in (None, m.to_wire(t[cls])):
            assert forged(robot, key, cls, sniffed, t[cls], 3, check=True)


# -- the attacker child -----------------------------------------------------------------------
CHILD = r'''
import sys
sys.path.insert(0, "tests")
from test_hostile_inputs import attacker_main
attacker_main(sys.argv[1:])
'''


def _ahead(sniffed: dict, cls: type, k: int) -> m.Message | None:
    """A sniffed message with seq a million ahead and the next tick (None if it does not decode)."""
    w = dict(sniffed)
    w["seq"] = min(w["seq"] + 10**6 + k, U64)
    if w.get("tick"):
        w["tick"] = min(w["tick"] + 1, U64)
    try:
        return m.decode(m.pack(w), cls)
    except m.MessageError:
        return None


def attacker_main(argv: list[str]) -> None:
    """Child process: sniff, then publish junk (and forged) payloads; print a JSON report at the end."""
    import argparse

    import zenoh

    from transport import session as ts

    ap = ts.add_config_arguments(argparse.ArgumentParser())
    ap.add_argument("--modules", type=int, default=6)
    ap.add_argument("--forged", action="store_true")
    ap.add_argument("--delay", type=float, default=0.0, help="s after the first sniffed frame")
    ap.add_argument("--seconds", type=float, default=30.0, help="attack at most this long")
    ap.add_argument("--period", type=float, default=0.01, help="s between rounds")
    ap.add_argument("--until-quiet", type=float, default=0.0, help="stop once the run is silent this long")
    ap.add_argument("--no-extreme-state-tick", action="store_true", help="see forged(extreme_state_tick)")
    args = ap.parse_args(argv)
    robot, n = args.robot, args.modules
    t = templates(robot, n)
    targets = data_keys(robot, n) + malformed_keys(robot)
    forgeable = {key for key, _ in data_keys(robot, n)}
    catalogue = {}
    accepted_junk = []
    expected: dict[str, dict[str, int]] = {}
    for key, cls in targets:
        other = t[m.ClockTick] if cls is not m.ClockTick else t[m.EncoderReading]
        items = []
        for label, payload in junk(robot, key, cls, t[cls], other, n):
            reason = expected_reason(robot, key, payload)
            if reason is None:
                accepted_junk.append(f"{key}:{label}")
            items.append((label, payload, reason))
        catalogue[key] = items
    sniffed: dict[str, dict] = {}
    legit = {"frames": 0, "last": 0.0, "first": None}

    def on_sample(sample) -> None:
        key = str(sample.key_expr)
        try:
            w = m.unpack(sample.payload.to_bytes())
        except m.MessageError:
            return
        if isinstance(w, dict) and w.get("robot") == robot:
            if key.endswith("/head/shape") and w.get("sender") != HEAD_ID:
                return
            sniffed[key] = w
        if key == keys.world_encoders(robot):
            now = time.monotonic()
            legit["frames"] += 1
            legit["last"] = now
            if legit["first"] is None:
                legit["first"] = now

    with ts.open_session(ts.config_from_args(args)) as s:
        sub = s.declare_subscriber(keys.everything(robot), on_sample, allowed_origin=zenoh.Locality.REMOTE)
        pubs = {key: ts.declare_control_publisher(s, key) for key, _ in targets}
        alive_pub = ts.declare_control_publisher(s, keys.alive(robot, "tool", "hostile"))
        print("ready", flush=True)
        while legit["first"] is None:
            time.sleep(0.002)
        time.sleep(args.delay)
        odd_ids = [("module", 200), ("tool", "hostile"), ("world", "rogue"), ("standby", "ghost")]
        forged_ids = [("module", i) for i in range(n)] + [("head", "rogue"), ("standby", "rogue"), ("world", "rogue2")]
        tokens = [s.liveliness().declare_token(keys.alive(robot, r, i))
                  for r, i in odd_ids + (forged_ids if args.forged else [])]
        bad_token = s.liveliness().declare_token(f"snake/{robot}/alive/module/07")
        start = time.monotonic()
        frames_at_start = legit["frames"]
        sent: dict[str, int] = {}
        rounds, last_put = 0, start
        while True:
            now = time.monotonic()
            if now - start >= args.seconds:
                break
            if args.until_quiet and now - legit["last"] >= args.until_quiet:
                break
            for key, cls in targets:
                label, payload, reason = catalogue[key][rounds % len(catalogue[key])]
                if key in sniffed and rounds % 2:  # the victim's own header, one tick and a million seq ahead:
                    head_ = _ahead(sniffed[key], cls, rounds)  # only the body's checks stand in the way
                    if head_ is not None:
                        other = t[m.ClockTick] if cls is not m.ClockTick else t[m.EncoderReading]
                        items = junk(robot, key, cls, head_, other, n)
                        label, payload = items[rounds % len(items)]
                        label = "own_header_" + label
                        reason = expected_reason(robot, key, payload)
                        if reason is None:
                            accepted_junk.append(f"{key}:{label}")
                pubs[key].put(payload)
                sent[label] = sent.get(label, 0) + 1
                if reason is not None:
                    per = expected.setdefault(key, {})
                    per[reason] = per.get(reason, 0) + 1
                if args.forged and key in forgeable:
                    for flabel, fpayload in forged(robot, key, cls, sniffed.get(key), t[cls], rounds,
                                                    extreme_state_tick=not args.no_extreme_state_tick):
                        pubs[key].put(fpayload)
                        sent["forged_" + flabel] = sent.get("forged_" + flabel, 0) + 1
            alive_pub.put(b"\xc1")
            if rounds % 20 == 10:  # tokens of nobody come and go
                bad_token.undeclare()
                bad_token = s.liveliness().declare_token(f"snake/{robot}/alive/module/07")
            last_put = time.monotonic()
            rounds += 1
            time.sleep(args.period)
        for tok in tokens + [bad_token]:
            tok.undeclare()
        stop = time.monotonic()
        report = {"start": start, "stop": stop, "last_put": last_put, "rounds": rounds, "sent": sent,
                  "expected": expected, "accepted_junk": accepted_junk,
                  "legit_frames_during": legit["frames"] - frames_at_start, "sniffed": sorted(sniffed)}
        print("report " + json.dumps(report), flush=True)
        sub.undeclare()
        time.sleep(0.5)


def spawn_attacker(*argv: str) -> subprocess.Popen:
    from transport.testing import spawn_python

    proc = spawn_python(CHILD, argv, cwd=str(ROOT))
    return proc


def attacker_report(proc: subprocess.Popen, timeout: float) -> dict:
    from transport.testing import kill_group

    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        kill_group(proc)
        out, err = proc.communicate(timeout=10)
    lines = [ln for ln in (out or "").splitlines() if ln.startswith("report ")]
    assert lines, f"attacker gave no report (exit {proc.returncode}):\n{(err or '')[-3000:]}"
    return json.loads(lines[-1].split(" ", 1)[1])


# -- judging the runs ------------------------------------------------------------------------
def events(path: Path) -> list[dict]:
    from transport.runtime import parse_events

    return parse_events(path.read_text(errors="replace")) if path.exists() else []


def stopped_rejections(log: Path) -> dict:
    ev = [e for e in events(log) if e["event"] == "stopped"]
    assert ev, f"no stopped event in {log}"
    return ev[-1].get("rejected", {})


def expected_by_reader(report: dict, robot: str, n: int) -> dict[str, set]:
    """Reasons each process must have counted: those of the keys it reads (deploy.launching.graph's inputs)."""
    def reasons(pred) -> set:
        return {r for key, per in report["expected"].items() if pred(key) for r in per}

    world = reasons(lambda k: k.endswith("/command"))
    # lockstep head: the active (even) modules' feedback; the clock only until the first tick, which the
    # attack follows; other heads' broadcasts only in realtime
    head = reasons(lambda k: any(k == keys.module_feedback(robot, i) for i in range(0, n, 2)))
    pitch = reasons(lambda k: k in (keys.world_encoders(robot),))
    active = pitch | reasons(lambda k: k == keys.head_shape(robot))
    return {"world": world, "head": head, **{f"module{i}": (active if i % 2 == 0 else pitch) for i in range(n)}}


def launch_cmd(tmp: Path, hub: str, robot: str, *argv: str) -> list[str]:
    return ["launch", "--json", str(tmp / "result.json"), "--log-dir", str(tmp / "logs"), "--hub", hub,
            "--robot", robot, *argv]


# -- probe 1: lockstep under junk is the in-process trial, bit for bit -------------------------
LOCKSTEP_SEED, LOCKSTEP_DURATION, N = 3, 4.0, 6


def test_lockstep_under_junk_on_every_key_equals_the_in_process_trial(tmp_path):
    from sim_world.params import RobotParams
    from sim_world.trial import TrialConfig, run_trial
    from systemrun import finish, start
    from transport.config import free_tcp_endpoint
    from transport.testing import kill_group, read_line

    t0 = time.monotonic()
    robot, hub = "hostilels", free_tcp_endpoint()
    attacker = spawn_attacker("--hub", hub, "--robot", robot, "--modules", str(N), "--period", "0.005",
                              "--until-quiet", "0.5", "--seconds", "60")
    try:
        assert read_line(attacker, 30.0) == "ready"
        launcher = start(*launch_cmd(tmp_path, hub, robot, "--modules", str(N), "--seed", str(LOCKSTEP_SEED),
                                     "--duration", str(LOCKSTEP_DURATION), "--controller", "amp-wave-phase"))
        code, _out, err = finish(launcher, 90)
        report = attacker_report(attacker, 15)
    finally:
        kill_group(attacker)
    assert code == 0, f"snake launch exited {code}\n{err[-3000:]}"
    result = json.loads((tmp_path / "result.json").read_text())
    expected = run_trial(TrialConfig(controller="amp-wave-phase", seed=LOCKSTEP_SEED, duration=LOCKSTEP_DURATION,
                                     robot=RobotParams(n_modules=N)))
    logs = tmp_path / "logs"
    counted = {"world": result["distributed"]["rejected"], "head": stopped_rejections(logs / "head.log"),
               **{f"module{i}": stopped_rejections(logs / f"module{i}.log") for i in range(N)}}
    print(f"attack: {report['rounds']} rounds over {report['stop'] - report['start']:.2f} s, "
          f"{report['legit_frames_during']} legitimate frames meanwhile; wall {time.monotonic() - t0:.1f} s")
    for who, c in counted.items():
        print(f"  {who} rejected: {dict(sorted(c.items()))}")
    # the attack covered the run: it was live while the world streamed most of its ticks
    ticks = round(LOCKSTEP_DURATION / 0.005)
    assert report["legit_frames_during"] >= 0.8 * ticks, (report["legit_frames_during"], ticks)
    # bit-equal to the in-process trial
    assert result["cycles_per_meter"] == expected.cycles_per_meter
    assert result["distance_m"] == expected.distance_m
    assert result["sim_time_s"] == expected.sim_time_s
    traj = expected.to_json()["trajectory"]
    np.testing.assert_array_equal(result["trajectory"]["x"], traj["x"])
    np.testing.assert_array_equal(result["trajectory"]["y"], traj["y"])
    assert result["distance_m"] > 0.01  # it moved: equal trajectories mean something
    assert report["accepted_junk"] == [], report["accepted_junk"]  # every payload sent was junk
    # every refusal was counted, by reason, by the process that read the key; none was a replay
    for who, reasons in expected_by_reader(report, robot, N).items():
        missing = reasons - set(counted[who])
        assert not missing, (who, missing, counted[who])
        assert rejections.REPLAYED not in counted[who], (who, counted[who])
    assert not result.get("partial")


# -- probe 2: realtime under junk and forged input recovers within 0.5 s -----------------------
REALTIME_DURATION = 9.0  # s of sim (and wall) time
ATTACK_DELAY, ATTACK_SECONDS = 2.0, 3.0


def test_a_module_keeps_taking_states_after_one_with_an_extreme_tick():
    """Pure: the module's store of the head's states, one forged state of tick 2^64-1 between real ones."""
    from types import SimpleNamespace

    from modules.process import Received

    rx = Received(silence=1.0)
    rx.add_shape(SimpleNamespace(epoch=1, tick=0, sender=HEAD_ID, inc=7), 0.0)
    rx.add_shape(SimpleNamespace(epoch=1, tick=U64, sender="x", inc=9), 0.1)  # passes its own gate: a new sender id
    rx.add_shape(SimpleNamespace(epoch=1, tick=0, sender=HEAD_ID, inc=7), 0.105)  # the real head's next state
    assert rx.newest_shape[1] == 0.105, SHAPE_TICK_RULE
    # the victim's own stream copied, tick 2^64-1: held off for at most the gates' quiet time
    rx.add_shape(SimpleNamespace(epoch=1, tick=U64, sender=HEAD_ID, inc=7), 0.2)
    rx.add_shape(SimpleNamespace(epoch=1, tick=0, sender=HEAD_ID, inc=7), 0.3)
    assert rx.newest_shape[1] == 0.2
    rx.add_shape(SimpleNamespace(epoch=1, tick=0, sender=HEAD_ID, inc=7), 0.2 + GATE_QUIET + 0.01)
    assert rx.newest_shape[1] == 0.2 + GATE_QUIET + 0.01, SHAPE_TICK_RULE
    # within one stream in lockstep, the higher tick stays the newest
    rx.add_shape(SimpleNamespace(epoch=1, tick=5, sender=HEAD_ID, inc=7), 1.0)
    rx.add_shape(SimpleNamespace(epoch=1, tick=4, sender=HEAD_ID, inc=7), 1.01)
    assert rx.newest_shape[0].tick == 5


def _tail(path, n: int = 8) -> list[str]:
    """A node's last log lines, for a failure's message."""
    return path.read_text(errors="replace").splitlines()[-n:] if path.exists() else [f"{path.name}: no log"]


def _state_at(evs: list[dict], kind: str, field: str, t: float):
    value = None
    for e in evs:
        if e["event"] == kind and e["t"] <= t:
            value = e[field]
    return value


@pytest.mark.parametrize("extreme_state_tick", [
    pytest.param(True, id="everything"),
    pytest.param(False, id="no_extreme_state_tick")])
def test_realtime_under_forged_and_junk_input_recovers_within_half_a_second(tmp_path, extreme_state_tick):
    from systemrun import finish, start
    from transport.config import free_tcp_endpoint
    from transport.testing import kill_group, read_line

    t0 = time.monotonic()
    robot, hub = "hostilert", free_tcp_endpoint()
    attacker = spawn_attacker("--hub", hub, "--robot", robot, "--modules", str(N), "--forged", "--period", "0.02",
                              "--delay", str(ATTACK_DELAY), "--seconds", str(ATTACK_SECONDS),
                              *(() if extreme_state_tick else ("--no-extreme-state-tick",)))
    try:
        assert read_line(attacker, 30.0) == "ready"
        launcher = start(*launch_cmd(tmp_path, hub, robot, "--mode", "realtime", "--rate", "100", "--modules", str(N),
                                     "--board", "slick", "--seed", "6", "--duration", str(REALTIME_DURATION),
                                     "--controller", "amp-wave-phase"))
        code, _out, err = finish(launcher, 120)
        report = attacker_report(attacker, 15)
    finally:
        kill_group(attacker)
    result = json.loads((tmp_path / "result.json").read_text()) if (tmp_path / "result.json").exists() else {}
    logs = tmp_path / "logs"
    head = events(logs / "head.log")
    mods = {i: events(logs / f"module{i}.log") for i in range(N)}
    stop = report["last_put"]
    judge_at = stop + RECOVERY + MACHINE_SLACK
    print(f"attack {report['start']:.2f}..{stop:.2f} ({report['rounds']} rounds), judged at +"
          f"{judge_at - stop:.2f} s; wall {time.monotonic() - t0:.1f} s")
    for e in head:
        if e["event"] in ("heard_epoch", "step_down", "takeover", "stopped", "module_dropped", "module_rejoined"):
            print("  head", e)
    for i, evs in mods.items():
        print(f"  module{i}", [(round(e["t"] - stop, 3), e.get("status", e.get("epoch"))) for e in evs
                               if e["event"] in ("status", "epoch") and e["t"] >= report["start"] - 0.1])
    d = result.get("distributed", {})
    print("  world rejected", d.get("rejected"), "max |command|", d.get("max_abs_command"))
    # no crash: the launcher exits 0 only if every node stopped cleanly, none restarted
    assert code == 0, f"snake launch exited {code}\n{err[-3000:]}"
    assert not result.get("partial"), result.get("reason")
    stops = [ev for ev in result["launch"]["events"] if ev[2].startswith(("stopped", "exited", "restart"))]
    assert sorted(ev[1] for ev in stops) == sorted(["head", *(f"module{i}" for i in range(N))]), stops
    unclean = [ev for ev in stops if ev[2] != "stopped 0"]
    assert not unclean, (unclean, [ln for ev in unclean for ln in _tail(logs / f"{ev[1]}.log")])
    assert result["sim_time_s"] >= REALTIME_DURATION - 0.01  # the world ran to the end
    # safety: no command beyond the joint limit reached the world
    assert 0.0 < d["max_abs_command"] <= m.COMMAND_LIMIT
    # the attack bit: forged commands and encoders pushed the real ones aside (refused as replays)
    assert d["rejected"].get(rejections.REPLAYED, 0) > 0, d["rejected"]
    assert any(stopped_rejections(logs / f"module{i}.log").get(rejections.REPLAYED, 0) > 0 for i in range(N))
    # the real head is in charge at the judgment and at the end, on its epoch
    final = [e for e in head if e["event"] == "stopped"][-1]
    assert final["active"] and final["sender"] == HEAD_ID, final
    epoch = final["epoch"]
    changes = [e for e in head if e["event"] in ("takeover", "step_down")]
    assert not changes or changes[-1]["event"] == "takeover", changes
    assert not changes or changes[-1]["t"] <= judge_at, changes
    # every module: ok (so fresh encoders, and for a shape module a fresh broadcast) on the head's epoch,
    # at the judgment and until the world stops (then the encoders go stale, as they should)
    world_end = [e for e in events(logs / "world.log") if e["event"] == "stopped"][-1]["t"]
    assert judge_at < world_end - 0.5, (judge_at, world_end)
    late = {}
    for i, evs in mods.items():
        status = _state_at(evs, "status", "status", judge_at)
        final_status = _state_at(evs, "status", "status", world_end - 0.1)
        if status != "ok" or final_status != "ok":
            late[i] = (status, final_status)
        if i % 2 == 0:
            assert _state_at(evs, "epoch", "epoch", judge_at) == epoch, (i, epoch)
            assert _state_at(evs, "epoch", "epoch", math.inf) == epoch, (i, epoch)
    assert not late, late
    # the head counts every active module in its shape force again: token present, feedback fresh
    for i in range(0, N, 2):
        token = [e["alive"] for e in head if e["event"] == "module_token" and e["index"] == i and e["t"] <= judge_at]
        assert token and token[-1] is True, (i, "the head holds module's token for gone", token[-3:])
        force = [e["event"] for e in head if e["event"] in ("module_dropped", "module_rejoined") and e["index"] == i
                 and e["t"] <= world_end - 0.1]
        assert not force or force[-1] == "module_rejoined", (i, force[-3:])
