"""`snake deploy` against real SSH hosts: sshd in network namespaces, pyinfra from an operator namespace.

Lab (deploy.faultlab.netlab, prefix ``snkd``, 10.198.0.0/24): ``op`` (the operator's
laptop: runs `snake deploy`), ``head``, ``m1``, ``m2``, ``m3``, each robot host
with its own sshd, address and install directory. The hosts share this
machine's filesystem but not its network: traffic goes only between the lab's
namespaces. The hosts have no package index: pip installs from the copied
wheelhouse (base dependencies only).

One scenario, in order (each step needs the one before):
1. bad inventories exit 2 with a clear message and no host sees a connection;
2. ``plan`` connects, lists the changes and creates nothing;
3. ``push`` puts the head and three modules up; the modules join the head's
   router over mutual TLS across namespaces (``status``, from liveliness), and
   the hosts' venvs hold no PyBullet or matplotlib;
4. a second ``push`` of a broken release fails its health check and rolls every
   host back by itself: ``current`` is the first release again, and it is up.
"""
import base64
import csv
import hashlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from deploy.faultlab.netlab import Netlab, available
from deploy.tcp_tuning import SYSCTLS

usable, why = available()
pytestmark = [pytest.mark.skipif(not usable, reason=why), pytest.mark.timeout(900)]

PREFIX, NET = "snkd", 198
ROBOT_HOSTS = ("head", "m1", "m2", "m3")
CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "snake-deploy-tests"


def _sshd() -> str:
    path = shutil.which("sshd") or "/usr/sbin/sshd"
    if os.path.exists(path):
        return path
    if os.geteuid() == 0 and shutil.which("apt-get"):  # `make test` installs it; try once here too
        for cmd in (["apt-get", "install", "-y", "-q", "openssh-server"], ["apt-get", "update", "-q"],
                    ["apt-get", "install", "-y", "-q", "openssh-server"]):
            subprocess.run(cmd, capture_output=True, timeout=300, env=dict(os.environ, DEBIAN_FRONTEND="noninteractive"))
            if os.path.exists(path):
                return path
    pytest.skip("sshd is not installed and could not be (apt-get install openssh-server)")


