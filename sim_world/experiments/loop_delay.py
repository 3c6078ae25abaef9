"""Which of the realtime loop's imperfections cost escapes: each is replayed, alone or combined, on
the in-process trial (100 Hz, 40 s) over a range of seeds, and the script prints the escapes out of
N, the median cycles per metre and one mark per seed (E escaped, U unstable). FACTORS names the
imperfections, combined with "+" ("none" for the plain trial); $STREAM picks another random stream,
$JOBS the worker processes (default 2). Run it as
`python -m sim_world.experiments.loop_delay FACTORS FIRST_SEED N [CONTROLLER]`.

Factors:
  fbD      the head sees each tick's torques D ticks late (fan-in latency);
  cmdD     the world applies each command D ticks late (encoder -> command latency);
  dropP    each tick, each active module with probability P drops out of the shape force (NaN
           torque) for 10 ticks: 50 ms to be found silent plus 50 ms of fresh feedback to rejoin;
  holdP    each tick, each active module with probability P holds its last command for 3 ticks
           (a stale-encoder hold);
  lateP    each tick with probability P the world's commands come 1-3 ticks late (a loaded tick);
  skipP    each tick with probability P the head misses 1-3 ticks (FixedRate skips them): no
           broadcast, the modules dead-reckon the last one, then the head steps once by dt, so its
           time base falls behind and the modules' wave time jumps back (the realtime head);
  stallP   each tick with probability P the world stalls and then makes up 5-25 ticks back to
           back: every motor keeps its last command through them (the modules hold on stale
           encoders, and no new command arrives during the burst);
  startS   each module holds the start pose for 0-S ticks (uniform) before its first command,
           as modules whose first broadcast comes late do (the realtime start);
  lead     with stall: through a stall's burst every motor has the wave's command for the burst's
           end (modules that kept commanding the wave through stale encoders), not its last one;
  slewR    after a hold (hold, stall), a module's command moves back to the wave at R rad/s at most.
"""
import os, re, sys, time, statistics
from collections import deque
from multiprocessing import Pool

import numpy as np

DROP_TICKS, HOLD_TICKS = 10, 3


def parse(factors: str) -> dict:
    out = {"fb": 0, "cmd": 0, "drop": 0.0, "hold": 0.0, "late": 0.0, "skip": 0.0, "stall": 0.0, "slew": 0.0, "lead": 0, "start": 0}
    for part in filter(lambda p: p not in ("", "none"), factors.split("+")):
        match = re.fullmatch(r"([a-z]+)([0-9.]*)", part)
        if match is None or match[1] not in out:
            raise SystemExit(f"unknown factor {part!r}")
        name, value = match[1], match[2] or "1"
        out[name] = type(out[name])(value)
    return out


