"""Our MCAP layout, written and read in one place (`snake record`, `snake replay`, `snake plot`).

Layout of a recording:

- one channel per key (topic = the Zenoh key, e.g. ``snake/sea/module/3/feedback``);
- one schema per message type, encoding ``jsonschema``, name = the type (``ModuleFeedback``),
  data = ``transport.messages.json_schema(Cls)`` (from the Struct declaration);
- messages re-encoded from msgpack to JSON (message encoding ``json``), so Foxglove and
  the ``mcap`` CLI show the fields without a plugin. JSON of a float64 is its ``repr``,
  so the JSON -> msgpack round trip gives back the very bytes that were sent
  (``wire_bytes``); a payload that is not a JSON-able map (a fault injector's garbage)
  is kept as it came, on a second channel of that topic with message encoding
  ``msgpack`` and no schema;
- ``log_time`` = receive time at the recorder (ns, Unix epoch); ``publish_time`` = the
  message's own ``stamp`` (ns of the sender's clock: monotonic or sim time, not Unix);
  ``sequence`` = the message's ``seq`` modulo 2^32;
- liveliness tokens on ``snake/<robot>/alive/<role>/<id>`` (schema ``Liveliness``,
  ``{"alive": true|false}``) as they appear and vanish;
- metadata ``run`` (the launcher's run options, when launched) and ``recording``
  (robot, counts, seq gaps) at the end.

Files are chunked and indexed by default: zstd chunks with a message index per chunk, and
at the end a summary (schemas, channels, statistics, chunk and metadata indexes, summary
offsets), so readers seek by time and topic (``mcap info`` reports every count). The
recorder flushes every ``FLUSH_EVERY`` s, which closes the open chunk: a crash loses at most
that much, and a file cut at any byte still yields every message of the chunks that end
before the cut (``iter_recording`` reads with the library's streaming reader and stops
quietly at the cut). ``--no-chunk`` writes every message as its own record in the data
section instead (no compression, no message index: a cut loses only the record it falls
in), still with a summary.
"""
from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from transport import keys, protocol
from transport.messages import json_schema, pack, type_name

PROFILE = "snake-shape-control"
LIVELINESS_SCHEMA = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "Liveliness",
                     "description": "a process's liveliness token appeared (true) or vanished (false)",
                     "type": "object", "properties": {"alive": {"type": "boolean"}},
                     "required": ["alive"], "additionalProperties": False}
FLUSH_EVERY = 0.2  # s
CHUNK_SIZE = 256 * 1024  # bytes of messages at most per chunk (a flush closes it sooner)
JSON_ENCODING, RAW_ENCODING = "json", "msgpack"


def _dumps(value: Any) -> bytes:
    return json.dumps(value, separators=(",", ":"), allow_nan=False).encode()


def to_json_bytes(wire: Any) -> bytes | None:
    """JSON of an unpacked msgpack value if it is a JSON-able map, else None."""
    if not isinstance(wire, dict):
        return None
    try:
        return _dumps(wire)
    except (TypeError, ValueError):
        return None


