"""The inventory schema, per-host rendering, the systemd units, certificates and the host-side switch.

No host and no network: bad inventories must fail here, before `snake deploy`
opens a connection (tests/test_deploy_ssh.py checks that against real hosts).
"""
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("cryptography", reason="snake deploy needs the deploy extra (pip install -e '.[deploy]')")

from deploy import certs  # noqa: E402
from deploy.host import hostctl  # noqa: E402
from deploy.health import expected, judge  # noqa: E402
from deploy.inventory import InventoryError, load, parse  # noqa: E402
from deploy.render import access_control, exec_line, identities, render_all  # noqa: E402
from head_planner.body import joint_arc_lengths  # noqa: E402
from transport import keys  # noqa: E402

GOOD = """
robot = "sea"
modules = 6
controller = "amp-wave-phase"
rate_hz = 100
input_timeout_s = 0.5
[head]
host = "head"
[hosts.head]
address = "192.0.2.10"
[hosts.m0]
address = "192.0.2.11"
modules = [0, 1, 2]
[hosts.m1]
address = "192.0.2.12"
modules = [3, 4, 5]
install_dir = "/srv/snake"
"""


def problems(text: str) -> list[str]:
    with pytest.raises(InventoryError) as err:
        parse(text, "robot.toml", Path("/tmp"))
    return err.value.problems


def test_a_good_inventory_parses_with_roles_and_defaults():
    inv = parse(GOOD, "robot.toml", Path("/tmp"))
    assert inv.robot == "sea" and inv.modules == 6 and inv.rate_hz == 100.0
    assert inv.hosts["head"].roles == ("router", "head")
    assert inv.hosts["m0"].roles == ("module",) and inv.hosts["m0"].modules == (0, 1, 2)
    assert inv.hosts["m1"].install_dir == "/srv/snake" and inv.hosts["m0"].install_dir == "/opt/snake"
    assert inv.router_endpoint() == "tls/192.0.2.10:7447"
    assert inv.host_of_module(4) == "m1"


@pytest.mark.parametrize("text, message", [
    (GOOD.replace("modules = [3, 4, 5]", "modules = [2, 3, 4, 5]"), "module 2 is placed twice: on 'm0' and on 'm1'"),
    (GOOD.replace("modules = [3, 4, 5]", "modules = [3, 5]"), "module 4 on no host"),
    (GOOD.replace("modules = [3, 4, 5]", "modules = [3]"), "modules 4-5 on no host"),
    (GOOD.replace('host = "head"', 'host = "hed"'), "[head].host: 'hed' is not a host (hosts: head, m0, m1)"),
    (GOOD.replace("[head]\nhost", "[head]\nstandby = \"m9\"\nhost"), "[head].standby: 'm9' is not a host"),
    (GOOD.replace("modules = [3, 4, 5]", "modules = [3, 4, 5, 6]"), "module 6 does not exist (modules = 6: indices 0..5)"),
    (GOOD.replace("modules = [3, 4, 5]", "modules = [3, 4, 4, 5]"), "[hosts.m1].modules: module 4 is listed twice"),
    (GOOD.replace('address = "192.0.2.12"', 'adress = "192.0.2.12"'), "[hosts.m1]: unknown key 'adress'"),
    (GOOD.replace('address = "192.0.2.12"', ''), "[hosts.m1]: missing 'address'"),
    (GOOD.replace('"192.0.2.12"', '"192.0.2.12 "'), "[hosts.m1].address: not an IP address or host name"),
    (GOOD.replace('"192.0.2.12"\nmodules', '"192.0.2.11"\ninstall_dir = "/opt/snake"\nmodules')
     .replace('install_dir = "/srv/snake"\n', ''), "hosts 'm0' and 'm1' have the same address and install_dir"),
    (GOOD.replace('install_dir = "/srv/snake"', 'install_dir = "srv/snake"'), "install_dir: must be an absolute path"),
    (GOOD.replace('robot = "sea"', 'robot = "Sea Robot"'), "robot:"),
    (GOOD.replace("modules = 6", "modules = 1"), "modules: a robot has 2..256 modules, got 1"),
    (GOOD.replace("modules = 6", 'modules = "6"'), "modules: must be int, got str '6'"),
    (GOOD.replace("rate_hz = 100", "rate_hz = -5"), "rate_hz: must be a positive number"),
    (GOOD.replace('controller = "amp-wave-phase"', 'controller = "amp-wav"'), "unknown controller 'amp-wav'"),
    (GOOD + '[hosts.spare]\naddress = "192.0.2.99"\n', "[hosts.spare]: runs nothing"),
    (GOOD + '[hosts.operator]\naddress = "192.0.2.98"\nmodules = []\n', "reserved for a certificate file"),
    (GOOD.replace("[head]", "[head\n"), "not valid TOML"),
    (GOOD.replace('robot = "sea"', 'robot = "sea"\nservice_manager = "runit"'), "service_manager: must be one of systemd, supervise"),
])
def test_bad_inventories_name_the_problem(text, message):
    found = problems(text)
    assert any(message in p for p in found), found


