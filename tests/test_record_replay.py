"""Recording, replay and plots of a real lockstep run.

One `snake launch --record` of a 6-module lockstep run (world, head, 6 modules, recorder:
real processes over Zenoh on loopback) is shared by the tests:

- the MCAP file reads back with the `mcap` library's own reader: one channel per key,
  each with its message type's JSON schema, every message strictly valid and bit-exact
  against msgpack;
- cut at many byte offsets (a crash mid-run), it still yields exactly the messages of the
  chunks that end before the cut (the default, chunked layout), or of the records that end
  before it (the ``--no-chunk`` layout);
- replayed into a head alone (recorded clock and feedback, no modules, no world), the head
  makes the same broadcasts, field for field, as in the recorded run (on a busy machine
  too: the head waits for every tick's feedback however slow the replay, the replay starts
  once the head is up, and a broadcast copy the second recorder drops is not compared);
- `snake plot` re-runs the physics with the recorded commands: the path equals the run's,
  bit for bit, and every figure and the animation are written.
"""
from __future__ import annotations

import json
import os
import random
import signal
import struct
import subprocess
import time

import pytest

from deploy.launching.graph import NODE_ENV
from systemrun import ROOT, finish, launch, snake, start

N_MODULES, DURATION, SEED = 6, 1.0, 1
ROBOT = "recrun"


