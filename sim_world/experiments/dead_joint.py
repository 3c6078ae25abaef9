"""How much a dead module costs the gait: escapes and cycles per metre of in-process trials in which
one module (8, or $DEAD_JOINT) dies at t = 1 s. Its torque leaves the shape force (NaN, as the
distributed head does for a silent module) and MODE says what its joint then does: holds its last
command (hold), goes limp (limp), is held straight (straight), creeps toward where it is pushed
(dampedF, F the share per tick), or still follows the wave (sensor: only its torque is lost).
"+shareK" adds its missing bend to its K yaw neighbours on each side ("+clipC": those bends within
+-C rad, default 1.5); "+rearlimp" makes every joint behind it limp, "+rearF" scales their commands
by F; "+nearlimp" makes its two yaw neighbours limp; "+virtualG" feeds the head, in place of NaN,
G x the torque an obstacle holding the joint where it is stuck would make. $CONTROLLER picks the
controller (default amp-wave-phase). It prints the escapes out of N, the median cycles per metre and
one mark per seed (E escaped, U unstable). Run it as
`python -m sim_world.experiments.dead_joint MODE[+shareK][+clipC][+rearF|+rearlimp][+nearlimp][+virtualG] FIRST_SEED N ['{"overrides"}']`.
"""
import json, os, sys, time, statistics
import numpy as np
from multiprocessing import Pool

def one(args):
    seed, mode, overrides = args
    from sim_world.trial import TrialConfig, initial_conditions, make_named_controller, run_loop
    from modules.sea import sea_external_torque
    from head_planner.body import active_joint_indices
    cfg = TrialConfig(controller=os.environ.get("CONTROLLER", "amp-wave-phase"), seed=seed, duration=40.0, control_dt=0.01,
                      overrides=overrides)
    init = initial_conditions(cfg)
    ctrl = make_named_controller(cfg, init)
    robot = cfg.robot
    active = active_joint_indices(robot.n_modules)
    command, previous = np.zeros(robot.n_modules), np.zeros(robot.n_modules)
    dead, held = int(os.environ.get("DEAD_JOINT", "8")), []
    wanted_prev = [0.0]  # the controller's angle for the dead joint at the last tick
    base, *extras = mode.split("+")
    share = next((x for x in extras if x.startswith("share")), "")
    virtual = next((float(x[7:]) for x in extras if x.startswith("virtual")), None)
    clip = next((float(x[4:]) for x in extras if x.startswith("clip")), 1.5)  # "+clipC": shared bends within +-C
    rear = next((x[4:] for x in extras if x.startswith("rear")), None)  # "+rearlimp" / "+rearF": the joints behind it

    def source(tick, enc):
        tau = sea_external_torque(enc.motor, enc.output, robot.k_spring)
        tau_a = tau[active].copy()
        if enc.t >= 1.0:
            if not held:
                held.append(float(previous[dead]))  # the last command before the death
            stuck = {"hold": held[0], "straight": 0.0}.get(base, float(enc.output[dead]))
            # "+virtualG": G x the torque of an obstacle holding the joint where it is stuck
            tau_a[list(active).index(dead)] = (np.nan if virtual is None else
                                               virtual * sea_external_torque(wanted_prev[0], stuck, robot.k_spring))
        command[active] = np.asarray(ctrl.step(enc.output[active], tau_a, enc.t, cfg.control_dt), dtype=float)
        wanted = wanted_prev[0] = float(command[dead])
        if enc.t >= 1.0:
            if base != "sensor":  # "sensor": only its torque is lost, its motor still follows the wave
                if base.startswith("damped"):  # a braked motor: creeps toward where the link is pushed
                    command[dead] = previous[dead] + float(base[6:]) * (enc.output[dead] - previous[dead])
                else:
                    command[dead] = stuck
            if share:  # its neighbours make up the bend it does not make
                assumed = float(command[dead]) if base in ("hold", "straight") else 0.0
                reach = int(share[5:] or 1)  # yaw neighbours on each side
                near = [j for k in range(1, reach + 1) for j in (dead - 2 * k, dead + 2 * k) if 0 <= j < robot.n_modules]
                for j in near:
                    command[j] = np.clip(command[j] + (wanted - assumed) / len(near), -clip, clip)
            if "nearlimp" in extras:  # its two yaw neighbours limp: the body bends around the kink as pushed
                near = [j for j in (dead - 2, dead + 2) if 0 <= j < robot.n_modules]
                command[near] = enc.output[near]
            if rear is not None:  # behind the dead joint: limp (a towed tail), or the wave scaled by F
                behind = np.arange(dead + 1, robot.n_modules)
                command[behind] = enc.output[behind] if rear == "limp" else float(rear) * command[behind]
        previous[:] = command
        return command

    r = run_loop(cfg, init, source, ctrl.omega_t)
    return seed, r.cycles_per_meter, r.escaped, r.unstable

if __name__ == "__main__":
    mode = sys.argv[1]; s0 = int(sys.argv[2]); n = int(sys.argv[3])
    overrides = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
    t = time.time()
    with Pool(2) as p:
        res = p.map(one, [(s, mode, overrides) for s in range(s0, s0 + n)], chunksize=1)
    print(mode, overrides, f"escaped {sum(r[2] for r in res)}/{n} median {statistics.median(r[1] for r in res):.1f} wall {time.time()-t:.0f}s")
    print("  ", " ".join(f"{s}:{'E' if e else ('U' if u else '-')}{c:.1f}" for s, c, e, u in res))
