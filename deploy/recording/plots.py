"""`snake plot FILE.mcap|FILE.json --out DIR`: the figures of a run.

Writes into DIR:

- ``top_view.png``: the pegs, the field, the mean-marker path and the body every ~1 s;
- ``shape_parameters.png``: A_j / A0 and omega_s,j / omega_s,0 at each active joint over t
  (the paper's Fig. 1) and the temporal phase deviation Omega_t - omega_T t (Fig. 4);
- ``windows.png``: omega_s,j and A_j of the activation windows over s and t with the window
  edges and the joints they couple (Figs. 2 and 3), and the joint setpoints over s and t;
- ``torques.png``: the measured torque of each active joint over t;
- ``body.gif``: the body moving through the pegs (matplotlib's PillowWriter).

Sources:

- a recording of `snake record` / `snake launch --record`: shape parameters and windows
  from the head's ShapeState broadcasts, torques and setpoints from ModuleFeedback. The
  key space carries no body pose, so the top view and the animation re-run the physics
  (PyBullet, in this process) with the recorded MotorCommands of each tick, using the
  run options the launcher stored as metadata ``run``. For a lockstep run this is the
  run itself, bit for bit (the world is deterministic given its commands; the path is
  checked against the recorded run where the trial JSON is at hand); for a realtime run
  the commands in force at each world tick are taken as the newest ones recorded before
  that tick's next encoder frame, an approximation. ``--no-sim`` skips it.
- a trial JSON (`snake trial/launch/demo --json`): the trial is re-run in process with the
  controller's trace (lockstep and in-process runs give the same numbers bit for bit);
  a realtime run's JSON gets its in-process twin, said so in the titles.
- a `snake shape --json` record: the shape figures only.

Imports matplotlib and PyBullet lazily: nothing here runs on a module computer.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

FRAME_PERIOD = 0.1  # s of sim time between animation frames (fewer for long runs)
MAX_FRAMES = 200
SNAPSHOT_PERIOD = 1.0  # s between bodies drawn on the top view


@dataclass
class RunData:
    title: str
    n_modules: int
    shape_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    windows: list = field(default_factory=list)  # per shape sample: [(start, end, omega_s, amplitude)] on the body
    phase_deviation: np.ndarray = field(default_factory=lambda: np.zeros(0))
    fb_t: dict = field(default_factory=dict)  # module -> t
    torque: dict = field(default_factory=dict)  # module -> torque
    setpoint: dict = field(default_factory=dict)  # module -> setpoint
    world: dict | None = None  # pegs_xy, peg_radius, field_radius, frames [(t, markers)], path (n, 2), exact
    notes: list = field(default_factory=list)

    @property
    def active(self) -> np.ndarray:
        from head_planner.body import active_joint_indices

        return active_joint_indices(self.n_modules)

    @property
    def joint_s(self) -> np.ndarray:
        from head_planner.body import active_joint_arc_lengths

        return active_joint_arc_lengths(self.n_modules)


# -- sources ----------------------------------------------------------------------------
def from_recording(path: Path, simulate: bool = True) -> RunData:
    from deploy.recording.mcap_io import iter_recording, read_metadata

    meta = read_metadata(path).get("run")
    shapes: list = []
    feedback: dict = {}
    commands: list = []
    encoders: list = []
    seen_shape, seen_fb = set(), set()
    lockstep = meta is None or meta.get("mode", "lockstep") == "lockstep"
    n_modules = int(meta["modules"]) if meta else 0
    for r in iter_recording(path):
        if r.schema not in ("ShapeState", "ModuleFeedback", "MotorCommand", "EncoderReading"):
            continue
        v = r.value
        if r.schema == "ShapeState":
            if lockstep:  # one state per tick; the rest are re-sends of it
                if (v["epoch"], v["tick"]) in seen_shape:
                    continue
                seen_shape.add((v["epoch"], v["tick"]))
            shapes.append(v)
        elif r.schema == "ModuleFeedback":
            n_modules = max(n_modules, v["index"] + 1)
            if lockstep and (v["index"], v["tick"]) in seen_fb:
                continue
            seen_fb.add((v["index"], v["tick"]))
            feedback.setdefault(v["index"], []).append(v)
        elif r.schema == "MotorCommand":
            commands.append(v)
        else:
            encoders.append(v)
            n_modules = max(n_modules, v["n_modules"])
    title = (f"{meta['controller']}, seed {meta['seed']}, {meta['mode']}, {n_modules} modules" if meta
             else f"{path.name}, {n_modules} modules")
    data = RunData(title, max(n_modules, 2))
    if shapes:
        shapes.sort(key=lambda v: (v["t"], v["seq"]))
        data.shape_t = np.array([v["t"] for v in shapes])
        data.phase_deviation = np.array([v["phase_deviation"] for v in shapes])
        data.windows = [[(v["edges"][j], v["edges"][j + 1], v["omega_s"][j], v["amplitude"][j])
                         for j in range(len(v["omega_s"])) if v["edges"][j + 1] > 0.0 and v["edges"][j] < 1.0]
                        for v in shapes]
    for i, rows in feedback.items():
        rows.sort(key=lambda v: (v["t"], v["seq"]))
        data.fb_t[i] = np.array([v["t"] for v in rows])
        data.torque[i] = np.array([v["torque"] for v in rows])
        data.setpoint[i] = np.array([v["setpoint"] for v in rows])
    if simulate and meta is not None and commands:
        data.world = resimulate(meta, commands_by_tick(commands, encoders, lockstep, data.n_modules))
        data.world["exact"] = lockstep
        if not lockstep:
            data.notes.append("body poses re-simulated from the recorded commands (realtime: approximate)")
    elif simulate:
        data.notes.append("no run metadata or no commands in the recording: no top view, no animation")
    return data


def commands_by_tick(commands: list, encoders: list, lockstep: bool, n: int) -> list[dict]:
    """Per world tick, the commands in force: {module: (mode, motor_angle)}.

    Lockstep: each tick's own commands (the world waits for them). Realtime (approximate):
    a command made from the encoders of tick j is taken as in force from tick j+1 until a newer one.
    """
    if lockstep:
        ticks: dict[int, dict] = {}
        for c in commands:
            ticks.setdefault(c["tick"], {})[c["index"]] = (c["mode"], c["motor_angle"])
        return [ticks.get(k, {}) for k in range(max(ticks) + 1)] if ticks else []
    out: list[dict] = []
    newest: dict[int, tuple] = {}
    by_tick: dict[int, list] = {}
    for c in commands:
        by_tick.setdefault(c["tick"] + 1, []).append(c)
    last = max([e["tick"] for e in encoders] + [0])
    for k in range(last + 1):
        for c in by_tick.get(k, []):
            newest[c["index"]] = (c["mode"], c["motor_angle"])
        out.append(dict(newest))
    return out


def run_config(meta: dict, duration: float):
    from sim_world.process import trial_config
    from sim_world.trial import initial_conditions

    args = SimpleNamespace(pegs=meta.get("pegs", "irregular"), spacing=meta.get("spacing"),
                           modules=int(meta.get("modules", 18)), controller=meta.get("controller"),
                           seed=int(meta.get("seed", 0)), duration=duration, overrides=meta.get("overrides"),
                           rate=float(meta.get("rate", 200.0)), no_stop_on_escape=True)
    config = trial_config(args)
    return config, initial_conditions(config)


def resimulate(meta: dict, per_tick: list[dict]) -> dict:
    """Step the run's world with the recorded commands; markers for the frames, the mean path."""
    from head_planner.controller import controller_params
    from sim_world.trial import run_loop

    dt = 1.0 / float(meta.get("rate", 200.0))
    config, init = run_config(meta, (len(per_tick) + 1) * dt)
    n = config.robot.n_modules
    command = np.zeros(n)

    def source(tick: int, enc):
        if tick >= len(per_tick):
            return None
        for i, (mode, angle) in per_tick[tick].items():
            if i < n:
                command[i] = float(enc.output[i]) if mode == "limp" else angle
        return command

    frames, every = _frame_recorder(len(per_tick) * dt, dt)

    def on_tick(world: Any, tick: int, markers: Any) -> None:
        if (tick + 1) % every == 0:
            frames.append((world.t, markers.copy()))

    result = run_loop(config, init, source, controller_params(config.controller, config.overrides).wave.omega_t,
                      on_tick=on_tick)
    first = result.snapshots[0]
    return {"pegs_xy": result.pegs_xy, "peg_radius": result.peg_radius, "field_radius": result.field_radius,
            "frames": [first] + frames, "path": result.trajectory_xy, "path_t": result.trajectory_t,
            "cycles_per_meter": result.cycles_per_meter, "escaped": result.escaped}


