"""What a user expects of the `snake` command: --version, --help everywhere, quiet progress off a terminal.

- `snake --version` prints ``snake <version>`` (the installed distribution's) and exits 0;
- `snake --help` lists every command with a one-line description, `snake bench --help`
  every bench, both exit 0 and import none of the subcommands (a module computer never
  loads PyBullet to print a help text);
- every command's and bench's target ("package.module:function") imports and is a function;
- `COMMAND --help` exits 0 for every command and bench; `snake deploy --help` lists every
  verb, `router` included;
- progress (`snake demo`, `snake launch`) is a line redrawn in place only on a terminal;
  into a file or a pipe it is plain lines, without carriage returns or escape codes.
"""
from __future__ import annotations

import io
import json
import subprocess
import sys
from importlib.metadata import version

import pytest

import snake_cli
from systemrun import ROOT, snake


def _run(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(snake(*argv), cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_version():
    proc = _run("--version")
    assert proc.returncode == 0 and proc.stdout == f"snake {version('snake-shape-control')}\n"


def test_help_lists_every_command_and_bench_with_one_line_each():
    top = _run("--help")
    assert top.returncode == 0
    for name, (_target, text) in snake_cli.COMMANDS.items():
        assert text and "\n" not in text
        assert any(line.split()[:1] == [name] and text in line for line in top.stdout.splitlines()), name
    assert any(line.split()[:1] == ["bench"] for line in top.stdout.splitlines())
    bench = _run("bench", "--help")
    assert bench.returncode == 0
    for name, (_target, text) in snake_cli.BENCHES.items():
        assert text and "\n" not in text
        assert any(line.split()[:1] == [name] and text in line for line in bench.stdout.splitlines()), name
    assert _run("bench").returncode == 2 and _run().returncode == 2 and _run("nope").returncode == 2


def test_help_imports_no_subcommand():
    code = ("import sys, snake_cli\n"
            "for argv in (['--help'], ['bench', '--help'], ['--version']):\n"
            "    assert snake_cli.main(argv) == 0\n"
            "packages = ('deploy', 'head_planner', 'sim_world', 'modules', 'transport', 'pybullet', 'matplotlib')\n"
            "loaded = sorted(m for m in sys.modules if m.split('.')[0] in packages)\n"
            "assert not loaded, loaded\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr


HELP_ALL = """
import contextlib, io, json, sys, snake_cli
codes = {}
for argv in json.loads(sys.argv[1]):
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
            code = snake_cli.main(argv)
    except SystemExit as exc:
        code = exc.code
    codes[" ".join(argv)] = [code, out.getvalue()]
print(json.dumps(codes))
"""


@pytest.mark.parametrize("target", sorted({t for t, _ in [*snake_cli.COMMANDS.values(), *snake_cli.BENCHES.values()]}))
def test_every_target_imports_and_is_a_function(target):
    import importlib

    module_name, func = target.split(":")
    assert callable(getattr(importlib.import_module(module_name), func))


def test_every_command_and_bench_help_exits_0():
    argvs = [[name, "--help"] for name in snake_cli.COMMANDS] + [["bench", name, "--help"]
                                                                 for name in snake_cli.BENCHES]
    argvs += [["deploy", verb, "--help"] for verb in ("certs", "render", "plan", "push", "status", "rollback",
                                                       "wheelhouse", "router")]
    proc = subprocess.run([sys.executable, "-c", HELP_ALL, json.dumps(argvs)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    codes = json.loads(proc.stdout)
    bad = {argv: code for argv, (code, _out) in codes.items() if code not in (0, None)}
    assert not bad, bad
    assert all("usage:" in out for _code, out in codes.values())


def test_deploy_help_lists_every_verb_router_included():
    proc = _run("deploy", "--help")
    assert proc.returncode == 0
    lines = [line.split() for line in proc.stdout.splitlines()]
    for verb in ("certs", "render", "plan", "push", "status", "rollback", "wheelhouse", "router"):
        assert any(words[:1] == [verb] and len(words) > 1 for words in lines), verb


PROGRESS = {"t": 4.0, "duration": 30.0, "displacement_m": 0.12, "modules_alive": 18}


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.parametrize("tty", [False, True])
def test_demo_progress_is_redrawn_only_on_a_terminal(tty):
    from deploy.launching.demo import ProgressPrinter

    clock = iter(range(0, 100)).__next__
    stream = _Tty() if tty else io.StringIO()
    printer = ProgressPrinter(stream, every=5.0, clock=lambda: float(clock()))
    for _ in range(12):
        printer(PROGRESS)
    printer.close()
    text = stream.getvalue()
    if tty:
        assert text.count("\r") == 12 and "\x1b[K" in text and text.endswith("\n")
    else:
        assert "\r" not in text and "\x1b" not in text
        lines = text.splitlines()
        assert 1 < len(lines) < 12 and all("4.0/30 s sim" in line for line in lines)


def test_launch_status_lines_are_plain_off_a_terminal(capsys):
    from deploy.launching.launch import _show

    _show("status", tty=False)
    _show("status", tty=True)
    err = capsys.readouterr().err
    assert err.startswith("status\n") and err.endswith("\rstatus\x1b[K")
