#!/usr/bin/env python3
"""snake-hostctl: the host-side half of a release switch (standard library only).

`snake deploy push` copies this file to ``<install_dir>/bin/snake-hostctl`` on
every host and runs it with the host's own Python, never from a release, so a
broken release cannot break its own rollback. Commands:

- ``activate RELEASE``: ``previous`` := the release ``current`` points at, then
  ``current`` := ``releases/RELEASE``, each by creating a new symlink and
  ``rename(2)``-ing it over the old one (atomic: a process or a reader sees the
  old or the new release, never a missing or half-written link); under systemd
  the release's units are installed into /etc/systemd/system; its kernel settings
  (``sysctl/``, deploy/tcp_tuning.py) are applied, and kept in /etc/sysctl.d under
  systemd. Then restarts.
- ``rollback``: ``current`` := ``previous`` (or the newest release older than
  current), the same way, then restarts.
- ``start | stop | restart``: the services of the current release
  (``config/host.json``: ``services``).
- ``status``: JSON (current, previous, releases, each service's state).
- ``prune --keep N``: delete old releases (never current or previous) and
  unused dependency environments.
- ``run UNIT``: internal; the stand-in supervisor (below).

Service managers: ``systemd`` (a real robot computer: ``systemctl``) or
``supervise``, for hosts whose PID 1 is not systemd (containers, the test hosts
in network namespaces). The stand-in runs exactly the unit file's
``ExecStart`` (with ``%i``), ``Environment`` and ``WorkingDirectory`` and
follows ``Restart=on-failure``/``RestartSec``/``StartLimitBurst`` and
``TimeoutStopSec``; one detached supervisor per service, its pid in
``run/<unit>.pid``, output in ``log/<unit>.log``. It does not apply the resource
limits or the sandboxing lines: those need systemd.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time

SYSTEMD_DIR = "/etc/systemd/system"
SYSCTL_DIR = "/etc/sysctl.d"
PROC_SYS = "/proc/sys"


# -- unit files -----------------------------------------------------------------------
def parse_unit(text: str) -> dict:
    """section -> {key: [values]} (repeated keys accumulate)."""
    out: dict = {}
    section = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            section = out.setdefault(line[1:-1], {})
            continue
        key, _, value = line.partition("=")
        if section is not None:
            section.setdefault(key.strip(), []).append(value.strip())
    return out


def parse_exec(line: str, instance: str | None) -> list[str]:
    """ExecStart to argv: systemd's quoting, %i, %% and $$."""
    words = shlex.split(line.replace("%%", "\x01").replace("%i", instance or ""))
    return [w.replace("\x01", "%").replace("$$", "$") for w in words]


def parse_environment(values: list[str]) -> dict:
    env = {}
    for value in values:
        for word in shlex.split(value):
            k, _, v = word.partition("=")
            env[k] = v
    return env


def unit_file(name: str) -> tuple[str, str | None]:
    """snake-module@3.service -> (snake-module@.service, "3")."""
    stem, _, suffix = name.rpartition(".")
    if "@" in stem:
        base, _, inst = stem.partition("@")
        return f"{base}@.{suffix}", inst
    return name, None


# -- layout ---------------------------------------------------------------------------
class Host:
    def __init__(self, root: str):
        self.root = os.path.abspath(root)
        self.current = os.path.join(self.root, "current")
        self.previous = os.path.join(self.root, "previous")
        self.releases = os.path.join(self.root, "releases")
        self.run = os.path.join(self.root, "run")
        self.log = os.path.join(self.root, "log")

    def release_of(self, link: str) -> str | None:
        if not os.path.islink(link):
            return None
        return os.path.basename(os.readlink(link).rstrip("/"))

    def manifest(self) -> dict:
        with open(os.path.join(self.current, "config", "host.json")) as f:
            return json.load(f)

    def all_releases(self) -> list[str]:
        if not os.path.isdir(self.releases):
            return []
        return sorted(d for d in os.listdir(self.releases) if os.path.isfile(os.path.join(self.releases, d, "RELEASE")))

    def switch(self, link: str, release: str) -> None:
        """Point ``link`` at releases/<release> atomically (symlink + rename)."""
        tmp = f"{link}.tmp-{os.getpid()}"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(os.path.join("releases", release), tmp)
        os.replace(tmp, link)