class McapLog:
    """Writes our layout; ``add(key, payload, log_ns)`` takes the raw msgpack bytes of a key."""

    def __init__(self, path: str | Path, chunked: bool = True, library: str = "snake record"):
        from mcap.writer import CompressionType, IndexType, Writer

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        self.chunked = chunked
        self.writer = Writer(self._file, chunk_size=CHUNK_SIZE,
                             compression=CompressionType.ZSTD if chunked else CompressionType.NONE,
                             index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True,
                             use_chunking=chunked, use_statistics=True, use_summary_offsets=True)
        self.writer.start(profile=PROFILE, library=library)
        self.schemas: dict[str, int] = {}
        self.channels: dict[tuple[str, str], int] = {}
        self.count = 0
        self.raw = 0  # payloads kept as msgpack (not JSON-able maps)
        self.last_seq: dict[str, int] = {}
        self.gaps = 0  # seq jumps of more than one per key: messages the recorder never got
        self.closed = False

    def _schema(self, name: str, schema: dict) -> int:
        if name not in self.schemas:
            self.schemas[name] = self.writer.register_schema(name, "jsonschema", _dumps(schema))
        return self.schemas[name]

    def _channel(self, topic: str, encoding: str, schema_id: int) -> int:
        cid = self.channels.get((topic, encoding))
        if cid is None:
            cid = self.writer.register_channel(topic, encoding, schema_id)
            self.channels[(topic, encoding)] = cid
        return cid

    def add(self, key: str, payload: bytes, log_ns: int) -> None:
        """One sample of a data key: JSON on the key's channel, or raw msgpack if it is not a message."""
        from transport.messages import MessageError, unpack

        try:
            cls = protocol.message_for_key(key)
        except keys.BadKey:
            cls = None
        try:
            wire = unpack(payload)
        except MessageError:
            wire = None
        data = to_json_bytes(wire) if cls is not None else None
        stamp, seq = 0.0, 0
        if data is not None and cls is not None:
            stamp, seq = wire.get("stamp", 0.0), wire.get("seq", 0)
            if not isinstance(stamp, float) or not 0.0 <= stamp < 1e10:
                stamp = 0.0
            if type(seq) is not int or seq < 0:
                seq = 0
            cid = self._channel(key, JSON_ENCODING, self._schema(type_name(cls), json_schema(cls)))
            last = self.last_seq.get(key)
            if last is not None and seq > last + 1:
                self.gaps += seq - last - 1
            self.last_seq[key] = seq
        else:
            data = bytes(payload)
            cid = self._channel(key, RAW_ENCODING, 0)
            self.raw += 1
        self.writer.add_message(cid, log_ns, data, int(stamp * 1e9), seq % 2**32)
        self.count += 1

    def add_token(self, key: str, alive: bool, log_ns: int) -> None:
        cid = self._channel(key, JSON_ENCODING, self._schema("Liveliness", LIVELINESS_SCHEMA))
        self.writer.add_message(cid, log_ns, _dumps({"alive": alive}), log_ns, 0)
        self.count += 1

    def metadata(self, name: str, data: dict) -> None:
        """Key-value metadata, every value as JSON text."""
        self.writer.add_metadata(name, {str(k): json.dumps(v) for k, v in data.items()})

    def flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.writer.finish()
            self._file.close()


# -- reading ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Record:
    """One recorded message: its key, schema name, times (ns) and decoded value."""

    topic: str
    schema: str | None  # ModuleFeedback, ..., Liveliness; None for a raw payload
    encoding: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes

    @property
    def value(self) -> Any:
        """The wire map (JSON channels) or None (raw)."""
        return json.loads(self.data) if self.encoding == JSON_ENCODING else None

    def wire_bytes(self) -> bytes:
        """The msgpack payload as it was sent."""
        return pack(self.value) if self.encoding == JSON_ENCODING else self.data


def iter_recording(path: str | Path) -> Iterator[Record]:
    """Every message of a recording in file order; a truncated file ends quietly at its last whole record.

    Uses the mcap library's streaming reader (it needs no summary), so a file whose writer
    crashed (no footer, a record cut in half) yields every message written before the cut.
    """
    from mcap.exceptions import EndOfFile, McapError
    from mcap.reader import NonSeekingReader

    with open(path, "rb") as f:
        reader = NonSeekingReader(f, record_size_limit=64 * 2**20)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                yield Record(channel.topic, schema.name if schema is not None else None,
                             channel.message_encoding, message.log_time, message.publish_time,
                             message.sequence, message.data)
        except (EndOfFile, McapError, EOFError, struct.error):  # the cut: a record ends short
            return


def read_metadata(path: str | Path) -> dict[str, dict]:
    """name -> metadata map (JSON values decoded), read in one pass that tolerates a truncated file."""
    from mcap.exceptions import EndOfFile, McapError
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader

    out: dict[str, dict] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, record_size_limit=64 * 2**20).records:
                if isinstance(record, Metadata):
                    out[record.name] = {k: _loads(v) for k, v in record.metadata.items()}
        except (EndOfFile, McapError, EOFError, struct.error):
            pass
    return out


def _loads(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return text
