"""The layout's rules, read from the code's own imports (ast, nothing is imported or run).

- Only the entry point (snake_cli.py) reaches into `deploy`: no file of transport,
  modules, head_planner or sim_world imports deploy or snake_cli, at any level
  (top of the file or inside a function).
- The top-level packages import each other without a loop.
- Inside the project no two files import each other in a circle, directly or
  through others. Every import counts here, the ones inside functions too: a
  lazy import still ties the two files together. So does a dynamic import of a
  string literal (``importlib.import_module("...")``, ``import_module`` taken
  from importlib, ``__import__("...")``); a name computed at run time is not seen.
- The controller core (head_planner.core) imports nothing of the project but
  itself, and a module (modules/) takes from head_planner only the core.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from systemrun import ROOT

PACKAGES = ("transport", "modules", "head_planner", "sim_world", "deploy")
NOT_DEPLOY = ("transport", "modules", "head_planner", "sim_world")
CORE = "head_planner.core"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _files(root: Path) -> dict[str, Path]:
    """Every module of the project's packages, by dotted name."""
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((root / pkg).rglob("*.py"))
            if "__pycache__" not in p.parts}


def _literal(node: ast.expr | None) -> str | None:
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


def _resolve(relative: str, package: str) -> str:
    """importlib's resolution of ``relative`` (leading dots) against the package ``package``."""
    level = len(relative) - len(relative.lstrip("."))
    base = package.rsplit(".", level - 1)[0] if level > 1 else package
    rest = relative[level:]
    return f"{base}.{rest}" if rest else base


def _dynamic_targets(node: ast.Call, package: str, is_import_module) -> list[str]:
    """Modules a call imports by a string literal: import_module(name[, package]) or
    __import__(name[, globals, locals, fromlist, level]); [] for anything else."""
    args = {**dict(enumerate(node.args)), **{k.arg: k.value for k in node.keywords if k.arg}}
    if is_import_module(node.func):
        target = _literal(args.get(0, args.get("name")))
        if target is None:
            return []
        if target.startswith("."):
            anchor = _literal(args.get(1, args.get("package")))
            target = _resolve(target, anchor if anchor is not None else package)
        return [target]
    if isinstance(node.func, ast.Name) and node.func.id == "__import__":
        target = _literal(args.get(0, args.get("name")))
        if target is None:
            return []
        level = args.get(4, args.get("level"))
        if isinstance(level, ast.Constant) and isinstance(level.value, int) and level.value > 0:
            target = _resolve("." * level.value + target, package)
        fromlist = args.get(3, args.get("fromlist"))
        subs = [v for v in (_literal(e) for e in fromlist.elts) if v] \
            if isinstance(fromlist, (ast.List, ast.Tuple)) else []
        return [target] + [f"{target}.{sub}" for sub in subs]
    return []


def _imports(name: str, path: Path, known: set[str]) -> list[tuple[str, int]]:
    """(imported project module, line) for every import statement of the file, at any depth, and
    every dynamic import of a string literal."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_package = path.name == "__init__.py"
    package = name if is_package else name.rpartition(".")[0]
    # the names under which this file reaches importlib.import_module
    modules = {a.asname or a.name for n in ast.walk(tree) if isinstance(n, ast.Import)
               for a in n.names if a.name == "importlib"}
    functions = {a.asname or a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
                 and n.module == "importlib" and not n.level for a in n.names if a.name == "import_module"}

    def is_import_module(func: ast.expr) -> bool:
        return (isinstance(func, ast.Attribute) and func.attr == "import_module"
                and isinstance(func.value, ast.Name) and func.value.id in modules) \
            or (isinstance(func, ast.Name) and func.id in functions)

    out = []
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Call):
            targets = _dynamic_targets(node, package, is_import_module)
        elif isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")[: len(name.split(".")) - node.level + (1 if is_package else 0)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            # `from pkg import sub` names the submodule when there is one
            targets = [f"{module}.{a.name}" if f"{module}.{a.name}" in known else module for a in node.names]
        for target in targets:
            if target.split(".")[0] in PACKAGES + ("snake_cli",):
                # the longest known module the dotted name starts with
                parts = target.split(".")
                while parts and ".".join(parts) not in known and parts != ["snake_cli"]:
                    parts.pop()
                if parts:
                    out.append((".".join(parts), node.lineno))
    return out


def _graph(root: Path = ROOT) -> tuple[dict[str, Path], dict[str, dict[str, int]]]:
    files = _files(root)
    known = set(files)
    graph: dict[str, dict[str, int]] = {}
    for name, path in files.items():
        edges = graph.setdefault(name, {})
        for target, line in _imports(name, path, known):
            if target != name:
                edges.setdefault(target, line)
    return files, graph


def _cycle(graph: dict[str, set[str]] | dict[str, dict[str, int]]) -> list[str] | None:
    """One cycle of the directed graph as a closed path, or None."""
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (found := visit(start)):
            return found
    return None


def _package_graph(graph: dict[str, dict[str, int]]) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {pkg: set() for pkg in PACKAGES}
    for name, edges in graph.items():
        for target in edges:
            a, b = name.split(".")[0], target.split(".")[0]
            if a != b and b in PACKAGES:
                out[a].add(b)
    return out


def deploy_imports(graph, files) -> list[str]:
    return [f"{files[name].relative_to(ROOT)}:{line} imports {target}"
            for name, edges in graph.items() if name.split(".")[0] in NOT_DEPLOY
            for target, line in edges.items() if target.split(".")[0] in ("deploy", "snake_cli")]


def core_leaks(graph, files) -> list[str]:
    """Imports that break the controller core's two rules."""
    out = []
    for name, edges in graph.items():
        for target, line in edges.items():
            inside_core = name == CORE or name.startswith(CORE + ".")
            to_core = target == CORE or target.startswith(CORE + ".")
            if inside_core and not to_core:
                out.append(f"{files[name].relative_to(ROOT)}:{line} (controller core) imports {target}")
            if name.split(".")[0] == "modules" and target.split(".")[0] == "head_planner" and not to_core:
                out.append(f"{files[name].relative_to(ROOT)}:{line} (a module) imports {target}")
    return out


