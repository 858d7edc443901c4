"""One robust, record-by-record MCAP reader for every file tool (score, repair, fleets).

A recorder killed mid-write, a copy cut short or a flipped byte damages an MCAP file somewhere;
everything before the damage is still good.  :func:`scan` reads the data section record by
record (MCAP specification, https://mcap.dev/spec) with every length checked against the bytes
that are really there, decompresses each chunk (zstd, lz4 or none), checks the chunk's CRC-32
when the writer stored one, and stops at the first record or chunk it cannot decode.  It never
raises for damage: the :class:`ScanReport` says how far it got (byte offset, percentage,
messages before the damage) and why it stopped.  Only a file that is not MCAP at all (wrong
magic) or cannot be opened is an :class:`~kinetosis_ros.errors.InputError`.

The reader also collects the file's Metadata records, so a label written by
``recorder --repair`` (rosbag2 ``custom_data`` inside the embedded ``serialized_metadata``)
travels with the ``.mcap`` file even without its ``metadata.yaml``.
"""
from __future__ import annotations

import mmap
import os
import queue
import struct
import threading
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kinetosis_ros.errors import InputError
from kinetosis_ros.io.read_ahead import put_unless_stopped, stop_worker

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_METADATA, OP_DATA_END = 0x07, 0x0C, 0x0F
KNOWN_OPS = range(0x01, 0x10)
"""Opcodes of the MCAP specification.  0x10-0x7F are reserved: in a file written by a ROS tool
one of them means a damaged opcode byte, not a future record type."""
PRIVATE_OPS = range(0x80, 0x100)

_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")
_CHUNK_HEAD = struct.Struct("<QQQI")