def _frame_recorder(duration: float, dt: float) -> tuple[list, int]:
    period = max(FRAME_PERIOD, duration / MAX_FRAMES)
    return [], max(1, int(round(period / dt)))


def from_json(path: Path, simulate: bool = True, modules: int | None = None) -> RunData:
    record = json.loads(path.read_text())
    if "windows" in record and "theta_d" in record:  # snake shape --json
        n = int(record.get("n_modules", 18))
        data = RunData(f"snake shape: {record.get('controller', '?')}", n)
        data.shape_t = np.array(record["t"])
        data.windows = [[(w["start"], w["end"], w["omega_s"], w["amplitude"]) for w in ws] for ws in record["windows"]]
        if "initial_phase" in record and "omega_t" in record:
            data.phase_deviation = np.array(record["phase"]) - (record["initial_phase"] + record["omega_t"] * data.shape_t)
        theta = np.array(record["theta_d"])
        for j, m in enumerate(data.active[: theta.shape[1]]):
            data.fb_t[int(m)], data.setpoint[int(m)] = data.shape_t, theta[:, j]
        data.notes.append("a `snake shape` record: no world, no torques")
        return data
    if "trajectory" in record and "controller" in record:
        return rerun_trial(dict(record, modules=modules or record.get("modules", 18)), simulate)
    raise ValueError(f"{path}: neither a trial JSON nor a `snake shape --json` record")


