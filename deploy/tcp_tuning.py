"""Kernel TCP settings of the robot's hosts: a lost segment costs milliseconds, not seconds.

Zenoh carries every message of a link on one TCP stream, so a lost segment holds
back all that follow it (head-of-line) until it is retransmitted. Linux waits at
least 200 ms for that and doubles the wait on each repeat, while a module
safe-stops when its encoders are 50 ms old (modules.policy.Deadlines). On a lossy
robot network every loss then stops the gait. A 10 ms floor on the retransmission
timeout (the robot's own network has sub-millisecond round trips) and linear,
not exponential, timeouts for thin streams (our control streams have a few
segments in flight) keep a repair within the deadlines. The settings are per
network namespace: `snake deploy` installs them on the robot's hosts, the fault
harness applies them in its test hosts (``Scenario.tcp_tuned``).
"""
from __future__ import annotations

SYSCTL_FILE = "sysctl/90-snake-tcp.conf"
SYSCTLS = {
    "net.ipv4.tcp_rto_min_us": "10000",  # RTO floor 10 ms (default 200 ms); rto_min route options still win
    "net.ipv4.tcp_thin_linear_timeouts": "1",  # up to 6 linear timeouts before backing off
}


def sysctl_conf() -> str:
    """The sysctl.d file `snake deploy` installs."""
    lines = ["# snake: fast TCP loss recovery for Zenoh control traffic (deploy/tcp_tuning.py)"]
    return "\n".join(lines + [f"{k} = {v}" for k, v in SYSCTLS.items()]) + "\n"
