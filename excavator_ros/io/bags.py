"""rosbag2 bags of excavator_ros: crash-tolerant writing, reading into float64 arrays, repair.

Everything here uses ``rosbags`` (rosbag2 format version 9, the ROS 2 Kilted type store) and never
imports rclpy, so bags can be written by the recorder node and read by the report without ROS.

Writing (:class:`BagWriter`) takes raw CDR bytes, as a ``raw=True`` subscription delivers them.
rosbags keeps the MCAP chunk being filled in memory (until 1 MiB) and writes the summary section and
``metadata.yaml`` only at ``close()``; a recorder killed with SIGKILL would lose the open chunk and leave
a bag no reader opens. :meth:`BagWriter.flush` therefore closes the pending chunk and flushes the file
(MCAP), or commits the transaction (sqlite3); the recorder calls it every ``flush_period_s``, so at most
that much is lost. :func:`repair` then makes the folder readable again: for MCAP it cuts the file after
the last complete chunk, rewrites that chunk's message indexes, appends a summary section (schemas,
channels, chunk indexes, statistics) and a footer, and rebuilds ``metadata.yaml``; for sqlite3 it
rebuilds ``metadata.yaml`` from the committed rows. ``custom_data`` (e.g. the run's profile/duration/
condition) is written at open time into the bag itself -- an MCAP metadata record named
:data:`CUSTOM_DATA_RECORD`, or a ``custom_data`` table in sqlite3 -- so repair restores it too.

The flush relies on two internals of rosbags 0.11's ``McapWriter`` (``chunk``, ``close_chunk()``,
``bio``); a test kills a recorder and reads the repaired bag, so a change there is caught.

Hot path: for MCAP, :meth:`BagWriter.write` appends the message record to rosbags' pending chunk itself
(one ``struct.pack`` of the record header, the same bookkeeping as ``McapWriter.write`` and
``Writer.write``: chunk message index, time ranges, channel statistics, counts, a new chunk past 1 MiB) instead of calling
``Writer.write``, which scans its connection list and builds each record from a dozen small writes: about
a third of the cost, which is most of what a recorder does per message besides rclpy's callback. The bag
is byte for byte the one ``Writer.write`` makes (test/test_bag_writer.py compares the files).
"""
from __future__ import annotations

import sqlite3
import struct
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

import numpy as np
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.rosbag2.storage_mcap import DECOMPRESSORS, get_qos
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

BAG_VERSION = 9
TYPESTORE = get_typestore(Stores.ROS2_KILTED)
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
STORAGE_SUFFIXES = {"mcap": ".mcap", "sqlite3": ".db3"}
CUSTOM_DATA_RECORD = "excavator_ros_custom_data"
_CUSTOM_DATA_TABLE = "excavator_ros_custom_data"
_TIME_TYPES = frozenset({"std_msgs/msg/Header", "builtin_interfaces/msg/Time"})

# MCAP record opcodes (https://mcap.dev/spec)
_MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_STATISTICS = 0x06, 0x07, 0x08, 0x0B
_OP_METADATA, _OP_DATA_END = 0x0C, 0x0F
#: opcode, record length, channel id, sequence, log time, publish time (rosbags writes sequence 0)
_MESSAGE_HEADER = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS_SIZE = 2 + 4 + 8 + 8
#: rosbags' McapWriter closes a chunk once it holds more than this (storage_mcap.McapWriter.write)
_CHUNK_SIZE = 2**20


class BagError(ValueError):
    """A bag folder that cannot be written, read or repaired; the message names the path."""


# ----------------------------------------------------------------------------------------------- QoS
def qos_profile(history: str, depth: int, reliability: str, durability: str) -> Qos:
    """A rosbags QoS record from policy names (``KEEP_ALL``, ``RELIABLE``, ``TRANSIENT_LOCAL`` ...)."""
    infinite = QosTime(0x7FFFFFFF, 0xFFFFFFFF)
    return Qos(QosHistory[history.upper()], int(depth), QosReliability[reliability.upper()],
               QosDurability[durability.upper()], infinite, infinite, QosLiveliness.AUTOMATIC,
               infinite, False)


