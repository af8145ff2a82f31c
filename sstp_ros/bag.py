"""rosbag2-compatible MCAP bags: writing, reading, and recovering after a crash. ROS-free.

A bag is what ``ros2 bag record -s mcap`` makes (Jazzy, metadata version 9): a directory
``<name>/`` with ``<name>_0.mcap`` and, once closed, ``metadata.yaml``. The MCAP file has
profile ``ros2``; one schema per type (name ``pkg/msg/Type``, encoding ``ros2msg``, data = the
full definition from :mod:`sstp_ros.msg_definitions`); one channel per topic (message
encoding ``cdr``, metadata ``offered_qos_profiles`` and ``topic_type_hash``); messages with
log_time = receive time and publish_time = the publisher's source timestamp (ns since the
epoch); zstd chunks; and on close a ``rosbag2`` metadata record, the summary and the footer.

Crash safety: a chunk is written and flushed to the OS once it holds ``chunk_size`` bytes or
is ``flush_period`` old, so a SIGKILL loses at most the chunk in progress. Such a file has no
summary or footer: :func:`read_messages` with ``tolerant=True`` streams it up to its last
complete chunk, and :func:`reindex` rewrites it as a complete bag (like ``ros2 bag reindex``).
A strict read of such a bag raises :class:`UnclosedBagError`, which names ``sstp reindex``;
anything else that is not a readable bag raises :class:`BagError` naming the path.
"""

from __future__ import annotations

import math
import os
import struct
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import yaml
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from sstp_ros import msg_definitions
from sstp_ros.errors import InputError

ROS_DISTRO = "jazzy"
METADATA_VERSION = 9
STORAGE_ID = "mcap"
PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
LIBRARY = "sstp_ros bag"
#: Chunks of ~64 KiB: at 1 kHz of ~100-byte messages that is well under a second of data.
DEFAULT_CHUNK_SIZE = 64 * 1024
#: Slow topics (/diagnostics at 1 Hz) would otherwise sit in an unwritten chunk for minutes.
DEFAULT_FLUSH_PERIOD = 1.0
#: How a stream read of a cut file fails at the cut (short read, garbage length, bad chunk).
_TRUNCATION_ERRORS = (McapError, struct.error, EOFError, ValueError, zstandard.ZstdError,
                      MemoryError, OverflowError, UnicodeDecodeError)
MAGIC = b"\x89MCAP0\r\n"
_HEADER_OPCODE = 0x01  # the record every MCAP file starts with, after the magic
#: RMW's "infinite" duration as rosbag2 writes it (sec, nsec of INT64_MAX ns).
INFINITE = {"sec": 9223372036, "nsec": 854775807}