# -- the stand-in supervisor ------------------------------------------------------------
def _pidfile(h: Host, service: str) -> str:
    return os.path.join(h.run, f"{service}.pid")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie is not running
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _read_pid(path: str) -> int | None:
    try:
        with open(path) as f:
            return int(f.read().strip())
    except (OSError, ValueError):
        return None


def supervise(h: Host, service: str) -> int:
    """Run one service like systemd would (restart policy included) until SIGTERM."""
    template, instance = unit_file(service)
    with open(os.path.join(h.current, "units", template)) as f:
        unit = parse_unit(f.read())
    svc = unit.get("Service", {})
    argv = parse_exec(svc["ExecStart"][0], instance)
    env = dict(os.environ, **parse_environment(svc.get("Environment", [])))
    cwd = os.path.realpath(svc.get("WorkingDirectory", [h.current])[0])
    restart = svc.get("Restart", ["no"])[0]
    restart_sec = float(svc.get("RestartSec", ["1"])[0])
    stop_sec = float(svc.get("TimeoutStopSec", ["5"])[0])
    burst = int(unit.get("Unit", {}).get("StartLimitBurst", ["5"])[0])
    interval = float(unit.get("Unit", {}).get("StartLimitIntervalSec", ["10"])[0])
    stopping = False
    child: list[subprocess.Popen] = []

    def on_term(signum, frame):
        nonlocal stopping
        stopping = True
        if child and child[0].poll() is None:
            child[0].send_signal(signal.SIGTERM)

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)
    starts: list[float] = []
    code = 0
    while not stopping:
        now = time.monotonic()
        starts = [t for t in starts if now - t < interval] + [now]
        if len(starts) > burst:
            print(f"{service}: start request repeated too quickly, giving up", flush=True)
            return 1
        print(f"{service}: starting {' '.join(shlex.quote(a) for a in argv)}", flush=True)
        child[:] = [subprocess.Popen(argv, cwd=cwd, env=env, stdin=subprocess.DEVNULL)]
        while True:
            try:
                code = child[0].wait(timeout=0.5)
                break
            except subprocess.TimeoutExpired:
                if stopping:
                    try:
                        code = child[0].wait(timeout=stop_sec)
                    except subprocess.TimeoutExpired:
                        child[0].kill()
                        code = child[0].wait()
                    break
        print(f"{service}: exited with {code}", flush=True)
        if stopping or restart == "no" or (restart == "on-failure" and code == 0):
            break
        deadline = time.monotonic() + restart_sec
        while not stopping and time.monotonic() < deadline:
            time.sleep(0.05)
    return 0 if stopping else code


def start_supervised(h: Host, service: str) -> None:
    os.makedirs(h.run, exist_ok=True)
    os.makedirs(h.log, exist_ok=True)
    pid = _read_pid(_pidfile(h, service))
    if pid and _alive(pid):
        return
    log = open(os.path.join(h.log, f"{service}.log"), "ab")
    proc = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--root", h.root, "run", service],
                            stdin=subprocess.DEVNULL, stdout=log, stderr=log, start_new_session=True,
                            close_fds=True)
    log.close()
    with open(_pidfile(h, service) + ".tmp", "w") as f:
        f.write(str(proc.pid))
    os.replace(_pidfile(h, service) + ".tmp", _pidfile(h, service))


