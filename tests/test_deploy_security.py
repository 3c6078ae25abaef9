"""Zenoh over mutual TLS with the rendered access control: real router process, real sessions, loopback.

The router is `snake deploy router` with the router.json5 that push renders for
the head host; every session uses the client config rendered for its host
(only the connect timeout is shortened so a refused session fails fast).
"""
import json
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

zenoh = pytest.importorskip("zenoh")
pytest.importorskip("cryptography", reason="snake deploy needs the deploy extra (pip install -e '.[deploy]')")

from deploy import certs  # noqa: E402
from deploy.inventory import parse  # noqa: E402
from deploy.render import identities, operator_config, render_all  # noqa: E402
from transport import keys  # noqa: E402
from transport.config import free_tcp_endpoint  # noqa: E402
from transport.testing import kill_group, wait_for  # noqa: E402

ROBOT = "sea"


def _inventory(tmp: Path, port: int) -> str:
    return f"""
robot = "{ROBOT}"
modules = 3
zenoh_port = {port}
service_manager = "supervise"
certs = "{tmp}/certs"
[head]
host = "head"
[hosts.head]
address = "127.0.0.2"
install_dir = "{tmp}/head"
[hosts.m1]
address = "127.0.0.3"
install_dir = "{tmp}/m1"
modules = [0, 1]
[hosts.m2]
address = "127.0.0.4"
install_dir = "{tmp}/m2"
modules = [2]
"""


