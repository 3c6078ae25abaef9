"""The pyinfra deploy that `snake deploy` runs (``pyinfra INVENTORY deploy/host/ops.py``); not imported otherwise.

Every host's data (``snake_*``, written by :mod:`deploy.remote`) says what to do:

- ``stage`` (push phase 1, and `plan` with ``--dry``): the TLS files and the
  host helper are put in place (pyinfra skips files whose checksum already
  matches); a host without the base-dependency environment ``envs/<deps
  hash>`` of this push's wheels gets the wheels and the environment (once per
  set of dependencies: later pushes send only the release), and the new
  release directory gets its config, units and a venv holding only our wheel
  (its ``.pth`` points at the shared dependency environment, so a release costs
  a second, not a numpy install). pip itself comes from the wheelhouse and runs
  from its wheel: the hosts need Python's ``venv`` module only. ``RELEASE`` is
  written last: a release without it is incomplete and never activated.
- ``plan``: as ``stage``, but the rendered config and units are compared with
  the current release's (``--dry`` shows what would change, touches nothing).
- ``activate`` / ``rollback`` / ``status`` / ``prune``: one call of
  ``<install_dir>/bin/snake-hostctl`` (the host's own Python; see hostctl.py).
"""
from pyinfra import host
from pyinfra.facts.files import Directory
from pyinfra.operations import files, server

d = host.data
root = d.snake_root
action = d.snake_action
hostctl = f"{d.snake_python} {root}/bin/snake-hostctl --root {root}"
systemd = d.snake_manager == "systemd"
group = d.snake_service_user if systemd else None
#: pip runs from its wheel (a zip Python can execute): the hosts need neither pip nor ensurepip
pip = f"{d.snake_python} {root}/wheelhouse/{d.snake_pip}/pip"


def _stage_common():
    if systemd:
        server.group(name=f"group {d.snake_service_user}", group=d.snake_service_user, system=True)
        server.user(name=f"user {d.snake_service_user}", user=d.snake_service_user, group=d.snake_service_user,
                    system=True, shell="/usr/sbin/nologin", ensure_home=False)
    files.put(name="snake-hostctl", src=d.snake_hostctl, dest=f"{root}/bin/snake-hostctl", mode="755")
    dirs = " ".join(f"{root}/{sub}" for sub in ("releases", "envs", "wheelhouse", "run", "log", "tls"))
    if action == "stage":  # one round trip: the layout, then old releases pruned
        server.shell(name="install directories; prune old releases", commands=[
            f"mkdir -p {dirs} && chmod 750 {root}/tls" + (f" && chgrp {group} {root}/tls" if group else "") +
            f" && {hostctl} prune --keep {d.snake_keep}"])
    for label, (name, src, mode) in zip(("the robot CA", "this host's certificate", "this host's key"), d.snake_tls):
        files.put(name=f"tls: {label}", src=src, dest=f"{root}/tls/{name}", mode=mode, group=group)


def _deps_env():
    """The wheels and the environment, only if this host lacks the environment of this set of wheels."""
    env = f"{root}/envs/{d.snake_deps}"
    if host.get_fact(Directory, path=env):
        return
    for wheel in d.snake_wheels:
        files.put(name=f"wheelhouse/{wheel['name']}", src=wheel["path"], dest=f"{root}/wheelhouse/{wheel['name']}",
                  mode="644")
    reqs = " ".join(d.snake_requirements)
    server.shell(name=f"dependency environment {d.snake_deps}", commands=[
        f"test -x {env}/bin/python || ( rm -rf {env}.tmp && {d.snake_python} -m venv --without-pip {env}.tmp"
        f" && {pip} --python {env}.tmp/bin/python install --quiet --no-index --find-links {root}/wheelhouse {reqs}"
        f" && mv {env}.tmp {env} )"])


def _release():
    """One archive (config, units, our wheel, the marker), unpacked in place; RELEASE appears last."""
    rel = f"{root}/releases/{d.snake_release}"
    env = f"{root}/envs/{d.snake_deps}"
    files.put(name=f"release {d.snake_release} archive", src=d.snake_archive, dest=f"{rel}.tar", mode="644")
    site = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    server.shell(name=f"release {d.snake_release}: files and a venv with {d.snake_wheel}", commands=[
        f"test -f {rel}/RELEASE || ( rm -rf {rel} && mkdir -p {rel} && tar -xf {rel}.tar -C {rel}"
        f" && {d.snake_python} -m venv --without-pip {rel}/venv"
        f" && {env}/bin/python -c \"{site}\" > \"$({rel}/venv/bin/python -c \"{site}\")/_snake_deps.pth\""
        f" && {pip} --python {rel}/venv/bin/python install --quiet --no-deps --no-index"
        f" {rel}/{d.snake_wheel} && mv {rel}/.RELEASE {rel}/RELEASE ) && rm -f {rel}.tar"])


if action == "stage":
    _stage_common()
    _deps_env()
    _release()
elif action == "plan":
    _stage_common()
    _deps_env()
    # one loop over every host's file names, so that pyinfra's change table has one row per file
    mine = dict(d.snake_files)
    for rel_path in host.loop(d.snake_all_files):
        if rel_path in mine:
            files.put(name=f"{rel_path} (against the current release)", src=mine[rel_path],
                      dest=f"{root}/current/{rel_path}", mode="644")
        else:
            files.file(name=f"{rel_path} (not on this host in the new release)", path=f"{root}/current/{rel_path}",
                       present=False)
    server.shell(name=f"activate release {d.snake_release}", commands=[f"{hostctl} activate {d.snake_release}"])
elif action == "activate":
    server.shell(name=f"activate release {d.snake_release}", commands=[f"{hostctl} activate {d.snake_release}"])
elif action == "rollback":
    server.shell(name="roll back to the previous release", commands=[f"{hostctl} rollback"])
elif action == "prune":
    server.shell(name="prune old releases", commands=[f"{hostctl} prune --keep {d.snake_keep}"])
elif action == "status":
    server.shell(name="release status", commands=[f"test -x {root}/bin/snake-hostctl && {hostctl} status"
                                                  f" || echo '{{\"current\": null}}'"])
else:
    raise ValueError(f"unknown snake_action {action!r}")