# ------------------------------------------------------------------------------------ CDR timestamps
def leads_with_time(msgtype: str) -> bool:
    """True when the first field of ``msgtype`` is a ``std_msgs/Header`` or a ``builtin_interfaces/Time``
    (JointState, PoseStamped, Path, Clock, ...): its CDR bytes then start with that stamp."""
    fields = TYPESTORE.fielddefs[msgtype][1]
    return bool(fields) and fields[0][1][1] in _TIME_TYPES


def cdr_leading_time_ns(data: bytes | memoryview) -> int:
    """The leading ``builtin_interfaces/Time`` of a CDR message (see :func:`leads_with_time`), in ns.

    The 4-byte encapsulation header says the byte order (odd id = little endian); ``sec`` (int32) and
    ``nanosec`` (uint32) follow it without padding.
    """
    if len(data) < 12:
        raise BagError(f"CDR message of {len(data)} bytes is too short to hold a time stamp")
    sec, nanosec = struct.unpack_from("<iI" if data[1] & 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nanosec


# -------------------------------------------------------------------------------------------- write
class BagWriter:
    """A new rosbag2 bag (version 9) of raw CDR messages; refuses an existing path; see module doc."""

    def __init__(self, path: str | Path, storage: str = "mcap",
                 custom_data: Mapping[str, str] | None = None) -> None:
        self.path = Path(path)
        if storage not in STORAGES:
            raise BagError(f"storage {storage!r}: unknown, expected one of {sorted(STORAGES)}")
        if self.path.exists() or self.path.is_symlink():
            raise BagError(f"bag {self.path}: already exists; refusing to overwrite it")
        if not self.path.absolute().parent.is_dir():
            raise BagError(f"bag {self.path}: parent folder {self.path.absolute().parent} does not exist")
        self.storage = storage
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=STORAGES[storage])
        for key, value in self.custom_data.items():
            self._writer.set_custom_data(key, value)
        self._writer.open()
        self._connections: dict[str, Connection] = {}
        self.counts: dict[str, int] = {}
        self._store_custom_data()

    def _store_custom_data(self) -> None:
        """Put ``custom_data`` into the storage file now, so :func:`repair` can restore it."""
        storage = self._writer.storage
        if self.storage == "mcap":
            rec = BytesIO()
            _write_string(rec, CUSTOM_DATA_RECORD)
            _write_string_map(rec, self.custom_data)
            _write_record(storage.bio, _OP_METADATA, rec)
            storage.bio.flush()
        else:
            storage.conn.execute(f"CREATE TABLE {_CUSTOM_DATA_TABLE}(key TEXT PRIMARY KEY, value TEXT NOT NULL)")
            storage.conn.executemany(f"INSERT INTO {_CUSTOM_DATA_TABLE} VALUES(?, ?)", self.custom_data.items())
            storage.conn.commit()

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] = ()) -> None:
        """Register ``topic`` of ``msgtype`` (e.g. ``sensor_msgs/msg/JointState``) with its offered QoS."""
        if topic in self._connections:
            raise BagError(f"topic {topic}: already added to bag {self.path}")
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=list(qos))
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one raw CDR message of a registered ``topic`` at ``timestamp_ns``."""
        connection = self._connections[topic]
        storage = self._writer.storage
        if self.storage != "mcap" or storage is None:
            self._writer.write(connection, timestamp_ns, data)
        else:                                  # McapWriter.write, in one pack (module docstring)
            cid = connection.id
            chunk = storage.chunk
            bio = chunk.bio
            chunk.msgs[cid].append((timestamp_ns, bio.tell()))
            bio.write(_MESSAGE_HEADER.pack(_OP_MESSAGE, _MESSAGE_FIELDS_SIZE + len(data), cid, 0,
                                           timestamp_ns, timestamp_ns))
            bio.write(data)
            writer = self._writer
            if timestamp_ns < chunk.message_start_time:          # a bag's minimum is some chunk's minimum
                chunk.message_start_time = timestamp_ns
                if timestamp_ns < storage.message_start_time:
                    storage.message_start_time = writer.min_timestamp = timestamp_ns
            if timestamp_ns > chunk.message_end_time:
                chunk.message_end_time = timestamp_ns
                if timestamp_ns > storage.message_end_time:
                    storage.message_end_time = writer.max_timestamp = timestamp_ns
            storage.channel_stats[cid] += 1
            writer.counts[cid] += 1
            if bio.tell() > _CHUNK_SIZE:
                storage.close_chunk()
        self.counts[topic] += 1

    def flush(self) -> None:
        """Make everything written so far survive a kill of this process (see module doc)."""
        storage = self._writer.storage
        if storage is None:
            return
        if self.storage == "mcap":
            if storage.chunk.msgs:
                storage.close_chunk()
            storage.bio.flush()
        else:
            storage.conn.commit()

    def close(self) -> None:
        """Write the summary and ``metadata.yaml``; the bag is complete."""
        if self._writer.storage is not None:
            self._writer.close()


# --------------------------------------------------------------------------------------------- read
@dataclass(frozen=True)
class BagInfo:
    """What a bag holds: message count per topic, message types, custom_data, time span (ns)."""

    path: Path
    storage: str
    counts: dict[str, int]
    types: dict[str, str]
    custom_data: dict[str, str]
    start_ns: int
    end_ns: int


def bag_info(bag_dir: str | Path) -> BagInfo:
    """Counts, types and custom_data of a readable bag (see :func:`repair` for an interrupted one)."""
    with _open_reader(bag_dir) as reader:
        counts: dict[str, int] = defaultdict(int)
        types = {}
        for conn in reader.connections:
            counts[conn.topic] += conn.msgcount
            types[conn.topic] = conn.msgtype
        meta = reader.storage.metadata
        return BagInfo(Path(bag_dir), _storage_of(Path(bag_dir)), dict(counts), types,
                       dict(meta.custom or {}), meta.start_time, meta.end_time)


def read_messages(bag_dir: str | Path, topics: Iterable[str] | None = None) -> dict[str, list[tuple[int, object]]]:
    """Deserialised messages per topic, in bag-time order: ``{topic: [(timestamp_ns, msg), ...]}``."""
    wanted = None if topics is None else set(topics)
    out: dict[str, list[tuple[int, object]]] = defaultdict(list)
    with _open_reader(bag_dir) as reader:
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        for conn, timestamp, data in reader.messages(connections=conns):
            out[conn.topic].append((timestamp, TYPESTORE.deserialize_cdr(data, conn.msgtype)))
    return dict(out)


@dataclass(frozen=True)
class JointSeries:
    """A ``sensor_msgs/JointState`` stream as float64 arrays; ``t`` = header stamps (s)."""

    t: np.ndarray
    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def stamps_s(messages: Sequence[tuple[int, object]]) -> np.ndarray:
    """Header stamps (s, float64) of stamped messages from :func:`read_messages`."""
    sec = np.array([m.header.stamp.sec for _, m in messages], dtype=np.float64)
    nsec = np.array([m.header.stamp.nanosec for _, m in messages], dtype=np.float64)
    return sec + nsec * 1e-9


def joint_series(messages: Sequence[tuple[int, object]]) -> JointSeries:
    """Stack JointState messages (all with the same names) into ``(N, n_joints)`` float64 arrays."""
    if not messages:
        raise BagError("no JointState messages to stack")
    names = tuple(messages[0][1].name)
    if any(tuple(m.name) != names for _, m in messages):
        raise BagError(f"JointState messages with differing names (first: {names})")
    return JointSeries(stamps_s(messages), names,
                       *(np.array([getattr(m, f) for _, m in messages], dtype=np.float64).reshape(len(messages), -1)
                         for f in ("position", "velocity", "effort")))


def wrench_series(messages: Sequence[tuple[int, object]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """WrenchStamped messages as ``(t (N,), force (N,3), torque (N,3))`` float64 arrays."""
    force = np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z] for _, m in messages], dtype=np.float64)
    torque = np.array([[m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z] for _, m in messages],
                      dtype=np.float64)
    return stamps_s(messages), force.reshape(-1, 3), torque.reshape(-1, 3)


def pose_series(messages: Sequence[tuple[int, object]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PoseStamped messages as ``(t (N,), position (N,3), quaternion xyzw (N,4))`` float64 arrays."""
    pos = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in messages],
                   dtype=np.float64)
    quat = np.array([[m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w]
                     for _, m in messages], dtype=np.float64)
    return stamps_s(messages), pos.reshape(-1, 3), quat.reshape(-1, 4)