#: The replay and plot tests compare the ticks before the first copy the recorder lost.
COMPARED_TICKS = 20


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The recorded run; run again (3 runs at most) if the recorder lost a copy of the first ticks.

    Publishers drop copies rather than block (congestion DROP), so under heavy load the
    recorder can miss one; CI once lost a command of tick 7, leaving nothing to compare.
    """
    for _ in range(3):
        tmp = tmp_path_factory.mktemp("recorded")
        result = launch(tmp, "--modules", str(N_MODULES), "--duration", str(DURATION), "--seed", str(SEED),
                        "--robot", ROBOT, "--record", str(tmp / "run.mcap"))
        if first_lost_tick(tmp / "run.mcap") >= COMPARED_TICKS:
            break
    return tmp, result


def first_lost_tick(path) -> int:
    """The first tick whose feedback or command of some module is not in the recording."""
    from deploy.recording.mcap_io import iter_recording

    got = {(r.schema, r.value["tick"], r.value["index"]) for r in iter_recording(path)
           if r.schema in ("ModuleFeedback", "MotorCommand")}
    ticks = round(DURATION * 200)
    return next((k for k in range(ticks) if any((s, k, m) not in got for s in ("ModuleFeedback", "MotorCommand")
                                                for m in range(N_MODULES))), ticks)


def shape_by_tick(path) -> dict:
    """The first broadcast of each tick (re-sends repeat it), without the header fields of the
    sending process (stamp, seq, incarnation) and the robot."""
    from deploy.recording.mcap_io import iter_recording

    out = {}
    for r in iter_recording(path):
        if r.schema == "ShapeState":
            v = r.value
            out.setdefault(v["tick"], {k: x for k, x in v.items() if k not in ("stamp", "seq", "inc", "robot")})
    return out


_FEEDBACK: dict = {}


def feedback_ticks(path) -> set:
    """(tick, module) of every recorded ModuleFeedback."""
    from deploy.recording.mcap_io import iter_recording

    if path not in _FEEDBACK:
        _FEEDBACK[path] = {(r.value["tick"], r.value["index"]) for r in iter_recording(path)
                           if r.schema == "ModuleFeedback"}
    return _FEEDBACK[path]


def test_mcap_has_a_channel_per_key_with_its_schema(run):
    from mcap.reader import make_reader

    from deploy.recording.mcap_io import read_metadata
    from transport import protocol
    from transport.messages import decode, json_schema, pack

    tmp, result = run
    assert result["distributed"]["rejected"] == {}
    with open(tmp / "run.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = list(reader.iter_messages(log_time_order=False))
    data_topics = {c.topic for c in summary.channels.values() if "/alive/" not in c.topic}
    expected = set(protocol.concrete_keys(ROBOT, N_MODULES)) - {f"snake/{ROBOT}/module/{i}/neighbor"
                                                                 for i in range(N_MODULES)} - {
        f"snake/{ROBOT}/head/cpg"}  # a shape-based head: no CPG feedback, no neighbour phases
    assert data_topics == expected
    assert len(data_topics) == len([c for c in summary.channels.values() if "/alive/" not in c.topic])
    for ch in summary.channels.values():
        schema = summary.schemas[ch.schema_id]
        assert ch.message_encoding == "json" and schema.encoding == "jsonschema"
        if "/alive/" not in ch.topic:
            cls = protocol.message_for_key(ch.topic)
            assert schema.name == cls.__name__ and json.loads(schema.data) == json_schema(cls)
    assert summary.statistics.message_count == len(messages)
    per_channel = {}
    for schema, channel, message in messages:
        per_channel[channel.topic] = per_channel.get(channel.topic, 0) + 1
        if "/alive/" in channel.topic:
            continue
        wire = json.loads(message.data)
        msg = decode(pack(wire), protocol.message_for_key(channel.topic))
        assert message.publish_time == int(msg.stamp * 1e9) and message.sequence == msg.seq % 2**32
    # Every copy the recorder got is in the file, and what it did not get is counted: per key,
    # seq rises, and first..last seq = messages + gaps (publishers drop copies under heavy load).
    seqs: dict[str, list[int]] = {}
    for _, channel, message in messages:
        if "/alive/" not in channel.topic:
            seqs.setdefault(channel.topic, []).append(json.loads(message.data)["seq"])
    gaps = 0
    for topic, seq in seqs.items():
        assert all(b > a for a, b in zip(seq, seq[1:])), topic
        gaps += seq[-1] - seq[0] + 1 - len(seq)
    recording = read_metadata(tmp / "run.mcap")["recording"]
    assert recording["seq_gaps"] == gaps and recording["messages"] == len(messages)
    ticks = round(DURATION * 200)
    if gaps == 0:
        for i in range(N_MODULES):
            assert per_channel[f"snake/{ROBOT}/module/{i}/feedback"] >= ticks
            assert per_channel[f"snake/{ROBOT}/module/{i}/command"] >= ticks
    assert len(shape_by_tick(tmp / "run.mcap")) >= ticks + 1 - gaps


def _record_ends(data: bytes, wanted: int) -> list[int]:
    """Byte offset just past each top-level record with opcode ``wanted`` (0x05 message, 0x06 chunk)."""
    ends, pos = [], 8  # after the magic
    while pos + 9 <= len(data):
        opcode, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        pos += 9 + length
        if opcode == wanted:
            ends.append(pos)
        if opcode == 0x02:  # footer
            break
    return ends


def _unchunked_copy(source, path) -> None:
    """The recording again, written with --no-chunk's layout (one record per message)."""
    from deploy.recording.mcap_io import McapLog, iter_recording

    log = McapLog(path, chunked=False)
    for r in iter_recording(source):
        if r.schema == "Liveliness":
            log.add_token(r.topic, r.value["alive"], r.log_time)
        else:
            log.add(r.topic, r.wire_bytes(), r.log_time)
    log.close()


