"""Session factory: safe defaults, flags over file, clear errors for bad config files."""
import argparse
import json
import time

import pytest

from transport import config
from transport.config import ConfigError, add_config_arguments, config_from_args, summary


def conf_for(argv):
    parser = add_config_arguments(argparse.ArgumentParser())
    return summary(config_from_args(parser.parse_args(argv)))


def test_defaults_are_peer_loopback_hub_no_multicast_short_lease():
    s = conf_for([])
    assert s["mode"] == "peer"
    assert s["scouting/multicast/enabled"] is False
    assert s["listen/endpoints"] == [config.DEFAULT_LISTEN] == ["tcp/127.0.0.1:0"]
    assert s["connect/endpoints"] == [config.DEFAULT_HUB]
    assert s["scouting/gossip/enabled"] is True
    assert s["transport/link/tx/lease"] == 1000
    assert s["transport/link/tx/keep_alive"] == 4
    assert s[config.REAL_TIME_QUEUE_KEY] == 16  # Zenoh's 2 dropped control messages of starved senders
    assert s[config.BATCH_SIZE_KEY] == 8192
    assert s[config.RX_BUFFER_KEY] == 16384  # two batches, not Zenoh's 64 kB per link


def test_every_endpoint_is_explicit_loopback_by_default():
    for argv in ([], ["--serve-hub"], ["--mode", "client"], ["--mode", "router"]):
        s = conf_for(argv)
        eps = s["connect/endpoints"] + (s["listen/endpoints"] if isinstance(s["listen/endpoints"], list) else [])
        assert all(e.startswith("tcp/127.0.0.1:") for e in eps), (argv, eps)
        assert s["scouting/multicast/enabled"] is False


def test_hub_roles():
    hub = conf_for(["--serve-hub", "--hub", "tcp/127.0.0.1:17000"])
    assert hub["listen/endpoints"] == ["tcp/127.0.0.1:17000"] and hub["connect/endpoints"] == []
    peer = conf_for(["--hub", "tcp/127.0.0.1:17000"])
    assert peer["connect/endpoints"] == ["tcp/127.0.0.1:17000"]
    router = conf_for(["--mode", "router"])
    assert router["listen/endpoints"] == [config.DEFAULT_HUB] and router["connect/endpoints"] == []


def test_flags_override():
    s = conf_for(["--mode", "client", "--connect", "tcp/[::1]:7000", "--connect", "udp/127.0.0.1:7001",
                  "--lease-ms", "500", "--robot", "r2"])
    assert s["mode"] == "client"
    assert s["connect/endpoints"] == ["tcp/[::1]:7000", "udp/127.0.0.1:7001"]
    assert s["transport/link/tx/lease"] == 500
    s = conf_for(["--listen", "tcp/127.0.0.1:7100", "--listen", "tcp/[::1]:7100"])
    assert s["listen/endpoints"] == ["tcp/127.0.0.1:7100", "tcp/[::1]:7100"]


ASK_FOR_SCOUTING = ["--multicast-scouting"]
SCOUTING = config.MULTICAST_KEY


def test_multicast_only_when_asked():
    enabled = conf_for(ASK_FOR_SCOUTING)[SCOUTING]
    assert enabled is True


