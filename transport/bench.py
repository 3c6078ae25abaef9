"""Encode/decode cost of every message type (``python -m transport.bench``).

Typical sizes: an 18-module robot, a ShapeState of 4 windows; ``--windows``
shows how the cost grows with the window count.
"""
from __future__ import annotations

import argparse
import math
import timeit

from transport.messages import (
    ClockTick, EncoderReading, HeadStatus, ModuleFeedback, MotorCommand, NeighborPhase, ShapeState,
)
from transport.schema import decode, encode


def samples(n_modules: int = 18, windows: int = 4) -> list:
    """One realistic instance of every message type."""
    w = windows
    return [
        ShapeState(robot="sea", sender="head-a", epoch=1, stamp=12.5, seq=2500, tick=2500, t=12.5,
                   basis="halfwave", steepness=40.0, gaussian_width=0.5, temporal_phase=37.7,
                   phase_rate=math.pi, phase_deviation=-0.01, phase_deviation_rate=0.002, offset=0.0,
                   offset_rate=0.0, first_index=-12, edges=tuple(-0.2 + 0.33 * j for j in range(w + 1)),
                   omega_s=(3 * math.pi,) * w, amplitude=(math.pi / 4,) * w, omega_s_rate=(0.01,) * w,
                   amplitude_rate=(-0.02,) * w, cpg_offset=0.0, cpg_offset_rate=0.0,
                   mean_signed_torque=0.12),
        ModuleFeedback(robot="sea", index=7, stamp=12.5, seq=2500, tick=2500, t=12.5, output_angle=0.41,
                       motor_angle=0.43, torque=-0.21, setpoint=0.42, status="ok", shape_seq=2499,
                       shape_epoch=1, loop_rate_hz=199.8),
        NeighborPhase(robot="sea", index=7, stamp=12.5, seq=2500, tick=2500, t=12.5, phase=40.1,
                      signed_torque=0.2, coupling_offset=1.05),
        EncoderReading(robot="sea", stamp=12.5, seq=2500, tick=2500, t=12.5, n_modules=n_modules,
                       motor_angle=tuple(0.01 * i for i in range(n_modules)),
                       output_angle=tuple(-0.01 * i for i in range(n_modules))),
        MotorCommand(robot="sea", index=7, stamp=12.5, seq=2500, tick=2500, t=12.5, motor_angle=0.44,
                     mode="position"),
        ClockTick(robot="sea", stamp=12.5, seq=2500, tick=2500, t=12.5, dt=0.005),
        HeadStatus(robot="sea", sender="head-a", epoch=1, active=True, stamp=12.5, seq=125, t=12.5,
                   alive=tuple(range(n_modules)), degraded=False, n_windows=w,
                   rejected={"malformed": 3, "replayed": 1}),
    ]


def measure(msg, number: int = 5000) -> tuple[int, float, float]:
    """(bytes, encode µs, decode µs) of one message."""
    data = encode(msg)
    cls = type(msg)
    enc = min(timeit.repeat(lambda: encode(msg), number=number, repeat=3)) / number * 1e6
    dec = min(timeit.repeat(lambda: decode(data, cls), number=number, repeat=3)) / number * 1e6
    return len(data), enc, dec


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m transport.bench", description=__doc__)
    parser.add_argument("--modules", type=int, default=18)
    parser.add_argument("--windows", type=int, default=4)
    parser.add_argument("--number", type=int, default=5000)
    args = parser.parse_args(argv)
    print(f"{'message':16} {'bytes':>6} {'encode us':>10} {'decode us':>10}")
    for msg in samples(args.modules, args.windows):
        size, enc, dec = measure(msg, args.number)
        print(f"{type(msg).__name__:16} {size:6d} {enc:10.1f} {dec:10.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