def stop_supervised(h: Host, service: str, grace: float = 8.0) -> None:
    path = _pidfile(h, service)
    pid = _read_pid(path)
    if pid and _alive(pid):
        try:
            os.killpg(pid, signal.SIGTERM)  # the supervisor leads its own group: it and its child
        except ProcessLookupError:
            pass
        deadline = time.monotonic() + grace
        while _alive(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        if _alive(pid):
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    if os.path.exists(path):
        os.unlink(path)


def known_services(h: Host) -> list[str]:
    """Services with a pid file (supervise) - what is running now, whatever release it came from."""
    if not os.path.isdir(h.run):
        return []
    return sorted(f[:-4] for f in os.listdir(h.run) if f.endswith(".service.pid"))


# -- commands -------------------------------------------------------------------------
def _systemctl(*args: str) -> None:
    subprocess.run(["systemctl", *args], check=True)


def install_units(h: Host) -> None:
    units = os.path.join(h.current, "units")
    for name in sorted(os.listdir(units)):
        shutil.copyfile(os.path.join(units, name), os.path.join(SYSTEMD_DIR, name + ".tmp"))
        os.replace(os.path.join(SYSTEMD_DIR, name + ".tmp"), os.path.join(SYSTEMD_DIR, name))
    _systemctl("daemon-reload")


def parse_sysctl(text: str) -> dict[str, str]:
    """A sysctl.d file's ``key = value`` lines."""
    out = {}
    for raw in text.splitlines():
        line = raw.strip()
        if line and not line.startswith(("#", ";")):
            key, _, value = line.partition("=")
            out[key.strip()] = value.strip()
    return out


def apply_sysctls(h: Host, systemd: bool, proc_sys: str = PROC_SYS, sysctl_dir: str = SYSCTL_DIR) -> dict:
    """The release's kernel settings (deploy/tcp_tuning.py), now and, under systemd, at every boot.

    Written to /proc/sys directly (no procps needed; in a network namespace they are that
    namespace's). A setting the host refuses is reported, not fatal: the robot runs without it,
    only its TCP loss recovery is slower.
    """
    conf_dir = os.path.join(h.current, "sysctl")
    if not os.path.isdir(conf_dir):
        return {}
    applied, refused = {}, {}
    for name in sorted(os.listdir(conf_dir)):
        path = os.path.join(conf_dir, name)
        with open(path) as f:
            settings = parse_sysctl(f.read())
        if systemd:
            try:
                shutil.copyfile(path, os.path.join(sysctl_dir, name + ".tmp"))
                os.replace(os.path.join(sysctl_dir, name + ".tmp"), os.path.join(sysctl_dir, name))
            except OSError as err:  # applied below all the same, only not kept for the next boot
                refused[f"{sysctl_dir}/{name}"] = err.strerror or str(err)
                print(f"snake-hostctl: warning: {name} not kept in {sysctl_dir}: {err}", file=sys.stderr)
        for key, value in settings.items():
            try:
                fd = os.open(os.path.join(proc_sys, *key.split(".")), os.O_WRONLY | os.O_TRUNC)  # never creates one
                try:
                    os.write(fd, value.encode())
                finally:
                    os.close(fd)
                applied[key] = value
            except OSError as err:
                refused[key] = err.strerror or str(err)
                print(f"snake-hostctl: warning: {key} = {value} not applied: {refused[key]}", file=sys.stderr)
    return {"applied": applied, "refused": refused}


def install_current(h: Host) -> dict:
    """What the current release puts outside its directory: units (systemd) and kernel settings."""
    systemd = h.manifest()["service_manager"] == "systemd"
    if systemd:
        install_units(h)
    return apply_sysctls(h, systemd)


def stop(h: Host, old_services: list[str] | None = None) -> None:
    try:
        m = h.manifest()
    except OSError:
        m = {"service_manager": "supervise", "services": []}
    services = list(dict.fromkeys((old_services or []) + m["services"]))
    if m["service_manager"] == "systemd":
        if services:
            subprocess.run(["systemctl", "stop", *services], check=False)
    else:
        for s in reversed(sorted(set(services) | set(known_services(h)), key=_order)):
            stop_supervised(h, s)


def _order(service: str) -> int:
    return 0 if service.startswith("snake-router") else 1 if service.startswith(("snake-head", "snake-standby")) else 2


def start(h: Host, old_services: list[str] | None = None) -> None:
    m = h.manifest()
    if m["service_manager"] == "systemd":
        gone = [s for s in (old_services or []) if s not in m["services"]]
        if gone:  # e.g. a module moved to another computer: it must not come back at boot
            subprocess.run(["systemctl", "disable", *gone], check=False)
        _systemctl("enable", *m["services"])
        _systemctl("restart", *m["services"])
    else:
        for s in sorted(m["services"], key=_order):
            start_supervised(h, s)


def status(h: Host) -> dict:
    services: dict[str, str] = {}
    out = {"current": h.release_of(h.current), "previous": h.release_of(h.previous),
           "releases": h.all_releases(), "services": services}
    try:
        m = h.manifest()
    except OSError:
        return out
    for s in m["services"]:
        if m["service_manager"] == "systemd":
            r = subprocess.run(["systemctl", "is-active", s], capture_output=True, text=True)
            services[s] = r.stdout.strip() or "unknown"
        else:
            pid = _read_pid(_pidfile(h, s))
            services[s] = "active" if pid and _alive(pid) else "inactive"
    return out


def activate(h: Host, release: str) -> dict:
    if release not in h.all_releases():
        raise SystemExit(f"snake-hostctl: no complete release {release!r} in {h.releases}")
    old = h.release_of(h.current)
    old_services = _services_of(h, old)
    stop(h, old_services)
    if old and old != release:
        h.switch(h.previous, old)
    h.switch(h.current, release)
    sysctl = install_current(h)
    start(h, old_services)
    return dict(status(h), sysctl=sysctl)


def _services_of(h: Host, release: str | None) -> list[str]:
    if not release:
        return []
    try:
        with open(os.path.join(h.releases, release, "config", "host.json")) as f:
            return json.load(f)["services"]
    except (OSError, ValueError, KeyError):
        return []


def rollback(h: Host) -> dict:
    cur = h.release_of(h.current)
    target = h.release_of(h.previous)
    releases = h.all_releases()
    if target not in releases or target == cur:
        older = [r for r in releases if cur is None or r < cur]
        target = older[-1] if older else None
    if target is None:
        raise SystemExit("snake-hostctl: no release to roll back to")
    old_services = _services_of(h, cur)
    stop(h, old_services)
    h.switch(h.current, target)
    if cur:
        h.switch(h.previous, cur)  # a second rollback returns (a roll forward)
    sysctl = install_current(h)
    start(h, old_services)
    return dict(status(h), sysctl=sysctl)


def prune(h: Host, keep: int) -> list[str]:
    keep_set = {h.release_of(h.current), h.release_of(h.previous)}
    releases = h.all_releases()
    removed = []
    for r in releases[:-keep] if keep > 0 else releases:
        if r not in keep_set:
            shutil.rmtree(os.path.join(h.releases, r))
            removed.append(r)
    # incomplete releases (a push that died half-way) are removed too
    if os.path.isdir(h.releases):
        for d in os.listdir(h.releases):
            if d not in releases and d not in keep_set:
                shutil.rmtree(os.path.join(h.releases, d), ignore_errors=True)
    used = set()
    for r in h.all_releases():
        try:
            with open(os.path.join(h.releases, r, "RELEASE")) as f:
                used.add(json.load(f).get("deps"))
        except (OSError, ValueError):
            pass
    envs = os.path.join(h.root, "envs")
    if os.path.isdir(envs):
        for e in os.listdir(envs):
            if e not in used and not e.endswith(".tmp"):
                shutil.rmtree(os.path.join(envs, e), ignore_errors=True)
    return removed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="snake-hostctl", description=__doc__.split("\n")[0])
    ap.add_argument("--root", required=True, help="install_dir of this host")
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("activate").add_argument("release")
    sub.add_parser("rollback")
    for name in ("start", "stop", "restart", "status"):
        sub.add_parser(name)
    sub.add_parser("prune").add_argument("--keep", type=int, default=3)
    sub.add_parser("run").add_argument("service")
    args = ap.parse_args(argv)
    h = Host(args.root)
    if args.command == "run":
        return supervise(h, args.service)
    if args.command == "activate":
        result = activate(h, args.release)
    elif args.command == "rollback":
        result = rollback(h)
    elif args.command == "start":
        start(h)
        result = status(h)
    elif args.command == "stop":
        stop(h)
        result = status(h)
    elif args.command == "restart":
        stop(h)
        start(h)
        result = status(h)
    elif args.command == "prune":
        result = {"removed": prune(h, args.keep)}
    else:
        result = status(h)
    print(json.dumps(result, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
