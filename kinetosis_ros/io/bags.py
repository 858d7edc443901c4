"""Reading bags (rosbag2 MCAP/SQLite3 directories, bare ``.mcap`` files, ROS 1 ``.bag``) and
writing result bags atomically.

Reading goes through ``rosbags.highlevel.AnyReader`` whenever it can open the bag. An MCAP file
that it cannot open -- truncated by a crash, or a rosbag2 directory whose ``metadata.yaml`` is
missing because the recorder was killed -- is streamed record by record with the ``mcap``
package instead: every complete chunk is read, the reader notes that the file is truncated, and
the caller decides (``kinetosis score`` scores what is readable and says so).

Messages are always streamed in chunks of raw (serialised) bytes; a whole bag is never loaded.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from kinetosis_ros.contract import NS_PER_S
from kinetosis_ros.errors import InputError
from kinetosis_ros.io.ros_messages import default_typestore

BAG_SUFFIXES = (".mcap", ".bag", ".db3")


@dataclass
class TopicInfo:
    topic: str
    msgtype: str
    count: int | None  # None when unknown (streamed MCAP before the first pass)


@dataclass
class BagReader:
    """A readable bag. Use :func:`open_bag` (a context manager) to make one.

    Attributes
    ----------
    path : Path the user gave
    topics : dict topic -> TopicInfo
    is_cdr : True for ROS 2 (CDR) payloads, False for ROS 1 serialisation
    truncated : True when only the complete part of a damaged MCAP could be read
    notes : human-readable remarks about how the bag was read (go into the quality report)
    """

    path: Path
    topics: dict
    is_cdr: bool
    truncated: bool = False
    notes: list = field(default_factory=list)
    _backend: object = None

    def raw_messages(self, topics):
        """Iterate ``(topic, log_time_ns, raw_bytes)`` of the given topics in file order."""
        missing = [t for t in topics if t not in self.topics]
        if missing:
            raise InputError(f"{self.path}: no topic(s) {', '.join(missing)} "
                             f"(bag has: {', '.join(sorted(self.topics)) or 'none'})")
        yield from self._backend.raw_messages(list(topics))

    def chunks(self, topics, chunk_size):
        """Lists of up to ``chunk_size`` ``(topic, log_time_ns, raw_bytes)`` tuples."""
        chunk = []
        for item in self.raw_messages(topics):
            chunk.append(item)
            if len(chunk) >= chunk_size:
                yield chunk
                chunk = []
        if chunk:
            yield chunk

    def deserialize(self, raw, msgtype):
        return self._backend.deserialize(raw, msgtype)


class _AnyReaderBackend:
    def __init__(self, reader):
        self.reader = reader

    def raw_messages(self, topics):
        connections = [c for c in self.reader.connections if c.topic in topics]
        for connection, t_ns, raw in self.reader.messages(connections=connections):
            yield connection.topic, int(t_ns), raw

    def deserialize(self, raw, msgtype):
        try:
            return self.reader.deserialize(raw, msgtype)
        except Exception as exc:  # rosbags raises several types for bad payloads
            raise InputError(f"cannot deserialise a {msgtype} message: {exc}") from None


@dataclass
class McapRecords:
    """The complete records of MCAP files read as a stream, up to the first damaged one.

    Works without the summary section (a killed writer never wrote it) and stops cleanly at a
    truncated or corrupt record, noting it: the reader's fallback and the recorder's repair
    both read damaged files this way.

    Attributes
    ----------
    schemas : dict id -> ``mcap.records.Schema``
    channels : dict id -> ``mcap.records.Channel``
    truncated : True once a damaged record ended the stream
    error : what was wrong with it (``Type: message``)
    """

    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    truncated: bool = False
    error: str | None = None

    def messages(self, path):
        """Yield ``(channel_id, log_time_ns, data)`` of the file's messages in file order,
        collecting its schemas and channels on the way."""
        from mcap.exceptions import McapError
        from mcap.records import Channel, Message, Schema
        from mcap.stream_reader import StreamReader

        with open(path, "rb") as stream:
            try:
                for record in StreamReader(stream, skip_magic=False, emit_chunks=False).records:
                    if isinstance(record, Schema):
                        self.schemas[record.id] = record
                    elif isinstance(record, Channel):
                        self.channels[record.id] = record
                    elif isinstance(record, Message):
                        yield record.channel_id, int(record.log_time), record.data
            except (McapError, EOFError, ValueError, OSError) as exc:
                self.truncated = True
                self.error = f"{type(exc).__name__}: {exc}".rstrip(": ")

    def topics_and_types(self):
        """channel id -> (topic, message type name; ``?`` without a schema)."""
        return {cid: (c.topic, self.schemas[c.schema_id].name if c.schema_id in self.schemas
                      else "?") for cid, c in self.channels.items()}


def scan_mcap(path):
    """Every complete record of one (possibly damaged) MCAP file: ``(McapRecords, messages)``
    with messages a list of ``(channel_id, log_time_ns, data)``."""
    records = McapRecords()
    return records, list(records.messages(path))


class _McapStreamBackend:
    """Sequential MCAP reading that survives a missing summary or a truncated tail."""

    def __init__(self, files, typestore):
        self.files = files
        self.typestore = typestore
        self.truncated = False
        self.channels = {}  # channel id -> (topic, msgtype)

    def scan(self):
        counts = {}
        for topic, _, _ in self._records(None):
            counts[topic] = counts.get(topic, 0) + 1
        by_topic = {}
        for topic, msgtype in self.channels.values():
            by_topic[topic] = TopicInfo(topic, msgtype, counts.get(topic, 0))
        return by_topic

    def _records(self, topics):
        records = McapRecords()
        for path in self.files:
            for channel_id, log_time, data in records.messages(path):
                channel = records.channels.get(channel_id)
                topic = "?" if channel is None else channel.topic
                if topics is None or topic in topics:
                    yield topic, log_time, data
            self.channels = records.topics_and_types()
            if records.truncated:
                self.truncated, self.error = True, records.error
                return  # everything after a damaged record is unreadable

    def raw_messages(self, topics):
        yield from self._records(set(topics))

    def deserialize(self, raw, msgtype):
        try:
            return self.typestore.deserialize_cdr(raw, msgtype)
        except Exception as exc:
            raise InputError(f"cannot deserialise a {msgtype} message: {exc}") from None


def _mcap_files(path: Path):
    if path.is_file():
        return [path]
    return sorted(path.glob("*.mcap"))


@contextmanager
def open_bag(path, typestore=None):
    """Open a bag for streaming; raise InputError (naming the path) when it cannot be read.

    Parameters
    ----------
    path : rosbag2 directory, ``.mcap`` file, ROS 1 ``.bag`` file (or a ``.db3`` inside a
        rosbag2 directory).
    typestore : rosbags typestore for bags without embedded definitions (default ROS 2 Jazzy).
    """
    from rosbags.highlevel import AnyReader

    path = Path(path)
    typestore = typestore or default_typestore()
    if not path.exists():
        raise InputError(f"{path}: no such bag (file or directory)")
    open_path = path.parent if path.suffix == ".db3" else path
    if open_path.is_dir() and not (open_path / "metadata.yaml").exists():
        if not _mcap_files(open_path):
            raise InputError(f"{path}: not a bag (directory without metadata.yaml or .mcap files)")
        reader = None  # killed recorder: only the MCAP stream is there
        first_error = "no metadata.yaml"
    else:
        reader = AnyReader([open_path], default_typestore=typestore)
        first_error = None
    if reader is not None:
        try:
            reader.open()
        except Exception as exc:  # noqa: BLE001 - any failure -> try the MCAP stream, else report
            first_error = f"{type(exc).__name__}: {exc}"
            reader = None
    if reader is not None:
        try:
            topics = {}
            for c in reader.connections:
                info = topics.setdefault(c.topic, TopicInfo(c.topic, c.msgtype, 0))
                info.count += int(getattr(c, "msgcount", 0) or 0)
            yield BagReader(path, topics, bool(reader.is2), _backend=_AnyReaderBackend(reader))
        finally:
            reader.close()
        return

    files = _mcap_files(open_path) if open_path.suffix not in (".bag",) else []
    if not files:
        raise InputError(f"{path}: cannot read bag ({first_error})")
    backend = _McapStreamBackend(files, typestore)
    topics = backend.scan()
    if not topics:
        raise InputError(f"{path}: cannot read bag ({first_error}; "
                         f"{getattr(backend, 'error', 'no readable MCAP records')})")
    notes = [f"read by streaming the MCAP records ({first_error})"]
    if backend.truncated:
        notes.append(f"MCAP file is truncated or damaged ({backend.error}): only the "
                     f"{sum(t.count for t in topics.values())} messages before the damage were read")
    yield BagReader(path, topics, True, truncated=backend.truncated, notes=notes, _backend=backend)


def playback_schedule(bag, topics, rate=1.0, start_offset_s=0.0):
    """Yield ``(due_s, topic, msgtype, cdr_bytes, log_ns)`` in bag order (ROS-free).

    ``due_s`` is the wall-clock offset from the start of playback at which the message is due.
    """
    if not rate > 0:
        raise InputError(f"rate must be positive, got {rate}")
    start_offset_ns = int(round(start_offset_s * NS_PER_S))
    first_ns = None
    convert = not bag.is_cdr
    store = default_typestore() if convert else None
    for topic, log_ns, raw in bag.raw_messages(topics):
        if first_ns is None:
            first_ns = log_ns
        rel = log_ns - first_ns - start_offset_ns
        if rel < 0:
            continue
        msgtype = bag.topics[topic].msgtype
        data = bytes(store.ros1_to_cdr(raw, msgtype)) if convert else bytes(raw)
        yield rel / NS_PER_S / rate, topic, msgtype, data, log_ns


def find_bags(directory):
    """All bags under ``directory`` (recursively): rosbag2 dirs, ``.mcap`` and ``.bag`` files.

    A rosbag2 directory counts once (its ``.mcap``/``.db3`` files are not listed separately).
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"{directory}: not a directory")
    bags = []
    for root, dirs, files in os.walk(directory):
        root_path = Path(root)
        if "metadata.yaml" in files or (root_path != directory and
                                        any(f.endswith(".mcap") for f in files) and
                                        not dirs and _looks_like_bag_dir(root_path)):
            bags.append(root_path)
            dirs[:] = []
            continue
        bags.extend(root_path / f for f in sorted(files) if f.endswith((".mcap", ".bag")))
        dirs.sort()
    return sorted(bags)


