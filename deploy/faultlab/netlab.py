"""Test hosts in network namespaces: a private switch and one namespace per host.

Every host and the bridge live in namespaces this lab creates, so no address is
ever configured in the root namespace and nothing can route to a real network.
Hosts get 10.<net>.0.<n>/24 on a veth whose other end is enslaved to a bridge in
the lab's own switch namespace. Faults: link down/up (partition), random loss with
nftables (`numgen random mod 100 < P drop`), bandwidth limits with `tc tbf`.
Every change is recorded with its time, so a test can compare what it did with
what the system reported. Needs root; `available()` says why not otherwise.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import time
from dataclasses import dataclass, field


class NetlabError(RuntimeError):
    pass


def available() -> tuple[bool, str]:
    """(usable, reason): root, iproute2 and nftables present."""
    if os.geteuid() != 0:
        return False, "network namespaces need root"
    for tool in ("ip", "tc", "nft"):
        if shutil.which(tool) is None:
            return False, f"{tool} is not installed (apt-get install iproute2 nftables)"
    return True, ""


def _run(*args: str, check: bool = True, stdin: str | None = None) -> subprocess.CompletedProcess:
    result = subprocess.run(args, capture_output=True, text=True, timeout=20, input=stdin)
    if check and result.returncode != 0:
        raise NetlabError(f"{' '.join(args)}: {result.stderr.strip() or result.stdout.strip()}")
    return result


@dataclass(frozen=True)
class Host:
    name: str  # host name in the lab
    netns: str  # its namespace
    address: str  # its IPv4 address
    veth: str  # its interface inside the namespace


@dataclass
class Netlab:
    """A switch and hosts; use as a context manager so everything is removed afterwards."""

    prefix: str  # short, unique per lab: namespaces are <prefix>-<name>
    net: int = 199  # second octet of the lab subnet 10.<net>.0.0/24
    hosts: dict[str, Host] = field(default_factory=dict)
    record: list[dict] = field(default_factory=list)

    @property
    def switch(self) -> str:
        return f"{self.prefix}-sw"

    def _log(self, action: str, **details) -> None:
        self.record.append({"t": time.monotonic(), "action": action, **details})

    def __enter__(self) -> "Netlab":
        ok, why = available()
        if not ok:
            raise NetlabError(why)
        self.remove()  # a crashed earlier run may have left pieces
        _run("ip", "netns", "add", self.switch)
        _run("ip", "-n", self.switch, "link", "add", "br0", "type", "bridge")
        _run("ip", "-n", self.switch, "link", "set", "br0", "up")
        self._log("switch", netns=self.switch)
        return self

    def __exit__(self, *exc) -> None:
        self.remove()

    def add_host(self, name: str, sysctls: dict[str, str] | None = None) -> Host:
        """A host on the switch; ``sysctls`` (per-namespace kernel settings, e.g. TCP's) set in it."""
        n = len(self.hosts) + 1
        if n > 250:
            raise NetlabError("a lab holds at most 250 hosts")
        netns, veth, port = f"{self.prefix}-{name}", f"eth0", f"p{n}"
        _run("ip", "netns", "add", netns)
        _run("ip", "-n", netns, "link", "set", "lo", "up")
        _run("ip", "-n", self.switch, "link", "add", port, "type", "veth", "peer", "name", veth, "netns", netns)
        _run("ip", "-n", self.switch, "link", "set", port, "master", "br0", "up")
        address = f"10.{self.net}.0.{n}"
        _run("ip", "-n", netns, "addr", "add", f"{address}/24", "dev", veth)
        _run("ip", "-n", netns, "link", "set", veth, "up")
        for key, value in (sysctls or {}).items():  # /proc/sys/net is the writer's namespace's (no procps needed)
            path = "/proc/sys/" + key.replace(".", "/")
            _run("ip", "netns", "exec", netns, "sh", "-c", f"echo {int(value)} > {path}")
        host = Host(name, netns, address, veth)
        self.hosts[name] = host
        self._log("host", host=name, address=address)
        return host

    def exec_args(self, name: str, argv: list[str]) -> list[str]:
        """argv run inside a host's namespace."""
        return ["ip", "netns", "exec", self.hosts[name].netns, *argv]

    def link(self, name: str, up: bool) -> None:
        """Partition (down) or heal (up) a host's link at the switch."""
        _run("ip", "-n", self.switch, "link", "set", self._port(name), "up" if up else "down")
        self._log("link_up" if up else "link_down", host=name)

    def _port(self, name: str) -> str:
        return f"p{list(self.hosts).index(name) + 1}"

    def loss(self, name: str, percent: int) -> None:
        """Drop `percent` % of the host's packets both ways, in transit at the switch, 0 clears.

        Dropping in the bridge's forward hook is silent, as a lossy cable is; dropping in
        the host's own output hook would return EPERM to the sender instead.
        """
        table = f"loss_{self._port(name)}"
        _run("ip", "netns", "exec", self.switch, "nft", "delete", "table", "bridge", table, check=False)
        if percent > 0:
            port, drop = self._port(name), f"numgen random mod 100 < {int(percent)} drop"
            rules = (f"table bridge {table} {{\n  chain forward {{ type filter hook forward priority 0;\n"
                     f"    iifname \"{port}\" {drop}\n    oifname \"{port}\" {drop}\n  }}\n}}\n")
            _run("ip", "netns", "exec", self.switch, "nft", "-f", "-", stdin=rules)
        self._log("loss", host=name, percent=int(percent))

    def cut(self, a: str, b: str, on: bool) -> None:
        """Drop every packet between hosts a and b at the switch (on), or pass them again; both
        keep their links to every other host (a partial partition)."""
        pa, pb = self._port(a), self._port(b)
        table = f"cut_{pa}_{pb}"
        _run("ip", "netns", "exec", self.switch, "nft", "delete", "table", "bridge", table, check=False)
        if on:
            rules = (f"table bridge {table} {{\n  chain forward {{ type filter hook forward priority 0;\n"
                     f"    iifname \"{pa}\" oifname \"{pb}\" drop\n    iifname \"{pb}\" oifname \"{pa}\" drop\n"
                     f"  }}\n}}\n")
            _run("ip", "netns", "exec", self.switch, "nft", "-f", "-", stdin=rules)
        self._log("cut" if on else "uncut", host=a, peer=b)

    def bandwidth(self, name: str, rate_kbit: int | None) -> None:
        """Limit the host's egress with a token bucket (tc tbf); None clears."""
        host = self.hosts[name]
        _run("ip", "netns", "exec", host.netns, "tc", "qdisc", "del", "dev", host.veth, "root", check=False)
        if rate_kbit:
            _run("ip", "netns", "exec", host.netns, "tc", "qdisc", "add", "dev", host.veth, "root", "tbf",
                 "rate", f"{int(rate_kbit)}kbit", "burst", "16kbit", "latency", "50ms")
        self._log("bandwidth", host=name, rate_kbit=rate_kbit)

    def remove(self) -> None:
        """Delete every namespace of this lab (veths and the bridge go with them)."""
        listed = _run("ip", "netns", "list", check=False).stdout.split("\n")
        for line in listed:
            netns = line.split(" ")[0]
            if netns.startswith(f"{self.prefix}-"):
                _run("ip", "netns", "del", netns, check=False)
