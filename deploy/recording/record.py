"""`snake record`: every message of a robot's key space into an MCAP file (layout: deploy/recording/mcap_io.py).

A separate process with its own session, so recording never runs on a control
loop's thread or GIL. The subscriber's callback only stamps the receive time and
appends ``(ns, key, bytes)`` to a deque (no decoding, no I/O, no Zenoh call);
the main thread wakes every ``--period`` s, converts what waits to JSON and writes
it, and flushes the file every ``FLUSH_EVERY`` s (closing the open chunk: files are
chunked and indexed unless ``--no-chunk``). Publishers use congestion DROP,
so even a stalled recorder could only lose its own copies, never block a sender;
lost copies show as ``seq`` gaps in the final ``recording`` metadata.

Stops on SIGINT/SIGTERM (or after ``--duration`` s) and writes the summary; a
killed recorder leaves a file without summary that `snake replay`/`plot` still
read up to the last flush.
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import sys
import time
from pathlib import Path

from transport.args import json_object, positive

TOOL_ID = "recorder"


def parser() -> argparse.ArgumentParser:
    from transport.config import add_config_arguments

    ap = argparse.ArgumentParser(prog="snake record", description="Record a robot's key space to MCAP.")
    ap.add_argument("--out", type=Path, default=None, help="the MCAP file (default: snake-<robot>-<time>.mcap)")
    ap.add_argument("--id", default=TOOL_ID, help="this recorder's liveliness id (alive/tool/<id>)")
    ap.add_argument("--duration", type=positive, default=None, help="stop after this many s (default: on a signal)")
    ap.add_argument("--chunk", dest="chunked", action=argparse.BooleanOptionalAction, default=True,
                    help="zstd chunks with a message index (default); --no-chunk: one record per message, "
                         "uncompressed, no message index (a crash loses only the record it cuts)")
    ap.add_argument("--meta", type=json_object, default=None, help="run description stored as metadata 'run'")
    ap.add_argument("--period", type=positive, default=0.05, help="s between writes of what was received")
    add_config_arguments(ap, mode_flag="--zenoh-mode")
    return ap


def recorder_node(options, path: Path):
    """The launcher's recorder node for a run (deploy.launching.graph.RunOptions), its options as metadata."""
    from dataclasses import asdict

    from deploy.launching.graph import Node

    command = ("snake", "record", "--out", str(path), "--robot", options.robot, "--meta", json.dumps(asdict(options)))
    return Node("recorder", "tool", command, 0.0, ("**",), 0.0)


def wait_ready(session, robot: str, stop=None, ident: str = TOOL_ID, timeout: float = 30.0) -> bool:
    """True once the recorder's token is up (it subscribes before declaring it)."""
    from transport import keys

    deadline = time.monotonic() + timeout
    while not stop and time.monotonic() < deadline:
        if any(r.ok is not None for r in session.liveliness().get(keys.alive(robot, "tool", ident), timeout=0.5)):
            return True
        time.sleep(0.05)
    return False


def main(argv: list[str] | None = None) -> int:
    from deploy.recording.mcap_io import FLUSH_EVERY, McapLog
    from transport import keys
    from transport.liveliness import declare_alive
    from transport.runtime import StopFlag, setup_logging
    from transport.session import ConfigError, config_from_args, open_session

    args = parser().parse_args(argv)
    try:
        keys.alive(args.robot, "tool", args.id)
        conf = config_from_args(args)
    except (ValueError, ConfigError, keys.BadKey) as err:
        print(f"snake record: error: {err}", file=sys.stderr)
        return 2
    out = args.out or Path(f"snake-{args.robot}-{time.strftime('%Y%m%d-%H%M%S')}.mcap")
    log = setup_logging("record", False)
    stop = StopFlag().install()
    pending: collections.deque = collections.deque()
    append, clock = pending.append, time.time_ns

    def on_sample(sample) -> None:  # binding thread: stamp and queue, nothing else
        append((clock(), str(sample.key_expr), sample.payload.to_bytes(), None))

    import zenoh

    put_kind = zenoh.SampleKind.PUT

    def on_token(sample) -> None:
        append((clock(), str(sample.key_expr), None, sample.kind == put_kind))

    mlog = McapLog(out, chunked=args.chunked)
    if args.meta:
        mlog.metadata("run", args.meta)
    started = time.monotonic()
    try:
        with open_session(conf) as session:
            subs = [session.declare_subscriber(keys.everything(args.robot), on_sample),
                    session.liveliness().declare_subscriber(keys.all_alive(args.robot), on_token, history=True)]
            token = declare_alive(session, args.robot, "tool", args.id)
            log.info("recording %s to %s", keys.everything(args.robot), out)
            next_flush = time.monotonic() + FLUSH_EVERY
            while not stop and (args.duration is None or time.monotonic() - started < args.duration):
                time.sleep(args.period)
                _drain(pending, mlog)
                if time.monotonic() >= next_flush:
                    mlog.flush()
                    next_flush = time.monotonic() + FLUSH_EVERY
            token.undeclare()
            for sub in subs:
                sub.undeclare()
            _drain(pending, mlog)
    except ConfigError as err:
        print(f"snake record: error: {err}", file=sys.stderr)
        mlog.close()
        return 2
    import resource

    usage = resource.getrusage(resource.RUSAGE_SELF)
    mlog.metadata("recording", {"robot": args.robot, "messages": mlog.count, "raw": mlog.raw,
                                "cpu_s": round(usage.ru_utime + usage.ru_stime, 3),
                                "seq_gaps": mlog.gaps, "channels": len(mlog.channels),
                                "wall_s": round(time.monotonic() - started, 3), "pid": os.getpid()})
    mlog.close()
    log.info("wrote %d messages on %d channels to %s (%d seq gaps)", mlog.count, len(mlog.channels), out, mlog.gaps)
    print(json.dumps({"recorded": {"path": str(out), "messages": mlog.count, "channels": len(mlog.channels),
                                   "seq_gaps": mlog.gaps, "cpu_s": round(usage.ru_utime + usage.ru_stime, 3)}}),
          flush=True)
    return 0


def _drain(pending: collections.deque, mlog) -> None:
    pop = pending.popleft
    while pending:
        ns, key, payload, alive = pop()
        if payload is None:
            mlog.add_token(key, alive, ns)
        else:
            mlog.add(key, payload, ns)


if __name__ == "__main__":
    sys.exit(main())
