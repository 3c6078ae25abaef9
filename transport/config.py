"""One Zenoh configuration factory for every process: flags, JSON5 file, safe defaults.

Default endpoint scheme (the "hub"): with no flags, a process is a Zenoh peer
that listens on ``tcp/127.0.0.1:0`` (loopback, OS-assigned port) and connects
to the hub endpoint ``tcp/127.0.0.1:7447``. Exactly one process per robot
runs with ``--serve-hub``: it listens on the hub endpoint and connects to
nobody (``snake launch`` on one computer, the head computer on the robot).
Gossip scouting (on, single hop) then tells every peer about the others
through the hub, and the peers link to each other directly: control data goes
peer to peer with no router hop, and the mesh survives the hub's death (a
process that starts after it needs another ``--connect``). Two robots may
share a hub: their keys never overlap. To run two hubs on one machine give
each its own ``--hub`` port (see :func:`free_tcp_endpoint`).

Multicast scouting is off unless ``--multicast-scouting`` is given (or a
config file sets it explicitly). The link lease is lowered from Zenoh's 10 s
to 1 s (keep-alive every lease/4) so a frozen or cut-off peer is dropped
within about a second; processes still check the age of every input. Each
link may queue 16 control (REAL_TIME) batches instead of 2, so a tx thread
starved for a few ms delays control messages instead of dropping them; batches
are 8 kB instead of 64 kB (peers use the smaller of their two sizes), and each
link's receive buffer holds two of them instead of 64 kB.

Precedence: flags > ``--config`` file > these defaults > Zenoh's defaults. A
key the file leaves at Zenoh's default counts as not set.
"""
from __future__ import annotations

import argparse
import json
import os
import re
from dataclasses import dataclass

import zenoh

from transport import keys

DEFAULT_HUB = "tcp/127.0.0.1:7447"
DEFAULT_LISTEN = "tcp/127.0.0.1:0"
DEFAULT_ROBOT = "sea"
DEFAULT_LEASE_MS = 1000
DEFAULT_KEEP_ALIVE = 4  # Zenoh's own default: keep-alives at lease / 4
#: Reconnect quickly when a process starts before the hub (Zenoh: 1 s .. 4 s).
DEFAULT_RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
#: Batches each link may queue for REAL_TIME (control) messages; Zenoh's default is 2. Two
#: control messages a tick on one link (feedback and command to the recorder) then filled it
#: whenever the tx thread was starved for a moment, and the next was dropped after 1 ms: 0.15-0.7 %
#: of them with 12 publishers at 200 Hz on a loaded 2-core machine, none with 16 (docs/design.md, rejected alternatives).
DEFAULT_REAL_TIME_QUEUE = 16
#: Bytes per batch (Zenoh: 65535). Our largest message is about 2.3 kB (72 modules' encoders;
#: larger ones are fragmented), and 8 kB batches keep the deeper queue's memory small.
DEFAULT_BATCH_SIZE = 8192
#: Batches each link's receive buffer holds (Zenoh: 65535 bytes, whatever the batch size). It is
#: allocated per link: at 18 modules, about 25 links a process, 64 kB put a module at 41.2 MB
#: resident and 16 kB at 40.0 MB (`snake bench loop`); the queues' batches are made lazily.
RX_BUFFER_BATCHES = 2
REAL_TIME_QUEUE_KEY = "transport/link/tx/queue/size/real_time"
BATCH_SIZE_KEY = "transport/link/tx/batch_size"
RX_BUFFER_KEY = "transport/link/rx/buffer_size"
MODES = ("peer", "client", "router")
MULTICAST_KEY = "scouting/multicast/enabled"
_ZENOH_DEFAULT_LEASE_MS = 10000


class ConfigError(Exception):
    """A configuration that cannot be used; the message names the file and the problem."""

    def __init__(self, reason: str, path: str | None = None):
        self.reason = reason
        self.path = path
        super().__init__(f"zenoh config {path}: {reason}" if path else f"zenoh config: {reason}")


