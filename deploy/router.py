"""`snake deploy router --config router.json5`: the head host's Zenoh router session.

There is no zenohd in our package registries; a Python session opened in
router mode does the same job. Its configuration (rendered by `snake deploy
push`) listens on TLS only, requires client certificates and holds the robot's
access-control policy. Light: imports zenoh and transport only, runs on the
head computer from the release's venv.
"""
from __future__ import annotations

import argparse
import sys
import time

from transport.runtime import StopFlag, setup_logging


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="snake deploy router", description=__doc__.split("\n")[0])
    ap.add_argument("--config", required=True, metavar="FILE.json5", help="router config (rendered by push)")
    args = ap.parse_args(argv)
    import zenoh

    from transport.config import ConfigError, _load, clean_zenoh_error, summary
    try:
        conf = _load(args.config)
        if summary(conf)["mode"] != "router":
            raise ConfigError("mode must be router", args.config)
        if summary(conf)["scouting/multicast/enabled"]:
            raise ConfigError("multicast scouting must be off", args.config)
    except ConfigError as err:
        print(f"snake deploy router: error: {err}", file=sys.stderr)
        return 2
    log = setup_logging("router", False)
    stop = StopFlag().install()
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        print(f"snake deploy router: error: cannot open: {clean_zenoh_error(exc)}", file=sys.stderr)
        return 2
    try:
        log.info("up: %s", summary(conf))
        while not stop:
            time.sleep(0.2)
    finally:
        session.close()
        log.info("stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