def _storage_file(bag_dir: Path) -> tuple[str, Path]:
    """The one storage file of ``bag_dir`` and its storage id."""
    if not bag_dir.is_dir():
        raise BagError(f"bag {bag_dir}: no such folder")
    found = [(sid, p) for sid, suffix in STORAGE_SUFFIXES.items() for p in sorted(bag_dir.glob(f"*{suffix}"))]
    if len(found) != 1:
        raise BagError(f"bag {bag_dir}: expected one .mcap or .db3 file, found {len(found)}")
    return found[0]


def _storage_of(bag_dir: Path) -> str:
    return _storage_file(bag_dir)[0]


class _open_reader:
    """``with _open_reader(dir) as reader`` with the errors of rosbags turned into :class:`BagError`."""

    def __init__(self, bag_dir: str | Path) -> None:
        self.bag_dir = Path(bag_dir)
        _storage_file(self.bag_dir)
        if not (self.bag_dir / "metadata.yaml").exists():
            raise BagError(f"bag {self.bag_dir}: no metadata.yaml (recorder interrupted? run "
                           f"`excavator bag-repair {self.bag_dir}`)")
        self.reader = Reader(self.bag_dir)

    def __enter__(self) -> Reader:
        try:
            self.reader.open()
        except Exception as exc:  # rosbags raises ReaderError, KeyError, struct.error ... on bad files
            raise BagError(f"bag {self.bag_dir}: unreadable: {exc}") from exc
        return self.reader

    def __exit__(self, *exc: object) -> None:
        self.reader.close()


