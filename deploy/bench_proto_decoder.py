"""Bench-only prototype (`python -m deploy.bench_proto_decoder`): Decoder with its key checks memoized.

The fix README "Benchmarks of the distributed loop" proposes for transport/session.py
Decoder._decode: keys.parse and protocol.message_for_key cached per key string (same
messages, same rejections). Prints µs per decode of each control message, both ways.
"""
from __future__ import annotations

import functools
import statistics
import timeit

from transport import keys, protocol
from transport.bench import samples
from transport.schema import KEY_MISMATCH, OVERSIZED, WRONG_ROBOT, MessageError, decode, encode
from transport.session import Decoder, RawSample


@functools.lru_cache(maxsize=4096)
def _key_facts(key):
    """(KeyInfo, expected type) of a key, or the MessageError to raise; cached per key string."""
    try:
        info = keys.parse(key)
    except keys.BadKey as exc:
        return MessageError(KEY_MISMATCH, str(exc))
    try:
        return info, protocol.message_for_key(key)
    except keys.BadKey as exc:
        return MessageError(KEY_MISMATCH, str(exc))


class FastDecoder(Decoder):
    def _decode(self, raw, now):
        facts = _key_facts(raw.key)
        if isinstance(facts, MessageError):
            raise MessageError(facts.reason, facts.detail)
        info, expected = facts
        if info.robot != self.robot:
            raise MessageError(WRONG_ROBOT, f"key of robot {info.robot!r}")
        if self.message is not None and expected is not self.message:
            raise MessageError(KEY_MISMATCH, f"{raw.key} carries {expected.__name__}, not {self.message.__name__}")
        if raw.oversize:
            raise MessageError(OVERSIZED, f"{raw.oversize} bytes > {self.max_bytes}")
        msg = decode(raw.payload, expected, self.max_bytes)
        if msg.robot != self.robot:
            raise MessageError(WRONG_ROBOT, f"message of robot {msg.robot!r} on {raw.key}")
        if info.index is not None and getattr(msg, "index", info.index) != info.index:
            raise MessageError(KEY_MISMATCH, f"index {msg.index} on the key of module {info.index}")
        if self.check_replay:
            self._check_sequence(raw.key, msg, now)
        return msg


def main() -> None:
    s = samples()
    cases = [("ShapeState", "snake/sea/head/shape", s[0]), ("ModuleFeedback", "snake/sea/module/7/feedback", s[1]),
             ("MotorCommand", "snake/sea/module/7/command", s[4]),
             ("EncoderReading", "snake/sea/world/encoders", s[3])]
    n = 2000
    for name, key, msg in cases:
        raws = [RawSample(key, encode(type(msg)(**{**msg.__dict__, "seq": i + 1}))) for i in range(n)]
        res = {}
        for label, cls in (("Decoder", Decoder), ("memoized keys", FastDecoder)):
            runs = []
            for _ in range(5):
                d = cls("sea", type(msg))
                t = timeit.timeit(lambda d=d: [d.decode(r, 1.0) for r in raws], number=1)
                runs.append(t / n * 1e6)
            res[label] = statistics.median(runs)
        assert Decoder("sea", type(msg)).decode(raws[0], 1.0) == FastDecoder("sea", type(msg)).decode(raws[0], 1.0)
        print(f"{name:15s} Decoder {res['Decoder']:6.1f} us  memoized {res['memoized keys']:6.1f} us  "
              f"({100 * (1 - res['memoized keys'] / res['Decoder']):.0f}% less)")


if __name__ == "__main__":
    main()