def test_every_problem_is_reported_at_once_one_per_line():
    text = GOOD.replace('host = "head"', 'host = "hed"').replace("modules = [3, 4, 5]", "modules = [2, 3]")
    found = problems(text)
    assert len(found) >= 3  # head host, module 2 twice, modules 4-5 missing
    err = InventoryError("robot.toml", found)
    assert str(err).splitlines()[0] == f"inventory robot.toml: {len(found)} problems"


def test_load_reports_a_missing_file(tmp_path):
    with pytest.raises(InventoryError, match="no such file"):
        load(tmp_path / "nope.toml")


def test_rendered_hosts_get_endpoints_index_arc_length_rates_and_deadlines():
    inv = parse(GOOD, "robot.toml", Path("/tmp"))
    out = render_all(inv)
    assert set(out) == {"head", "m0", "m1"}
    assert out["head"].services == ("snake-router.service", "snake-head.service")
    assert out["m1"].services == ("snake-module@3.service", "snake-module@4.service", "snake-module@5.service")
    m1 = json.loads(out["m1"].files["config/host.json"])
    s = joint_arc_lengths(6)
    assert [(m["index"], m["arc_length"]) for m in m1["modules"]] == [(i, float(s[i])) for i in (3, 4, 5)]
    assert m1["rate_hz"] == 100.0 and m1["deadlines"]["input_timeout_s"] == 0.5
    zc = json.loads(out["m1"].files["config/zenoh.json5"])
    assert zc["mode"] == "client" and zc["connect"]["endpoints"] == ["tls/192.0.2.10:7447"]
    assert zc["scouting"]["multicast"]["enabled"] is False and zc["listen"]["endpoints"] == []
    assert zc["transport"]["link"]["tls"]["connect_certificate"] == "/srv/snake/tls/m1.pem"
    head = json.loads(out["head"].files["config/zenoh.json5"])
    assert head["connect"]["endpoints"] == ["tls/127.0.0.1:7447"]  # its own router, over loopback
    router = json.loads(out["head"].files["config/router.json5"])
    assert router["listen"]["endpoints"] == ["tls/192.0.2.10:7447", "tls/127.0.0.1:7447"]
    unit = out["m1"].files["units/snake-module@.service"]
    assert "--index %i" in unit and "--rate 100.0" in unit and "--input-timeout 0.5" in unit
    assert "--config /srv/snake/current/config/zenoh.json5 --zenoh-mode client" in unit
    assert "--mode realtime" in unit


def test_units_carry_the_process_graph_commands():
    """The module unit is the graph's module node (deploy/launching/graph.py), plus only the session flags."""
    from deploy.launching.graph import RunOptions, build_graph
    inv = parse(GOOD, "robot.toml", Path("/tmp"))
    unit = hostctl.parse_unit(render_all(inv)["m0"].files["units/snake-module@.service"])
    argv = hostctl.parse_exec(unit["Service"]["ExecStart"][0], "2")
    graph = build_graph(RunOptions(modules=6, mode="realtime", rate=100.0, input_timeout=0.5,
                                   module_restart="on-failure"))
    assert argv[0] == "/opt/snake/current/venv/bin/snake"
    assert argv[1:-4] == list(graph.node("module2").command[1:])
    assert argv[-4:] == ["--config", "/opt/snake/current/config/zenoh.json5", "--zenoh-mode", "client"]


def test_acl_lets_each_host_publish_only_its_own_keys():
    inv = parse(GOOD, "robot.toml", Path("/tmp"))
    acl = access_control(inv)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["publish-head"]["key_exprs"] == [keys.head_shape("sea"), keys.head_cpg("sea"), keys.head_status("sea")]
    m0 = rules["publish-m0"]["key_exprs"]
    assert keys.module_feedback("sea", 2) in m0 and keys.module_feedback("sea", 3) not in m0
    assert keys.head_shape("sea") not in m0
    assert rules["alive-m0"]["key_exprs"] == [keys.alive("sea", "module", i) for i in (0, 1, 2)]
    ingress_put = [r for r in acl["rules"] if "put" in r["messages"] and "ingress" in r["flows"]]
    assert all(r["id"].startswith("publish-") for r in ingress_put)  # nobody else may publish anything
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects["host-m0"] == ["sea-m0"] and subjects["operator"] == ["sea-operator"]
    own = {p["id"]: p for p in acl["policies"]}
    assert own["own-m0"]["subjects"] == ["host-m0"] and "operator" not in str(own.get("own-operator"))


