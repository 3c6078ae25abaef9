"""`snake replay FILE.mcap`: republish a recording on a robot's key space, original timing scaled.

Messages go out in file order, message i at ``start + (log_time_i - log_time_0) / rate``,
each as the msgpack bytes that were recorded (JSON channels are re-packed: bit-exact), on
the same key, or on another robot's key with ``--robot`` (the payload's ``robot`` field is
rewritten too). ``--only KEYEXPR`` (repeatable; relative ones such as
``module/*/feedback`` are under ``snake/<robot>/``) keeps only matching keys; liveliness
tokens are not replayed (a head fed by a replay sees no module tokens, so it waits for
every active module, as in the run).

Debugging the head against a real run ("the head alone"): start `snake head` with the
run's flags on a spare robot name, then::

    snake replay run.mcap --robot dbg --only world/clock --only 'module/*/feedback' --follow-head

``--wait-for head`` (implied by ``--follow-head``) waits for the head's token before the
first message. ``--follow-head`` paces a lockstep recording by the live head instead of
the clock: a ModuleFeedback of tick k goes out only once the head has broadcast tick k
(a ShapeState on head/shape, or for the CPG controllers a CpgFeedback on head/cpg),
as the modules answered in the run, so a head that is slower or faster than the original
still gets the same input sequence and (being deterministic) makes the same broadcasts.
It also sends the recording in tick order (the recorder's arrival order mixes links).

Publishers keep each stream's priority and express flag but use congestion BLOCK, not
the run's DROP: a replay sends bursts (a whole tick at once), and on a loaded machine
Zenoh's one-batch REAL_TIME queue then drops some of a burst (seen here: a tick's
feedback lost, the head stepping without it). Blocking stalls only the replay, never a
control loop, and a replay must not lose what it replays.
"""
from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

from transport.args import positive

FOLLOW_TIMEOUT = 5.0  # s to wait for the head to reach a tick before going on


def parser() -> argparse.ArgumentParser:
    from transport.config import add_config_arguments

    ap = argparse.ArgumentParser(prog="snake replay", description="Republish an MCAP recording.")
    ap.add_argument("file", type=Path, help="a recording of `snake record`")
    ap.add_argument("--rate", type=positive, default=1.0, help="speed factor: 2 plays twice as fast")
    ap.add_argument("--only", action="append", default=[], metavar="KEYEXPR",
                    help="replay only keys matching this key expression (repeatable)")
    ap.add_argument("--wait-for", choices=("head", "nothing"), default="nothing",
                    help="wait for this process's liveliness token before the first message")
    ap.add_argument("--follow-head", action="store_true",
                    help="lockstep: send feedback of tick k only after the live head broadcast tick k")
    ap.add_argument("--startup-timeout", type=positive, default=30.0)
    add_config_arguments(ap, mode_flag="--zenoh-mode")
    return ap


def head_broadcast_keys(robot: str) -> tuple[str, str]:
    """The keys a head broadcasts its ticks on: head/shape (shape-based) and head/cpg (CPGs)."""
    from transport import keys

    return keys.head_shape(robot), keys.head_cpg(robot)


def target_key(topic: str, source_robot: str, robot: str) -> str:
    prefix = f"snake/{source_robot}/"
    return f"snake/{robot}/" + topic[len(prefix):] if topic.startswith(prefix) else topic