class _PageRelease:
    """Gives the pages of the mapped file that the scan has left behind back to the OS.

    Mapped pages once read stay in the process's resident set until unmapped, so a 10-hour
    bag (1.3 GB) would show as 1.3 GB of RSS though nothing of it is used again; every
    ``STEP`` bytes the pages before the scan position are dropped from the mapping (they stay
    in the page cache; the mapping is read-only, nothing is lost)."""

    STEP = 8 * 2**20

    def __init__(self, mapped):
        self.mapped, self.done = mapped, 0
        self.usable = hasattr(mapped, "madvise") and hasattr(mmap, "MADV_DONTNEED")

    def upto(self, pos):
        end = (pos // mmap.PAGESIZE) * mmap.PAGESIZE
        if not self.usable or end - self.done < self.STEP:
            return
        self.mapped.madvise(mmap.MADV_DONTNEED, self.done, end - self.done)
        self.done = end


class _LooseMessages:
    """Message records outside chunks (an unchunked file), gathered into batches of up to
    ``LIMIT`` so that they take the same batch path as chunked ones."""

    LIMIT = 4096

    def __init__(self, scan, topics):
        self.scan, self.topics = scan, topics
        self.parts, self.offset = [], 0

    @property
    def full(self):
        return len(self.parts) >= self.LIMIT

    def add(self, content, pos):
        if not self.parts:
            self.offset = pos
        # The record again, header included, so the chunk path reads it unchanged.
        self.parts.append(bytes([OP_MESSAGE]) + _U64.pack(len(content)) + bytes(content))

    def flush(self):
        if not self.parts:
            return
        inner, self.parts = b"".join(self.parts), []
        yield from self.scan._chunk(inner, self.topics, self.offset)


class Damage(Exception):
    """A record that cannot be decoded (internal: ends the scan, never escapes it)."""


@dataclass(frozen=True)
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict


@dataclass
class ScanReport:
    """How far a scan got.

    Attributes
    ----------
    path : the file
    size_bytes : file size
    good_bytes : offset just past the last record that decoded (the damage starts there)
    messages : messages yielded before the damage
    error : why the scan stopped early at a record it could not decode (None: no damage)
    complete : True when the data section ended properly (DataEnd or Footer record)
    unterminated : True when the file ends on a record boundary without DataEnd/Footer (a
        killed recorder): everything in the file was read, nothing was cut
    metadata : {name: {key: value}} of the Metadata records read
    """

    path: Path
    size_bytes: int = 0
    good_bytes: int = 0
    messages: int = 0
    error: str | None = None
    complete: bool = False
    unterminated: bool = False
    metadata: dict = field(default_factory=dict)

    @property
    def damaged(self):
        return self.error is not None

    @property
    def percent_read(self):
        return 100.0 * self.good_bytes / self.size_bytes if self.size_bytes else 0.0

    def describe(self):
        """One sentence for the user: where the damage is and what was kept."""
        if not self.damaged:
            end = (" up to its last complete record (no summary: recorder killed or still "
                   "writing)" if self.unterminated else " completely")
            return f"{self.path}: read{end} ({self.messages} messages)"
        return (f"{self.path}: damaged after byte {self.good_bytes} of {self.size_bytes} "
                f"(the first {self.percent_read:.1f} % of the file is intact): {self.error}; "
                f"{self.messages} messages before the damage were kept")


# --------------------------------------------------------------------------------------------
# primitive decoding with bounds checks
# --------------------------------------------------------------------------------------------
class _Cursor:
    """Reads little-endian MCAP primitives from a buffer; Damage instead of IndexError."""

    __slots__ = ("buf", "pos", "end")

    def __init__(self, buf, pos=0, end=None):
        self.buf, self.pos, self.end = buf, pos, len(buf) if end is None else end

    def need(self, n, what):
        if n < 0 or self.pos + n > self.end:
            raise Damage(f"{what} needs {n} bytes, only {self.end - self.pos} left in the record")

    def unpack(self, st, what):
        self.need(st.size, what)
        value = st.unpack_from(self.buf, self.pos)
        self.pos += st.size
        return value

    def u16(self, what):
        return self.unpack(_U16, what)[0]

    def u32(self, what):
        return self.unpack(_U32, what)[0]

    def u64(self, what):
        return self.unpack(_U64, what)[0]

    def raw(self, n, what):
        self.need(n, what)
        out = bytes(self.buf[self.pos:self.pos + n])
        self.pos += n
        return out

    def string(self, what):
        data = self.raw(self.u32(what), what)
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError:
            raise Damage(f"{what} is not UTF-8") from None

    def string_map(self, what):
        size = self.u32(what)
        self.need(size, what)
        inner = _Cursor(self.buf, self.pos, self.pos + size)
        self.pos += size
        out = {}
        while inner.pos < inner.end:
            key = inner.string(what)
            out[key] = inner.string(what)
        return out


def _decompressor(compression):
    """``f(data, size) -> bytes`` for a chunk compression (looked up once per name)."""
    found = _DECOMPRESSORS.get(compression)
    if found is None:
        found = _DECOMPRESSORS[compression] = _find_decompressor(compression)
    return found


_DECOMPRESSORS = {}


def _find_decompressor(compression):
    if compression == "":
        return lambda data, size: data
    if compression == "zstd":
        return _zstd_decompressor()
    if compression == "lz4":
        from lz4.frame import decompress

        return lambda data, size: decompress(data)
    raise Damage(f"unsupported chunk compression {compression!r}")


def _zstd_decompressor():
    """python-zstandard (a dependency of mcap) first: it releases the GIL while it works, so
    :class:`ChunkPrefetch` decompresses on another core; the standard library's zstd (3.14,
    or its backport, a dependency of rosbags) holds the GIL.  python-zstandard reads only the
    first frame: a chunk written as several frames comes out short and goes to the standard
    library's, which reads them all."""
    try:
        import zstandard
    except ImportError:
        zstd = _standard_zstd()
        return lambda data, size: zstd.decompress(data)

    def decompress(data, size):
        out = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        if len(out) < size:
            zstd = _standard_zstd()   # imported only for such a chunk
            if zstd is not None:
                return zstd.decompress(data)
        return out
    return decompress


def _standard_zstd():
    """The standard library's zstd module (3.14, or its backport), or None."""
    try:
        from compression import zstd  # Python 3.14
    except ImportError:
        try:
            from backports import zstd
        except ImportError:
            zstd = None
    return zstd


def _chunk_records(content, offset):
    """The uncompressed inner records of a Chunk record's content (Damage when corrupt)."""
    c = _Cursor(content)
    _, _, size, crc = c.unpack(_CHUNK_HEAD, "chunk header")
    compression = c.string("chunk compression")
    compressed = c.raw(c.u64("chunk data length"), "chunk data")
    try:
        data = _decompressor(compression)(compressed, size)
    except Damage:
        raise
    except Exception as exc:  # noqa: BLE001 - zstd/lz4 raise their own types for bad data
        raise Damage(f"chunk at byte {offset} does not decompress "
                     f"({compression}: {type(exc).__name__}: {exc})") from None
    if len(data) != size:
        raise Damage(f"chunk at byte {offset} holds {len(data)} bytes, its header says {size}")
    if crc and zlib.crc32(data) != crc:
        raise Damage(f"chunk at byte {offset}: CRC-32 mismatch (corrupted data)")
    return data


# --------------------------------------------------------------------------------------------
# the scan
# --------------------------------------------------------------------------------------------
class Scan:
    """Iterate the messages of one MCAP file, stopping cleanly at the first damage.

    Usage::

        scan = Scan(path)
        for channel, log_time_ns, data in scan.messages():
            ...
        scan.report  # ScanReport: how far it got
        scan.schemas, scan.channels  # by id, as read so far

    Raises InputError (at construction) when the file cannot be opened or is not MCAP.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.schemas = {}
        self.channels = {}
        try:
            with open(self.path, "rb") as f:
                head = f.read(32)
                size = os.fstat(f.fileno()).st_size
        except IsADirectoryError:
            raise InputError(f"{self.path}: is a directory, not an MCAP file") from None
        except OSError as exc:
            raise InputError(f"{self.path}: cannot read: {exc.strerror or exc}") from None
        self.report = ScanReport(self.path, size_bytes=size)
        check_magic(self.path, head)

    def messages(self, topics=None):
        """Yield ``(Channel, log_time_ns, data bytes)`` in file order (only ``topics`` when
        given); see the class doc.  One message at a time, from :meth:`batches`."""
        for batch in self.batches(topics):
            channels = batch.topics
            for i, t_ns, data in zip(batch.topic_index.tolist(), batch.log_ns.tolist(),
                                     batch.raws()):
                yield channels[i], t_ns, data

    def batches(self, topics=None, prefetch=True):
        """Yield the messages in file order as :class:`~kinetosis_ros.io.mcap_batch.
        MessageBatch` es, one per chunk: ``batch.topics`` holds the :class:`Channel` s that
        ``batch.topic_index`` points into.  The records of a chunk are walked by one compiled
        pass (:func:`~kinetosis_ros.io.mcap_batch.record_table`); damage ends the scan after
        the whole records before it, as record by record."""
        report = self.report
        report.messages, report.error, report.complete = 0, None, False
        report.unterminated = False
        # Memory-mapped: the OS pages the file in and out, a long bag is never loaded whole.
        try:
            with open(self.path, "rb") as f:
                mapped = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except (OSError, ValueError) as exc:
            raise InputError(f"{self.path}: cannot read: {exc}") from None
        view = memoryview(mapped)
        # ``prefetch``: decompress in a second thread (not when the caller's cores are busy)
        prefetch = ChunkPrefetch(view, len(MAGIC), len(view)) if prefetch else None
        try:
            yield from self._scan(view, topics, _PageRelease(mapped), prefetch)
        finally:
            if prefetch is not None:
                prefetch.close()
            del view
            try:
                mapped.close()
            except BufferError:  # a caller still holds a view: the GC closes it later
                pass

    def _scan(self, view, topics, release=None, prefetch=None):
        report = self.report
        pos = len(MAGIC)
        report.good_bytes = pos
        end = len(view)
        loose = _LooseMessages(self, topics)  # messages outside chunks (unchunked files)
        try:
            while pos < end:
                op, content, next_pos = _next_record(view, pos, end)
                if op == OP_MESSAGE:
                    loose.add(content, pos)
                else:
                    yield from loose.flush()
                    if op == OP_CHUNK:
                        inner = prefetch.take(pos) if prefetch is not None else None
                        if inner is None:
                            inner = _chunk_records(content, pos)
                        yield from self._chunk(inner, topics, pos)
                    elif op in (OP_DATA_END, OP_FOOTER):
                        report.good_bytes = next_pos
                        report.complete = True
                        return
                    else:
                        self._one(op, content, pos)
                pos = next_pos
                if loose.full:
                    yield from loose.flush()
                report.good_bytes = pos
                if release is not None and not loose.parts:
                    release.upto(pos)
            yield from loose.flush()
            # Ends on a record boundary without DataEnd/Footer: a killed recorder (or a writer
            # still at work).  Every record in the file was read; none was cut.
            report.unterminated = True
        except Damage as exc:
            report.error = str(exc)
            try:
                yield from loose.flush()  # the whole messages before the damage
            except Damage:
                report.good_bytes = loose.offset

    def _chunk(self, inner, topics, chunk_offset):
        """The messages of one decompressed chunk, batch by batch between its other records
        (a channel defined inside the chunk applies to the messages after it)."""
        from kinetosis_ros.io.mcap_batch import record_table

        records = np.frombuffer(inner, dtype=np.uint8)
        table = record_table(records)
        others = np.flatnonzero(table.ops != OP_MESSAGE).tolist()
        lo = 0
        for i in [*others, len(table.ops)]:
            if i > lo:
                yield from self._message_rows(records, table, lo, i, topics, chunk_offset)
            if i < len(table.ops):
                op = int(table.ops[i])
                if op == OP_CHUNK:
                    raise Damage(f"chunk at byte {chunk_offset} contains a chunk record")
                start = int(table.starts[i])
                self._one(op, inner[start:start + int(table.lengths[i])], chunk_offset)
            lo = i + 1
        if table.error is not None:
            raise Damage(f"inside the chunk at byte {chunk_offset}: record at byte {table.stop} "
                         f"of the chunk: {table.error}")

    def _message_rows(self, records, table, lo, hi, topics, offset):
        """Messages ``lo:hi`` of a record table (all Message records) as one batch."""
        from kinetosis_ros.io.mcap_batch import chunk_messages

        ids = table.channels[lo:hi]
        known = np.zeros(max(self.channels, default=0) + 1, bool)   # lookup by channel id
        known[list(self.channels)] = True
        ok = ids < known.size
        ok[ok] = known[ids[ok]]
        bad = np.flatnonzero(~ok)
        cut = int(bad[0]) if bad.size else hi - lo
        wanted = [c for c in self.channels.values() if topics is None or c.topic in topics]
        if cut and wanted:
            part = slice(lo, lo + cut)
            batch = chunk_messages(records, table, {c.id: k for k, c in enumerate(wanted)},
                                   wanted, part)
            if len(batch):
                self.report.messages += len(batch)
                yield batch
        if bad.size:
            raise Damage(f"message near byte {offset} on unknown channel id {int(ids[cut])}")

    def _one(self, op, content, offset):
        """A record other than a message: schemas and channels are kept, the rest checked."""
        if op in (OP_SCHEMA, OP_CHANNEL):
            _definition(op, content, offset, self.schemas, self.channels)
        elif op == OP_METADATA:
            c = _Cursor(content)
            name = c.string("metadata name")
            self.report.metadata[name] = c.string_map("metadata")
        elif op == OP_MESSAGE_INDEX:
            c = _Cursor(content)
            c.u16("message index channel")
            size = c.u32("message index entries")
            if size % 16 or c.pos + size != len(content):
                raise Damage(f"message index near byte {offset} has an inconsistent length")
        elif op not in KNOWN_OPS and op not in PRIVATE_OPS:
            raise Damage(f"unknown record opcode 0x{op:02x} near byte {offset}")
        # Header, attachments, indexes, statistics: nothing the tools need.

    def msgtype(self, channel):
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else None


def _definition(op, content, offset, schemas, channels):
    """Decode a Schema or Channel record into ``schemas``/``channels`` (by id)."""
    c = _Cursor(content)
    if op == OP_SCHEMA:
        sid = c.u16("schema id")
        name, encoding = c.string("schema name"), c.string("schema encoding")
        schemas[sid] = Schema(sid, name, encoding, c.raw(c.u32("schema data"), "schema data"))
        return
    cid, sid = c.u16("channel id"), c.u16("channel schema id")
    topic, encoding = c.string("channel topic"), c.string("channel encoding")
    meta = c.string_map("channel metadata")
    if sid and sid not in schemas:
        raise Damage(f"channel {topic!r} near byte {offset} names unknown schema {sid}")
    channels[cid] = Channel(cid, sid, topic, encoding, meta)


class ChunkPrefetch:
    """Decompresses and CRC-checks the chunks ahead of the scan, in a worker thread.

    zstd, lz4 and zlib's CRC release the GIL: on a second core the next chunks are ready when
    the scan reaches them, and the scan's own work (record walk, decoding, the models)
    overlaps with them.  The worker walks the same top-level records as the scan, at most
    ``depth`` chunks ahead (memory stays bounded); what it hands over for a chunk is exactly
    what :func:`_chunk_records` gives there, its :class:`Damage` included.  :meth:`take`
    returns None whenever the worker has nothing for that chunk (it stopped at damage of the
    record layout, or fell behind after an error): the scan then decompresses it itself.
    """

    def __init__(self, view, start, end, depth=3):
        self._queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._done = False
        self._thread = threading.Thread(target=self._work, args=(view, start, end),
                                        name="mcap-chunk-prefetch", daemon=True)
        self._thread.start()

    def _work(self, view, pos, end):
        try:
            while pos < end and not self._stop.is_set():
                op, content, next_pos = _next_record(view, pos, end)
                if op == OP_MESSAGE:
                    return      # an unchunked file: nothing to decompress, no second walk
                if op == OP_CHUNK:
                    try:
                        item = (pos, _chunk_records(content, pos), None)
                    except Damage as exc:
                        item = (pos, None, exc)
                    del content
                    if not self._put(item) or item[2] is not None:
                        return
                elif op in (OP_DATA_END, OP_FOOTER):
                    return
                pos = next_pos
        except Damage:
            return      # the scan meets the same damage on its own walk
        finally:
            self._put(None)

    def _put(self, item):
        return put_unless_stopped(self._queue, item, self._stop)

    def take(self, pos):
        """The decompressed chunk at byte ``pos`` (raises its Damage), or None."""
        if self._done:
            return None
        item = self._queue.get()
        if item is None or item[0] != pos:
            self._done = True           # ended, or out of step: the scan goes on alone
            return None
        if item[2] is not None:
            self._done = True
            raise item[2]
        return item[1]

    def close(self):
        """Stop the worker and wait for it (it holds views of the mapped file)."""
        stop_worker(self._thread, self._queue, self._stop)
        self._queue = None


def _next_record(view, pos, end):
    if end - pos < _RECORD_HEAD.size:
        raise Damage(f"record at byte {pos} is cut off ({end - pos} of "
                     f"{_RECORD_HEAD.size} header bytes)")
    op, length = _RECORD_HEAD.unpack_from(view, pos)
    start = pos + _RECORD_HEAD.size
    if length > end - start:
        raise Damage(f"record 0x{op:02x} at byte {pos} claims {length} bytes, only "
                     f"{end - start} remain (cut off or damaged length)")
    return op, view[start:start + length], start + length


def check_magic(path, head):
    """InputError unless ``head`` starts with the MCAP magic; says what the file looks like."""
    if head[:len(MAGIC)] == MAGIC:
        return
    if not head:
        raise InputError(f"{path}: cannot read bag: empty file (0 bytes), not MCAP")
    raise InputError(f"{path}: cannot read bag: not an MCAP file ({describe_content(head)}; "
                     f"an MCAP file "
                     f"starts with the bytes 89 4D 43 41 50 30 0D 0A)")


def describe_content(head):
    """What a file that is not MCAP seems to be, from its first bytes (for error messages)."""
    head = bytes(head)
    if head.startswith(b"SQLite format"):
        return "it is an SQLite database: a rosbag2 .db3 file"
    if head.startswith(b"#ROSBAG"):
        return "it is a ROS 1 bag"
    if head.startswith(MAGIC):
        return "it is an MCAP file: name it .mcap"
    if head.startswith(b"\x89MCAP"):
        return "its MCAP magic is damaged"
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        return f"it starts with the bytes {head[:8].hex(' ')}"
    if all(ch.isprintable() or ch.isspace() for ch in text):
        return f"it is a text file starting {text[:24]!r}"
    return f"it starts with the bytes {head[:8].hex(' ')}"


# --------------------------------------------------------------------------------------------
# the summary section: topics and counts without reading the data
# --------------------------------------------------------------------------------------------
OP_STATISTICS = 0x0B
_FOOTER_BYTES = 1 + 8 + 20   # opcode, length, summary_start u64, summary_offset_start u64, crc u32
_STATISTICS_HEAD = struct.Struct("<QHIIIIQQ")


@dataclass
class Summary:
    """What an MCAP file's summary section says: schemas and channels by id, messages per
    channel (the Statistics record)."""

    schemas: dict
    channels: dict
    channel_counts: dict


def read_summary(path):
    """The :class:`Summary` of a complete MCAP file, or None when it has none that checks out.

    The footer's summary offset, every record length and (when the writer stored one) the
    summary CRC-32 are checked; a file without a footer (killed recorder, cut copy), with a
    damaged summary or without a Statistics record gives None, and the caller reads the data
    section instead.  Costs two small reads at the end of the file, whatever its size."""
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size < len(MAGIC) * 2 + _FOOTER_BYTES:
                return None
            f.seek(size - len(MAGIC) - _FOOTER_BYTES)
            tail = f.read()
            if tail[-len(MAGIC):] != MAGIC or tail[0] != OP_FOOTER:
                return None
            length, start, offset_start, crc = struct.unpack_from("<QQQI", tail, 1)
            footer_at = size - len(MAGIC) - _FOOTER_BYTES
            if length != 20 or start == 0 or not len(MAGIC) <= start <= footer_at:
                return None
            f.seek(start)
            section = f.read(footer_at - start)
    except OSError:
        return None
    if crc and zlib.crc32(tail[:1 + 8 + 16], zlib.crc32(section)) != crc:
        return None
    end = (offset_start - start) if offset_start else len(section)
    if not 0 <= end <= len(section):
        return None
    return _summary_records(memoryview(section), end)


def _summary_records(view, end):
    """Schemas, channels and the Statistics counts of a summary section (None when damaged)."""
    schemas, channels, counts, pos = {}, {}, None, 0
    try:
        while pos < end:
            op, content, next_pos = _next_record(view, pos, end)
            if op in (OP_SCHEMA, OP_CHANNEL):
                _definition(op, content, pos, schemas, channels)
            elif op == OP_STATISTICS:
                counts = _channel_counts(content)
            pos = next_pos
    except Damage:
        return None
    if counts is None or set(counts) - set(channels):
        return None
    return Summary(schemas, channels, counts)


def _channel_counts(content):
    c = _Cursor(content)
    c.unpack(_STATISTICS_HEAD, "statistics")
    size = c.u32("channel message counts")
    if size % 10 or c.pos + size != len(content):
        raise Damage("statistics record has an inconsistent length")
    counts = {}
    while c.pos < len(content):
        channel = c.u16("channel id")
        counts[channel] = c.u64("channel message count")
    return counts