def test_exec_lines_quote_like_systemd_and_round_trip():
    argv = ["/x/snake", "head", "--overrides", '{"gain": 2.5, "name": "a b"}', "50%", "$HOME"]
    line = exec_line(argv)
    assert "%%" in line and "$$HOME" in line
    assert hostctl.parse_exec(line, None) == argv


def test_certificates_per_host_with_names_and_a_ca(tmp_path):
    inv = parse(GOOD, "robot.toml", Path("/tmp"))
    written = certs.ensure(tmp_path, "sea", identities(inv))
    assert set(written) == {"ca.pem", "head.pem", "m0.pem", "m1.pem", "operator.pem"}
    assert certs.certificate_common_name(tmp_path / "m0.pem") == "sea-m0"
    assert oct((tmp_path / "m0.key").stat().st_mode & 0o777) == "0o600"
    verify = subprocess.run(["openssl", "verify", "-CAfile", str(tmp_path / "ca.pem"), str(tmp_path / "m0.pem")],
                            capture_output=True, text=True) if shutil.which("openssl") else None
    if verify is not None:
        assert verify.returncode == 0, verify.stderr
        text = subprocess.run(["openssl", "x509", "-in", str(tmp_path / "head.pem"), "-noout", "-text"],
                              capture_output=True, text=True).stdout
        assert "IP Address:192.0.2.10" in text and "IP Address:127.0.0.1" in text
    assert certs.ensure(tmp_path, "sea", identities(inv)) == []  # nothing replaced on a second run
    # a host whose address changed gets a new certificate, the rest stay
    moved = parse(GOOD.replace("192.0.2.12", "192.0.2.13"), "robot.toml", Path("/tmp"))
    assert certs.ensure(tmp_path, "sea", identities(moved)) == ["m1.pem"]


def test_health_is_judged_by_presence_held_for_the_settle_time():
    want = ["head/head", "module/0", "module/1"]
    assert judge(want, {"head/head": 0.0, "module/0": 0.0, "module/1": 0.0}, 2.0, 2.0).ok
    h = judge(want, {"head/head": 0.0, "module/0": 1.5}, 2.0, 2.0)
    assert not h.ok and h.missing == ("module/1",) and h.unstable == ("module/0",)
    inv = parse(GOOD, "robot.toml", Path("/tmp"))
    assert expected(inv) == ["head/head"] + [f"module/{i}" for i in range(6)]


# -- systemd-analyze verify -----------------------------------------------------------------
def _systemd_analyze() -> str:
    path = shutil.which("systemd-analyze")
    if path is None and os.geteuid() == 0 and shutil.which("apt-get"):
        subprocess.run(["apt-get", "install", "-y", "-q", "systemd"], capture_output=True, timeout=300,
                       env=dict(os.environ, DEBIAN_FRONTEND="noninteractive"))
        path = shutil.which("systemd-analyze")
    if path is None:
        pytest.skip("systemd-analyze is not installed (apt-get install systemd)")
    probe = subprocess.run([path, "verify", "--help"], capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"systemd-analyze verify cannot run here: {probe.stderr.strip()[:200]}")
    return path


