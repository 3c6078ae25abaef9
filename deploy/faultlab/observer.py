"""The fault lab's hub and observer: serve the hub endpoint, print what is seen as JSON lines.

Runs on the lab's "hub" host (`python -m deploy.faultlab.observer --listen tcp/10.x.0.1:7447`).
It is the meeting point every process connects to (gossip then makes the mesh),
and it reports, with ``time.monotonic()`` stamps, every liveliness token that
comes or goes and every change of a head's status (active, epoch, degraded,
modules alive). It reads only tokens and the 10 Hz HeadStatus, never the
control streams, so it costs the lab next to nothing.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from transport import keys
from transport.config import SessionSettings, build_config
from transport.inbox import Inbox
from transport.liveliness import LivelinessWatcher
from transport.messages import HeadStatus
from transport.runtime import StopFlag
from transport.session import Decoder, open_session


def emit(**fields) -> None:
    print(json.dumps({"t": time.monotonic(), **fields}, sort_keys=True), flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fault_observer")
    ap.add_argument("--listen", required=True, help="the hub endpoint, e.g. tcp/10.197.0.1:7447")
    ap.add_argument("--robot", default="sea")
    ap.add_argument("--lease-ms", type=int, default=None)
    args = ap.parse_args(argv)
    stop = StopFlag().install()
    conf = build_config(SessionSettings(robot=args.robot, hub=args.listen, serve_hub=True, listen=(args.listen,),
                                        lease_ms=args.lease_ms))
    with open_session(conf) as session:
        watcher = LivelinessWatcher(session, args.robot)
        inbox = Inbox(session, capacity=256)
        inbox.subscribe(keys.head_status(args.robot), "status")
        decoder = Decoder(args.robot, HeadStatus, check_replay=False)
        last: dict[str, tuple] = {}
        emit(event="ready")
        try:
            while not stop:
                d = inbox.get(0.01)
                now = time.monotonic()
                for p in watcher.poll(now):
                    emit(event="token", role=p.role, ident=p.ident, alive=p.alive)
                for d in ([d] if d is not None else []) + inbox.drain():
                    msg = decoder.decode(d.raw, now)
                    if msg is None:
                        continue
                    view = (msg.active, msg.epoch, msg.degraded, msg.alive)
                    if last.get(msg.sender) != view:
                        last[msg.sender] = view
                        emit(event="head_status", sender=msg.sender, active=msg.active, epoch=msg.epoch,
                             degraded=msg.degraded, alive=list(msg.alive), rejected=msg.rejected)
        finally:
            inbox.close()
            watcher.close()
    emit(event="stopped", rejected=decoder.counter.by_reason())
    return 0


if __name__ == "__main__":
    sys.exit(main())
