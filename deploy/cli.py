"""`snake deploy {certs,render,plan,push,status,rollback,wheelhouse,router}`: put the robot on its computers.

- ``certs -i INV``: the robot CA and one certificate per host (+ the operator's).
- ``render -i INV --out DIR``: every host's release files, locally, for review.
- ``plan -i INV``: what a push would change on each host (pyinfra ``--dry``: it
  connects and compares, it changes nothing).
- ``push -i INV [--wheel W] [--wheelhouse DIR]``: stage a new release on every
  host (phase 1: nothing switched if any host fails), switch all hosts to it and
  restart (phase 2), check health over Zenoh (phase 3); if the check fails, roll
  every host back to its previous release by itself and check again.
- ``status -i INV``: which processes are up, from Zenoh liveliness.
- ``rollback -i INV``: every host back to its previous release, then the check.
- ``wheelhouse --dest DIR``: download the base dependencies' wheels.
- ``router --config FILE``: the head host's router (what its unit runs).

The inventory is checked first: a bad one exits 2 before any host is
contacted. Exit codes: 0 done and healthy, 1 failed (rolled back if it could),
2 bad input.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Iterator

DEFAULT_INVENTORY = "robot.toml"


def _err(text: str) -> None:
    print(f"snake deploy: error: {text}", file=sys.stderr)


def _load(path: str):
    from deploy.inventory import InventoryError, load
    from deploy.render import render_all
    try:
        inv = load(path)
        rendered = render_all(inv)
    except InventoryError as exc:
        _err(str(exc))
        return None, None
    except ValueError as exc:
        _err(f"inventory {path}: {exc}")
        return None, None
    return inv, rendered


def _check_certs(inv) -> bool:
    from deploy.certs import OPERATOR
    certs = Path(inv.certs)
    missing = [f"{s}.{ext}" for s in ["ca", *sorted(inv.hosts), OPERATOR] for ext in ("pem", "key")
               if not (certs / f"{s}.{ext}").exists() and not (s == "ca" and ext == "key")]
    if missing:
        _err(f"certificates missing in {certs}: {', '.join(missing)} (run: snake deploy certs -i {inv.path})")
        return False
    return True


def _wheels(args, work: Path):
    from deploy.wheel import BuildError, build_wheel, collect, wheelhouse
    try:
        own = Path(args.wheel) if args.wheel else build_wheel(work / "own")
        if not own.is_file():
            raise BuildError(f"no such wheel: {own}")
        house = Path(args.wheelhouse) if args.wheelhouse else work / "wheelhouse"
        if not args.wheelhouse:
            wheelhouse(house)
        return collect(own, house)
    except BuildError as exc:
        _err(str(exc))
        return None


def _tail(text: str, lines: int = 40) -> str:
    return "\n".join(text.strip().splitlines()[-lines:])


def cmd_certs(args) -> int:
    from deploy.certs import ensure
    from deploy.render import identities
    inv, _ = _load(args.inventory)
    if inv is None:
        return 2
    written = ensure(Path(inv.certs), inv.robot, identities(inv), args.days, args.force)
    print(f"certificates in {inv.certs}: " + (f"wrote {', '.join(written)}" if written else "all present"))
    return 0


def cmd_render(args) -> int:
    inv, rendered = _load(args.inventory)
    if inv is None:
        return 2
    out = Path(args.out)
    for name, r in rendered.items():
        for rel, text in r.files.items():
            p = out / name / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(text)
    print(f"rendered {len(rendered)} hosts into {out}")
    return 0


def _summary(inv, rendered) -> str:
    lines = [f"robot {inv.robot}: {inv.modules} modules, {inv.controller} at {inv.rate_hz:g} Hz; "
             f"router {inv.router_endpoint()} (mutual TLS, access control); services by {inv.service_manager}"]
    for name, r in sorted(rendered.items()):
        host = inv.hosts[name]
        lines.append(f"  {name} {host.user}@{host.address}:{host.install_dir}  {', '.join(r.services)}")
    return "\n".join(lines)


@contextlib.contextmanager
def _new_release(args) -> Iterator[tuple | None]:
    """The inventory, a work directory, and the wheels, release id and Stage of the release to
    push from this tree, for the `with` block; None if the inventory, certificates or wheels
    are not usable (reported)."""
    from deploy.remote import Stage, release_id
    inv, rendered = _load(args.inventory)
    if inv is None or not _check_certs(inv):
        yield None
        return
    with tempfile.TemporaryDirectory(prefix="snake-deploy-") as tmp:
        work = Path(tmp)
        wheels = _wheels(args, work)
        if wheels is None:
            yield None
            return
        release = release_id(wheels.own)
        print(_summary(inv, rendered))
        yield inv, work, wheels, release, Stage(work, inv, rendered, wheels, release)


def cmd_plan(args) -> int:
    from deploy.remote import RemoteError, run
    with _new_release(args) as new:
        if new is None:
            return 2
        _, work, wheels, release, stage = new
        print(f"would stage and activate release {release} ({wheels.own.name}, deps {wheels.deps_hash})")
        try:
            proc = run(work, stage.write(), "plan", dry=True, verbose=args.verbose)
        except RemoteError as exc:
            _err(str(exc))
            return 1
        text = proc.stdout + proc.stderr
        if not args.verbose and "--> Detected changes" in text:
            text = text[text.index("--> Detected changes"):]
            text = text[:text.index("--> Disconnecting")] if "--> Disconnecting" in text else text
        print(text.rstrip())
        if proc.returncode != 0:
            _err(f"plan failed (pyinfra exit {proc.returncode}):\n{_tail(proc.stderr)}")
            return 1
    return 0


def _phase(work, inv_py, action, verbose, what) -> bool:
    from deploy.remote import RemoteError, run
    t0 = time.monotonic()
    try:
        proc = run(work, inv_py, action, verbose=verbose)
    except RemoteError as exc:
        _err(f"{what}: {exc}")
        return False
    if verbose:
        print(proc.stdout)
    if proc.returncode != 0:
        _err(f"{what} failed (pyinfra exit {proc.returncode}):\n{_tail(proc.stdout + proc.stderr)}")
        return False
    print(f"{what}: done ({time.monotonic() - t0:.1f} s)")
    return True


def _health(inv, label: str):
    from deploy.health import wait_healthy
    t0 = time.monotonic()
    health = wait_healthy(inv)
    print(f"health check ({label}): {'ok' if health.ok else 'FAILED'}: {health.text()} "
          f"({time.monotonic() - t0:.1f} s)")
    return health


def cmd_push(args) -> int:
    with _new_release(args) as new:
        if new is None:
            return 2
        inv, work, wheels, release, stage = new
        print(f"release {release}: {wheels.own.name} + {len(wheels.deps)} dependency wheels (deps {wheels.deps_hash})")
        inv_py = stage.write()
        if not _phase(work, inv_py, "stage", args.verbose, f"stage {release} on {len(inv.hosts)} hosts"):
            print("nothing was switched: every host still runs its current release")
            return 1
        activated = _phase(work, inv_py, "activate", args.verbose, f"activate {release}")
        if activated:
            health = _health(inv, release)
            if health.ok:
                print(f"pushed {release}")
                return 0
        print("rolling back every host to its previous release")
        if not _phase(work, inv_py, "rollback", args.verbose, "rollback"):
            _err("rollback failed: the robot may be running the failed release")
            return 1
        health = _health(inv, "after rollback")
        print(f"push of {release} failed; rolled back" + ("" if health.ok else " (and the previous release is not healthy either)"))
        return 1


def cmd_rollback(args) -> int:
    from deploy.remote import Stage, Wheels
    inv, rendered = _load(args.inventory)
    if inv is None or not _check_certs(inv):
        return 2
    with tempfile.TemporaryDirectory(prefix="snake-deploy-") as tmp:
        work = Path(tmp)
        dummy = work / "none.whl"
        dummy.write_bytes(b"")
        inv_py = Stage(work, inv, rendered, Wheels(dummy, ()), "rollback").write()
        if not _phase(work, inv_py, "rollback", args.verbose, "rollback"):
            return 1
    return 0 if _health(inv, "after rollback").ok else 1


def cmd_status(args) -> int:
    from deploy.health import snapshot
    from transport.session import ConfigError
    inv, _ = _load(args.inventory)
    if inv is None or not _check_certs(inv):
        return 2
    try:
        snap = snapshot(inv, args.timeout)
    except ConfigError as exc:
        _err(f"cannot reach the router at {inv.router_endpoint()}: {exc.reason}")
        return 1
    if args.json:
        print(json.dumps(snap, indent=1, sort_keys=True))
    else:
        for name, procs in sorted(snap["hosts"].items()):
            states = ", ".join(f"{p} {'up' if up else 'DOWN'}" for p, up in procs.items())
            print(f"{name:12s} {inv.hosts[name].address:16s} {states}")
        for sender, view in sorted(snap["heads"].items()):
            print(f"head {sender!r} ({'active' if view['active'] else 'standby'}, epoch {view['epoch']}) counts modules "
                  f"{view['alive']} alive{' (degraded)' if view['degraded'] else ''}")
        print("all up" if not snap["missing"] else f"missing: {', '.join(snap['missing'])}")
    return 0 if not snap["missing"] else 1


def cmd_wheelhouse(args) -> int:
    from deploy.wheel import BuildError, wheelhouse
    try:
        got = wheelhouse(Path(args.dest), args.requirement or None, args.platform, args.python_version)
    except BuildError as exc:
        _err(str(exc))
        return 1
    print("\n".join(str(p) for p in got))
    return 0


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="snake deploy", description="Deploy the robot to its computers.")
    sub = ap.add_subparsers(dest="command", required=True)

    def inv(p):
        p.add_argument("-i", "--inventory", default=DEFAULT_INVENTORY, help=f"inventory TOML (default {DEFAULT_INVENTORY})")
        return p

    p = inv(sub.add_parser("certs", help="robot CA and one certificate per host"))
    p.add_argument("--days", type=int, default=825)
    p.add_argument("--force", action="store_true", help="replace the CA and every certificate")
    p.set_defaults(func=cmd_certs)
    p = inv(sub.add_parser("render", help="write every host's release files locally"))
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_render)
    for name, func, text in (("plan", cmd_plan, "what a push would change (touches nothing)"),
                             ("push", cmd_push, "stage, switch, check health, roll back on failure")):
        p = inv(sub.add_parser(name, help=text))
        p.add_argument("--wheel", help="our wheel (default: build it from this checkout)")
        p.add_argument("--wheelhouse", help="directory of dependency wheels (default: pip download)")
        p.add_argument("--verbose", action="store_true", help="show pyinfra's full output")
        p.set_defaults(func=func)
    p = inv(sub.add_parser("status", help="which processes are up (Zenoh liveliness)"))
    p.add_argument("--timeout", type=float, default=2.0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_status)
    p = inv(sub.add_parser("rollback", help="every host back to its previous release"))
    p.add_argument("--verbose", action="store_true")
    p.set_defaults(func=cmd_rollback)
    p = sub.add_parser("wheelhouse", help="download the base dependencies' wheels")
    p.add_argument("--dest", required=True)
    p.add_argument("--platform", help="e.g. manylinux2014_aarch64")
    p.add_argument("--python-version", help="e.g. 3.11")
    p.add_argument("--requirement", action="append", help="instead of the installed versions of the base deps")
    p.set_defaults(func=cmd_wheelhouse)
    # `main` hands `router ...` to deploy.router before parsing (no pyinfra on the head computer);
    # the entry here lists it in `snake deploy --help`.
    p = sub.add_parser("router", help="the head host's Zenoh router (what its unit runs)", add_help=False)
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=_router)
    return ap


def _router(args: argparse.Namespace) -> int:
    from deploy.router import main as router_main
    return router_main(args.rest)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["router"]:  # the head computer: light, no pyinfra, no inventory
        from deploy.router import main as router_main
        return router_main(argv[1:])
    args = parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