def test_units_pass_systemd_analyze_verify(tmp_path):
    analyze = _systemd_analyze()
    root = tmp_path / "opt" / "snake"
    text = GOOD.replace('[hosts.head]\naddress = "192.0.2.10"',
                        f'[hosts.head]\naddress = "192.0.2.10"\ninstall_dir = "{root}"')
    text = text.replace('install_dir = "/srv/snake"', f'install_dir = "{root}"')
    text = text.replace('[hosts.m0]\naddress = "192.0.2.11"', f'[hosts.m0]\naddress = "192.0.2.11"\ninstall_dir = "{root}2"')
    out = render_all(parse(text, "robot.toml", tmp_path))
    units = tmp_path / "units"
    units.mkdir()
    for r in out.values():
        for rel, body in r.files.items():
            if rel.startswith("units/"):
                (units / Path(rel).name).write_text(body)
    for base in (root, Path(f"{root}2")):  # ExecStart must name an executable
        exe = base / "current" / "venv" / "bin" / "snake"
        exe.parent.mkdir(parents=True)
        exe.write_text("#!/bin/sh\n")
        exe.chmod(0o755)
    shutil.copy(units / "snake-module@.service", units / "snake-module@3.service")  # an instance
    names = ["snake-router.service", "snake-head.service", "snake-module@3.service"]
    proc = subprocess.run([analyze, "verify", *[str(units / n) for n in names]], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "" and proc.stderr.strip() == "", proc.stdout + proc.stderr
    # the check can fail: a typo in a unit is reported
    (units / "snake-head.service").write_text(out["head"].files["units/snake-head.service"]
                                              .replace("Restart=on-failure", "Restart=sometimes"))
    bad = subprocess.run([analyze, "verify", str(units / "snake-head.service")], capture_output=True, text=True,
                         timeout=120)
    assert "restart specifier" in bad.stderr


# -- the host-side switch (hostctl), on a local directory ------------------------------------
def _release(root: Path, name: str, command: str) -> None:
    rel = root / "releases" / name
    (rel / "config").mkdir(parents=True)
    (rel / "units").mkdir()
    (rel / "config" / "host.json").write_text(json.dumps(
        {"service_manager": "supervise", "services": ["snake-module@7.service"]}))
    (rel / "units" / "snake-module@.service").write_text(
        "[Unit]\nStartLimitBurst=3\nStartLimitIntervalSec=60\n[Service]\n"
        f"ExecStart={sys.executable} -c \"{command}\" %i\nRestart=on-failure\nRestartSec=0.2\nTimeoutStopSec=2\n")
    (rel / "RELEASE").write_text("{}")


def test_hostctl_switches_atomically_restarts_and_rolls_back(tmp_path):
    root = tmp_path / "snake"
    marker = tmp_path / "ran"
    good_cmd = f"import sys, time; open('{marker}', 'a').write(sys.argv[1] + chr(10)); time.sleep(60)"
    _release(root, "r1", good_cmd)
    _release(root, "r2", "import sys; sys.exit(3)")
    (root / "releases" / "r3-incomplete" / "config").mkdir(parents=True)
    h = hostctl.Host(str(root))
    try:
        status = hostctl.activate(h, "r1")
        assert status["current"] == "r1" and status["services"] == {"snake-module@7.service": "active"}
        deadline = time.monotonic() + 20
        while not (marker.exists() and marker.read_text() == "7\n") and time.monotonic() < deadline:
            time.sleep(0.05)
        assert marker.read_text() == "7\n"  # ran the unit's ExecStart with %i = 7
        with pytest.raises(SystemExit, match="no complete release"):
            hostctl.activate(h, "r3-incomplete")
        hostctl.activate(h, "r2")
        assert os.readlink(root / "current") == "releases/r2" and os.readlink(root / "previous") == "releases/r1"
        deadline = time.monotonic() + 20  # the broken release: restarted 3 times, then given up
        while hostctl.status(h)["services"]["snake-module@7.service"] == "active" and time.monotonic() < deadline:
            time.sleep(0.05)
        log = (root / "log" / "snake-module@7.service.log").read_text()
        assert "exited with 3" in log and "giving up" in log, log
        status = hostctl.rollback(h)
        assert status["current"] == "r1" and status["previous"] == "r2"
        assert status["services"] == {"snake-module@7.service": "active"}
        assert hostctl.prune(h, keep=2) == []  # current and previous are kept
        assert not (root / "releases" / "r3-incomplete").exists()
    finally:
        hostctl.stop(h)
    assert hostctl.status(h)["services"] == {"snake-module@7.service": "inactive"}


def test_the_example_inventory_and_a_standby_render():
    example = load(Path(__file__).resolve().parent.parent / "deploy" / "inventory.example.toml")
    out = render_all(example)
    assert sum(len(r.services) for r in out.values()) == 18 + 2
    inv = parse(GOOD.replace('[head]\nhost = "head"', '[head]\nhost = "head"\nstandby = "m0"'), "robot.toml",
                Path("/tmp"))
    out = render_all(inv)
    assert "snake-standby.service" in out["m0"].services and inv.hosts["m0"].roles == ("standby", "module")
    unit = hostctl.parse_unit(out["m0"].files["units/snake-standby.service"])
    argv = hostctl.parse_exec(unit["Service"]["ExecStart"][0], None)
    assert argv[1] == "head" and "--standby" in argv and argv[argv.index("--id") + 1] == "standby"
    assert "snake-router.service" not in out["m0"].services
    rules = {r["id"]: r for r in access_control(inv)["rules"]}
    assert keys.head_shape("sea") in rules["publish-m0"]["key_exprs"]  # a standby may take over
    assert expected(inv)[:2] == ["head/head", "standby/standby"]


def test_hostctl_under_systemd_installs_units_and_drives_systemctl(tmp_path, monkeypatch):
    """The systemd path, with a recording stand-in for systemctl (no systemd as PID 1 here)."""
    calls = tmp_path / "calls"
    fake = tmp_path / "bin" / "systemctl"
    fake.parent.mkdir()
    fake.write_text(f"#!/bin/sh\necho \"$@\" >> {calls}\necho active\n")
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake.parent}:{os.environ['PATH']}")
    monkeypatch.setattr(hostctl, "SYSTEMD_DIR", str(tmp_path / "etc"))
    (tmp_path / "etc").mkdir()
    root = tmp_path / "snake"
    for name, services in (("r1", ["snake-module@1.service", "snake-module@2.service"]),
                           ("r2", ["snake-module@1.service"])):
        rel = root / "releases" / name
        (rel / "config").mkdir(parents=True)
        (rel / "units").mkdir()
        (rel / "config" / "host.json").write_text(json.dumps({"service_manager": "systemd", "services": services}))
        (rel / "units" / "snake-module@.service").write_text(f"[Service]\nExecStart=/bin/true {name}\n")
        (rel / "RELEASE").write_text("{}")
    h = hostctl.Host(str(root))
    hostctl.activate(h, "r1")
    assert "r1" in (tmp_path / "etc" / "snake-module@.service").read_text()
    calls.write_text("")
    status = hostctl.activate(h, "r2")
    assert "r2" in (tmp_path / "etc" / "snake-module@.service").read_text()
    log = calls.read_text().splitlines()
    assert log[:4] == ["stop snake-module@1.service snake-module@2.service", "daemon-reload",
                       "disable snake-module@2.service", "enable snake-module@1.service"], log
    assert log[4] == "restart snake-module@1.service" and status["services"] == {"snake-module@1.service": "active"}
    hostctl.rollback(h)
    assert "r1" in (tmp_path / "etc" / "snake-module@.service").read_text()