def _requirements():
    pytest.importorskip("pyinfra", reason="snake deploy needs the deploy extra (pip install -e '.[deploy]')")
    pytest.importorskip("cryptography", reason="snake deploy needs the deploy extra")
    if not os.path.exists("/usr/bin/python3"):
        pytest.skip("the test hosts' interpreter /usr/bin/python3 is missing")
    probe = subprocess.run(["/usr/bin/python3", "-c", "import venv, ensurepip"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("/usr/bin/python3 cannot make venvs (apt-get install python3-venv)")


def _wheels(tmp: Path) -> tuple[Path, Path]:
    """Our wheel (built now) and the dependency wheelhouse (downloaded once, cached)."""
    from deploy.wheel import BuildError, build_wheel, installed_pins, wheelhouse
    pins = installed_pins()
    house = CACHE / ("wheelhouse-" + hashlib.sha256(" ".join(pins).encode()).hexdigest()[:10])
    if not (house / "complete").exists():
        try:
            wheelhouse(house, pins)
        except BuildError as exc:
            pytest.skip(f"cannot fetch the dependency wheels: {exc}")
        (house / "complete").write_text("\n".join(pins))
    try:
        own = build_wheel(tmp / "own")
    except BuildError as exc:
        pytest.skip(f"cannot build the wheel: {exc}")
    return own, house


def broken_copy(wheel: Path, dest_dir: Path) -> Path:
    """The same wheel with a module process that exits at once, as a build-tagged wheel (a broken release)."""
    name, version, *rest = wheel.name[:-4].split("-")
    out = dest_dir / f"{name}-{version}-1broken-{rest[-3]}-{rest[-2]}-{rest[-1]}.whl"
    record_name = f"{name}-{version}.dist-info/RECORD"
    with zipfile.ZipFile(wheel) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        rows = []
        for item in src.infolist():
            if item.filename == record_name:
                continue
            data = src.read(item.filename)
            if item.filename == "modules/process.py":
                data = (b"import sys\n\ndef main(argv=None):\n    print('broken release', file=sys.stderr)\n"
                        b"    return 3\n")
            if item.filename.endswith(".dist-info/WHEEL"):
                data = data + b"Build: 1broken\n" if b"Build:" not in data else data
            dst.writestr(item.filename, data)
            digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
            rows.append((item.filename, f"sha256={digest}", str(len(data))))
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows(rows + [(record_name, "", "")])
        dst.writestr(record_name, buf.getvalue())
    return out


def _keygen(path: Path) -> str:
    subprocess.run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-f", str(path)], check=True, timeout=30)
    return path.with_suffix(".pub").read_text().strip()


class Lab:
    """The netlab, sshd per robot host, an operator key, and how to run `snake deploy` from ``op``."""

    def __init__(self, tmp: Path, net: Netlab, sshd_path: str):
        self.tmp, self.net, self.sshd_path = tmp, net, sshd_path
        self.sshd: dict[str, subprocess.Popen] = {}
        self.key = tmp / "op_key"
        _keygen(self.key)
        (tmp / "authorized_keys").write_text(self.key.with_suffix(".pub").read_text())
        os.makedirs("/run/sshd", exist_ok=True)
        self.net.add_host("op")
        known = []
        for name in ROBOT_HOSTS:
            host = self.net.add_host(name)
            d = tmp / "ssh" / name
            d.mkdir(parents=True)
            pub = _keygen(d / "ssh_host_ed25519_key")
            known.append(f"{host.address} {' '.join(pub.split()[:2])}")
            cfg = d / "sshd_config"
            cfg.write_text("\n".join([
                f"ListenAddress {host.address}", "Port 22", f"HostKey {d / 'ssh_host_ed25519_key'}",
                f"PidFile {d / 'sshd.pid'}", f"AuthorizedKeysFile {tmp / 'authorized_keys'}",
                "PermitRootLogin prohibit-password", "PasswordAuthentication no",
                "KbdInteractiveAuthentication no", "UsePAM no", "StrictModes no", "UseDNS no",
                "Subsystem sftp internal-sftp", "LogLevel VERBOSE", "MaxStartups 100", ""]))
            self.sshd[name] = subprocess.Popen(
                net.exec_args(name, [sshd_path, "-D", "-f", str(cfg), "-E", str(d / "sshd.log")]),
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                start_new_session=True)
        (tmp / "known_hosts").write_text("\n".join(known) + "\n")
        deadline = time.monotonic() + 60
        for name in ROBOT_HOSTS:
            log = tmp / "ssh" / name / "sshd.log"
            while "Server listening" not in (log.read_text() if log.exists() else ""):
                if self.sshd[name].poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"sshd on {name} did not start: {log.read_text() if log.exists() else ''}")
                time.sleep(0.05)

    def install_dir(self, name: str) -> Path:
        return self.tmp / "hosts" / name / "opt" / "snake"

    def inventory(self, path: Path, **changes) -> Path:
        a = {n: self.net.hosts[n].address for n in ROBOT_HOSTS}
        mods = {"m1": [0], "m2": [1], "m3": [2]}
        mods.update(changes.pop("modules", {}))
        text = ['robot = "sea"', f"modules = {changes.pop('n', 3)}", 'service_manager = "supervise"',
                'python = "/usr/bin/python3"', f'certs = "{self.tmp / "certs"}"', "health_timeout_s = 25",
                "health_settle_s = 2", "zenoh_port = 7447",
                "[ssh]", 'user = "root"', f'key = "{self.key}"', f'known_hosts = "{self.tmp / "known_hosts"}"',
                "[head]", f'host = "{changes.pop("head", "head")}"']
        for n in ROBOT_HOSTS:
            text += [f"[hosts.{n}]", f'address = "{a[n]}"', f'install_dir = "{self.install_dir(n)}"']
            if n in mods:
                text.append(f"modules = {mods[n]}")
        assert not changes, changes
        path.write_text("\n".join(text) + "\n")
        return path

    def deploy(self, *args: str, timeout: float = 420) -> subprocess.CompletedProcess:
        """`snake deploy ...` run on the operator's host (its namespace)."""
        argv = self.net.exec_args("op", [sys.executable, "-m", "snake_cli", "deploy", *args])
        return subprocess.run(argv, capture_output=True, text=True, timeout=timeout,
                              env=dict(os.environ, PYTHONUNBUFFERED="1"))

    def connections(self) -> int:
        return sum((self.tmp / "ssh" / n / "sshd.log").read_text().count("Connection from") for n in ROBOT_HOSTS)

    def current(self, name: str) -> str | None:
        link = self.install_dir(name) / "current"
        return os.path.basename(os.readlink(link)) if link.is_symlink() else None

    def stop_everything(self) -> None:
        for name in ROBOT_HOSTS:
            root = self.install_dir(name)
            if (root / "bin" / "snake-hostctl").exists():
                subprocess.run(["/usr/bin/python3", str(root / "bin" / "snake-hostctl"), "--root", str(root), "stop"],
                               capture_output=True, timeout=60)
        for proc in self.sshd.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(10)
        # anything still inside our namespaces was started by this test (by the hosts' supervisors)
        for host in self.net.hosts.values():
            pids = subprocess.run(["ip", "netns", "pids", host.netns], capture_output=True, text=True).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    _requirements()
    sshd = _sshd()
    tmp = tmp_path_factory.mktemp("deploy")
    own, house = _wheels(tmp)
    with Netlab(PREFIX, net=NET) as net:
        lab = Lab(tmp, net, sshd)
        lab.wheel, lab.house = own, house
        try:
            yield lab
        finally:
            lab.stop_everything()


def _out(proc: subprocess.CompletedProcess) -> str:
    return f"exit {proc.returncode}\n--- stdout\n{proc.stdout}\n--- stderr\n{proc.stderr}"


def test_deploy_to_ssh_hosts_join_over_tls_and_a_broken_push_rolls_back(lab):
    t0 = time.monotonic()
    inv = lab.inventory(lab.tmp / "robot.toml")
    certs = subprocess.run([sys.executable, "-m", "snake_cli", "deploy", "certs", "-i", str(inv)],
                           capture_output=True, text=True, timeout=60)
    assert certs.returncode == 0, _out(certs)
    wheel_args = ["--wheel", str(lab.wheel), "--wheelhouse", str(lab.house)]

    # 1. bad inventories: clear errors, no host contacted
    before = lab.connections()
    cases = {
        "duplicate": (dict(modules={"m2": [0]}), "module 0 is placed twice: on 'm1' and on 'm2'"),
        "missing": (dict(n=4), "module 3 on no host"),
        "unknown": (dict(head="hed"), "[head].host: 'hed' is not a host"),
    }
    for label, (change, message) in cases.items():
        proc = lab.deploy("push", "-i", str(lab.inventory(lab.tmp / f"bad-{label}.toml", **change)), *wheel_args)
        assert proc.returncode == 2, _out(proc)
        assert message in proc.stderr, _out(proc)
    assert lab.connections() == before, "a bad inventory reached a host"
    assert not any(lab.install_dir(n).exists() for n in ROBOT_HOSTS)

    # 2. plan: connects, says what would change, creates nothing
    plan = lab.deploy("plan", "-i", str(inv), *wheel_args)
    assert plan.returncode == 0, _out(plan)
    assert lab.connections() > before
    assert "snake-module@0.service" in plan.stdout and "Detected changes" in plan.stdout, _out(plan)
    assert "activate release" in plan.stdout and "units/snake-module@.service" in plan.stdout, _out(plan)
    assert not any(lab.install_dir(n).exists() for n in ROBOT_HOSTS), "plan changed a host"
    t_plan = time.monotonic()

    # 3. the first push: head and three modules up, joined over TLS across namespaces
    push = lab.deploy("push", "-i", str(inv), *wheel_args)
    assert push.returncode == 0, _out(push)
    t_push = time.monotonic()
    first = {n: lab.current(n) for n in ROBOT_HOSTS}
    assert len(set(first.values())) == 1 and None not in first.values(), first
    status = lab.deploy("status", "-i", str(inv), "--json", timeout=60)
    assert status.returncode == 0, _out(status)
    snap = json.loads(status.stdout)
    assert snap["missing"] == [] and {"head/head", "module/0", "module/1", "module/2"} <= set(snap["alive"]), snap
    assert snap["hosts"]["m2"] == {"module/1": True}
    # the head itself hears the modules through the router: its HeadStatus counts the pitch module 1 by its
    # token (the active joints 0 and 2 also need fresh encoder-based feedback, and these hosts have no motors)
    assert snap["heads"]["head"]["active"] and 1 in snap["heads"]["head"]["alive"], snap
    release = lab.install_dir("m1") / "releases" / first["m1"]
    probe = subprocess.run([str(release / "venv/bin/python"), "-c",
                            "import importlib.util as u, zenoh, numpy, modules.process;"
                            "print(u.find_spec('pybullet'), u.find_spec('matplotlib'))"],
                           capture_output=True, text=True, timeout=60)
    assert probe.stdout.strip() == "None None", _out(probe)  # the light package: no physics, no plotting
    for n in ROBOT_HOSTS:  # the release's TCP settings (deploy/tcp_tuning.py), in each host's own namespace
        rto = subprocess.run(lab.net.exec_args(n, ["cat", "/proc/sys/net/ipv4/tcp_rto_min_us"]),
                             capture_output=True, text=True, timeout=10)
        assert rto.stdout.strip() == SYSCTLS["net.ipv4.tcp_rto_min_us"] != "200000", _out(rto)
    for n in ROBOT_HOSTS:
        key = lab.install_dir(n) / "tls" / f"{n}.key"
        assert key.exists() and oct(key.stat().st_mode & 0o777) == "0o640"
        assert not (lab.install_dir(n) / "tls" / "ca.key").exists(), "the CA key left the operator"

    # 4. a broken release: fails its health check, every host rolls back by itself
    broken = broken_copy(lab.wheel, lab.tmp)
    bad = lab.deploy("push", "-i", str(inv), "--wheel", str(broken), "--wheelhouse", str(lab.house))
    t_broken = time.monotonic()
    assert bad.returncode == 1, _out(bad)
    assert "health check" in bad.stdout and "FAILED" in bad.stdout, _out(bad)
    assert "rolled back" in bad.stdout, _out(bad)
    assert "health check (after rollback): ok" in bad.stdout, _out(bad)
    assert {n: lab.current(n) for n in ROBOT_HOSTS} == first
    second = [r for r in os.listdir(lab.install_dir("m1") / "releases") if r != first["m1"]]
    assert len(second) == 1 and "broken release" in (lab.install_dir("m1") / "log" / "snake-module@0.service.log").read_text()
    assert os.path.basename(os.readlink(lab.install_dir("m1") / "previous")) == second[0]
    status = lab.deploy("status", "-i", str(inv), timeout=60)
    assert status.returncode == 0 and "all up" in status.stdout, _out(status)
    print(f"\nplan {t_plan - t0:.1f} s (incl. bad inventories), first push {t_push - t_plan:.1f} s, "
          f"broken push + rollback {t_broken - t_push:.1f} s")
