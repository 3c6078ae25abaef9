"""Encode/decode cost of every message type (``snake bench messages``, ``python -m transport.bench``).

For each type: payload bytes, strict ``decode`` and ``encode`` through transport.messages,
and a bare ``msgpack.unpackb`` of the same bytes (no checks at all), best of several
timeit repeats, side by side. ``ratio`` is decode / unpackb: what strictness costs.
Typical sizes: an 18-module robot, a ShapeState of 4 windows (``--windows`` to grow it).
"""
from __future__ import annotations

import argparse
import json
import math
import timeit
from typing import Any

import msgpack

from transport.messages import (
    ClockTick, CpgFeedback, EncoderReading, HeadStatus, Message, ModuleFeedback, MotorCommand, NeighborPhase,
    ShapeState, decode, encode, type_name,
)

INC = 0x5EA5EA5EA5EA5EA5


def samples(n_modules: int = 18, windows: int = 4) -> list[Message]:
    """One realistic instance of every message type."""
    w = windows
    return [
        ShapeState(robot="sea", sender="head-a", inc=INC, epoch=1, stamp=12.5, seq=2500, tick=2500, t=12.5,
                   basis="halfwave", steepness=40.0, gaussian_width=0.5, temporal_phase=37.7,
                   phase_rate=math.pi, phase_deviation=-0.01, phase_deviation_rate=0.002, offset=0.0,
                   offset_rate=0.0, first_index=-12, edges=tuple(-0.2 + 0.33 * j for j in range(w + 1)),
                   omega_s=(3 * math.pi,) * w, amplitude=(math.pi / 4,) * w, omega_s_rate=(0.01,) * w,
                   amplitude_rate=(-0.02,) * w),
        CpgFeedback(robot="sea", sender="head-a", inc=INC, epoch=1, stamp=12.5, seq=2500, tick=2500, t=12.5,
                    cpg_offset=1.05, cpg_offset_rate=0.001, mean_signed_torque=0.12),
        ModuleFeedback(robot="sea", inc=INC, index=7, stamp=12.5, seq=2500, tick=2500, t=12.5, output_angle=0.41,
                       motor_angle=0.43, torque=-0.21, setpoint=0.42, status="ok", shape_seq=2499,
                       shape_epoch=1, loop_rate_hz=199.8),
        NeighborPhase(robot="sea", inc=INC, index=7, stamp=12.5, seq=2500, tick=2500, t=12.5, phase=40.1,
                      signed_torque=0.2, coupling_offset=1.05),
        EncoderReading(robot="sea", inc=INC, stamp=12.5, seq=2500, tick=2500, t=12.5, n_modules=n_modules,
                       motor_angle=tuple(0.01 * i for i in range(n_modules)),
                       output_angle=tuple(-0.01 * i for i in range(n_modules))),
        MotorCommand(robot="sea", inc=INC, index=7, stamp=12.5, seq=2500, tick=2500, t=12.5, motor_angle=0.44,
                     mode="position"),
        ClockTick(robot="sea", inc=INC, stamp=12.5, seq=2500, tick=2500, t=12.5, dt=0.005),
        HeadStatus(robot="sea", sender="head-a", inc=INC, epoch=1, active=True, stamp=12.5, seq=125, t=12.5,
                   alive=tuple(range(n_modules)), degraded=False, n_windows=w,
                   rejected={"malformed": 3, "replayed": 1}),
    ]


def _best(fn, number: int, repeat: int) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def measure(msg: Message, number: int = 5000, repeat: int = 5) -> dict:
    """One row: bytes, decode / encode / bare unpackb µs (best of ``repeat``), decode / unpackb ratio."""
    data = encode(msg)
    cls = type(msg)
    unpackb = msgpack.unpackb
    row: dict[str, Any] = {"message": type_name(cls), "bytes": len(data)}
    # interleaved, so a burst of load on the shared cores hits all three alike
    dec, enc, raw = [], [], []
    for _ in range(repeat):
        dec.append(_best(lambda: decode(data, cls), number, 1))
        enc.append(_best(lambda: encode(msg), number, 1))
        raw.append(_best(lambda: unpackb(data), number, 1))
    row.update(decode_us=round(min(dec), 3), encode_us=round(min(enc), 3), unpackb_us=round(min(raw), 3))
    row["ratio"] = round(row["decode_us"] / row["unpackb_us"], 2)
    return row


def table(rows: list[dict]) -> str:
    lines = [f"{'message':16} {'bytes':>6} {'decode us':>10} {'encode us':>10} {'unpackb us':>11} {'ratio':>6}"]
    for r in rows:
        lines.append(f"{r['message']:16} {r['bytes']:6d} {r['decode_us']:10.2f} {r['encode_us']:10.2f} "
                     f"{r['unpackb_us']:11.2f} {r['ratio']:6.2f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="snake bench messages", description=__doc__.split("\n")[0])
    parser.add_argument("--modules", type=int, default=18, help="modules in an EncoderReading (default 18)")
    parser.add_argument("--windows", type=int, default=4, help="windows in a ShapeState (default 4)")
    parser.add_argument("--number", type=int, default=5000, help="calls per timing (default 5000)")
    parser.add_argument("--repeat", type=int, default=5, help="timings per figure, the best kept (default 5)")
    parser.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    args = parser.parse_args(argv)
    rows = [measure(msg, args.number, args.repeat) for msg in samples(args.modules, args.windows)]
    print(table(rows))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
