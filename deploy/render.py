"""Per-host files rendered from the inventory and the process graph: Zenoh configs, ACL, units, manifest.

The commands come from ``deploy.launching.graph.build_graph`` (the graph `snake launch`
runs): the head node and the module nodes, in realtime mode, without the world
(a robot has motors, not a simulator). Deploy adds only where each process
finds its session config (``--config``, ``--zenoh-mode client``).

Network shape on the robot: the head host runs a Zenoh router session
(``snake deploy router``) listening on TLS at ``<head address>:<zenoh_port>`` and
on loopback; every process, the head's included, is a Zenoh client of it, so
all traffic passes the one place that holds the access-control policy. No
multicast or gossip scouting, endpoints always named. Mutual TLS: every link
presents a certificate of the robot CA, and the router's ACL matches the
certificate's common name (``<robot>-<host>``):

- the head host (and the standby's) may publish ``head/shape``, ``head/cpg`` and
  ``head/status`` and hold the ``alive/head/*`` and ``alive/standby/*`` tokens;
- a module host may publish ``module/<i>/{feedback,command,neighbor}`` and hold
  ``alive/module/<i>`` for the indices it runs, nothing else;
- the operator (``snake deploy status``) may only subscribe and query liveliness;
- everyone may subscribe to the robot's keys; anything else is denied.

The trust unit is the host: processes on one computer share its key.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from deploy import certs as certs_mod
from deploy import tcp_tuning
from deploy.launching.graph import NODE_ENV, RunOptions, build_graph
from deploy.inventory import HostSpec, Inventory
from head_planner.body import joint_arc_lengths
from transport import keys

INDEX = "\x00index\x00"  # placeholder in a module command for systemd's %i
ROUTER_UNIT = "snake-router.service"
HEAD_UNIT = "snake-head.service"
STANDBY_UNIT = "snake-standby.service"
MODULE_UNIT = "snake-module@.service"
#: resource limits per process (measured: ~29 MB resident for a module; the head a little more)
MEMORY_MAX = {"router": "256M", "head": "256M", "module": "160M"}
TASKS_MAX = 64


@dataclass(frozen=True)
class Layout:
    """Where things live on a host, under its install_dir."""

    root: str

    @property
    def current(self) -> str:
        return f"{self.root}/current"

    @property
    def tls(self) -> str:
        return f"{self.root}/tls"

    @property
    def snake(self) -> str:
        return f"{self.current}/venv/bin/snake"

    def config(self, name: str) -> str:
        return f"{self.current}/config/{name}"


def graph_commands(inv: Inventory) -> tuple[list[str], list[str]]:
    """(head argv, module argv with INDEX) from the process graph, realtime, no world."""
    graph = build_graph(RunOptions(robot=inv.robot, modules=inv.modules, controller=inv.controller,
                                   mode="realtime", rate=inv.rate_hz, input_timeout=inv.input_timeout_s,
                                   overrides=inv.overrides, module_restart="on-failure"))
    head = list(graph.node("head").command) + ["--feedback-timeout", repr(inv.feedback_timeout_s)]
    modules = graph.by_role("module")
    template = [INDEX if (a == str(0) and modules[0].command[i - 1] == "--index") else a
                for i, a in enumerate(modules[0].command)]
    for node in modules:  # the template unit only works if modules differ by their index alone
        index = node.command[node.command.index("--index") + 1]
        if [index if a == INDEX else a for a in template] != list(node.command):
            raise ValueError(f"graph node {node.name} differs from module 0 by more than its index")
    return head, template


def head_supports_standby() -> bool:
    from head_planner.process import parser
    return any("--standby" in a.option_strings for a in parser()._actions)


# -- Zenoh configuration ------------------------------------------------------------
def tls_block(layout: Layout, host: str) -> dict:
    key, cert = f"{layout.tls}/{host}.key", f"{layout.tls}/{host}.pem"
    return {"root_ca_certificate": f"{layout.tls}/ca.pem", "enable_mtls": True,
            "listen_private_key": key, "listen_certificate": cert,
            "connect_private_key": key, "connect_certificate": cert,
            "verify_name_on_connect": True}


def _base(inv: Inventory, mode: str) -> dict:
    return {"mode": mode,
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "transport": {"link": {"tx": {"lease": inv.lease_ms, "keep_alive": 4}}}}


def client_config(inv: Inventory, host: HostSpec, layout: Layout | None = None) -> dict:
    """Every process on a host: a client of the head host's router, over mutual TLS."""
    layout = layout or Layout(host.install_dir)
    conf = _base(inv, "client")
    local = host.name == inv.head
    conf["connect"] = {"endpoints": [f"tls/127.0.0.1:{inv.zenoh_port}" if local else inv.router_endpoint()],
                       # wait for the router however long it takes (boot order across computers)
                       "timeout_ms": -1, "exit_on_failure": False,
                       "retry": {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}}
    conf["listen"] = {"endpoints": []}
    conf["transport"]["link"]["tls"] = tls_block(layout, host.name)
    return conf


