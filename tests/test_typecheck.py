"""mypy over the packages and the entry point ([tool.mypy] in pyproject.toml): no error anywhere.

One mypy run checks every target in the configuration; each target is its own test case,
so a failure names the package whose files have errors and lists them.
"""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mypy", reason="the type check needs the dev extra (pip install -e '.[dev]')")

ROOT = Path(__file__).resolve().parents[1]
TARGETS = ("transport", "modules", "head_planner", "sim_world", "deploy", "snake_cli.py")
ERROR = re.compile(r"^(?P<path>[^:\s]+\.py):\d+: error: ", re.M)


@pytest.fixture(scope="module")
def mypy_output(tmp_path_factory) -> str:
    cache = tmp_path_factory.mktemp("mypy_cache")
    proc = subprocess.run([sys.executable, "-m", "mypy", "--cache-dir", str(cache), "--no-color-output",
                           "--no-error-summary"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode in (0, 1), f"mypy could not run (exit {proc.returncode}):\n{proc.stdout}{proc.stderr}"
    assert proc.returncode == 0 or ERROR.search(proc.stdout), proc.stdout + proc.stderr
    return proc.stdout


def test_the_configuration_checks_every_target():
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mypy"]
    assert tuple(config["files"]) == TARGETS
    assert not config.get("strict", False)


@pytest.mark.parametrize("target", TARGETS)
def test_no_type_errors(mypy_output, target):
    errors = [line for line in mypy_output.splitlines()
              if (m := ERROR.match(line)) and (m["path"] == target or m["path"].startswith(target + "/"))]
    assert not errors, f"{len(errors)} mypy errors in {target}:\n" + "\n".join(errors)