def rerun_trial(record: dict, simulate: bool = True) -> RunData:
    """The trial again, in process, with the controller's trace, torques and body frames."""
    from head_planner.controller import make_controller
    from sim_world.trial import in_process_source, run_loop

    mode = record.get("distributed", {}).get("mode", "inprocess")
    n = int(record.get("modules", 18))
    meta = {"controller": record["controller"], "seed": record["seed"], "pegs": record["pegs"]["kind"],
            "modules": n, "rate": 200.0, "overrides": record.get("overrides")}
    config, init = run_config(meta, record["sim_time_s"] + 0.5 / meta["rate"])
    data = RunData(f"{record['controller']}, seed {record['seed']} ({mode} run, re-run in process)", config.robot.n_modules)
    if not simulate:
        data.notes.append("--no-sim: a trial JSON holds no shape or torque series")
        return data
    ctrl = make_controller(config.controller, joint_s=data.joint_s, initial_phase=init.phase,
                           overrides=config.overrides, record=True)
    torques, times = [], []

    def step(angles, tau, t, dt):
        times.append(t)
        torques.append(np.array(tau, dtype=float))
        return ctrl.step(angles, tau, t, dt)

    dt = config.control_dt
    frames, every = _frame_recorder(record["sim_time_s"], dt)

    def on_tick(world: Any, tick: int, markers: Any) -> None:
        if (tick + 1) % every == 0:
            frames.append((world.t, markers.copy()))

    result = run_loop(config, init, in_process_source(step, config.robot, dt), ctrl.omega_t, on_tick=on_tick)
    trace = ctrl.trace()
    data.shape_t = np.array(trace["t"])
    data.windows = [[(w["start"], w["end"], w["omega_s"], w["amplitude"]) for w in ws] for ws in trace["windows"]]
    data.phase_deviation = np.array(trace["phase"]) - (init.phase + ctrl.omega_t * data.shape_t)
    theta, tau = np.array(trace["theta_d"]), np.array(torques)
    for j, m in enumerate(data.active):
        data.fb_t[int(m)], data.torque[int(m)], data.setpoint[int(m)] = np.array(times), tau[:, j], theta[:, j]
    same = (len(result.trajectory_xy) == len(record["trajectory"]["x"])
            and np.array_equal(result.trajectory_xy[:, 0], record["trajectory"]["x"]))
    data.world = {"pegs_xy": result.pegs_xy, "peg_radius": result.peg_radius, "field_radius": result.field_radius,
                  "frames": [result.snapshots[0]] + frames, "path": result.trajectory_xy,
                  "path_t": result.trajectory_t, "cycles_per_meter": result.cycles_per_meter,
                  "escaped": result.escaped, "exact": same}
    if not same:
        data.notes.append("the in-process re-run differs from the JSON's path (a realtime run, or other options)")
    return data


