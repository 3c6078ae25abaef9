"""The test-host lab: namespaces, a private switch, and the network faults it injects."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from deploy.faultlab.netlab import Netlab, available
from systemrun import ROOT

usable, why = available()
pytestmark = pytest.mark.skipif(not usable, reason=why)

RECEIVER = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind((sys.argv[1], 9999)); s.settimeout(1.5); n = 0
print("ready", flush=True)
try:
    while True:
        s.recv(64); n += 1
except OSError:
    pass
print(n, flush=True)
"""
SENDER = """
import socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
for i in range(int(sys.argv[2])):
    s.sendto(b"x", (sys.argv[1], 9999)); time.sleep(0.0003)
"""


def count_received(lab: Netlab, packets: int) -> int:
    receiver = lab.hosts["b"].address
    rx = subprocess.Popen(lab.exec_args("b", [sys.executable, "-c", RECEIVER, receiver]),
                          stdout=subprocess.PIPE, text=True)
    assert rx.stdout.readline().strip() == "ready"
    subprocess.run(lab.exec_args("a", [sys.executable, "-c", SENDER, receiver, str(packets)]), check=True, timeout=30)
    return int(rx.communicate(timeout=30)[0].strip())


def namespaces() -> str:
    return subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout


def test_hosts_talk_lose_packets_and_partition_and_leave_nothing():
    with Netlab("snkt") as lab:
        lab.add_host("a")
        lab.add_host("b")
        assert count_received(lab, 300) == 300  # also resolves ARP before the loss
        lab.loss("a", 30)
        got = count_received(lab, 1000)
        assert 600 <= got <= 800, got  # about 70 % pass
        lab.loss("a", 0)
        lab.link("a", up=False)
        assert count_received(lab, 200) == 0
        lab.link("a", up=True)
        time.sleep(0.2)
        assert count_received(lab, 200) > 150
        actions = [r["action"] for r in lab.record]
        assert actions[-4:] == ["loss", "loss", "link_down", "link_up"]
        assert "snkt-" in namespaces()
    assert "snkt-" not in namespaces()


def test_a_host_gets_its_own_tcp_settings_and_the_machine_keeps_its():
    from deploy.tcp_tuning import SYSCTLS

    def rto(argv):
        return subprocess.run(argv + ["cat", "/proc/sys/net/ipv4/tcp_rto_min_us"], capture_output=True,
                              text=True, check=True).stdout.strip()

    machine = rto([])
    with Netlab("snks") as lab:
        lab.add_host("tuned", SYSCTLS)
        lab.add_host("plain")
        assert rto(lab.exec_args("tuned", [])) == SYSCTLS["net.ipv4.tcp_rto_min_us"] != machine
        assert rto(lab.exec_args("plain", [])) == "200000"
    assert rto([]) == machine


def test_snake_faults_stopped_by_sigterm_removes_its_hosts_and_processes(tmp_path):
    """`kill <pid>` of a fault run: every process it started is stopped, every namespace removed,
    and the rows finished so far are written (once, a killed run left 20 processes and 22 namespaces)."""
    out = tmp_path / "faults.json"
    proc = subprocess.Popen([sys.executable, "-m", "snake_cli", "faults", "--scenario", "baseline", "--json", str(out),
                             "--log-dir", str(tmp_path / "logs")], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    prefix = f"sf{proc.pid % 100000}-"
    pids, deadline = set(), time.monotonic() + 60
    try:
        while time.monotonic() < deadline and proc.poll() is None:  # until the world runs in its host
            names = [n.split()[0] for n in subprocess.run(["ip", "netns", "list"], capture_output=True,
                                                           text=True).stdout.splitlines() if n.startswith(prefix)]
            pids = {int(p) for n in names for p in subprocess.run(["ip", "netns", "pids", n], capture_output=True,
                                                                  text=True).stdout.split()}
            if (tmp_path / "logs").exists() and any((tmp_path / "logs").glob("*/world.log")) and len(pids) >= 8:
                break
            time.sleep(0.5)
        assert proc.poll() is None and len(pids) >= 8, f"the run did not start: {pids}"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted (SIGTERM)" in err
    left = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert prefix not in left, left
    assert [p for p in pids if _running(p)] == []
    assert json.loads(out.read_text())["interrupted"] is True


def _running(pid: int) -> bool:
    """Alive and not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