def test_file_then_flags(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text("""{
      // comments and trailing commas: JSON5
      mode: 'peer',
      listen: { endpoints: ['tcp/127.0.0.1:7300'], },
      transport: { link: { tx: { lease: 3000, batch_size: 4096, queue: { size: { real_time: 4 } } } } },
    }""")
    s = conf_for(["--config", str(f)])
    assert s[config.REAL_TIME_QUEUE_KEY] == 4  # the file's explicit queue wins
    assert s[config.RX_BUFFER_KEY] == 8192  # two of the file's batches
    assert s["listen/endpoints"] == ["tcp/127.0.0.1:7300"]
    assert s["connect/endpoints"] == [config.DEFAULT_HUB]
    assert s["transport/link/tx/lease"] == 3000  # the file's explicit lease wins
    assert s[config.MULTICAST_KEY] is False  # unset in file -> our default
    s = conf_for(["--config", str(f), "--listen", "tcp/127.0.0.1:7301", "--mode", "client"])
    assert s["listen/endpoints"] == ["tcp/127.0.0.1:7301"] and s["mode"] == "client"


def test_file_may_enable_multicast_explicitly(tmp_path):
    """Only checks the built config: no session is opened with scouting on."""
    f = tmp_path / "m.json5"
    for in_file in (True, False):
        f.write_text(json.dumps({"scouting": {"multicast": {"enabled": in_file}}}))
        assert conf_for(["--config", str(f)])[SCOUTING] == in_file
        enabled = conf_for(["--config", str(f)] + ASK_FOR_SCOUTING)[SCOUTING]
        assert enabled is True


@pytest.mark.parametrize("name,text,needle", [
    ("syntax.json5", "{mode: 'peer' listen: }", "expected"),
    ("type.json5", "{mode: 5}", "invalid type"),
    ("unknown.json5", "{moode: 'peer'}", "unknown field `moode`"),
    ("endpoint.json5", "{listen: {endpoints: ['nonsense']}}", "Endpoints must be of the form"),
    ("lease.json5", "{transport: {link: {tx: {lease: 'soon'}}}}", "error parsing number"),
    ("wrongext.txt", "{mode: 'peer'}", "Unsupported file type"),
])
def test_bad_file_raises_config_error_naming_file_and_reason(tmp_path, name, text, needle):
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(ConfigError) as err:
        conf_for(["--config", str(f)])
    assert err.value.path == str(f)
    assert str(f) in str(err.value) and needle in str(err.value)
    assert ".rs:" not in str(err.value)  # no Rust source locations in user-facing text


def test_missing_and_directory_config(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        conf_for(["--config", str(tmp_path / "absent.json5")])
    with pytest.raises(ConfigError, match="not a regular file"):
        conf_for(["--config", str(tmp_path)])


def test_bad_flag_values():
    with pytest.raises(ConfigError, match="Endpoints must be"):
        conf_for(["--connect", "127.0.0.1:7447"])
    parser = add_config_arguments(argparse.ArgumentParser())
    for argv in (["--robot", "Bad/Name"], ["--mode", "hub"], ["--lease-ms", "0"]):
        with pytest.raises(SystemExit):
            parser.parse_args(argv)


def test_free_tcp_endpoint():
    ep = config.free_tcp_endpoint()
    assert ep.startswith("tcp/127.0.0.1:") and int(ep.rsplit(":", 1)[1]) > 0
    assert json.loads(json.dumps(ep)) == ep


def test_our_small_batches_carry_big_messages_both_ways_with_zenoh_defaults():
    """8 kB batches (ours) against 64 kB (Zenoh's): peers agree on one size; bigger messages fragment."""
    import zenoh

    hub = config.free_tcp_endpoint()
    ours = config.build_config(config.SessionSettings(hub=hub, serve_hub=True))
    theirs = zenoh.Config()
    for key, value in ((config.MULTICAST_KEY, False), ("listen/endpoints", []), ("connect/endpoints", [hub])):
        theirs.insert_json5(key, json.dumps(value))
    sizes = [100, 8100, 20_000, 200_000]
    with zenoh.open(ours) as a, zenoh.open(theirs) as b:
        for sender, receiver in ((a, b), (b, a)):
            got = []
            sub = receiver.declare_subscriber("batchtest/x", lambda s: got.append(len(s.payload.to_bytes())))
            pub = sender.declare_publisher("batchtest/x", express=True, priority=zenoh.Priority.REAL_TIME)
            deadline = time.monotonic() + 5.0
            while not pub.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.02)
            for n in sizes:
                pub.put(b"x" * n)
            while len(got) < len(sizes) and time.monotonic() < deadline:
                time.sleep(0.02)
            assert got == sizes
            sub.undeclare()
            pub.undeclare()
