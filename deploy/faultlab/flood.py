"""A message flood: bad messages on every key of a robot, from a lab host (an injector process).

Cycles through the kinds of garbage the receivers must reject and count
(transport/PROTOCOL.md, strict decoding): not msgpack, truncated, oversized,
wrong version, wrong robot in the payload, wrong message type, out of range
(a MotorCommand past the joint limit), and replays of real messages it
captured (old ``seq`` of a live sender). ``--rate`` bursts per second, one
message per key per burst. Prints one JSON line when it starts and, on
SIGTERM, one with what it sent by kind.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import msgpack
from typing import Any

from transport import keys, protocol
from transport.config import SessionSettings, build_config
from transport.runtime import StopFlag
from transport.session import declare_control_publisher, open_session

KINDS = ("malformed", "truncated", "oversized", "wrong_version", "wrong_robot", "wrong_message", "out_of_range",
         "replayed")


def garbage(kind: str, key: str, robot: str, captured: dict) -> bytes | None:
    """One bad payload of ``kind`` for ``key`` (None: nothing to replay yet)."""
    if kind == "malformed":
        return b"\xc1 not msgpack"
    if kind == "truncated":
        return b"\x85\xa4_msg"
    if kind == "oversized":
        return b"\x00" * 20000
    cls = protocol.message_for_key(key)
    if kind == "wrong_version":
        return msgpack.packb({"_msg": f"{cls.__name__}/99"})
    if kind == "wrong_message":
        return msgpack.packb({"_msg": "Nope/1"})
    if kind == "wrong_robot":
        real = captured.get(key)
        if real is None:
            return msgpack.packb({"_msg": f"{cls.__name__}/1", "robot": "intruder"})
        data = msgpack.unpackb(real)
        data["robot"] = "intruder"
        return msgpack.packb(data)
    if kind == "out_of_range":
        if "command" not in key:
            return None
        index = keys.parse(key, robot).index
        return msgpack.packb({"_msg": "MotorCommand/1", "robot": robot, "inc": 1, "index": index, "stamp": time.monotonic(),
                              "seq": 2**40, "tick": 0, "t": 0.0, "motor_angle": 3.0, "mode": "position"})
    if kind == "replayed":
        return captured.get(key)
    raise ValueError(kind)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fault_flood")
    ap.add_argument("--robot", default="sea")
    ap.add_argument("--modules", type=int, default=18)
    ap.add_argument("--hub", required=True)
    ap.add_argument("--listen", required=True)
    ap.add_argument("--rate", type=float, default=100.0, help="bursts per second (one message per key each)")
    args = ap.parse_args(argv)
    stop = StopFlag().install()
    conf = build_config(SessionSettings(robot=args.robot, hub=args.hub, listen=(args.listen,)))
    captured: dict[str, bytes] = {}
    sent: dict[str, int] = {}
    with open_session(conf) as s:
        targets = protocol.concrete_keys(args.robot, args.modules)

        def capture(sample) -> None:  # the first real (decodable) message of each key, for replays
            key = str(sample.key_expr)
            if key in captured:
                return
            data = sample.payload.to_bytes()
            try:
                ok = isinstance(msgpack.unpackb(data), dict)
            except Exception:  # noqa: BLE001 - another flooder's garbage, not a message
                ok = False
            if ok:
                captured[key] = data

        import zenoh

        sub: Any = s.declare_subscriber(keys.everything(args.robot), capture, allowed_origin=zenoh.Locality.REMOTE)
        pubs = {k: declare_control_publisher(s, k) for k in targets}
        print(json.dumps({"t": time.monotonic(), "event": "flood_started", "keys": len(pubs)}), flush=True)
        n, period = 0, 1.0 / args.rate
        next_t = time.monotonic()
        stop_capture = next_t + 2.0
        while not stop:
            if sub is not None and (len(captured) >= len(targets) or time.monotonic() > stop_capture):
                sub.undeclare()  # enough to replay; reading every control stream costs CPU
                sub = None
            kind = KINDS[n % len(KINDS)]
            for key, pub in pubs.items():
                payload = garbage(kind, key, args.robot, captured)
                if payload is not None:
                    pub.put(payload)
                    sent[kind] = sent.get(kind, 0) + 1
            n += 1
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))
        if sub is not None:
            sub.undeclare()
    print(json.dumps({"t": time.monotonic(), "event": "flood_stopped", "sent": sent}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