def one(args):
    seed, factors, controller = args
    from sim_world.trial import TrialConfig, initial_conditions, make_named_controller, run_loop
    from modules.sea import sea_external_torque
    from head_planner.body import active_joint_indices
    f = parse(factors)
    cfg = TrialConfig(controller=controller, seed=seed, duration=40.0, control_dt=0.01)
    init = initial_conditions(cfg)
    ctrl = make_named_controller(cfg, init)
    robot, rng = cfg.robot, np.random.default_rng([seed, 8, int(os.environ.get("STREAM", "0"))])
    active = active_joint_indices(robot.n_modules)
    torques = deque(maxlen=f["fb"] + 1)
    commands = deque(maxlen=f["cmd"] + 4)
    dropped = np.zeros(len(active), dtype=int)  # ticks of drop left per active module
    held = np.zeros(robot.n_modules, dtype=int)
    applied = np.zeros(robot.n_modules)
    catching = np.zeros(robot.n_modules, dtype=bool)
    stall = [0]  # ticks left of the current stall
    first_command = rng.integers(0, f["start"] + 1, size=robot.n_modules)  # start: per module
    lead = np.zeros(len(active))
    head = {"state": None, "sent_at": 0.0, "asleep": 0}  # skip: the broadcast state and when it went out

    def shape_step(tau, t, dt, ahead=0.0):
        """The in-process controller's step, with the realtime head's time base (skip)."""
        from head_planner.head import head_step
        from head_planner.core.module_side import joint_setpoint
        from head_planner.shape_state import initial_shape_state
        if head["state"] is None:
            head["state"], head["sent_at"] = initial_shape_state(ctrl.params, ctrl.joint_s, t), t
        state = head["state"]
        shape_t = state.t + (t - head["sent_at"])  # modules: the head's time base, carried forward
        setpoints = np.array([joint_setpoint(state, ctrl.params, s, shape_t) for s in ctrl.joint_s])
        if ahead > 0:  # lead: what the module would command at the burst's end, from this state
            lead[:] = [joint_setpoint(state, ctrl.params, s, shape_t + ahead) for s in ctrl.joint_s]
        if head["asleep"] > 0:
            head["asleep"] -= 1
        elif rng.uniform() < f["skip"]:
            head["asleep"] = int(rng.integers(1, 4)) - 1
        else:
            head["state"] = head_step(state, ctrl.params, ctrl.joint_s, tau, state.t + dt, dt)
            head["sent_at"] = t + dt
        return setpoints

    def source(tick, enc):
        stall[0] = max(stall[0] - 1, int(rng.integers(5, 26)) if rng.uniform() < f["stall"] else 0)
        tau = sea_external_torque(enc.motor, enc.output, robot.k_spring)[active]
        torques.append(tau)
        seen = torques[0].copy()  # the oldest kept: fb ticks ago (fewer at the start)
        dropped[:] = np.maximum(dropped - 1, 0)
        dropped[rng.uniform(size=len(active)) < f["drop"]] = DROP_TICKS
        seen[dropped > 0] = np.nan
        wanted = np.zeros(robot.n_modules)
        ahead = stall[0] * cfg.control_dt if f["lead"] else 0.0
        step = ctrl.step if ctrl.is_cpg else lambda _angles, tau, t, dt: shape_step(tau, t, dt, ahead)
        wanted[active] = np.asarray(step(enc.output[active], seen, enc.t, cfg.control_dt), dtype=float)
        commands.append(wanted)
        lag = f["cmd"] + (int(rng.integers(1, 4)) if rng.uniform() < f["late"] else 0)
        fresh = commands[max(0, len(commands) - 1 - lag)]
        held[:] = np.maximum(held - 1, 0)
        held[rng.uniform(size=robot.n_modules) < f["hold"]] = HOLD_TICKS
        if stall[0] > 0 and not f["lead"]:
            held[:] = np.maximum(held, stall[0])
        if f["lead"] and stall[0] > 0:
            fresh = wanted.copy()
            fresh[active] = lead
        if f["slew"] > 0:  # a module that held moves back to the wave at the slew rate
            reach = f["slew"] * cfg.control_dt
            catching[held > 0] = True
            target = np.where(catching, np.clip(fresh, applied - reach, applied + reach), fresh)
            catching[:] = catching & (np.abs(target - fresh) > 1e-9)
            fresh = target
        if tick == 0:
            applied[:] = enc.motor  # the motors hold the start pose until their first command
        starting = tick < first_command
        applied[:] = np.where(held > 0, applied, np.where(starting, applied, fresh))
        return applied

    r = run_loop(cfg, init, source, ctrl.omega_t)
    return seed, r.cycles_per_meter, r.escaped, r.unstable


if __name__ == "__main__":
    factors, s0, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    controller = sys.argv[4] if len(sys.argv) > 4 else "amp-wave-phase"
    chosen = parse(factors)  # here: a SystemExit in a worker would hang the pool
    if controller.startswith("cpg") and (chosen["lead"] or chosen["skip"]):
        raise SystemExit("lead and skip replay the shape-based head's broadcast; not for a CPG")
    t = time.time()
    with Pool(int(os.environ.get("JOBS", "2"))) as p:
        res = p.map(one, [(s, factors, controller) for s in range(s0, s0 + n)], chunksize=1)
    print(factors or "none", controller, f"escaped {sum(r[2] for r in res)}/{n} "
          f"median {statistics.median(r[1] for r in res):.1f} wall {time.time() - t:.0f}s")
    print("  ", " ".join(f"{s}:{'E' if e else ('U' if u else '-')}{c:.1f}" for s, c, e, u in res))