def _looks_like_bag_dir(path: Path):
    # A killed recorder leaves <dir>/<dir>_0.mcap without metadata.yaml.
    return any(p.stem.startswith(path.name) for p in path.glob("*.mcap"))


# --------------------------------------------------------------------------------------------
# atomic output
# --------------------------------------------------------------------------------------------
@contextmanager
def atomic_output(final_path):
    """Yield a temporary path next to ``final_path``; move it into place only on success.

    Nothing is left behind when the body raises (so no half-written results). Refuses to
    overwrite an existing path.
    """
    final_path = Path(final_path)
    if final_path.exists():
        raise InputError(f"{final_path}: exists already (not overwriting)")
    parent = final_path.parent if str(final_path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"{final_path}: directory {parent} does not exist")
    tmp_dir = Path(tempfile.mkdtemp(prefix=f".{final_path.name}.", suffix=".tmp", dir=parent))
    tmp_path = tmp_dir / final_path.name
    try:
        yield tmp_path
        if not tmp_path.exists():
            raise RuntimeError(f"nothing was written to {tmp_path}")
        os.replace(tmp_path, final_path)
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)


class ResultBagWriter:
    """rosbag2 MCAP writer (rosbags) with one connection per topic, standard message types."""

    def __init__(self, path, typestore=None):
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.typestore = typestore or default_typestore()
        self._writer = Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP)
        self._connections = {}

    def __enter__(self):
        self._writer.open()
        return self

    def __exit__(self, *exc):
        self._writer.close()

    def write(self, topic, msg, t_ns):
        msgtype = msg.__msgtype__
        connection = self._connections.get(topic)
        if connection is None:
            connection = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
            self._connections[topic] = connection
        self._writer.write(connection, int(t_ns), self.typestore.serialize_cdr(msg, msgtype))
