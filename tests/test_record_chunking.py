"""Recordings are chunked and indexed by default; `--no-chunk` writes plain records.

The files are read back with the `mcap` library's seeking reader: a default recording has
zstd chunks, a chunk index and message indexes in its summary; a `--no-chunk` one has no
chunk at all (still a summary with its channels and statistics). Once through the writer
class, and once through `snake record` processes recording a publisher over Zenoh on
loopback.
"""
from __future__ import annotations

import os
import struct
import subprocess

import pytest

from systemrun import ROOT, finish, snake

pytest.importorskip("mcap", reason="snake record needs the sim extra (pip install -e '.[sim]')")

ROBOT = "chunkrec"
CHUNK_OPCODE = 0x06


def _feedback(i: int, seq: int) -> bytes:
    from transport.messages import ModuleFeedback, encode

    return encode(ModuleFeedback(robot=ROBOT, inc=1, index=i, stamp=1.0 + seq * 0.01, seq=seq, tick=seq, t=seq * 0.01,
                                 output_angle=0.1, motor_angle=0.2, torque=0.0, setpoint=0.1, status="ok",
                                 shape_seq=seq, shape_epoch=0, loop_rate_hz=100.0))


def _opcodes(data: bytes) -> list[int]:
    """Opcodes of the top-level records of an MCAP file, in file order."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        opcode, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        out.append(opcode)
        pos += 9 + length
        if opcode == 0x02:  # footer
            break
    return out


def _summary(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = list(reader.iter_messages(log_time_order=False))
    assert summary is not None, f"{path}: no summary"
    return summary, messages


def _assert_chunked(path, n_messages: int) -> None:
    summary, messages = _summary(path)
    assert len(messages) == n_messages == summary.statistics.message_count
    assert summary.chunk_indexes and summary.statistics.chunk_count == len(summary.chunk_indexes)
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert all(c.message_index_offsets for c in summary.chunk_indexes)  # a message index per chunk
    assert summary.channels and summary.schemas
    assert CHUNK_OPCODE in _opcodes(path.read_bytes())


def _assert_unchunked(path, n_messages: int) -> None:
    summary, messages = _summary(path)
    assert len(messages) == n_messages == summary.statistics.message_count
    assert summary.chunk_indexes == [] and summary.statistics.chunk_count == 0
    assert CHUNK_OPCODE not in _opcodes(path.read_bytes())


@pytest.mark.parametrize("chunked", [True, False])
def test_the_writer_chunks_and_indexes_unless_told_not_to(tmp_path, chunked):
    from deploy.recording.mcap_io import McapLog, iter_recording

    path = tmp_path / "log.mcap"
    log = McapLog(path) if chunked else McapLog(path, chunked=False)
    for seq in range(300):
        for i in range(3):
            log.add(f"snake/{ROBOT}/module/{i}/feedback", _feedback(i, seq), 10**9 + seq * 10**7 + i)
        if seq % 100 == 99:
            log.flush()
    log.add_token(f"snake/{ROBOT}/alive/module/0", True, 10**9)
    log.close()
    (_assert_chunked if chunked else _assert_unchunked)(path, 901)
    assert [r.value["seq"] for r in iter_recording(path) if r.schema == "ModuleFeedback"][:3] == [0, 0, 0]


PUBLISHER = r"""
import sys, time
import zenoh
from transport.config import SessionSettings, build_config
from transport.messages import ModuleFeedback, encode

hub, robot, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
session = zenoh.open(build_config(SessionSettings(robot=robot, hub=hub, serve_hub=True)))
pub = session.declare_publisher(f"snake/{robot}/module/0/feedback")
print("ready", flush=True)
seq, end = 0, time.monotonic() + seconds
while time.monotonic() < end:
    pub.put(encode(ModuleFeedback(robot=robot, inc=1, index=0, stamp=time.monotonic(), seq=seq, tick=seq, t=seq * 0.01,
                                  output_angle=0.1, motor_angle=0.2, torque=0.0, setpoint=0.1, status="ok",
                                  shape_seq=seq, shape_epoch=0, loop_rate_hz=100.0)))
    seq += 1
    time.sleep(0.01)
session.close()
"""


def test_snake_record_is_chunked_by_default_and_plain_with_no_chunk(tmp_path):
    from transport.config import free_tcp_endpoint
    from transport.testing import kill_group, read_line, spawn_python

    hub = free_tcp_endpoint()
    publisher = spawn_python(PUBLISHER, [hub, ROBOT, "8"], cwd=str(ROOT))
    recorders = {}
    try:
        assert read_line(publisher, 30) == "ready"
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        for name, extra in (("default", []), ("plain", ["--no-chunk"])):
            recorders[name] = subprocess.Popen(
                snake("record", "--robot", ROBOT, "--hub", hub, "--duration", "2.5",
                      "--out", str(tmp_path / f"{name}.mcap"), *extra),
                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, env=env)
        results = {name: finish(proc, 60) for name, proc in recorders.items()}
    finally:
        kill_group(publisher)
        for proc in recorders.values():
            kill_group(proc)
    for name, (code, _out, err) in results.items():
        assert code == 0, f"{name}: exit {code}\n{err[-2000:]}"
    from deploy.recording.mcap_io import iter_recording

    counts = {name: len(list(iter_recording(tmp_path / f"{name}.mcap"))) for name in results}
    assert all(n > 20 for n in counts.values()), counts  # at 100 Hz for about 2.5 s, tokens too
    _assert_chunked(tmp_path / "default.mcap", counts["default"])
    _assert_unchunked(tmp_path / "plain.mcap", counts["plain"])


def test_record_help_names_the_opt_out():
    proc = subprocess.run(snake("record", "--help"), cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "--no-chunk" in proc.stdout
