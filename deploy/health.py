"""Who is up, read from Zenoh liveliness through the head host's router (operator certificate).

`snake deploy status` prints it; `snake deploy push` uses :func:`wait_healthy` as
its health check: every expected process (the head, the standby if any, every
module) must hold its liveliness token, continuously, for ``settle`` seconds,
within ``timeout`` seconds. A process that starts and crashes (a broken
release) never passes: its token is missing, or vanishes during the settle time.
The judgement is a pure function of the events and ``now`` (:func:`judge`).
"""
from __future__ import annotations

import json
import time
from typing import Any
from dataclasses import dataclass

from deploy.inventory import Inventory
from transport import keys


@dataclass(frozen=True)
class Health:
    ok: bool
    up: tuple[str, ...]  # "head/head", "module/3", ...
    missing: tuple[str, ...]
    unstable: tuple[str, ...]  # seen alive but for less than settle
    error: str = ""

    def text(self) -> str:
        if self.error:
            return self.error
        parts = [f"up: {', '.join(self.up) or 'nothing'}"]
        if self.missing:
            parts.append(f"missing: {', '.join(self.missing)}")
        if self.unstable:
            parts.append(f"not yet stable: {', '.join(self.unstable)}")
        return "; ".join(parts)


def expected(inv: Inventory) -> list[str]:
    out = ["head/head"] + (["standby/standby"] if inv.standby else [])
    return out + [f"module/{i}" for i in range(inv.modules)]


def judge(want: list[str], since: dict[str, float], now: float, settle: float) -> Health:
    """since: token -> when it was last seen appearing (absent: not alive now)."""
    up = tuple(t for t in want if t in since and now - since[t] >= settle)
    unstable = tuple(t for t in want if t in since and now - since[t] < settle)
    missing = tuple(t for t in want if t not in since)
    return Health(not missing and not unstable, up, missing, unstable)


def _token_name(robot: str, key: str) -> str | None:
    try:
        info = keys.parse(key, robot)
    except keys.BadKey:
        return None
    return f"{info.role}/{info.ident}" if info.role else None


def operator_session(inv: Inventory):
    import zenoh

    from deploy.render import operator_config
    from transport.session import open_session
    return open_session(zenoh.Config.from_json5(json.dumps(operator_config(inv, inv.certs))))


def wait_healthy(inv: Inventory, timeout: float | None = None, settle: float | None = None,
                 clock=time.monotonic) -> Health:
    """Watch the robot's tokens until all are stably up (ok) or the timeout passes."""
    import zenoh

    from transport.session import ConfigError
    timeout = inv.health_timeout_s if timeout is None else timeout
    settle = inv.health_settle_s if settle is None else settle
    want = expected(inv)
    start = clock()
    deadline = start + timeout
    last_error = ""
    while clock() < deadline:  # the router itself may be restarting: retry the session
        try:
            with operator_session(inv) as session:
                sub = session.liveliness().declare_subscriber(keys.all_alive(inv.robot),
                                                              zenoh.handlers.FifoChannel(1024), history=True)
                since: dict[str, float] = {}
                while True:
                    now = clock()
                    while (sample := sub.try_recv()) is not None:
                        name = _token_name(inv.robot, str(sample.key_expr))
                        if name is None:
                            continue
                        if sample.kind == zenoh.SampleKind.PUT:
                            since.setdefault(name, now)
                        else:
                            since.pop(name, None)
                    health = judge(want, since, now, settle)
                    if health.ok or now >= deadline:
                        return health
                    if not session.info.routers_zid():
                        last_error = "lost the router"
                        break
                    time.sleep(0.05)
        except ConfigError as exc:
            last_error = f"cannot reach the router at {inv.router_endpoint()}: {exc.reason}"
            time.sleep(0.5)
    return Health(False, (), tuple(want), (), last_error or "timed out")


def snapshot(inv: Inventory, timeout: float = 2.0) -> dict:
    """The tokens alive now (liveliness query), by host, and each head's own view (its HeadStatus)."""
    from transport.messages import HeadStatus
    from transport.session import Decoded, Decoder, latest_per_key_subscriber
    heads: dict[str, Any] = {}
    with operator_session(inv) as session:
        status = Decoded(latest_per_key_subscriber(session, keys.head_status(inv.robot)),
                         Decoder(inv.robot, HeadStatus))
        alive = set()
        for reply in session.liveliness().get(keys.all_alive(inv.robot), timeout=timeout):
            if reply.ok is not None:
                name = _token_name(inv.robot, str(reply.ok.key_expr))
                if name:
                    alive.add(name)
        deadline = time.monotonic() + min(timeout, 1.0)  # HeadStatus comes at about 10 Hz
        while time.monotonic() < deadline and not heads:
            time.sleep(0.05)
            for msg in status.take(time.monotonic()).values():
                heads[msg.sender] = {"active": msg.active, "epoch": msg.epoch, "alive": list(msg.alive),
                                     "degraded": msg.degraded}
    rows = {}
    for name, host in inv.hosts.items():
        procs = {}
        if name == inv.head:
            procs["head/head"] = "head/head" in alive
        if name == inv.standby:  # after a take-over the standby holds a head token
            procs["standby/standby"] = bool({"standby/standby", "head/standby"} & alive)
        for i in host.modules:
            procs[f"module/{i}"] = f"module/{i}" in alive
        rows[name] = procs
    if "head/standby" in alive:
        alive.add("standby/standby")
    return {"alive": sorted(alive), "hosts": rows, "missing": [t for t in expected(inv) if t not in alive],
            "heads": heads}