def test_every_host_gets_the_tcp_settings_and_hostctl_applies_them(tmp_path):
    """deploy/tcp_tuning.py's settings: rendered for every host, written to /proc/sys, kept for boot."""
    from deploy.tcp_tuning import SYSCTL_FILE, SYSCTLS
    out = render_all(parse(GOOD, "robot.toml", Path("/tmp")))
    assert all(hostctl.parse_sysctl(r.files[SYSCTL_FILE]) == SYSCTLS for r in out.values())
    root = tmp_path / "snake"
    rel = root / "releases" / "r1"
    (rel / "sysctl").mkdir(parents=True)
    (rel / SYSCTL_FILE).write_text(out["m0"].files[SYSCTL_FILE])
    hostctl.Host(str(root)).switch(str(root / "current"), "r1")
    proc, boot = tmp_path / "proc", tmp_path / "sysctl.d"
    boot.mkdir()
    rto = proc / "net" / "ipv4" / "tcp_rto_min_us"
    rto.parent.mkdir(parents=True)
    rto.write_text("200000")  # the second setting's file is missing: refused, reported, not fatal
    got = hostctl.apply_sysctls(hostctl.Host(str(root)), systemd=True, proc_sys=str(proc), sysctl_dir=str(boot))
    assert rto.read_text() == SYSCTLS["net.ipv4.tcp_rto_min_us"]
    assert got["applied"] == {"net.ipv4.tcp_rto_min_us": SYSCTLS["net.ipv4.tcp_rto_min_us"]}
    assert list(got["refused"]) == ["net.ipv4.tcp_thin_linear_timeouts"]
    assert (boot / Path(SYSCTL_FILE).name).read_text() == out["m0"].files[SYSCTL_FILE]
    # no sysctl.d to keep them in: still applied now, the gap reported
    got = hostctl.apply_sysctls(hostctl.Host(str(root)), systemd=True, proc_sys=str(proc),
                                sysctl_dir=str(tmp_path / "missing"))
    assert "net.ipv4.tcp_rto_min_us" in got["applied"] and f"{tmp_path / 'missing'}/90-snake-tcp.conf" in got["refused"]


def test_the_wheelhouse_carries_every_base_dependency_of_the_package():
    import re
    from pathlib import Path

    from deploy.remote import BASE_REQUIREMENTS

    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    project = tomllib.loads((Path(__file__).parent.parent / "pyproject.toml").read_text())["project"]
    names = {re.split(r"[<>=!~ ;\[]", dep, maxsplit=1)[0] for dep in project["dependencies"]}
    assert set(BASE_REQUIREMENTS) == names