def _listening(address: str, port: int) -> bool:
    try:
        with socket.create_connection((address, port), timeout=0.2):
            return True
    except OSError:
        return False


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sec")
    port = int(free_tcp_endpoint().rsplit(":", 1)[1])
    inv = parse(_inventory(tmp, port), str(tmp / "robot.toml"), tmp)
    certs.ensure(Path(inv.certs), ROBOT, identities(inv))
    rendered = render_all(inv)
    for name, r in rendered.items():  # lay each host's files out as the release would
        root = Path(inv.hosts[name].install_dir)
        for rel, text in r.files.items():
            (root / "current" / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / "current" / rel).write_text(text)
        (root / "tls").mkdir()
        for f in ("ca.pem", f"{name}.pem", f"{name}.key"):
            shutil.copy(Path(inv.certs) / f, root / "tls" / f)
    router = subprocess.Popen([sys.executable, "-m", "snake_cli", "deploy", "router", "--config",
                               str(tmp / "head/current/config/router.json5")],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for(lambda: _listening("127.0.0.2", port) or router.poll() is not None, 60)
        assert router.poll() is None, router.stderr.read()
        yield inv, tmp
    finally:
        kill_group(router, 15)


def _config(inv, tmp, host: str, timeout_ms: int = 3000) -> "zenoh.Config":
    conf = json.loads((tmp / host / "current/config/zenoh.json5").read_text())
    conf["connect"]["timeout_ms"] = timeout_ms
    return zenoh.Config.from_json5(json.dumps(conf))


def test_router_config_is_tls_only_without_multicast(robot):
    inv, tmp = robot
    conf = json.loads((tmp / "head/current/config/router.json5").read_text())
    assert conf["scouting"]["multicast"]["enabled"] is False
    assert all(ep.startswith("tls/") for ep in conf["listen"]["endpoints"])
    assert conf["transport"]["link"]["tls"]["enable_mtls"] is True
    assert conf["access_control"]["default_permission"] == "deny"
    for host in ("m1", "m2"):
        client = json.loads((tmp / host / "current/config/zenoh.json5").read_text())
        assert client["connect"]["endpoints"] == [f"tls/127.0.0.2:{inv.zenoh_port}"]
        assert client["listen"]["endpoints"] == [] and client["scouting"]["multicast"]["enabled"] is False


def test_a_module_certificate_cannot_publish_shape_state_or_another_modules_feedback(robot):
    inv, tmp = robot
    received: dict[str, list[bytes]] = {}
    tokens_seen: set[str] = set()
    with zenoh.open(zenoh.Config.from_json5(json.dumps(operator_config(inv, inv.certs)))) as op, \
            zenoh.open(_config(inv, tmp, "head")) as head, zenoh.open(_config(inv, tmp, "m1")) as m1:
        op.declare_subscriber(keys.everything(ROBOT),
                              lambda s: received.setdefault(str(s.key_expr), []).append(s.payload.to_bytes()))
        op.liveliness().declare_subscriber(keys.all_alive(ROBOT), lambda s: tokens_seen.add(str(s.key_expr)),
                                           history=True)
        tokens = [m1.liveliness().declare_token(keys.alive(ROBOT, "module", 0)),  # its own: allowed
                  m1.liveliness().declare_token(keys.alive(ROBOT, "module", 2)),  # m2's: denied
                  m1.liveliness().declare_token(keys.alive(ROBOT, "head", "head"))]  # the head's: denied
        attempts = {  # (session, key): allowed?
            (head, keys.head_shape(ROBOT)): True,
            (m1, keys.module_feedback(ROBOT, 0)): True,
            (m1, keys.module_feedback(ROBOT, 1)): True,
            (m1, keys.head_shape(ROBOT)): False,
            (m1, keys.module_feedback(ROBOT, 2)): False,
            (m1, keys.module_command(ROBOT, 2)): False,
            (m1, keys.world_encoders(ROBOT)): False,
            (m1, keys.head_status(ROBOT)): False,
            (op, keys.module_feedback(ROBOT, 0)): False,
        }
        pubs = {(s, k): s.declare_publisher(k) for s, k in attempts}
        allowed = {k for (s, k), ok in attempts.items() if ok}
        deadline = time.monotonic() + 10
        n = 0
        while time.monotonic() < deadline and not allowed <= set(received):
            for (s, k), pub in pubs.items():
                pub.put(f"{'head' if s is head else 'm1' if s is m1 else 'op'} {n}".encode())
            n += 1
            time.sleep(0.02)
        for _ in range(10):  # as many again after the allowed ones got through
            for pub in pubs.values():
                pub.put(b"late")
            time.sleep(0.02)
        time.sleep(0.3)
        del tokens
    assert allowed <= set(received), f"allowed publications never arrived: {sorted(allowed - set(received))}"
    # the shape state that arrived is the head's only, feedback 0/1 are m1's
    assert all(p.startswith((b"head", b"late")) for p in received[keys.head_shape(ROBOT)])
    forged = {k: len(v) for k, v in received.items() if k not in allowed}
    assert not forged, f"denied publications got through: {forged}"
    head_shape = received[keys.head_shape(ROBOT)]
    assert not any(p.startswith(b"m1") for p in head_shape)
    assert keys.alive(ROBOT, "module", 0) in tokens_seen
    assert keys.alive(ROBOT, "module", 2) not in tokens_seen
    assert keys.alive(ROBOT, "head", "head") not in tokens_seen


def _client(inv, ca: Path | None, cert_stem: Path | None) -> "zenoh.Config":
    tls = {"verify_name_on_connect": True}
    if ca:
        tls["root_ca_certificate"] = str(ca)
    if cert_stem:
        tls.update(enable_mtls=True, connect_private_key=f"{cert_stem}.key", connect_certificate=f"{cert_stem}.pem")
    return zenoh.Config.from_json5(json.dumps({
        "mode": "client", "scouting": {"multicast": {"enabled": False}},
        "connect": {"endpoints": [inv.router_endpoint()], "timeout_ms": 1000},
        "transport": {"link": {"tls": tls}}}))


def _connects(conf) -> bool:
    try:
        session = zenoh.open(conf)
    except zenoh.ZError:
        return False
    try:
        return bool(session.info.routers_zid())
    finally:
        session.close()


def test_a_session_without_a_valid_certificate_cannot_connect(robot, tmp_path):
    inv, tmp = robot
    ca = Path(inv.certs) / "ca.pem"
    assert _connects(_client(inv, ca, Path(inv.certs) / "operator"))  # the control: a valid one can
    assert not _connects(_client(inv, ca, None)), "a session without a client certificate connected"
    # a certificate with the head's own name, but from another CA
    rogue = tmp_path / "rogue"
    certs.ensure(rogue, ROBOT, [certs.Identity("head", certs.common_name(ROBOT, "head"), ("127.0.0.1",))])
    assert not _connects(_client(inv, ca, rogue / "head")), "a certificate of another CA connected"
    assert not _connects(_client(inv, rogue / "ca.pem", rogue / "head")), "the rogue CA's session connected"
    # plain TCP to the TLS port
    plain = zenoh.Config.from_json5(json.dumps({
        "mode": "client", "scouting": {"multicast": {"enabled": False}},
        "connect": {"endpoints": [inv.router_endpoint().replace("tls/", "tcp/")], "timeout_ms": 1000}}))
    assert not _connects(plain), "a plain TCP session connected to the TLS router"
