"""The robot's inventory: which computer runs what, checked before any host is touched.

A TOML file (example: ``deploy/inventory.example.toml``)::

    robot = "sea"               # key space snake/<robot>/
    modules = 18                # indices 0..modules-1, each on exactly one host
    controller = "amp-wave-phase"
    rate_hz = 200.0             # control rate of head and modules
    input_timeout_s = 1.0       # deadlines handed to every process
    feedback_timeout_s = 0.05
    lease_ms = 1000             # Zenoh link lease (dead-peer detection)
    zenoh_port = 7447           # the head host's router listens here (TLS)
    service_manager = "systemd" # or "supervise" (hosts whose PID 1 is not systemd)
    python = "/usr/bin/python3" # the interpreter the release venvs are made from
    certs = "certs"             # certificate directory (snake deploy certs), relative to this file

    [ssh]                       # defaults for every host
    user = "root"
    key = "~/.ssh/id_ed25519"
    known_hosts = "~/.ssh/known_hosts"

    [head]
    host = "head"               # a name under [hosts]
    # standby = "head"          # optional second head process (needs `snake head --standby`)

    [hosts.head]
    address = "192.168.50.10"
    install_dir = "/opt/snake"

    [hosts.m0]
    address = "192.168.50.11"
    modules = [0, 1, 2]         # module indices this computer runs (one process each)
    # motor_device = "/dev/snake-motor%i"  # the one device a module unit may open (%i: its index),
                                           # or "socketcan"; none: the units see no device at all

`load(path)` returns an :class:`Inventory` or raises :class:`InventoryError`
listing every problem found (each one line: where, what, and what would be
valid). Nothing here opens a connection: a bad inventory never reaches a host.
"""
from __future__ import annotations

import ipaddress
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from transport import keys

SERVICE_MANAGERS = ("systemd", "supervise")
MAX_MODULES = 256
_HOST_NAME = re.compile(r"^[a-z0-9]([a-z0-9-]{0,30}[a-z0-9])?$")
_DNS = re.compile(r"^(?=.{1,253}$)([A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")
_USER = re.compile(r"^[a-z_][a-z0-9_-]{0,31}$")
RESERVED_HOSTS = ("operator", "ca")  # certificate file stems used by `snake deploy certs`

TOP_KEYS = {"robot", "modules", "controller", "rate_hz", "input_timeout_s", "feedback_timeout_s", "lease_ms",
            "zenoh_port", "service_manager", "python", "certs", "ssh", "head", "hosts", "health_timeout_s",
            "health_settle_s", "keep_releases", "overrides"}
SSH_KEYS = {"user", "port", "key", "known_hosts"}
HEAD_KEYS = {"host", "standby"}
HOST_KEYS = {"address", "modules", "install_dir", "user", "port", "key", "known_hosts", "python",
             "service_user", "motor_device"}
#: a module's motor device node (``%i``: the module index), or "socketcan" (a CAN interface, no device node)
_MOTOR_DEVICE = re.compile(r"^(/dev/[A-Za-z0-9._/%-]+|socketcan)$")


class InventoryError(ValueError):
    """Every problem of an inventory, one per line."""

    def __init__(self, path: str, problems: list[str]):
        self.path = path
        self.problems = problems
        super().__init__(f"inventory {path}: " + (problems[0] if len(problems) == 1 else
                         f"{len(problems)} problems\n" + "\n".join(f"  - {p}" for p in problems)))


@dataclass(frozen=True)
class HostSpec:
    name: str
    address: str
    modules: tuple[int, ...]
    install_dir: str
    user: str
    port: int
    key: str | None
    known_hosts: str | None
    python: str
    service_user: str
    roles: tuple[str, ...]  # "router", "head", "standby", "module" (in that order)
    motor_device: str | None = None  # the module units' one device (DeviceAllow=), or "socketcan"