# ------------------------------------------------------------------------------------------- repair
@dataclass
class _Chunk:
    """One complete MCAP chunk found while scanning a (possibly truncated) file."""

    start: int                      # file offset of the chunk record
    end: int                        # file offset just past it
    compression: str
    compressed_size: int
    uncompressed_size: int
    index: dict[int, list[tuple[int, int]]] = field(default_factory=lambda: defaultdict(list))
    index_offsets: dict[int, int] = field(default_factory=dict)   # channel -> file offset of its 0x07
    index_end: int = 0              # file offset just past its last message index record


@dataclass
class _Scan:
    """Everything :func:`_scan_mcap` learned from a file."""

    schemas: dict[int, bytes] = field(default_factory=dict)          # id -> schema record body
    channels: dict[int, bytes] = field(default_factory=dict)         # id -> channel record body
    chunks: list[_Chunk] = field(default_factory=list)
    custom_data: dict[str, str] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=lambda: defaultdict(int))
    start_ns: int = 2**63 - 1
    end_ns: int = 0
    data_end: int = 0               # where the kept data section ends if there is no chunk


def repair(bag_dir: str | Path) -> str:
    """Make a bag whose recorder was killed readable again, in place; returns a one-line summary.

    An intact bag is left untouched. Raises :class:`BagError` (a ValueError naming the folder) when the
    folder holds no bag.
    """
    bag_dir = Path(bag_dir)
    storage, path = _storage_file(bag_dir)
    if (bag_dir / "metadata.yaml").exists():
        try:
            info = bag_info(bag_dir)
        except BagError:
            pass
        else:
            return f"{bag_dir}: intact, nothing to repair ({sum(info.counts.values())} messages)"
    topics, custom_data = _repair_mcap(path) if storage == "mcap" else _repair_sqlite(path)
    _write_metadata_yaml(bag_dir, storage, path.name, topics, custom_data)
    info = bag_info(bag_dir)
    return (f"repaired {bag_dir}: {sum(info.counts.values())} messages on {len(info.counts)} topics, "
            f"{max(info.end_ns - info.start_ns, 0) * 1e-9:.3f} s")