def router_config(inv: Inventory, layout: Layout | None = None) -> dict:
    head = inv.head_host
    layout = layout or Layout(head.install_dir)
    conf = _base(inv, "router")
    conf["listen"] = {"endpoints": list(dict.fromkeys([inv.router_endpoint(), f"tls/127.0.0.1:{inv.zenoh_port}"]))}
    conf["connect"] = {"endpoints": []}
    conf["transport"]["link"]["tls"] = tls_block(layout, head.name)
    conf["access_control"] = access_control(inv)
    return conf


def access_control(inv: Inventory) -> dict:
    """The router's policy: default deny; see the module docstring."""
    r = inv.robot
    everything = keys.everything(r)
    rules = [
        {"id": "deliver", "permission": "allow", "flows": ["egress"],
         "messages": ["put", "delete", "declare_subscriber", "liveliness_token", "declare_liveliness_subscriber",
                      "liveliness_query", "reply"],
         "key_exprs": [everything]},
        {"id": "read", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
         "key_exprs": [everything]},
    ]
    subjects: list[dict[str, Any]] = [{"id": "operator", "cert_common_names": [certs_mod.common_name(r, certs_mod.OPERATOR)]}]
    policies = []
    heads = {inv.head} | ({inv.standby} if inv.standby else set())
    for name in sorted(inv.hosts):
        host = inv.hosts[name]
        subjects.append({"id": f"host-{name}", "cert_common_names": [certs_mod.common_name(r, name)]})
        puts, tokens = [], []
        if name in heads:
            puts += [keys.head_shape(r), keys.head_cpg(r), keys.head_status(r)]
            tokens += [keys.all_alive(r, "head"), keys.all_alive(r, "standby")]
        for i in host.modules:
            puts += [keys.module_feedback(r, i), keys.module_command(r, i), keys.module_neighbor(r, i)]
            tokens.append(keys.alive(r, "module", i))
        own = []
        if puts:
            rules.append({"id": f"publish-{name}", "permission": "allow", "flows": ["ingress"],
                          "messages": ["put"], "key_exprs": puts})
            own.append(f"publish-{name}")
        if tokens:
            rules.append({"id": f"alive-{name}", "permission": "allow", "flows": ["ingress"],
                          "messages": ["liveliness_token"], "key_exprs": tokens})
            own.append(f"alive-{name}")
        if own:
            policies.append({"id": f"own-{name}", "rules": own, "subjects": [f"host-{name}"]})
    policies.insert(0, {"id": "everyone-reads", "rules": ["deliver", "read"],
                        "subjects": [s["id"] for s in subjects]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def operator_config(inv: Inventory, cert_dir: str) -> dict:
    """The operator's session (status, health check): a client with the operator certificate."""
    conf = _base(inv, "client")
    conf["connect"] = {"endpoints": [inv.router_endpoint()], "timeout_ms": 5000}
    conf["listen"] = {"endpoints": []}
    key, cert = f"{cert_dir}/{certs_mod.OPERATOR}.key", f"{cert_dir}/{certs_mod.OPERATOR}.pem"
    conf["transport"]["link"]["tls"] = {"root_ca_certificate": f"{cert_dir}/ca.pem", "enable_mtls": True,
                                        "connect_private_key": key, "connect_certificate": cert,
                                        "verify_name_on_connect": True}
    return conf


def identities(inv: Inventory) -> list[certs_mod.Identity]:
    """One certificate per host (names it is dialled by) and one for the operator."""
    out = []
    for name, host in sorted(inv.hosts.items()):
        addresses: tuple[str, ...] = (host.address,) if _is_ip(host.address) else ()
        dns: tuple[str, ...] = (name,) + (() if _is_ip(host.address) else (host.address,))
        if name == inv.head:
            addresses += ("127.0.0.1",)
            dns += ("localhost",)
        out.append(certs_mod.Identity(name, certs_mod.common_name(inv.robot, name), addresses, dns))
    out.append(certs_mod.Identity(certs_mod.OPERATOR, certs_mod.common_name(inv.robot, certs_mod.OPERATOR)))
    return out


def _is_ip(text: str) -> bool:
    import ipaddress
    try:
        ipaddress.ip_address(text)
        return True
    except ValueError:
        return False


# -- systemd units --------------------------------------------------------------------
def _quote(arg: str) -> str:
    """One ExecStart argument in systemd's syntax (also valid for shlex.split)."""
    if arg == INDEX:
        return "%i"
    arg = arg.replace("%", "%%").replace("$", "$$")
    if arg and all(ch.isalnum() or ch in "-_./:=,+@" for ch in arg):
        return arg
    return '"' + arg.replace("\\", "\\\\").replace('"', '\\"') + '"'


def exec_line(argv: list[str]) -> str:
    return " ".join(_quote(a) for a in argv)


def unit(inv: Inventory, host: HostSpec, description: str, argv: list[str], kind: str,
         after: tuple[str, ...] = (), identifier: str = "snake") -> str:
    layout = Layout(host.install_dir)
    systemd = inv.service_manager == "systemd"
    user = host.service_user if systemd else host.user
    lines = [
        "[Unit]",
        f"Description=snake robot {inv.robot}: {description}",
        f"Documentation=file://{layout.config('host.json')}",
        "After=network-online.target" + "".join(f" {a}" for a in after),
        "Wants=network-online.target" + "".join(f" {a}" for a in after),
        # give up after 10 failed starts in a minute (a broken release must not spin forever)
        "StartLimitIntervalSec=60",
        "StartLimitBurst=10",
        "",
        "[Service]",
        "Type=exec",
        f"User={user}",
        f"Group={user}",
        f"WorkingDirectory={layout.current}",
        *(f'Environment="{name}={value}"' for name, value in NODE_ENV.items()),
        "Environment=PYTHONUNBUFFERED=1",
        "Environment=PYTHONDONTWRITEBYTECODE=1",
        f"ExecStart={exec_line(argv)}",
        "Restart=on-failure",
        "RestartSec=1",
        "TimeoutStopSec=5",
        "KillSignal=SIGTERM",
        f"MemoryMax={MEMORY_MAX[kind]}",
        f"TasksMax={TASKS_MAX}",
        "LimitNOFILE=1024",
        "Nice=-5" if kind != "router" else "Nice=0",
        "StandardOutput=journal",
        "StandardError=journal",
        f"SyslogIdentifier={identifier}",
        *sandbox(host, kind),
        "",
        "[Install]",
        "WantedBy=multi-user.target",
        "",
    ]
    return "\n".join(lines)


#: address families every process needs: TCP/TLS (IPv4, IPv6), local sockets, netlink (interface lookup)
ADDRESS_FAMILIES = "AF_INET AF_INET6 AF_UNIX AF_NETLINK"
STATE_DIRECTORY = "snake"  # /var/lib/snake, the processes' one writable place besides their private /tmp


def sandbox(host: HostSpec, kind: str) -> list[str]:
    """systemd hardening of one unit (``systemd-analyze security`` scores it; tests/test_deploy_units.py).

    A process reads its release and TLS files, talks Zenoh over TCP/TLS, and writes only
    its journal, its private /tmp and the state directory. No capability, no setuid, no
    namespaces, no kernel tunables, no W+X memory (CPython, numpy and zenoh run without it).
    The router and the head see no device at all; a module unit whose host names a
    ``motor_device`` sees that one node (serial adapter: ``DeviceAllow=``, group ``dialout``)
    or gets CAN sockets (``socketcan``), and nothing else.
    """
    device = host.motor_device if kind == "module" else None
    families = ADDRESS_FAMILIES + (" AF_CAN" if device == "socketcan" else "")
    node = device if device not in (None, "socketcan") else None
    lines = [
        "NoNewPrivileges=yes",
        "CapabilityBoundingSet=",
        "AmbientCapabilities=",
        "ProtectSystem=strict",
        "ProtectHome=yes",
        "PrivateTmp=yes",
        "PrivateMounts=yes",
        f"ReadOnlyPaths={host.install_dir}",
        f"StateDirectory={STATE_DIRECTORY}",
        "StateDirectoryMode=0750",
        f"ReadWritePaths=/var/lib/{STATE_DIRECTORY}",
        "UMask=0077",
        "ProtectKernelTunables=yes",
        "ProtectKernelModules=yes",
        "ProtectKernelLogs=yes",
        "ProtectControlGroups=yes",
        "ProtectClock=yes",
        "ProtectHostname=yes",
        "ProtectProc=invisible",
        "ProcSubset=pid",
        f"RestrictAddressFamilies={families}",
        "RestrictNamespaces=yes",
        "RestrictRealtime=yes",
        "RestrictSUIDSGID=yes",
        "LockPersonality=yes",
        "MemoryDenyWriteExecute=yes",
        "RemoveIPC=yes",
        "PrivateIPC=yes",
        "KeyringMode=private",
        "SystemCallArchitectures=native",
        "SystemCallFilter=@system-service",
        "SystemCallFilter=~@privileged @resources @mount @swap @reboot @raw-io @module @obsolete @cpu-emulation "
        "@debug",
        "SystemCallErrorNumber=EPERM",
    ]
    if node is None:
        lines += ["PrivateDevices=yes", "PrivateUsers=yes"]
    else:  # the real /dev, closed but for the motor's node; group dialout owns serial adapters
        lines += ["PrivateDevices=no", "DevicePolicy=closed", f"DeviceAllow={node} rw",
                  "SupplementaryGroups=dialout"]
    return lines


@dataclass(frozen=True)
class Rendered:
    """Everything one host gets in a release: relative path -> text, and the services it runs."""

    host: str
    files: dict
    services: tuple[str, ...]  # unit instances, e.g. snake-module@3.service


def render_host(inv: Inventory, name: str) -> Rendered:
    host = inv.hosts[name]
    layout = Layout(host.install_dir)
    head_argv, module_argv = graph_commands(inv)
    conf_args = ["--config", layout.config("zenoh.json5"), "--zenoh-mode", "client"]
    files, services = {}, []
    files["config/zenoh.json5"] = json.dumps(client_config(inv, host), indent=2) + "\n"
    files[tcp_tuning.SYSCTL_FILE] = tcp_tuning.sysctl_conf()
    if "router" in host.roles:
        files["config/router.json5"] = json.dumps(router_config(inv), indent=2) + "\n"
        argv = [layout.snake, "deploy", "router", "--config", layout.config("router.json5")]
        files[f"units/{ROUTER_UNIT}"] = unit(inv, host, "Zenoh router (TLS, access control)", argv, "router",
                                             identifier="snake-router")
        services.append(ROUTER_UNIT)
    after = (ROUTER_UNIT,) if "router" in host.roles else ()
    if "head" in host.roles:
        argv = [layout.snake, *head_argv[1:], *conf_args]
        files[f"units/{HEAD_UNIT}"] = unit(inv, host, "head (shape-based controller)", argv, "head", after,
                                           identifier="snake-head")
        services.append(HEAD_UNIT)
    if "standby" in host.roles:
        argv = [layout.snake, *head_argv[1:], "--id", "standby", "--standby", *conf_args]
        files[f"units/{STANDBY_UNIT}"] = unit(inv, host, "standby head", argv, "head", after,
                                              identifier="snake-standby")
        services.append(STANDBY_UNIT)
    if host.modules:
        argv = [layout.snake, *module_argv[1:], *conf_args]
        files[f"units/{MODULE_UNIT}"] = unit(inv, host, "module %i", argv, "module", after,
                                             identifier="snake-module-%i")
        services += [f"snake-module@{i}.service" for i in host.modules]
    s = joint_arc_lengths(inv.modules)
    manifest = {
        "robot": inv.robot, "host": name, "address": host.address, "roles": list(host.roles),
        "modules": [{"index": i, "arc_length": float(s[i]), "service": f"snake-module@{i}.service"}
                    for i in host.modules],
        "controller": inv.controller, "n_modules": inv.modules, "rate_hz": inv.rate_hz,
        "deadlines": {"input_timeout_s": inv.input_timeout_s, "feedback_timeout_s": inv.feedback_timeout_s,
                      "lease_ms": inv.lease_ms},
        "router": inv.router_endpoint(), "service_manager": inv.service_manager,
        "service_user": host.service_user if inv.service_manager == "systemd" else host.user,
        "services": services, "install_dir": host.install_dir,
    }
    files["config/host.json"] = json.dumps(manifest, indent=2) + "\n"
    return Rendered(name, files, tuple(services))


def render_all(inv: Inventory) -> dict[str, Rendered]:
    if inv.standby and not head_supports_standby():
        raise ValueError("[head].standby: this version of `snake head` has no --standby flag; "
                         "remove the standby or deploy a version that has it")
    return {name: render_host(inv, name) for name in inv.hosts}

