"""Bench-only prototype: `snake module` whose realtime loop reacts to its inputs instead of polling.

The fix README "Benchmarks of the distributed loop" proposes for modules/process.py, run
beside ours by `snake bench loop --module-wrapper deploy.bench_proto_module` (the "proto"
rows): `python -m deploy.bench_proto_module module --index I ...`. It replaces
modules.process.run_realtime in this process, nothing else, and is not used by the system:

- wait in Inbox.get(timeout) (GIL released) instead of FixedRate.wait;
- a new ShapeState -> core.update and publish the feedback at once (fan-in path);
- a new encoder frame -> core.update and publish the motor command at once (encoder -> command path);
- neither for 1.5 periods -> core.update on the module's own clock and publish both
  (dead reckoning and the safe stop still come from the input ages, as before).
"""
from __future__ import annotations

import math
import sys
import time

import modules.process as mp
from modules import core
from transport.messages import TORQUE_LIMIT, TWO_PI, ModuleFeedback, NeighborPhase
from transport.schema import encode


def _publish(p, reading, inputs, out, tick, now, command: bool, feedback: bool):
    shape, t = inputs.shape, inputs.t
    if command:
        p.hw.write(out.motor_angle, out.mode, t, tick)
    fb = nb = None
    if feedback:
        p.seq["feedback"] += 1
        fb = ModuleFeedback(
            robot=p.robot, index=p.spec.index, stamp=now, seq=p.seq["feedback"], tick=tick, t=t,
            output_angle=reading.output, motor_angle=reading.motor,
            torque=mp._clip(out.torque, TORQUE_LIMIT), setpoint=mp._clip(out.setpoint, TWO_PI), status=out.status,
            shape_seq=shape.seq if shape is not None else 0, shape_epoch=shape.epoch if shape is not None else 0,
            loop_rate_hz=p.rate.rate())
        p.feedback_pub.put(encode(fb))
        if out.neighbor is not None:
            p.seq["neighbor"] += 1
            nb = NeighborPhase(robot=p.robot, index=p.spec.index, stamp=now, seq=p.seq["neighbor"], tick=tick, t=t,
                               phase=out.neighbor.phase,
                               signed_torque=mp._clip(out.neighbor.signed_torque, TORQUE_LIMIT),
                               coupling_offset=out.neighbor.offset)
            p.neighbor_pub.put(encode(nb))
    if fb is not None:
        p.last_sent = [(reading, out, tick, fb, nb)]
    if out.status != p.logged_status:
        p.log.info("status %s at t=%.3f s (tick %d)", out.status, t, tick)
        p.logged_status = out.status


def run_realtime_event(p, stop):
    spec = p.spec
    fallback = 1.5 * spec.dt
    start = last_act = time.monotonic()
    neighbor_timeout = spec.deadlines.shape_grace
    used_shape, used_tick, timer_acts = None, None, 0
    while not stop:
        now = time.monotonic()
        d = p.inbox.get(min(0.1, max(0.0, last_act + fallback - now)))
        now = time.monotonic()
        if d is not None:
            p.dispatch(d, now)
        for d in p.inbox.drain():
            p.dispatch(d, now)
        reading = p.hw.peek()
        if reading is None:
            last_act = now
            continue
        entry = p.rx.newest_shape if spec.is_active else None
        shape_id = (entry[0].sender, entry[0].epoch, entry[0].seq) if entry is not None else None
        new_shape = shape_id is not None and shape_id != used_shape
        new_enc = reading.tick != used_tick
        timer = now - last_act >= fallback
        if not (new_shape or new_enc or timer):
            continue
        timer_acts += timer and not (new_shape or new_enc)
        shape, shape_age, shape_t = None, math.inf, now - start
        if entry is not None:
            shape, arrived = entry
            shape_age = now - arrived
            shape_t = shape.t + shape_age
        nbs = []
        for m in (spec.previous, spec.following):
            got = p.rx.newest_neighbor.get(m) if m is not None else None
            nbs.append(mp.core_neighbor(got[0]) if got is not None and now - got[1] <= neighbor_timeout else None)
        inputs = core.Inputs(t=now - start, shape_t=shape_t, motor=reading.motor, output=reading.output,
                             shape=shape, shape_age=shape_age, encoder_age=now - reading.fresh_at,
                             previous=nbs[0], following=nbs[1])
        p.state, out = core.update(spec, p.state, inputs)
        p.rate.tick(now)
        feedback = new_shape or timer or not spec.is_active and new_enc
        _publish(p, reading, inputs, out, reading.tick, now, command=new_enc or timer, feedback=feedback)
        used_shape, used_tick, last_act = shape_id, reading.tick, now
    p.missed_ticks = timer_acts


mp.run_realtime = run_realtime_event

if __name__ == "__main__":
    import snake_cli

    sys.exit(snake_cli.main(sys.argv[1:]))