@dataclass(frozen=True)
class SessionSettings:
    """What the flags ask for; ``None`` / empty means "file or default"."""

    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    hub: str = DEFAULT_HUB
    serve_hub: bool = False
    multicast_scouting: bool = False
    lease_ms: int | None = None
    robot: str = DEFAULT_ROBOT


def _robot_arg(text: str) -> str:
    try:
        return keys.robot_name(text)
    except keys.BadKey as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0: {value}")
    return value


def add_config_arguments(parser: argparse.ArgumentParser, mode_flag: str = "--mode") -> argparse.ArgumentParser:
    """Add the session flags every process shares (zenoh-python's examples' shape).

    ``mode_flag`` renames the Zenoh mode flag (then parsed into ``zenoh_mode``)
    for processes whose own ``--mode`` means lockstep/realtime (`snake module`,
    `head`, `world`).
    """
    g = parser.add_argument_group("zenoh session")
    g.add_argument(mode_flag, dest="mode" if mode_flag == "--mode" else "zenoh_mode", choices=MODES,
                   help="zenoh mode (default: peer)")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help=f"endpoint to connect to, repeatable (default: the hub, {DEFAULT_HUB})")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help=f"endpoint to listen on, repeatable (default: {DEFAULT_LISTEN})")
    g.add_argument("--config", metavar="FILE.json5", help="zenoh JSON5 config file; flags override it")
    g.add_argument("--robot", type=_robot_arg, default=DEFAULT_ROBOT,
                   help=f"robot name, the key space namespace (default: {DEFAULT_ROBOT})")
    g.add_argument("--hub", default=DEFAULT_HUB, metavar="ENDPOINT",
                   help=f"the hub endpoint peers meet at (default: {DEFAULT_HUB})")
    g.add_argument("--serve-hub", action="store_true",
                   help="be the hub: listen on the hub endpoint, connect to nobody")
    g.add_argument(
        "--multicast-scouting",
        action="store_true",
        help="enable multicast scouting (off by default; do not use on shared networks)",
    )
    g.add_argument("--lease-ms", type=_positive_int, default=None,
                   help=f"link lease in ms (default: {DEFAULT_LEASE_MS})")
    return parser


def settings_from_args(args: argparse.Namespace) -> SessionSettings:
    return SessionSettings(
        mode=args.zenoh_mode if hasattr(args, "zenoh_mode") else args.mode, connect=tuple(args.connect), listen=tuple(args.listen),
        config_file=args.config, hub=args.hub, serve_hub=args.serve_hub,
        multicast_scouting=args.multicast_scouting, lease_ms=args.lease_ms, robot=args.robot,
    )


def config_from_args(args: argparse.Namespace) -> zenoh.Config:
    """The zenoh.Config for parsed flags; raises ConfigError."""
    return build_config(settings_from_args(args))


def clean_zenoh_error(exc: BaseException) -> str:
    """Zenoh's message without the Rust source location it appends."""
    return re.sub(r"\s+at /\S+\.rs:\d+\.?", "", str(exc)).strip()


def _load(path: str | None) -> zenoh.Config:
    if path is None:
        return zenoh.Config()
    if not os.path.exists(path):
        raise ConfigError("no such file", path)
    if not os.path.isfile(path):
        raise ConfigError("not a regular file", path)
    if not os.access(path, os.R_OK):
        raise ConfigError("not readable", path)
    try:
        return zenoh.Config.from_file(path)
    except zenoh.ZError as exc:
        raise ConfigError(clean_zenoh_error(exc), path) from None


def _get(conf: zenoh.Config, key: str):
    return json.loads(conf.get_json(key))


def _set(conf: zenoh.Config, key: str, value, path: str | None) -> None:
    try:
        conf.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise ConfigError(f"{key} = {json.dumps(value)}: {clean_zenoh_error(exc)}", path) from None