@dataclass(frozen=True)
class _TopicRow:
    name: str
    msgtype: str
    qos: list[Qos]
    count: int
    start_ns: int
    end_ns: int


def _repair_mcap(path: Path) -> tuple[list[_TopicRow], dict[str, str]]:
    """Cut ``path`` after its last complete chunk and append a summary section and footer."""
    data = path.read_bytes()
    scan = _scan_mcap(data, path)
    with path.open("r+b") as bio:
        if scan.chunks:
            last = scan.chunks[-1]
            bio.truncate(last.end)
            bio.seek(last.end)
            last.index_offsets = {}
            for cid, entries in last.index.items():
                last.index_offsets[cid] = bio.tell()
                rec = BytesIO()
                rec.write(struct.pack("<HI", cid, 16 * len(entries)))
                for ts, offset in entries:
                    rec.write(struct.pack("<QQ", ts, offset))
                _write_record(bio, _OP_MESSAGE_INDEX, rec)
            last.index_end = bio.tell()
        else:
            bio.truncate(scan.data_end)
            bio.seek(scan.data_end)
        _write_summary(bio, scan)
    topics = []
    times = _channel_times(scan)
    for cid, body in sorted(scan.channels.items()):
        topic, msgtype, metadata = _parse_channel(body, scan.schemas)
        lo, hi = times.get(cid, (0, 0))
        topics.append(_TopicRow(topic, msgtype, get_qos(metadata), scan.counts.get(cid, 0), lo, hi))
    return topics, scan.custom_data


def _channel_times(scan: _Scan) -> dict[int, tuple[int, int]]:
    """First/last log time per channel over all chunks."""
    out: dict[int, tuple[int, int]] = {}
    for chunk in scan.chunks:
        for cid, entries in chunk.index.items():
            ts = [t for t, _ in entries]
            lo, hi = out.get(cid, (2**63 - 1, 0))
            out[cid] = (min(lo, min(ts)), max(hi, max(ts)))
    return out


def _scan_mcap(data: bytes, path: Path) -> _Scan:
    """Walk the records of a possibly truncated MCAP file; stop at the first incomplete one."""
    if not data.startswith(_MAGIC):
        raise BagError(f"bag file {path}: not an MCAP file (bad magic)")
    scan = _Scan()
    pos = len(_MAGIC)
    while pos + 9 <= len(data):
        op = data[pos]
        (size,) = struct.unpack_from("<Q", data, pos + 1)
        body_start, end = pos + 9, pos + 9 + size
        if end > len(data) or op in (_OP_DATA_END, _OP_FOOTER):
            break
        body = data[body_start:end]
        if op == _OP_CHUNK:
            chunk = _parse_chunk(body, pos, end, scan)
            if chunk is None:
                break
            scan.chunks.append(chunk)
        elif op == _OP_MESSAGE_INDEX and scan.chunks:
            (cid,) = struct.unpack_from("<H", body)
            scan.chunks[-1].index_offsets[cid] = pos
            scan.chunks[-1].index_end = end
        elif op == _OP_METADATA:
            name, values = _parse_metadata(body)
            if name == CUSTOM_DATA_RECORD:
                scan.custom_data = values
        elif op == _OP_SCHEMA:
            scan.schemas[struct.unpack_from("<H", body)[0]] = body
        elif op == _OP_CHANNEL:
            scan.channels[struct.unpack_from("<H", body)[0]] = body
        elif op == _OP_HEADER:
            pass
        else:
            break               # an unchunked message or a summary record: not written by rosbags' data section
        if not scan.chunks:
            scan.data_end = end
        pos = end
    if not scan.data_end:
        raise BagError(f"bag file {path}: truncated inside its MCAP header")
    return scan