@dataclass(frozen=True)
class Inventory:
    path: str
    robot: str
    modules: int
    controller: str
    rate_hz: float
    input_timeout_s: float
    feedback_timeout_s: float
    lease_ms: int
    zenoh_port: int
    service_manager: str
    certs: str
    head: str
    standby: str | None
    hosts: dict[str, HostSpec]
    health_timeout_s: float = 30.0
    health_settle_s: float = 2.0
    keep_releases: int = 3
    overrides: dict | None = None
    extra: dict = field(default_factory=dict)

    @property
    def head_host(self) -> HostSpec:
        return self.hosts[self.head]

    def host_of_module(self, index: int) -> str:
        return next(h.name for h in self.hosts.values() if index in h.modules)

    def router_endpoint(self) -> str:
        return f"tls/{_ep_host(self.head_host.address)}:{self.zenoh_port}"


def _ep_host(address: str) -> str:
    return f"[{address}]" if ":" in address else address


class _Checker:
    def __init__(self):
        self.problems: list[str] = []

    def add(self, text: str) -> None:
        self.problems.append(text)

    def unknown(self, where: str, table: dict, allowed: set) -> None:
        for k in sorted(set(table) - allowed):
            self.add(f"{where}: unknown key {k!r} (known: {', '.join(sorted(allowed))})")

    def get(self, table: dict, key: str, kind, where: str, default=None, required=False):
        if key not in table:
            if required:
                self.add(f"{where}: missing {key!r}")
            return default
        value = table[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if isinstance(value, bool) and bool not in kinds or not isinstance(value, kinds):
            names = " or ".join(k.__name__ for k in kinds)
            self.add(f"{where}.{key}: must be {names}, got {type(value).__name__} {value!r}")
            return default
        return value


def _address(text: str) -> bool:
    try:
        ipaddress.ip_address(text)
        return True
    except ValueError:
        return bool(_DNS.match(text)) and not text.replace(".", "").isdigit()


def _positive(c: _Checker, value, where: str) -> None:
    if value is not None and not (value > 0 and math.isfinite(value)):
        c.add(f"{where}: must be a positive number, got {value}")


def parse(text: str, path: str = "<inventory>", base_dir: Path | None = None) -> Inventory:
    """Check an inventory's text; raise InventoryError with every problem."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InventoryError(path, [f"not valid TOML: {exc}"]) from None
    base = base_dir or Path(path).resolve().parent
    c = _Checker()
    c.unknown("top level", data, TOP_KEYS)

    robot = c.get(data, "robot", str, "top level", required=True)
    if robot is not None:
        try:
            keys.robot_name(robot)
        except keys.BadKey as exc:
            c.add(f"robot: {exc}")
    n = c.get(data, "modules", int, "top level", required=True)
    if n is not None and not 2 <= n <= MAX_MODULES:
        c.add(f"modules: a robot has 2..{MAX_MODULES} modules, got {n}")
        n = None
    controller = c.get(data, "controller", str, "top level", "amp-wave-phase")
    rate = c.get(data, "rate_hz", (int, float), "top level", 200.0)
    _positive(c, rate, "rate_hz")
    input_timeout = c.get(data, "input_timeout_s", (int, float), "top level", 1.0)
    _positive(c, input_timeout, "input_timeout_s")
    feedback_timeout = c.get(data, "feedback_timeout_s", (int, float), "top level", 0.05)
    _positive(c, feedback_timeout, "feedback_timeout_s")
    lease = c.get(data, "lease_ms", int, "top level", 1000)
    if lease is not None and not 100 <= lease <= 60000:
        c.add(f"lease_ms: must be 100..60000, got {lease}")
    port = c.get(data, "zenoh_port", int, "top level", 7447)
    if port is not None and not 1 <= port <= 65535:
        c.add(f"zenoh_port: must be 1..65535, got {port}")
    manager = c.get(data, "service_manager", str, "top level", "systemd")
    if manager is not None and manager not in SERVICE_MANAGERS:
        c.add(f"service_manager: must be one of {', '.join(SERVICE_MANAGERS)}, got {manager!r}")
    python = c.get(data, "python", str, "top level", "/usr/bin/python3")
    certs = c.get(data, "certs", str, "top level", "certs")
    health_timeout = c.get(data, "health_timeout_s", (int, float), "top level", 30.0)
    _positive(c, health_timeout, "health_timeout_s")
    settle = c.get(data, "health_settle_s", (int, float), "top level", 2.0)
    _positive(c, settle, "health_settle_s")
    keep = c.get(data, "keep_releases", int, "top level", 3)
    if keep is not None and keep < 2:
        c.add(f"keep_releases: must be at least 2 (the current release and one to roll back to), got {keep}")
    overrides = c.get(data, "overrides", dict, "top level", None)

    ssh = c.get(data, "ssh", dict, "top level", {}) or {}
    c.unknown("[ssh]", ssh, SSH_KEYS)
    head_table = c.get(data, "head", dict, "top level", None, required=True) or {}
    c.unknown("[head]", head_table, HEAD_KEYS)
    hosts_table = c.get(data, "hosts", dict, "top level", None, required=True) or {}
    if "hosts" in data and not hosts_table:
        c.add("[hosts]: no hosts")

    hosts: dict[str, dict] = {}
    placed: dict[int, str] = {}
    places: dict[tuple[str, str], str] = {}
    for name, table in hosts_table.items():
        where = f"[hosts.{name}]"
        if not _HOST_NAME.match(name):
            c.add(f"{where}: host names are lower-case letters, digits and '-', 1..32 characters")
        elif name in RESERVED_HOSTS:
            c.add(f"{where}: the name {name!r} is reserved for a certificate file")
        if not isinstance(table, dict):
            c.add(f"{where}: must be a table")
            continue
        c.unknown(where, table, HOST_KEYS)
        address = c.get(table, "address", str, where, required=True)
        if address is not None and not _address(address):
            c.add(f"{where}.address: not an IP address or host name: {address!r}")
        mods = c.get(table, "modules", list, where, []) or []
        indices = []
        for i in mods:
            if isinstance(i, bool) or not isinstance(i, int):
                c.add(f"{where}.modules: module indices are integers, got {i!r}")
                continue
            if n is not None and not 0 <= i < n:
                c.add(f"{where}.modules: module {i} does not exist (modules = {n}: indices 0..{n - 1})")
                continue
            if i in placed:
                other = placed[i]
                c.add(f"module {i} is placed twice: on {other!r} and on {name!r}" if other != name else
                      f"{where}.modules: module {i} is listed twice")
                continue
            placed[i] = name
            indices.append(i)
        install_dir = c.get(table, "install_dir", str, where, "/opt/snake")
        if install_dir is not None and not (install_dir.startswith("/") and
                                            re.match(r"^/[A-Za-z0-9._/-]*$", install_dir) and ".." not in install_dir):
            c.add(f"{where}.install_dir: must be an absolute path of letters, digits, '._-/', got {install_dir!r}")
        user = c.get(table, "user", str, where, ssh.get("user", "root"))
        if user is not None and not _USER.match(str(user)):
            c.add(f"{where}.user: not a user name: {user!r}")
        service_user = c.get(table, "service_user", str, where, "snake")
        if service_user is not None and not _USER.match(service_user):
            c.add(f"{where}.service_user: not a user name: {service_user!r}")
        motor_device = c.get(table, "motor_device", str, where, None)
        if motor_device is not None and not (_MOTOR_DEVICE.match(motor_device) and ".." not in motor_device
                                             and motor_device.replace("%i", "").count("%") == 0):
            c.add(f"{where}.motor_device: a device path under /dev/ (%i: the module index) or 'socketcan', "
                  f"got {motor_device!r}")
        ssh_port = c.get(table, "port", int, where, ssh.get("port", 22))
        if isinstance(ssh_port, int) and not 1 <= ssh_port <= 65535:
            c.add(f"{where}.port: must be 1..65535, got {ssh_port}")
        key = c.get(table, "key", str, where, ssh.get("key"))
        known = c.get(table, "known_hosts", str, where, ssh.get("known_hosts"))
        if address is not None and install_dir is not None:
            spot = (address, install_dir)
            if spot in places:
                c.add(f"hosts {places[spot]!r} and {name!r} have the same address and install_dir "
                      f"({address}:{install_dir}): their releases would overwrite each other")
            places[spot] = name
        hosts[name] = dict(address=address, modules=tuple(sorted(indices)), install_dir=install_dir, user=user,
                           port=ssh_port, key=_path(key, base), known_hosts=_path(known, base),
                           python=c.get(table, "python", str, where, python), service_user=service_user,
                           motor_device=motor_device)

    head = c.get(head_table, "host", str, "[head]", required="head" in data)
    standby = c.get(head_table, "standby", str, "[head]", None)
    for label, value in (("host", head), ("standby", standby)):
        if value is not None and value not in hosts_table:
            c.add(f"[head].{label}: {value!r} is not a host (hosts: {', '.join(sorted(hosts_table)) or 'none'})")
    if n is not None:
        missing = [i for i in range(n) if i not in placed]
        if missing:
            c.add(f"module{'s' if len(missing) > 1 else ''} {_ranges(missing)} on no host "
                  f"(modules = {n}: every index 0..{n - 1} must be on exactly one host)")
    for name, h in hosts.items():
        if not h["modules"] and name not in (head, standby):
            c.add(f"[hosts.{name}]: runs nothing (neither the head, the standby nor a module)")
    if controller is not None and n is not None and rate is not None and not c.problems:
        _check_controller(c, controller, n, overrides, float(rate))
    if c.problems:
        raise InventoryError(path, c.problems)

    specs = {}
    for name, h in hosts.items():
        roles = tuple(r for r, on in (("router", name == head), ("head", name == head),
                                      ("standby", name == standby), ("module", bool(h["modules"]))) if on)
        specs[name] = HostSpec(name=name, roles=roles, **h)
    return Inventory(path=path, robot=robot, modules=n, controller=controller, rate_hz=float(rate),
                     input_timeout_s=float(input_timeout), feedback_timeout_s=float(feedback_timeout),
                     lease_ms=lease, zenoh_port=port, service_manager=manager, certs=str(_path(certs, base)),
                     head=head, standby=standby, hosts=specs, health_timeout_s=float(health_timeout),
                     health_settle_s=float(settle), keep_releases=keep, overrides=overrides)


def _check_controller(c: _Checker, controller: str, n: int, overrides, rate: float) -> None:
    """The processes' own validation, so the inventory fails here and not on the robot."""
    try:
        from modules.core import make_spec
        from head_planner.process import make_head_spec
        make_spec(0, n, controller, overrides, 0.0, rate)
        make_head_spec(controller, n, overrides, 0.0, rate)
    except ValueError as exc:
        c.add(f"controller/overrides: {exc}")


def _path(value: str | None, base: Path) -> str | None:
    if value is None:
        return None
    p = Path(value).expanduser()
    return str(p if p.is_absolute() else (base / p).resolve())


def _ranges(indices: list[int]) -> str:
    out, start = [], None
    for i, v in enumerate(indices):
        if start is None:
            start = v
        if i + 1 == len(indices) or indices[i + 1] != v + 1:
            out.append(str(start) if start == v else f"{start}-{v}")
            start = None
    return ", ".join(out)


def load(path: str | Path) -> Inventory:
    p = Path(path)
    if not p.exists():
        raise InventoryError(str(path), ["no such file"])
    if not p.is_file():
        raise InventoryError(str(path), ["not a regular file"])
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InventoryError(str(path), [f"cannot read: {exc}"]) from None
    return parse(text, str(path), p.resolve().parent)
