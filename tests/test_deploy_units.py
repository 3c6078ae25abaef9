"""The example inventory's systemd units: valid (`systemd-analyze verify`) and sandboxed (`... security`).

The units are rendered into a tmp dir with their ExecStart binaries in place (a tiny shell
script at the rendered path, under the tmp dir), verified without man-page checks, and
scored offline: the router and the head must score 2.5 or less; the module, which opens its
motor's device node, at most MODULE_MAX (the device ACL, the real /dev and the dialout
group cost it a few tenths).
"""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

pytest.importorskip("cryptography", reason="snake deploy needs the deploy extra (pip install -e '.[deploy]')")

from deploy.inventory import parse  # noqa: E402
from deploy.render import render_all  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "deploy" / "inventory.example.toml"
ROUTER_HEAD_MAX = 2.5
MODULE_MAX = 2.0


def _analyze() -> str:
    path = shutil.which("systemd-analyze")
    if path is None:
        pytest.skip("systemd-analyze is not installed (apt-get install systemd)")
    for verb in ("verify", "security"):
        probe = subprocess.run([path, verb, "--help"], capture_output=True, text=True)
        if probe.returncode != 0:
            pytest.skip(f"systemd-analyze {verb} cannot run here: {probe.stderr.strip()[:200]}")
    return path


def _render(tmp_path: Path, text: str | None = None) -> dict[str, Path]:
    """unit name -> file; install dirs moved under tmp_path so ExecStart names a real executable."""
    text = EXAMPLE.read_text() if text is None else text
    root = tmp_path / "opt" / "snake"
    text = text.replace('install_dir = "/opt/snake"', f'install_dir = "{root}"')
    text = re.sub(r'(\[hosts\.(?!head\])[a-z]+\]\n)', rf'\1install_dir = "{root}"\n', text)
    out = render_all(parse(text, str(EXAMPLE), EXAMPLE.parent))
    exe = root / "current" / "venv" / "bin" / "snake"
    exe.parent.mkdir(parents=True)
    exe.write_text("#!/bin/sh\n")
    exe.chmod(0o755)
    units = tmp_path / "units"
    units.mkdir()
    found: dict[str, Path] = {}
    for host, r in sorted(out.items()):
        for rel, body in r.files.items():
            if not rel.startswith("units/"):
                continue
            template = name = Path(rel).name
            if template.endswith("@.service"):
                index = next(i for i in range(100) if f"snake-module@{i}.service" in r.services)
                name = template.replace("@.service", f"@{index}.service")
            if not any(n.split("@")[0] == template.split("@")[0] for n in found):
                (units / name).write_text(body)
                found[name] = units / name
    return found


def _score(analyze: str, unit: Path) -> float:
    proc = subprocess.run([analyze, "security", "--offline=yes", "--no-pager", str(unit)], capture_output=True,
                          text=True, timeout=120)
    match = re.search(r"Overall exposure level for \S+: (\d+\.\d+)", proc.stdout + proc.stderr)
    assert match, proc.stdout + proc.stderr
    return float(match.group(1))


def test_example_units_pass_systemd_analyze_verify(tmp_path):
    analyze = _analyze()
    units = _render(tmp_path)
    assert set(units) == {"snake-router.service", "snake-head.service", "snake-module@0.service"}
    proc = subprocess.run([analyze, "verify", "--man=no", *map(str, units.values())], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0 and proc.stderr.strip() == "", proc.stdout + proc.stderr


def test_example_units_are_sandboxed(tmp_path):
    analyze = _analyze()
    units = _render(tmp_path)
    scores = {name: _score(analyze, path) for name, path in units.items()}
    assert scores["snake-router.service"] <= ROUTER_HEAD_MAX, scores
    assert scores["snake-head.service"] <= ROUTER_HEAD_MAX, scores
    assert scores["snake-module@0.service"] <= MODULE_MAX, scores
    module = units["snake-module@0.service"].read_text()
    assert "DevicePolicy=closed" in module and "DeviceAllow=/dev/snake-motor%i rw" in module
    for text in map(Path.read_text, units.values()):
        for line in ("ProtectSystem=strict", "CapabilityBoundingSet=", "NoNewPrivileges=yes",
                     "SystemCallFilter=@system-service", "MemoryDenyWriteExecute=yes",
                     "RestrictAddressFamilies=AF_INET AF_INET6 AF_UNIX AF_NETLINK"):
            assert line in text.splitlines(), line


def test_a_module_without_a_motor_device_sees_no_device_and_socketcan_gets_can_sockets(tmp_path):
    analyze = _analyze()
    text = EXAMPLE.read_text()
    plain = _render(tmp_path / "plain", text.replace('motor_device = "/dev/snake-motor%i"\n', ""))
    module = plain["snake-module@0.service"].read_text().splitlines()
    assert "PrivateDevices=yes" in module and not any(a.startswith("DeviceAllow=") for a in module)
    assert _score(analyze, plain["snake-module@0.service"]) <= ROUTER_HEAD_MAX
    can = _render(tmp_path / "can", text.replace('"/dev/snake-motor%i"', '"socketcan"'))
    module = can["snake-module@0.service"].read_text().splitlines()
    assert "RestrictAddressFamilies=AF_INET AF_INET6 AF_UNIX AF_NETLINK AF_CAN" in module
    assert "PrivateDevices=yes" in module