def _parse_chunk(body: bytes, start: int, end: int, scan: _Scan) -> _Chunk | None:
    """Decode one chunk record; None when it is damaged."""
    _, _, uncompressed_size, _crc = struct.unpack_from("<QQQI", body)
    (clen,) = struct.unpack_from("<I", body, 28)
    compression = body[32:32 + clen].decode()
    (compressed_size,) = struct.unpack_from("<Q", body, 32 + clen)
    records = body[40 + clen:40 + clen + compressed_size]
    try:
        raw = DECOMPRESSORS[compression](records, uncompressed_size)
    except Exception:           # unknown compression or a damaged stream: drop this chunk and the rest
        return None
    if len(raw) != uncompressed_size:
        return None
    chunk = _Chunk(start, end, compression, compressed_size, uncompressed_size)
    pos = 0
    while pos + 9 <= len(raw):
        op = raw[pos]
        (size,) = struct.unpack_from("<Q", raw, pos + 1)
        rec = raw[pos + 9:pos + 9 + size]
        if op == _OP_SCHEMA:
            scan.schemas[struct.unpack_from("<H", rec)[0]] = rec
        elif op == _OP_CHANNEL:
            scan.channels[struct.unpack_from("<H", rec)[0]] = rec
        elif op == _OP_MESSAGE:
            cid, _seq, log_time = struct.unpack_from("<HIQ", rec)
            chunk.index[cid].append((log_time, pos))
            scan.counts[cid] += 1
            scan.start_ns = min(scan.start_ns, log_time)
            scan.end_ns = max(scan.end_ns, log_time)
        pos += 9 + size
    return chunk


def _write_summary(bio, scan: _Scan) -> None:
    """DataEnd, summary section (schemas, channels, chunk indexes, statistics), footer, magic."""
    _write_record(bio, _OP_DATA_END, BytesIO(struct.pack("<I", 0)))
    summary_start = bio.tell()
    for body in scan.schemas.values():
        _write_record(bio, _OP_SCHEMA, BytesIO(body))
    for body in scan.channels.values():
        _write_record(bio, _OP_CHANNEL, BytesIO(body))
    for chunk in scan.chunks:
        times = [t for entries in chunk.index.values() for t, _ in entries]
        rec = BytesIO()
        rec.write(struct.pack("<QQQQ", min(times, default=2**63 - 1), max(times, default=0),
                              chunk.start, chunk.end - chunk.start))
        rec.write(struct.pack("<I", 10 * len(chunk.index_offsets)))
        for cid, offset in chunk.index_offsets.items():
            rec.write(struct.pack("<HQ", cid, offset))
        rec.write(struct.pack("<Q", max(chunk.index_end - chunk.end, 0)))
        _write_string(rec, chunk.compression)
        rec.write(struct.pack("<QQ", chunk.compressed_size, chunk.uncompressed_size))
        _write_record(bio, _OP_CHUNK_INDEX, rec)
    total = sum(scan.counts.values())
    rec = BytesIO()
    rec.write(struct.pack("<QHIIIIQQ", total, len(scan.schemas), len(scan.channels), 0, 0, len(scan.chunks),
                          scan.start_ns if total else 0, scan.end_ns))
    rec.write(struct.pack("<I", 10 * len(scan.counts)))
    for cid, count in sorted(scan.counts.items()):
        rec.write(struct.pack("<HQ", cid, count))
    _write_record(bio, _OP_STATISTICS, rec)
    _write_record(bio, _OP_FOOTER, BytesIO(struct.pack("<QQI", summary_start, 0, 0)))
    bio.write(_MAGIC)


