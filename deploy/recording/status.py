"""`snake status`: a live table of a running robot, from its tokens, feedback and head streams.

Per module: up/stale/down (liveliness token, and feedback younger than ``--stale-after``),
its status (ok, dead_reckoning, safe_stop, ...), loop rate, data age, torque, setpoint and
the head epoch it obeys. The head: id, epoch, active, time, window count, degraded,
rejections, and its newest broadcast: a shape-based head's ShapeState on head/shape (A_j,
omega_s,j of the windows on the body, Omega_t and its deviation), or a CPG head's CpgFeedback
on head/cpg (the offset epsilon, its rate and the mean signed torque). Refreshes every ``--interval`` s; ``--once`` prints one
snapshot after ``--settle`` s of listening and exits; ``--json`` prints one JSON object per
snapshot instead of the table (for scripts and tests).

Cheap on purpose: no Python callback on the data path (ring channels of
transport.session, drained once per refresh), so watching costs the robot nothing but
the copies Zenoh sends. A killed module's token is gone within ~20 ms, so it shows
``down`` at the next refresh. Data age is the time since this tool last saw a new
``seq`` from the module (so it is at most one refresh interval coarse).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from transport.args import positive


def parser() -> argparse.ArgumentParser:
    from transport.config import add_config_arguments

    ap = argparse.ArgumentParser(prog="snake status", description="Live table of a running robot.")
    ap.add_argument("--once", action="store_true", help="print one snapshot and exit")
    ap.add_argument("--json", action="store_true", help="one JSON object per snapshot instead of the table")
    ap.add_argument("--interval", type=positive, default=0.5, help="s between refreshes")
    ap.add_argument("--settle", type=positive, default=1.0, help="--once: listen this long (s) first")
    ap.add_argument("--modules", type=int, default=None, help="list modules 0..N-1 even if never seen")
    ap.add_argument("--stale-after", type=positive, default=0.5, help="feedback older than this (s) is stale")
    add_config_arguments(ap, mode_flag="--zenoh-mode")
    return ap


class StatusModel:
    """What the tool knows, updated by ``poll(now)``; ``snapshot(now)`` is a plain dict."""

    def __init__(self, session, robot: str, n_modules: int | None, stale_after: float):
        from transport import keys
        from transport.liveliness import LivelinessWatcher
        from transport.messages import CpgFeedback, HeadStatus, ModuleFeedback, ShapeState
        from transport.session import Decoded, Decoder, latest_per_key_subscriber, latest_value_subscriber

        self.robot, self.n, self.stale_after = robot, n_modules, stale_after
        self.watcher = LivelinessWatcher(session, robot)
        self.feedback = Decoded(latest_per_key_subscriber(session, keys.all_feedback(robot), capacity=1024),
                                Decoder(robot, ModuleFeedback, check_replay=False))
        self.head_status = Decoded(latest_value_subscriber(session, keys.head_status(robot)),
                                   Decoder(robot, HeadStatus, check_replay=False))
        self.head_shape = Decoded(latest_value_subscriber(session, keys.head_shape(robot)),
                                  Decoder(robot, ShapeState, check_replay=False))
        self.head_cpg = Decoded(latest_value_subscriber(session, keys.head_cpg(robot)),
                                Decoder(robot, CpgFeedback, check_replay=False))
        self.modules: dict[int, tuple] = {}  # index -> (feedback, when a new seq was last seen)
        self.status: tuple[Any, float] | None = None  # (HeadStatus, seen)
        self.shape: tuple[Any, float] | None = None  # (ShapeState, seen)
        self.cpg: tuple[Any, float] | None = None  # (CpgFeedback, seen)

    def poll(self, now: float) -> None:
        self.watcher.poll(now)
        for msg in self.feedback.take(now).values():
            old = self.modules.get(msg.index)
            if old is None or old[0].seq != msg.seq or old[0].stamp != msg.stamp:
                self.modules[msg.index] = (msg, now)
        got = self.head_status.latest(now)
        if got is not None:
            self.status = (got, now)
        got = self.head_shape.latest(now)
        if got is not None:
            self.shape = (got, now)
        got = self.head_cpg.latest(now)
        if got is not None:
            self.cpg = (got, now)

    def snapshot(self, now: float) -> dict:

        table = self.watcher.table
        tokens = {int(p.ident): p.alive for p in table.values() if p.role == "module" and p.ident.isdigit()}
        indices = set(tokens) | set(self.modules) | set(range(self.n or 0))
        rows = []
        for i in sorted(indices):
            fb, seen = self.modules.get(i, (None, None))
            age = now - seen if seen is not None else None
            alive = tokens.get(i)
            if alive is False or (alive is None and (age is None or age > self.stale_after)):
                state = "down"
            elif age is None or age > self.stale_after:
                state = "stale"
            else:
                state = "up"
            rows.append({"index": i, "state": state, "token": alive, "status": fb.status if fb else None,
                         "loop_rate_hz": fb.loop_rate_hz if fb else None, "age_s": age,
                         "torque": fb.torque if fb else None, "setpoint": fb.setpoint if fb else None,
                         "epoch": fb.shape_epoch if fb else None, "tick": fb.tick if fb else None})
        others = {f"{p.role}/{p.ident}": p.alive for p in table.values() if p.role != "module"}
        head = None
        if self.status is not None:
            hs, seen = self.status
            head = {"sender": hs.sender, "epoch": hs.epoch, "active": hs.active, "t": hs.t,
                    "n_windows": hs.n_windows, "degraded": hs.degraded, "alive": list(hs.alive),
                    "rejected": dict(hs.rejected), "age_s": now - seen}
        shape = None
        if self.shape is not None:
            ss, seen = self.shape
            on = [j for j in range(len(ss.omega_s)) if ss.edges[j + 1] > 0.0 and ss.edges[j] < 1.0]
            shape = {"sender": ss.sender, "epoch": ss.epoch, "t": ss.t, "tick": ss.tick, "basis": ss.basis,
                     "temporal_phase": ss.temporal_phase, "phase_deviation": ss.phase_deviation,
                     "windows_on_body": len(on),
                     "amplitude": [ss.amplitude[j] for j in on], "omega_s": [ss.omega_s[j] for j in on],
                     "edges": [ss.edges[j] for j in on] + ([ss.edges[on[-1] + 1]] if on else []),
                     "age_s": now - seen}
        cpg = None
        if self.cpg is not None:
            cf, seen = self.cpg
            cpg = {"sender": cf.sender, "epoch": cf.epoch, "t": cf.t, "tick": cf.tick, "cpg_offset": cf.cpg_offset,
                   "cpg_offset_rate": cf.cpg_offset_rate, "mean_signed_torque": cf.mean_signed_torque,
                   "age_s": now - seen}
        return {"robot": self.robot, "wall": time.time(), "modules": rows, "processes": others,
                "head": head, "shape": shape, "cpg": cpg,
                "up": sum(r["state"] == "up" for r in rows), "down": [r["index"] for r in rows if r["state"] == "down"]}

    def close(self) -> None:
        for x in (self.feedback, self.head_status, self.head_shape, self.head_cpg, self.watcher):
            x.close()


def _f(x, fmt: str, none: str = "-") -> str:
    return none if x is None else format(x, fmt)


def render(snap: dict) -> str:
    lines = [f"robot {snap['robot']}: {snap['up']}/{len(snap['modules'])} modules up"
             + (f", down {snap['down']}" if snap["down"] else "")
             + "   processes " + (" ".join(f"{k}:{'up' if v else 'down'}" for k, v in sorted(snap["processes"].items()))
                                  or "-")]
    h = snap["head"]
    if h:
        lines.append(f"head {h['sender']} epoch {h['epoch']} {'active' if h['active'] else 'standby'}  "
                     f"t {h['t']:.2f} s  windows {h['n_windows']}  {'DEGRADED' if h['degraded'] else 'ok'}  "
                     f"rejected {sum(h['rejected'].values())}  (status {1e3 * h['age_s']:.0f} ms old)")
    else:
        lines.append("head: no status heard")
    s = snap["shape"]
    if s:
        lines.append(f"shape {s['basis']} tick {s['tick']}  Ωt {s['temporal_phase']:.3f} rad  "
                     f"Ωt-ωT·t {s['phase_deviation']:+.3f} rad  windows on body {s['windows_on_body']}")
        lines.append("  A_j  " + " ".join(f"{a:.3f}" for a in s["amplitude"]))
        lines.append("  ωs_j " + " ".join(f"{w:.3f}" for w in s["omega_s"]))
    c = snap.get("cpg")
    if c:
        lines.append(f"cpg tick {c['tick']}  ε {c['cpg_offset']:+.3f} rad  dε/dt {c['cpg_offset_rate']:+.3f} rad/s  "
                     f"mean τ·sign(θ) {c['mean_signed_torque']:+.3f} N·m")
    lines.append(f"{'mod':>4} {'state':<6} {'status':<15} {'loop Hz':>8} {'age ms':>7} {'torque':>8} "
                 f"{'setpoint':>9} {'epoch':>5}")
    for r in snap["modules"]:
        lines.append(f"{r['index']:>4} {r['state']:<6} {r['status'] or '-':<15} {_f(r['loop_rate_hz'], '8.1f'):>8} "
                     f"{_f(None if r['age_s'] is None else 1e3 * r['age_s'], '7.0f'):>7} "
                     f"{_f(r['torque'], '+8.3f'):>8} {_f(r['setpoint'], '+9.3f'):>9} {_f(r['epoch'], '5d'):>5}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from transport.runtime import StopFlag
    from transport.session import ConfigError, config_from_args, open_session

    args = parser().parse_args(argv)
    try:
        conf = config_from_args(args)
    except (ValueError, ConfigError) as err:
        print(f"snake status: error: {err}", file=sys.stderr)
        return 2
    stop = StopFlag().install()
    tty = sys.stdout.isatty() and not args.json
    try:
        with open_session(conf) as session:
            model = StatusModel(session, args.robot, args.modules, args.stale_after)
            try:
                start = time.monotonic()
                if args.once:
                    while not stop and time.monotonic() - start < args.settle:
                        time.sleep(min(0.05, args.settle))
                        model.poll(time.monotonic())
                    _emit(model.snapshot(time.monotonic()), args.json, False)
                    return 0
                while not stop:
                    model.poll(time.monotonic())
                    _emit(model.snapshot(time.monotonic()), args.json, tty)
                    time.sleep(args.interval)
            finally:
                model.close()
    except ConfigError as err:
        print(f"snake status: error: {err}", file=sys.stderr)
        return 2
    return 0


def _emit(snap: dict, as_json: bool, tty: bool) -> None:
    if as_json:
        print(json.dumps(snap), flush=True)
    elif tty:
        print("\x1b[H\x1b[2J" + render(snap), flush=True)
    else:
        print(render(snap) + "\n", flush=True)


if __name__ == "__main__":
    sys.exit(main())