def test_a_truncated_file_yields_every_complete_message_before_the_cut(run, tmp_path):
    from deploy.recording.mcap_io import iter_recording

    tmp, _ = run
    plain = tmp_path / "plain.mcap"
    _unchunked_copy(tmp / "run.mcap", plain)
    full = plain.read_bytes()
    everything = list(iter_recording(plain))
    assert everything == list(iter_recording(tmp / "run.mcap"))
    ends = _record_ends(full, 0x05)
    assert len(ends) == len(everything) > 1000
    rng = random.Random(9)
    cuts = [9, 200, ends[0], ends[0] - 1, ends[10] + 3, ends[len(ends) // 2], ends[len(ends) // 2] - 5,
            ends[-1], ends[-1] + 1, len(full) - 10] + [rng.randrange(ends[0], ends[-1]) for _ in range(6)]
    for cut in cuts:
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(full[:cut])
        got = list(iter_recording(part))
        complete = sum(1 for e in ends if e <= cut)
        assert len(got) == complete, f"cut at {cut}: {len(got)} messages, {complete} complete before it"
        assert got == everything[:complete]


def test_a_truncated_chunked_file_yields_every_message_of_the_chunks_before_the_cut(run, tmp_path):
    """The default layout: a cut loses the chunk it falls in (at most one flush period), nothing before it."""
    from deploy.recording.mcap_io import iter_recording

    tmp, _ = run
    full = (tmp / "run.mcap").read_bytes()
    everything = list(iter_recording(tmp / "run.mcap"))
    ends = _record_ends(full, 0x06)
    assert len(ends) > 3, "a 1 s run flushed every 0.2 s has several chunks"
    counts = []
    for end in ends:  # a cut just after a chunk keeps it whole
        part = tmp_path / f"chunk{end}.mcap"
        part.write_bytes(full[:end])
        got = list(iter_recording(part))
        assert got == everything[:len(got)]
        counts.append(len(got))
    assert counts == sorted(set(counts)) and counts[0] > 0 and counts[-1] == len(everything)
    rng = random.Random(9)
    bounds = [0] + ends
    for k in [rng.randrange(len(ends)) for _ in range(6)] + [0, len(ends) - 1]:
        cut = rng.randrange(bounds[k] + 1, ends[k])  # inside chunk k
        part = tmp_path / f"cut{cut}.mcap"
        part.write_bytes(full[:cut])
        got = list(iter_recording(part))
        assert got == everything[:counts[k - 1] if k else 0], f"cut at {cut} inside chunk {k}"


def test_replay_into_the_head_alone_reproduces_its_broadcasts(run, tmp_path):
    from deploy.recording.mcap_io import read_metadata
    from transport.config import free_tcp_endpoint

    tmp, _ = run
    meta = read_metadata(tmp / "run.mcap")["run"]
    assert meta["mode"] == "lockstep" and meta["modules"] == N_MODULES
    robot, hub = "rechead", free_tcp_endpoint()
    env = dict(os.environ, PYTHONUNBUFFERED="1", **NODE_ENV)
    procs = []

    def spawn(*argv):
        p = subprocess.Popen(snake(*argv), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True, env=env)
        procs.append(p)
        return p

    head_log = tmp_path / "head.log"
    try:
        recorder = spawn("record", "--robot", robot, "--out", str(tmp_path / "replayed.mcap"), "--serve-hub",
                         "--hub", hub)
        # --input-timeout 60: on a loaded machine the replay may lag a tick's feedback by more than the
        # run's 1 s, and a head that went on without it would broadcast something else (not a replay)
        with open(head_log, "w") as log:
            head = subprocess.Popen(
                snake("head", "--controller", meta["controller"], "--modules", str(N_MODULES), "--mode", "lockstep",
                      "--rate", repr(meta["rate"]), "--initial-phase", repr(meta["initial_phase"]), "--robot", robot,
                      "--hub", hub, "--input-timeout", "60"),
                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=log, text=True, start_new_session=True, env=env)
        procs.append(head)
        up = time.monotonic() + 120
        while time.monotonic() < up and " up: " not in head_log.read_text() and head.poll() is None:
            time.sleep(0.1)
        assert " up: " in head_log.read_text(), head_log.read_text()[-2000:]
        time.sleep(1.0)  # its subscriptions reach the hub's other peers after its token (loaded: slowly)
        replay = spawn("replay", str(tmp / "run.mcap"), "--robot", robot, "--only", "world/clock",
                       "--only", "module/*/feedback", "--follow-head", "--hub", hub)
        code, out, err = finish(replay, 150)
        assert code == 0, err[-2000:]
        report = json.loads(out.strip().splitlines()[-1])["replayed"]
        assert report["head_tick"] == round(DURATION * 200)
    finally:
        for p in procs[1:]:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs[1:]:
            if p.stdout is not None:
                finish(p, 20)
            else:
                p.wait(20)
        if procs and procs[0].poll() is None:
            os.killpg(procs[0].pid, signal.SIGTERM)
        code, _, err = finish(procs[0], 20)
        assert code == 0, err[-2000:]
    original, replayed = shape_by_tick(tmp / "run.mcap"), shape_by_tick(tmp_path / "replayed.mcap")
    # the head made every tick (head_tick above); the second recorder may drop a copy under load
    # (congestion DROP), but never has a tick the run had not, and misses few
    assert set(replayed) <= set(original), sorted(set(replayed) - set(original))[:5]
    missing = sorted(set(original) - set(replayed))
    assert len(missing) <= len(original) // 10, f"{len(missing)} broadcasts not recorded, from tick {missing[0]}"
    # The head is deterministic given its inputs: compare every broadcast made from a complete
    # recorded tick (all once the recorder lost nothing, the usual case; a copy dropped by a
    # publisher under heavy load ends the comparable part at that tick).
    incomplete = [k for k in range(len(original) - 1) if any((k, m) not in feedback_ticks(tmp / "run.mcap")
                                                             for m in range(0, N_MODULES, 2))]
    upto = incomplete[0] + 1 if incomplete else len(original)
    if upto < COMPARED_TICKS:
        pytest.skip(f"the recording lacks feedback of tick {upto - 1}: nothing to compare")
    compared = [k for k in range(upto) if k in replayed]
    assert len(compared) >= COMPARED_TICKS
    differ = [k for k in compared if original[k] != replayed[k]]
    assert not differ, f"ticks {differ[:5]} differ, e.g. {original[differ[0]]} vs {replayed[differ[0]]}"
    assert original[len(original) - 1]["amplitude"] != original[0]["amplitude"]  # it did comply: not trivial


def test_plot_of_the_recording_re_runs_the_same_path(run, tmp_path):
    import numpy as np
    from PIL import Image

    from deploy.recording.mcap_io import iter_recording
    from deploy.recording.plots import animate, from_recording, plot_top_view

    tmp, result = run
    data = from_recording(tmp / "run.mcap")
    commands = {(r.value["tick"], r.value["index"]) for r in iter_recording(tmp / "run.mcap")
                if r.schema == "MotorCommand"}
    ticks = round(DURATION * 200)
    missing = [k for k in range(ticks) if any((k, m) not in commands for m in range(N_MODULES))]
    # the path is sampled every 10 ticks; sample j is after tick 10 j - 1
    upto = len(result["trajectory"]["x"]) if not missing else missing[0] // 10 + 1
    if upto < 2:
        pytest.skip(f"three recordings lost a command of tick {missing[0]}: nothing to compare")
    np.testing.assert_array_equal(data.world["path"][:upto, 0], result["trajectory"]["x"][:upto])
    np.testing.assert_array_equal(data.world["path"][:upto, 1], result["trajectory"]["y"][:upto])
    if not missing:
        assert data.world["cycles_per_meter"] == result["cycles_per_meter"]
    assert sorted(data.torque) == list(range(N_MODULES)) and len(data.shape_t) >= ticks + 1 - len(missing)
    assert plot_top_view(data, tmp_path / "top_view.png").stat().st_size > 10_000
    with Image.open(animate(data, tmp_path / "body.gif")) as gif:
        assert gif.n_frames == len(data.world["frames"]) >= 10
    proc = start("plot", str(tmp / "run.mcap"), "--out", str(tmp_path / "cli"), "--no-sim")
    code, out, err = finish(proc, 90)
    assert code == 0, err[-2000:]
    assert {os.path.basename(p) for p in out.split()} == {"shape_parameters.png", "windows.png", "torques.png"}