@pytest.fixture(scope="module")
def project():
    return _graph()


def test_only_the_entry_point_imports_deploy(project):
    files, graph = project
    assert deploy_imports(graph, files) == []


def test_top_level_packages_import_each_other_without_a_loop(project):
    _, graph = project
    assert _cycle(_package_graph(graph)) is None


def test_no_file_level_import_circle(project):
    _, graph = project
    assert _cycle(graph) is None


def test_the_controller_core_stands_alone_and_modules_take_only_it(project):
    files, graph = project
    assert core_leaks(graph, files) == []


def test_the_guards_fail_on_a_bad_import(project):
    """Each rule, fed one bad import, reports it (the checks can fail)."""
    files, graph = project
    bad = {name: dict(edges) for name, edges in graph.items()}
    bad["sim_world.trial"]["deploy.launching.launch"] = 1  # inside a function or not: both are walked
    assert deploy_imports(bad, files) == ["sim_world/trial.py:1 imports deploy.launching.launch"]
    assert _cycle(_package_graph(bad)) is not None  # deploy imports sim_world already
    circle = {name: dict(edges) for name, edges in graph.items()}
    circle["transport.keys"]["transport.session"] = 1  # session imports keys
    assert _cycle(circle) is not None
    leak = {name: dict(edges) for name, edges in graph.items()}
    leak["modules.core"]["head_planner.process"] = 1
    assert core_leaks(leak, files) == ["modules/core.py:1 (a module) imports head_planner.process"]


def test_the_parser_sees_function_level_and_relative_imports(tmp_path):
    pkg = tmp_path / "sim_world"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from deploy.launching import launch\n    from . import b\n")
    (pkg / "b.py").write_text("from .a import f\n")
    dep = tmp_path / "deploy"
    dep.mkdir()
    (dep / "__init__.py").write_text("")
    known = {"sim_world", "sim_world.a", "sim_world.b", "deploy", "deploy.launching", "deploy.launching.launch"}
    got = _imports("sim_world.a", pkg / "a.py", known)
    assert ("deploy.launching.launch", 2) in got and ("sim_world.b", 3) in got
    assert _imports("sim_world.b", pkg / "b.py", known) == [("sim_world.a", 1)]


def test_the_parser_sees_dynamic_imports_of_string_literals(tmp_path):
    pkg = tmp_path / "sim_world"
    (pkg / "sub").mkdir(parents=True)
    for f in ("__init__.py", "sub/__init__.py", "b.py", "sub/c.py"):
        (pkg / f).write_text("")
    (pkg / "sub" / "a.py").write_text(
        "import importlib\n"
        "import importlib as il\n"
        "from importlib import import_module as im\n"
        "def f(name):\n"
        "    importlib.import_module('deploy.launching.launch')\n"
        "    il.import_module('..b', 'sim_world.sub')\n"
        "    im('.c', package=__package__)\n"
        "    __import__('deploy', fromlist=['launching'])\n"
        "    __import__('b', globals(), locals(), [], 2)\n"
        "    importlib.import_module(name)\n"  # computed at run time: not seen
        "    other.import_module('deploy')\n")  # not importlib's
    known = {"sim_world", "sim_world.b", "sim_world.sub", "sim_world.sub.a", "sim_world.sub.c", "deploy",
             "deploy.launching", "deploy.launching.launch"}
    got = _imports("sim_world.sub.a", pkg / "sub" / "a.py", known)
    assert sorted(got) == [("deploy", 8), ("deploy.launching", 8), ("deploy.launching.launch", 5),
                           ("sim_world.b", 6), ("sim_world.b", 9), ("sim_world.sub.c", 7)], got
