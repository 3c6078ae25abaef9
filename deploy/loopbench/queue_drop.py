"""Whether express REAL_TIME Zenoh messages drop when a sender's tx thread is starved: 12 publisher
processes each put 2 keys at 200 Hz (congestion DROP) to one subscriber over loopback for 25 s,
beside LOAD busy loops (at nice -5 where allowed), and the subscriber prints one JSON line with
the keys, the messages received and the messages lost. QUEUE_BATCHES sets the real-time tx
queue's size (default: Zenoh's). Run it as
`python -m deploy.loopbench.queue_drop [QUEUE_BATCHES] [LOAD (default 4)]`.
"""
import json, os, subprocess, sys, time

import zenoh

HUB = "tcp/127.0.0.1:17999"
PUBLISHERS, RATE_HZ, SECONDS = 12, 200.0, 25.0


def config(serve: bool, queue: str | None) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps([HUB] if serve else ["tcp/127.0.0.1:0"]))
    c.insert_json5("connect/endpoints", json.dumps([] if serve else [HUB]))
    if queue:
        c.insert_json5("transport/link/tx/queue/size/real_time", queue)
    return c


def subscribe(queue, seconds: float) -> None:
    got: dict = {}
    session = zenoh.open(config(True, queue))
    session.declare_subscriber("qdrop/**", lambda s: got.setdefault(str(s.key_expr), []).append(
        int(s.payload.to_bytes())))
    time.sleep(seconds)
    lost = sum(max(v) - min(v) + 1 - len(v) for v in got.values())
    print(json.dumps({"queue": queue or "zenoh default", "keys": len(got),
                      "received": sum(map(len, got.values())), "lost": lost}), flush=True)
    os._exit(0)  # skip the session's orderly close: the numbers are out


def publish(queue, index: int) -> None:
    session = zenoh.open(config(False, queue))
    time.sleep(1.0)  # links up
    pubs = [session.declare_publisher(f"qdrop/{index}/{j}", express=True, priority=zenoh.Priority.REAL_TIME,
                                      congestion_control=zenoh.CongestionControl.DROP) for j in range(2)]
    n, t = 0, time.monotonic()
    end = t + SECONDS
    while t < end:
        n += 1
        for p in pubs:
            p.put(str(n))
        t += 1.0 / RATE_HZ
        time.sleep(max(0.0, t - time.monotonic()))
    time.sleep(0.5)
    os._exit(0)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--sub"]:
        subscribe(sys.argv[2] or None, float(sys.argv[3]))
    elif sys.argv[1:2] == ["--pub"]:
        publish(sys.argv[2] or None, int(sys.argv[3]))
    else:
        queue = sys.argv[1] if len(sys.argv) > 1 else ""
        load = int(sys.argv[2]) if len(sys.argv) > 2 else 4
        me = [sys.executable, "-m", "deploy.loopbench.queue_drop"]
        spin = "import os\ntry: os.nice(-5)\nexcept OSError: pass\nwhile True: pass"  # ahead of us, as root
        busy = [subprocess.Popen([sys.executable, "-c", spin]) for _ in range(load)]
        try:
            sub = subprocess.Popen(me + ["--sub", queue, str(SECONDS + 5)])
            time.sleep(0.5)
            pubs = [subprocess.Popen(me + ["--pub", queue, str(i)]) for i in range(PUBLISHERS)]
            for p in pubs + [sub]:
                p.wait()
        finally:
            for b in busy:
                b.kill()