# -- figures ----------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _subsample(n: int, most: int = 1500) -> np.ndarray:
    return np.arange(0, n, max(1, n // most))


def window_field(data: RunData, s_grid: np.ndarray, which: int, rows: np.ndarray) -> np.ndarray:
    """Window parameter ``which`` (2: omega_s, 3: amplitude) of the window covering each s, per shape sample."""
    out = np.full((len(rows), len(s_grid)), np.nan)
    for r, k in enumerate(rows):
        for w in data.windows[k]:
            inside = (s_grid >= w[0]) & (s_grid < w[1])
            out[r, inside] = w[which]
    return out


def plot_shape_parameters(data: RunData, path: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True, constrained_layout=True)
    rows = _subsample(len(data.shape_t))
    t = data.shape_t[rows]
    s = data.joint_s
    if len(rows) and any(data.windows):
        for ax, which, label in ((axes[0], 3, "A / A0"), (axes[1], 2, "ωs / ωs,0")):
            f = window_field(data, s, which, rows)
            nominal = np.nanmedian(f[0]) if np.isfinite(f[0]).any() else 1.0
            colors = plt.cm.viridis(np.linspace(0, 1, len(s)))
            for j in range(len(s)):
                ax.plot(t, f[:, j] / nominal, color=colors[j], lw=1, label=f"joint {int(data.active[j])}")
            ax.axhline(1.0, color="k", lw=0.5)
            ax.set_ylabel(label)
        axes[0].legend(loc="upper right", fontsize=7, ncol=3)
    axes[0].set_title(f"{data.title}: shape parameters at each active joint (Fig. 1)")
    if len(data.phase_deviation):
        axes[2].plot(t, data.phase_deviation[rows], color="C3")
    axes[2].set(title="temporal phase Ωt − ωT t (Fig. 4)", xlabel="t (s)", ylabel="rad")
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_windows(data: RunData, path: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(15, 6), sharey=True, constrained_layout=True)
    rows = _subsample(len(data.shape_t), 600)
    s_grid = np.linspace(0, 1, 200)
    t = data.shape_t[rows] if len(rows) else np.zeros(0)
    for ax, which, label, cmap in ((axes[0], 2, "ωs,j (rad per body length)", "viridis"),
                                   (axes[1], 3, "A_j (rad)", "magma")):
        if len(rows) > 1 and any(data.windows):
            mesh = ax.pcolormesh(s_grid, t, window_field(data, s_grid, which, rows), shading="auto", cmap=cmap)
            fig.colorbar(mesh, ax=ax, label=label)
            es, et = [], []
            for r, k in enumerate(rows):
                for w in data.windows[k]:
                    for e in (w[0], w[1]):
                        if 0.0 <= e <= 1.0:
                            es.append(e)
                            et.append(t[r])
            ax.plot(es, et, ",", color="w")
        for js in data.joint_s:
            ax.axvline(js, color="k", lw=0.4)
        ax.set(xlabel="s (body length)", title=f"windows: {label.split(' ')[0]} over s and t, joints as lines")
    axes[0].set_ylabel("t (s)")
    ax = axes[2]
    act = [int(m) for m in data.active if int(m) in data.setpoint]
    if act:
        grid = data.fb_t[act[0]]
        grid = grid[_subsample(len(grid), 600)]
        z = np.column_stack([np.interp(grid, data.fb_t[m], data.setpoint[m]) for m in act])
        mesh = ax.pcolormesh(data.joint_s[: len(act)], grid, z, shading="nearest", cmap="coolwarm")
        fig.colorbar(mesh, ax=ax, label="θd (rad)")
    ax.set(title="joint setpoints over s and t (Figs. 2-3)", xlabel="s (body length)")
    fig.suptitle(data.title)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_torques(data: RunData, path: Path) -> Path:
    plt = _plt()
    act = [int(m) for m in data.active if int(m) in data.torque]
    fig, axes = plt.subplots(max(1, len(act)), 1, figsize=(10, 1.1 * max(1, len(act)) + 1.5), sharex=True,
                             squeeze=False, constrained_layout=True)
    for ax, m in zip(axes[:, 0], act):
        rows = _subsample(len(data.fb_t[m]), 3000)
        ax.plot(data.fb_t[m][rows], data.torque[m][rows], lw=0.8)
        ax.axhline(0.0, color="k", lw=0.4)
        ax.set_ylabel(f"joint {m}\nN·m", fontsize=8)
    axes[-1, 0].set_xlabel("t (s)")
    axes[0, 0].set_title(f"{data.title}: measured joint torque τext" if act else f"{data.title}: no torque data")
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _draw_field(ax, world: dict) -> None:
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    ax.add_collection(PatchCollection([Circle((x, y), world["peg_radius"]) for x, y in world["pegs_xy"]],
                                      facecolor="0.35", edgecolor="none"))
    ax.add_patch(Circle((0, 0), world["field_radius"], fill=False, ls="--", color="0.5", lw=0.8))
    r = world["field_radius"] + 0.3
    ax.set(xlim=(-r, r), ylim=(-r, r), xlabel="x (m)", ylabel="y (m)")
    ax.set_aspect("equal")


def _world(data: RunData) -> dict:
    if data.world is None:
        raise ValueError(f"{data.title}: no world path in this run's data (nothing to draw)")
    return data.world


def plot_top_view(data: RunData, path: Path) -> Path:
    plt = _plt()
    world = _world(data)
    fig, ax = plt.subplots(figsize=(7, 7))
    _draw_field(ax, world)
    frames = world["frames"]
    step = max(1, int(round(SNAPSHOT_PERIOD / max(1e-9, frames[1][0] - frames[0][0])))) if len(frames) > 1 else 1
    shown = frames[::step] + ([frames[-1]] if (len(frames) - 1) % step else [])
    colors = plt.cm.viridis(np.linspace(0, 1, max(2, len(shown))))
    for (t, markers), c in zip(shown, colors):
        ax.plot(markers[:, 0], markers[:, 1], "-o", color=c, ms=2.5, lw=1.5, alpha=0.8)
        ax.plot(markers[0, 0], markers[0, 1], "o", color=c, ms=5)
    ax.plot(world["path"][:, 0], world["path"][:, 1], color="tab:red", lw=1.2, label="mean marker")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"{data.title}\n{world['cycles_per_meter']:.2f} cycles/m, body every {SNAPSHOT_PERIOD:.0f} s"
                 + ("" if world.get("exact") else " (re-simulated, approximate)"), fontsize=9)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def animate(data: RunData, path: Path, fps: int = 10) -> Path:
    plt = _plt()
    from matplotlib.animation import FuncAnimation, PillowWriter

    world = _world(data)
    frames = world["frames"]
    fig, ax = plt.subplots(figsize=(5, 5))
    _draw_field(ax, world)
    allm = np.concatenate([m for _, m in frames])
    pad = 0.25
    ax.set(xlim=(allm[:, 0].min() - pad, allm[:, 0].max() + pad), ylim=(allm[:, 1].min() - pad, allm[:, 1].max() + pad))
    body, = ax.plot([], [], "-o", color="tab:green", ms=3, lw=2)
    head, = ax.plot([], [], "o", color="tab:red", ms=6)
    trail, = ax.plot([], [], color="tab:red", lw=0.8, alpha=0.6)
    label = ax.set_title("")
    means = np.array([m.mean(axis=0) for _, m in frames])

    def draw(k):
        t, m = frames[k]
        body.set_data(m[:, 0], m[:, 1])
        head.set_data([m[0, 0]], [m[0, 1]])
        trail.set_data(means[: k + 1, 0], means[: k + 1, 1])
        label.set_text(f"{data.title}\nt = {t:.1f} s")
        return body, head, trail, label

    FuncAnimation(fig, draw, frames=len(frames), blit=False).save(str(path), writer=PillowWriter(fps=fps), dpi=70)
    plt.close(fig)
    return path


def plot_all(data: RunData, out: Path, gif: bool = True) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    made = []
    if len(data.shape_t):
        made += [plot_shape_parameters(data, out / "shape_parameters.png"), plot_windows(data, out / "windows.png")]
    if data.torque:
        made.append(plot_torques(data, out / "torques.png"))
    if data.world is not None:
        made.append(plot_top_view(data, out / "top_view.png"))
        if gif:
            made.append(animate(data, out / "body.gif"))
    return made


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="snake plot", description="Figures of a recorded run (MCAP) or a trial JSON.")
    ap.add_argument("file", type=Path, help="FILE.mcap (snake record) or FILE.json (snake trial/launch/demo/shape)")
    ap.add_argument("--out", type=Path, required=True, help="directory for the figures")
    ap.add_argument("--no-sim", action="store_true", help="no physics re-run: no top view, no animation")
    ap.add_argument("--no-gif", action="store_true", help="skip the animation")
    ap.add_argument("--modules", type=int, default=None, help="trial JSON: the robot's module count (default 18)")
    args = ap.parse_args(argv)
    if not args.file.is_file():
        print(f"snake plot: error: no such file {args.file}", file=sys.stderr)
        return 2
    try:
        if args.file.suffix == ".json":
            data = from_json(args.file, not args.no_sim, args.modules)
        else:
            data = from_recording(args.file, not args.no_sim)
    except (ValueError, KeyError) as err:
        print(f"snake plot: error: {err}", file=sys.stderr)
        return 2
    made = plot_all(data, args.out, gif=not args.no_gif)
    for note in data.notes:
        print(f"note: {note}", file=sys.stderr)
    for p in made:
        print(p)
    return 0 if made else 1


if __name__ == "__main__":
    sys.exit(main())
