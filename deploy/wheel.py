"""The light package a robot computer gets: our wheel plus the base dependencies' wheels.

``build_wheel`` builds ``pip wheel --no-deps`` from the files git tracks (plus
untracked, not ignored ones) copied to a clean directory, so a build never
picks up ``build/``, ``.venv`` or another checkout's leftovers, and never
writes into the work tree. ``wheelhouse`` fetches the base dependencies only
(eclipse-zenoh, msgpack, msgspec, numpy: no PyBullet, no plotting) with ``pip
download`` (and pip's own wheel, which the hosts run pip from), optionally for another platform (e.g. ``manylinux2014_aarch64``
and ``--python-version 3.11`` for ARM module computers). Both need the
package index; the robot's hosts never do: pip installs there from the copied
wheelhouse with ``--no-index``.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from deploy.remote import BASE_REQUIREMENTS, Wheels


class BuildError(RuntimeError):
    pass


def project_root() -> Path:
    return Path(__file__).resolve().parent.parent


def _source_files(root: Path) -> list[str]:
    try:
        out = subprocess.run(["git", "-C", str(root), "ls-files", "-co", "--exclude-standard", "-z"],
                             capture_output=True, check=True, timeout=60).stdout
    except (OSError, subprocess.CalledProcessError):
        raise BuildError(f"{root} is not a git checkout; pass --wheel") from None
    return [f for f in out.decode().split("\0") if f and (root / f).is_file()]


def build_wheel(out_dir: Path, root: Path | None = None) -> Path:
    root = root or project_root()
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="snake-wheel-") as tmp:
        src = Path(tmp) / "src"
        for rel in _source_files(root):
            dest = src / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(root / rel, dest)
        dist = Path(tmp) / "dist"
        proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(dist), str(src)],
                              capture_output=True, text=True, timeout=600)
        if proc.returncode != 0:
            raise BuildError(f"pip wheel failed:\n{proc.stderr.strip()[-2000:]}")
        built = sorted(dist.glob("*.whl"))
        if len(built) != 1:
            raise BuildError(f"pip wheel made {len(built)} wheels")
        target = out_dir / built[0].name
        shutil.copy2(built[0], target)
        return target


def installed_pins() -> list[str]:
    """The base requirements (and pip, which hosts run from its wheel) pinned to this interpreter's versions."""
    from importlib import metadata
    pins = []
    for name in (*BASE_REQUIREMENTS, "pip"):
        try:
            pins.append(f"{name}=={metadata.version(name)}")
        except metadata.PackageNotFoundError:
            pins.append(name)
    return pins


def wheelhouse(dest: Path, requirements: list[str] | None = None, platform: str | None = None,
               python_version: str | None = None) -> list[Path]:
    dest.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "pip", "download", "--quiet", "--only-binary=:all:", "-d", str(dest)]
    if platform:
        argv += ["--platform", platform]
    if python_version:
        argv += ["--python-version", python_version]
    reqs = list(requirements or installed_pins())
    if not any(r.split("=")[0].split("<")[0].split(">")[0].strip().lower() == "pip" for r in reqs):
        reqs.append("pip")  # the hosts run pip from its wheel
    proc = subprocess.run(argv + reqs, capture_output=True, text=True, timeout=900)
    if proc.returncode != 0:
        raise BuildError(f"pip download failed:\n{proc.stderr.strip()[-2000:]}")
    return sorted(dest.glob("*.whl"))


def collect(own: Path, house: Path) -> Wheels:
    """Our wheel and the dependency wheels of a wheelhouse directory (anything else there is ignored)."""
    wheels = [p for p in sorted(house.glob("*.whl")) if not p.name.startswith("snake_shape_control-")]
    pips = [p for p in wheels if p.name.startswith("pip-")]
    deps = tuple(p for p in wheels if p not in pips)
    names = {p.name.split("-")[0].lower().replace("_", "-") for p in deps}
    missing = [r for r in BASE_REQUIREMENTS if r not in names] + ([] if pips else ["pip"])
    if missing:
        raise BuildError(f"wheelhouse {house} lacks {', '.join(missing)} (snake deploy wheelhouse fetches them)")
    bad = [p.name for p in deps if p.name.split("-")[0].lower() in ("pybullet", "matplotlib")]
    if bad:
        raise BuildError(f"wheelhouse {house} holds {', '.join(bad)}: the robot gets the light package only")
    dupes = sorted(n for n in names if sum(p.name.split("-")[0].lower().replace("_", "-") == n for p in deps) > 1)
    if dupes:
        raise BuildError(f"wheelhouse {house} holds several versions of {', '.join(dupes)}: keep one of each")
    return Wheels(own, deps, pips[-1])