def qos_dict(
    *,
    reliability: str = "reliable",
    durability: str = "volatile",
    history: str = "unknown",
    depth: int = 0,
    deadline_ns: int | None = None,
    lifespan_ns: int | None = None,
    liveliness: str = "automatic",
    liveliness_lease_duration_ns: int | None = None,
    avoid_ros_namespace_conventions: bool = False,
) -> dict[str, Any]:
    """One offered QoS profile in rosbag2's v9 form (None durations = infinite).

    History and depth are not part of DDS discovery, so for a remote publisher they are
    ``unknown``/0, exactly as rosbag2 records them.
    """

    def duration(ns: int | None) -> dict[str, int]:
        if ns is None or ns >= 2**63 - 1:
            return dict(INFINITE)
        return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}

    return {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": duration(deadline_ns),
        "lifespan": duration(lifespan_ns),
        "liveliness": liveliness,
        "liveliness_lease_duration": duration(liveliness_lease_duration_ns),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def dump_qos(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The ``offered_qos_profiles`` channel-metadata text (a YAML list, "" when none)."""
    if not profiles:
        return ""
    return yaml.safe_dump([dict(p) for p in profiles], sort_keys=False).strip()


def bag_file_name(bag_dir: Path) -> str:
    """rosbag2's name of the first (only) storage file of a bag directory."""
    return f"{Path(bag_dir).name}_0.mcap"


def refuse_existing(bag_dir: Path, file_name: str | None = None) -> None:
    """FileExistsError if ``bag_dir`` already holds a bag (a bag is never overwritten)."""
    bag_dir = Path(bag_dir)
    if (bag_dir / (file_name or bag_file_name(bag_dir))).exists() or (
            bag_dir / "metadata.yaml").exists():
        raise FileExistsError(f"{bag_dir} already holds a bag (nothing is overwritten)")


@dataclass
class _Topic:
    name: str
    msgtype: str
    channel_id: int
    offered_qos: list[dict[str, Any]]
    type_hash: str
    count: int = 0


@dataclass
class BagWriter:
    """Write one rosbag2 bag directory; use as a context manager or call :meth:`close`.

    Not thread-safe: one thread (the recorder's writer thread) owns it.
    """

    bag_dir: Path
    file_name: str | None = None
    chunk_size: int = DEFAULT_CHUNK_SIZE
    flush_period: float = DEFAULT_FLUSH_PERIOD
    custom_data: Mapping[str, str] | None = None
    _topics: dict[str, _Topic] = field(default_factory=dict, init=False, repr=False)
    _schemas: dict[str, int] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        self.bag_dir = Path(self.bag_dir)
        self.path = self.bag_dir / (self.file_name or bag_file_name(self.bag_dir))
        if not (isinstance(self.chunk_size, int) and self.chunk_size >= 1):
            raise InputError(f"chunk_size = {self.chunk_size!r} must be an integer >= 1 byte")
        if not (math.isfinite(self.flush_period) and self.flush_period > 0):
            raise InputError(f"flush_period = {self.flush_period!r} must be a finite number "
                             "of seconds > 0")
        refuse_existing(self.bag_dir, self.path.name)
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "xb")  # noqa: SIM115 - closed in close()
        # The mcap Writer only cuts a chunk when it is full and never flushes the file; we cut
        # chunks ourselves (size or age) with flush(), so each one reaches the OS whole.
        self._writer = Writer(self._file, chunk_size=2**62, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._pending = 0
        self._chunk_started = time.monotonic()
        self._start_ns: int | None = None
        self._end_ns = 0
        self.closed = False

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def message_count(self, topic: str | None = None) -> int:
        """Messages written so far (on one topic, or in all)."""
        if topic is not None:
            return self._topics[topic].count
        return sum(t.count for t in self._topics.values())

    def add_topic(
        self,
        topic: str,
        msgtype: str,
        *,
        offered_qos: Sequence[Mapping[str, Any]] = (),
        type_hash: str | None = None,
        definition: str | None = None,
    ) -> None:
        """Declare a topic (idempotent). The definition defaults to the installed .msg files.

        ``type_hash`` defaults to the RIHS01 hash installed with the type.
        """
        if topic in self._topics:
            return
        msgtype = msg_definitions.normalize_type(msgtype)
        schema_id = self._schemas.get(msgtype)
        if schema_id is None:
            text = msg_definitions.full_definition(msgtype) if definition is None else definition
            schema_id = self._writer.register_schema(msgtype, SCHEMA_ENCODING, text.encode())
            self._schemas[msgtype] = schema_id
        if type_hash is None:
            type_hash = msg_definitions.type_hash(msgtype)
        qos = [dict(p) for p in offered_qos]
        channel_id = self._writer.register_channel(
            topic,
            MESSAGE_ENCODING,
            schema_id,
            {"offered_qos_profiles": dump_qos(qos), "topic_type_hash": type_hash},
        )
        self._topics[topic] = _Topic(topic, msgtype, channel_id, qos, type_hash)

    def write(
        self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Append one serialised (CDR) message exactly as received; the topic must exist.

        The MCAP sequence number is the message's index on its topic in this bag (gaps never
        occur in a bag; DDS loss shows in the publisher's stamps instead).
        """
        info = self._topics[topic]
        self._writer.add_message(
            info.channel_id,
            log_time=log_time_ns,
            data=data,
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
            sequence=info.count & 0xFFFFFFFF,
        )
        info.count += 1
        if self._start_ns is None or log_time_ns < self._start_ns:
            self._start_ns = log_time_ns
        self._end_ns = max(self._end_ns, log_time_ns)
        self._pending += len(data) + 31  # the Message record's fixed overhead
        if self._pending >= self.chunk_size:
            self.flush()

    def flush_if_due(self) -> None:
        """Write the chunk in progress if it is older than ``flush_period`` (call when idle)."""
        if self._pending and time.monotonic() - self._chunk_started >= self.flush_period:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress and hand it to the OS (it survives a SIGKILL)."""
        self._writer.flush()
        self._pending = 0
        self._chunk_started = time.monotonic()

    def metadata(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` mapping for what has been written so far."""
        start = self._start_ns or 0
        duration = self._end_ns - start if self._start_ns is not None else 0
        count = self.message_count()
        name = self.path.name
        return {
            "version": METADATA_VERSION,
            "storage_identifier": STORAGE_ID,
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.msgtype,
                        "serialization_format": MESSAGE_ENCODING,
                        "offered_qos_profiles": t.offered_qos,
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": t.count,
                }
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [name],
            "files": [
                {
                    "path": name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": dict(self.custom_data) if self.custom_data else None,
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> dict[str, Any]:
        """Finish the MCAP (rosbag2 record, summary, footer), write metadata.yaml; idempotent.

        Returns the bag metadata. metadata.yaml is written last and atomically, so its
        presence means the .mcap is complete.
        """
        info = self.metadata()
        if self.closed:
            return info
        self._writer.add_metadata(
            "rosbag2", {"serialized_metadata": yaml.safe_dump(info, sort_keys=False)}
        )
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        tmp = self.bag_dir / "metadata.yaml.tmp"
        tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
        tmp.replace(self.bag_dir / "metadata.yaml")
        self.closed = True
        return info


# --- reading ----------------------------------------------------------------------------------
class BagError(InputError):
    """A path that is not a readable bag; the message names it and says what is wrong."""


class UnclosedBagError(BagError):
    """A bag whose recorder died before closing it (no footer or no metadata.yaml)."""


def reindex_hint(bag_path: Path) -> str:
    bag_path = Path(bag_path)
    return f"recover it with: sstp reindex {bag_path if bag_path.is_dir() else bag_path.parent}"


class RawMessage(NamedTuple):
    """One stored message: its topic, times (ns) and the CDR bytes as received."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


def mcap_path(bag_path: Path) -> Path:
    """The .mcap file of a bag directory (or the path itself if it is a file)."""
    bag_path = Path(bag_path)
    if bag_path.is_file():
        return bag_path
    if not bag_path.exists():
        raise BagError(f"{bag_path}: no such bag (no file or directory of that name)")
    if (bag_path / "metadata.yaml").exists():
        info = load_metadata(bag_path)
        path = bag_path / Path(info["relative_file_paths"][0]).name
        if not path.is_file():
            raise BagError(f"{bag_path}: metadata.yaml names {path.name}, which is missing")
        return path
    files = sorted(bag_path.glob("*.mcap"))
    if not files:
        raise BagError(f"{bag_path}: not a bag (no .mcap file in it)")
    return files[0]


def check_closed(bag_path: Path) -> Path:
    """The .mcap file of a bag that was closed cleanly, else :class:`BagError` saying why.

    Closed means the file starts with the MCAP magic and a header record and ends with the
    magic (after the footer), and a bag directory holds metadata.yaml (our writer writes it
    last). A recorder that died leaves neither: :class:`UnclosedBagError`.
    """
    bag_path = Path(bag_path)
    path = mcap_path(bag_path)
    size = _check_mcap_start(path)
    with open(path, "rb") as f:
        f.seek(max(0, size - len(MAGIC)))
        tail = f.read()
    if tail != MAGIC or size < 2 * len(MAGIC):
        raise UnclosedBagError(f"{path}: bag not closed ({size} bytes, no footer: its recorder "
                               f"died?); {reindex_hint(bag_path)}")
    if path != bag_path and not (path.parent / "metadata.yaml").exists():
        raise UnclosedBagError(f"{path.parent}: bag not closed (no metadata.yaml); "
                               f"{reindex_hint(bag_path)}")
    return path


def _check_mcap_start(path: Path) -> int:
    """The file's size, once it is known to start as an MCAP file (or a cut prefix of one)."""
    with open(path, "rb") as f:
        head = f.read(len(MAGIC) + 1)
    if not head.startswith(MAGIC) and not MAGIC.startswith(head):
        raise BagError(f"{path}: not an MCAP file (it starts with {head[:len(MAGIC)]!r}, "
                       "not the MCAP magic)")
    if len(head) > len(MAGIC) and head[-1] != _HEADER_OPCODE:
        raise BagError(f"{path}: not an MCAP file (no header record after the magic)")
    return path.stat().st_size


def load_metadata(bag_dir: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of a closed bag's metadata.yaml."""
    meta = Path(bag_dir) / "metadata.yaml"
    if not meta.is_file():
        check_closed(bag_dir)  # says what is wrong: no such path, not a bag, not closed
        raise BagError(f"{bag_dir}: no metadata.yaml (give the bag directory)")
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
    except (yaml.YAMLError, TypeError, KeyError) as exc:
        raise BagError(f"{meta}: not a rosbag2 metadata file ({type(exc).__name__}: "
                       f"{exc})") from None
    if not isinstance(info, dict):
        raise BagError(f"{meta}: rosbag2_bagfile_information is not a mapping")
    return info


def _stream_records(path: Path) -> Iterator[Schema | Channel | Message]:
    """Schemas, channels and messages in file order, stopping at the first incomplete record.

    A file cut by a crash ends mid-record: the stream reader fails there (short read, a
    length that does not parse, a chunk that does not decompress); all before it is whole.
    No record can be longer than the file, which keeps a garbage length from being read.
    """
    limit = Path(path).stat().st_size
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream, validate_crcs=True,
                                       record_size_limit=limit).records:
                if isinstance(record, Schema | Channel | Message):
                    yield record
        except _TRUNCATION_ERRORS:
            return


def _iter_raw(
    path: Path, topics: set[str] | None, tolerant: bool
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    if not tolerant:
        with open(path, "rb") as stream:
            try:
                reader = make_reader(stream)
                yield from reader.iter_messages(topics=sorted(topics) if topics else None)
            except _TRUNCATION_ERRORS as exc:
                raise BagError(f"{path}: damaged MCAP ({type(exc).__name__}: {exc}); "
                               "`sstp reindex --output NEW_DIR` keeps its complete chunks"
                               ) from None
        return
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    for record in _stream_records(path):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        else:
            channel = channels[record.channel_id]
            if topics is None or channel.topic in topics:
                yield schemas.get(channel.schema_id), channel, record


def _mcap_to_read(bag_path: Path, tolerant: bool) -> Path:
    return mcap_path(bag_path) if tolerant else check_closed(bag_path)


def read_messages(
    bag_path: Path, topics: Iterable[str] | None = None, *, tolerant: bool = False
) -> Iterator[RawMessage]:
    """Raw messages of a bag (directory or .mcap file), in log-time order per chunk.

    ``tolerant=True`` reads a file without summary or footer (a recorder that was killed) up
    to its last complete chunk instead of raising.
    """
    wanted = set(topics) if topics is not None else None
    for _, channel, message in _iter_raw(_mcap_to_read(bag_path, tolerant), wanted, tolerant):
        yield RawMessage(channel.topic, message.log_time, message.publish_time, message.data)


def read_decoded(
    bag_path: Path, topics: Iterable[str] | None = None, *, tolerant: bool = False
) -> Iterator[tuple[str, int, int, Any]]:
    """(topic, log_time_ns, publish_time_ns, message) decoded from the stored schemas.

    Uses ``mcap_ros2`` (no ROS needed); messages are its dynamic objects with the .msg field
    names (``msg.header.stamp.sec``, ``msg.position``).
    """
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    wanted = set(topics) if topics is not None else None
    for schema, channel, message in _iter_raw(_mcap_to_read(bag_path, tolerant), wanted,
                                              tolerant):
        decoder = decoders.get(channel.id)
        if decoder is None:
            decoder = factory.decoder_for(channel.message_encoding, schema)
            decoders[channel.id] = decoder
        yield channel.topic, message.log_time, message.publish_time, decoder(message.data)


DAMAGED_SUFFIX = ".damaged"


def reindex(bag_dir: Path, output: Path | None = None) -> dict[str, Any]:
    """Make a crashed recording a complete bag again (like ``ros2 bag reindex``).

    Reads the .mcap tolerantly (every complete chunk, up to the first incomplete or corrupt
    one), writes it complete (summary, footer, metadata.yaml) with the same schemas,
    channels and messages, and returns the new bag's metadata. Nothing is overwritten:

    - ``output`` None: in place, only for a bag that was not closed. The cut file is kept
      as ``<name>.mcap.damaged`` (and a metadata.yaml that existed as
      ``metadata.yaml.damaged``); the recovered file takes the original name. A reindex
      that was itself interrupted is resumed from the ``.damaged`` file.
    - ``output`` a new directory: the recovered bag is written there, the source is left
      untouched (for any bag, closed or not, e.g. one with a corrupt chunk).
    """
    bag_dir = Path(bag_dir)
    if output is not None:
        src = _reindex_source(bag_dir)
        output = Path(output)
        if output.exists() and any(output.iterdir()):
            raise BagError(f"--output {output}: exists and is not empty (nothing is "
                           "overwritten)")
        return _rewrite(src, output, bag_file_name(output))
    if not bag_dir.is_dir():
        mcap_path(bag_dir)  # no such path: says so
        raise BagError(f"{bag_dir}: not a bag directory (reindex works on the directory)")
    resumed = sorted(bag_dir.glob(f"*.mcap{DAMAGED_SUFFIX}"))
    meta = bag_dir / "metadata.yaml"
    if resumed and not meta.exists():  # a reindex that did not finish: start it again
        damaged = resumed[0]
        partial = damaged.with_suffix("")
        partial.unlink(missing_ok=True)  # our own unfinished output, not the recording
    else:
        try:
            check_closed(bag_dir)
        except UnclosedBagError:
            pass
        else:
            raise BagError(f"{bag_dir}: bag already closed, nothing to recover (use "
                           "--output NEW_DIR to rewrite a copy)")
        src = mcap_path(bag_dir)
        kept = [p for p in (src, meta) if p.exists()]
        for path in kept:
            if path.with_name(path.name + DAMAGED_SUFFIX).exists():
                raise BagError(f"{path}{DAMAGED_SUFFIX}: exists from an earlier recovery; "
                               "move it away first (nothing is overwritten)")
        for path in kept:
            path.replace(path.with_name(path.name + DAMAGED_SUFFIX))
        damaged, partial = src.with_name(src.name + DAMAGED_SUFFIX), src
    return _rewrite(damaged, bag_dir, partial.name)


def _reindex_source(bag_dir: Path) -> Path:
    """The file to recover: the bag's .mcap, or the .damaged one an earlier reindex kept."""
    if bag_dir.is_dir() and not list(bag_dir.glob("*.mcap")):
        damaged = sorted(bag_dir.glob(f"*.mcap{DAMAGED_SUFFIX}"))
        if damaged:
            return damaged[0]
    src = mcap_path(bag_dir)
    _check_mcap_start(src)
    return src


def _rewrite(src: Path, bag_dir: Path, file_name: str) -> dict[str, Any]:
    """Copy every complete record of ``src`` into a new, closed bag ``bag_dir/file_name``."""
    schemas: dict[int, Schema] = {}
    topics: dict[int, str] = {}
    with BagWriter(bag_dir, file_name=file_name) as out:
        for record in _stream_records(src):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                schema = schemas[record.schema_id]
                out.add_topic(
                    record.topic,
                    schema.name,
                    offered_qos=yaml.safe_load(record.metadata.get("offered_qos_profiles", ""))
                    or [],
                    type_hash=record.metadata.get("topic_type_hash", ""),
                    definition=schema.data.decode(),
                )
                topics[record.id] = record.topic
            else:
                out.write(
                    topics[record.channel_id], record.data, record.log_time, record.publish_time
                )
    return out.metadata()