def main(argv: list[str] | None = None) -> int:
    import zenoh

    from deploy.recording.mcap_io import JSON_ENCODING, iter_recording
    from transport import keys, protocol
    from transport.runtime import StopFlag, setup_logging
    from transport.messages import pack
    from transport.session import ENCODING, ConfigError, config_from_args, open_session

    args = parser().parse_args(argv)
    if not args.file.is_file():
        print(f"snake replay: error: no such file {args.file}", file=sys.stderr)
        return 2
    try:
        conf = config_from_args(args)
        only = [zenoh.KeyExpr(k if k.startswith("snake/") else f"snake/{args.robot}/{k}") for k in args.only]
    except (ValueError, ConfigError, zenoh.ZError) as err:
        print(f"snake replay: error: {err}", file=sys.stderr)
        return 2
    log = setup_logging("replay", False)
    stop = StopFlag().install()
    records = []
    for r in iter_recording(args.file):
        if r.schema == "Liveliness" or not r.topic.startswith("snake/"):
            continue
        records.append(r)
    if not records:
        print("snake replay: nothing to replay", file=sys.stderr)
        return 1
    if args.follow_head:
        records = by_tick(records)
    source_robot = records[0].topic.split("/")[1]
    head_tick = [-1]
    seen_tick = threading.Event()

    def on_shape(sample) -> None:
        try:
            tick = _tick_of(sample.payload.to_bytes())
        except Exception:
            return
        if tick > head_tick[0]:
            head_tick[0] = tick
            seen_tick.set()

    sent = skipped = 0
    try:
        with open_session(conf) as session:
            token = session.liveliness().declare_token(keys.alive(args.robot, "tool", "replay"))
            head_subs = [session.declare_subscriber(key, on_shape, allowed_origin=zenoh.Locality.REMOTE)
                         for key in head_broadcast_keys(args.robot)] if args.follow_head else []
            if args.follow_head or args.wait_for == "head":
                if not _wait_token(session, keys.all_alive(args.robot, "head"), args.startup_timeout, stop):
                    print("snake replay: no head came up", file=sys.stderr)
                    return 1
                time.sleep(0.2)  # its subscriptions reach us with its token; a margin for the rest
            pubs: dict[str, Any] = {}
            t0, wall0 = records[0].log_time, time.monotonic()
            for r in records:
                if stop:
                    break
                key = target_key(r.topic, source_robot, args.robot)
                if only and not any(k.intersects(zenoh.KeyExpr(key)) for k in only):
                    continue
                value = r.value if r.encoding == JSON_ENCODING else None
                if value is not None and source_robot != args.robot and "robot" in value:
                    value["robot"] = args.robot
                payload = pack(value) if value is not None else r.data
                if args.follow_head and r.schema == "ModuleFeedback" and value is not None:
                    deadline = time.monotonic() + FOLLOW_TIMEOUT
                    while head_tick[0] < value["tick"] and not stop and time.monotonic() < deadline:
                        seen_tick.wait(0.05)
                        seen_tick.clear()
                    if head_tick[0] < value["tick"]:
                        skipped += 1
                        log.warning("head did not reach tick %d within %.0f s", value["tick"], FOLLOW_TIMEOUT)
                else:
                    delay = wall0 + (r.log_time - t0) * 1e-9 / args.rate - time.monotonic()
                    if delay > 0 and not args.follow_head:
                        time.sleep(delay)
                pub = pubs.get(key)
                if pub is None:
                    try:
                        qos = protocol.stream(keys.parse(key).stream).qos
                    except (keys.BadKey, KeyError):
                        qos = protocol.STATUS_QOS
                    pub = session.declare_publisher(  # the run's QoS, but BLOCK: see the module docstring
                        key, encoding=ENCODING, express=qos == protocol.CONTROL,
                        priority=zenoh.Priority.REAL_TIME if qos == protocol.CONTROL else zenoh.Priority.DATA,
                        congestion_control=zenoh.CongestionControl.BLOCK)
                    pubs[key] = pub
                pub.put(payload)
                sent += 1
            time.sleep(0.1)  # let the last messages leave before the session closes
            for pub in pubs.values():
                pub.undeclare()
            for sub in head_subs:
                sub.undeclare()
            token.undeclare()
    except ConfigError as err:
        print(f"snake replay: error: {err}", file=sys.stderr)
        return 2
    print(json.dumps({"replayed": {"sent": sent, "follow_timeouts": skipped, "from": source_robot,
                                   "to": args.robot, "head_tick": head_tick[0]}}), flush=True)
    return 130 if stop else 0


def by_tick(records: list) -> list:
    """Lockstep records in tick order (stable): the recorder's arrival order mixes links, so a
    module's tick-k feedback may be logged after another's tick k+1; the run's causal order is by tick.
    A message without a tick keeps the tick of the one before it."""
    keyed, tick = [], -1
    for i, r in enumerate(records):
        value = r.value if r.encoding == "json" else None
        if isinstance(value, dict) and type(value.get("tick")) is int:
            tick = value["tick"]
        keyed.append((tick, i, r))
    keyed.sort(key=lambda x: (x[0], x[1]))
    return [r for _, _, r in keyed]


def _tick_of(payload: bytes) -> int:
    from transport.messages import unpack

    wire = unpack(payload)
    return int(wire["tick"]) if isinstance(wire, dict) and type(wire.get("tick")) is int else -1


def _wait_token(session, keyexpr: str, timeout: float, stop) -> bool:
    """True once some token matches ``keyexpr`` (a liveliness query, repeated)."""
    deadline = time.monotonic() + timeout
    while not stop and time.monotonic() < deadline:
        if any(r.ok is not None for r in session.liveliness().get(keyexpr, timeout=0.5)):
            return True
        time.sleep(0.1)
    return False


if __name__ == "__main__":
    sys.exit(main())