def _repair_sqlite(path: Path) -> tuple[list[_TopicRow], dict[str, str]]:
    """Topics, counts and custom_data from the committed rows of a sqlite3 bag (a hot journal is rolled back)."""
    with sqlite3.connect(path) as conn:
        rows = conn.execute(
            "SELECT topics.name, topics.type, topics.offered_qos_profiles, count(messages.id), "
            "min(messages.timestamp), max(messages.timestamp) FROM topics LEFT JOIN messages "
            "ON topics.id == messages.topic_id GROUP BY topics.id ORDER BY topics.id").fetchall()
        has_custom = conn.execute("SELECT count(*) FROM sqlite_master WHERE type='table' AND name=?",
                                  (_CUSTOM_DATA_TABLE,)).fetchone()[0]
        custom = dict(conn.execute(f"SELECT key, value FROM {_CUSTOM_DATA_TABLE}").fetchall()) if has_custom else {}
    conn.close()
    return [_TopicRow(n, t, parse_qos(q), c, lo or 0, hi or 0) for n, t, q, c, lo, hi in rows], custom


def _write_metadata_yaml(bag_dir: Path, storage: str, file_name: str, topics: Sequence[_TopicRow],
                         custom_data: Mapping[str, str]) -> None:
    """``metadata.yaml`` in the layout rosbags' Writer.close() produces (version 9)."""
    counted = [t for t in topics if t.count]
    start = min((t.start_ns for t in counted), default=0)
    duration = max((t.end_ns for t in counted), default=0) - start
    count = sum(t.count for t in topics)
    info = {
        "version": BAG_VERSION,
        "storage_identifier": storage,
        "relative_file_paths": [file_name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.msgtype, "serialization_format": "cdr",
                                "offered_qos_profiles": dump_qos_v9(t.qos),
                                "type_description_hash": _type_hash(t.msgtype)},
             "message_count": t.count}
            for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": dict(custom_data) or None,
        "ros_distro": "rosbags",
    }
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    tmp = bag_dir / "metadata.yaml.tmp"
    with tmp.open("w", encoding="utf8") as stream:
        yaml.dump({"rosbag2_bagfile_information": info}, stream)
    tmp.replace(bag_dir / "metadata.yaml")


def _type_hash(msgtype: str) -> str:
    try:
        return TYPESTORE.hash_rihs01(msgtype)
    except Exception:           # a type the Kilted store does not know: rosbag2 accepts an empty hash
        return ""


# ---------------------------------------------------------------------------------- MCAP primitives
def _write_record(bio, op: int, rec: BytesIO) -> None:
    bio.write(bytes((op,)) + struct.pack("<Q", len(rec.getbuffer())))
    bio.write(rec.getbuffer())


def _write_string(bio: BytesIO, text: str) -> None:
    data = text.encode()
    bio.write(struct.pack("<I", len(data)) + data)


def _write_string_map(bio: BytesIO, values: Mapping[str, str]) -> None:
    body = BytesIO()
    for key, value in values.items():
        _write_string(body, key)
        _write_string(body, value)
    bio.write(struct.pack("<I", len(body.getbuffer())))
    bio.write(body.getbuffer())


def _read_string(data: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", data, pos)
    return data[pos + 4:pos + 4 + n].decode(), pos + 4 + n


def _parse_metadata(body: bytes) -> tuple[str, dict[str, str]]:
    name, pos = _read_string(body, 0)
    (n,) = struct.unpack_from("<I", body, pos)
    pos, stop, values = pos + 4, pos + 4 + n, {}
    while pos < stop:
        key, pos = _read_string(body, pos)
        values[key], pos = _read_string(body, pos)
    return name, values


def _parse_channel(body: bytes, schemas: Mapping[int, bytes]) -> tuple[str, str, bytes]:
    """(topic, message type, metadata map bytes) of a channel record body."""
    _cid, schema_id = struct.unpack_from("<HH", body)
    topic, pos = _read_string(body, 4)
    _encoding, pos = _read_string(body, pos)
    (n,) = struct.unpack_from("<I", body, pos)
    msgtype = _read_string(schemas[schema_id], 2)[0] if schema_id in schemas else ""
    return topic, msgtype, body[pos + 4:pos + 4 + n]