def _file_endpoints(conf: zenoh.Config, key: str) -> list[str] | None:
    """Endpoints a file set explicitly (a list, or a per-mode map), else None."""
    value = _get(conf, key)
    default = _get(zenoh.Config(), key)
    if value == default or value in ([], {}, None):
        return None
    return value


def default_endpoints(mode: str, hub: str, serve_hub: bool) -> tuple[list[str], list[str]]:
    """(listen, connect) of the hub scheme for a mode; see the module docstring."""
    if mode == "router" or serve_hub:
        return [hub], []
    if mode == "client":
        return [], [hub]
    return [DEFAULT_LISTEN], [hub]


def build_config(s: SessionSettings) -> zenoh.Config:
    """Apply flags over the file over our defaults; raise ConfigError on any bad value."""
    keys.robot_name(s.robot)
    path = s.config_file
    conf = _load(path)
    mode = s.mode or _get(conf, "mode") or "peer"
    if mode not in MODES:
        raise ConfigError(f"mode must be one of {MODES}, got {mode!r}", path)
    _set(conf, "mode", mode, path)

    listen_default, connect_default = default_endpoints(mode, s.hub, s.serve_hub)
    listen = list(s.listen) or _file_endpoints(conf, "listen/endpoints") or listen_default
    connect = list(s.connect) or _file_endpoints(conf, "connect/endpoints") or connect_default
    if mode != "client" or s.listen:
        _set(conf, "listen/endpoints", listen, path)
    _set(conf, "connect/endpoints", connect, path)
    if _get(conf, "connect/retry") is None:
        _set(conf, "connect/retry", DEFAULT_RETRY, path)

    # Off unless the flag asks for it or the file set it explicitly.
    if s.multicast_scouting or _get(conf, MULTICAST_KEY) is None:
        _set(conf, MULTICAST_KEY, s.multicast_scouting, path)
    if _get(conf, "scouting/gossip/enabled") is None:
        _set(conf, "scouting/gossip/enabled", True, path)

    zenoh_default = zenoh.Config()
    for key, ours in ((REAL_TIME_QUEUE_KEY, DEFAULT_REAL_TIME_QUEUE), (BATCH_SIZE_KEY, DEFAULT_BATCH_SIZE)):
        if _get(conf, key) == _get(zenoh_default, key):
            _set(conf, key, ours, path)
    if _get(conf, RX_BUFFER_KEY) == _get(zenoh_default, RX_BUFFER_KEY):  # room for whole batches, whichever size
        _set(conf, RX_BUFFER_KEY, RX_BUFFER_BATCHES * _get(conf, BATCH_SIZE_KEY), path)

    lease = _get(conf, "transport/link/tx/lease")
    if s.lease_ms is not None:
        _set(conf, "transport/link/tx/lease", s.lease_ms, path)
    elif lease == _ZENOH_DEFAULT_LEASE_MS:
        _set(conf, "transport/link/tx/lease", DEFAULT_LEASE_MS, path)
    return conf


def summary(conf: zenoh.Config) -> dict:
    """The settings that matter, for a process's start-up log line."""
    return {k: _get(conf, k) for k in (
        "mode", "listen/endpoints", "connect/endpoints", MULTICAST_KEY,
        "scouting/gossip/enabled", "transport/link/tx/lease", "transport/link/tx/keep_alive",
        REAL_TIME_QUEUE_KEY, BATCH_SIZE_KEY, RX_BUFFER_KEY)}


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """A ``tcp/host:port`` with a port free right now (for a hub per robot or per test).

    The port is released before returning, so another process could take it;
    on loopback, in a test or a launcher, that race is harmless in practice.
    """
    import socket  # here, not at the top: a module process never needs it (0.8 MB)

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port = sock.getsockname()[1]
    return f"tcp/[{host}]:{port}" if family == socket.AF_INET6 else f"tcp/{host}:{port}"
