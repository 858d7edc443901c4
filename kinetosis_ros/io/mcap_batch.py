"""The records of a decompressed MCAP chunk found in one compiled pass, for batch decoding.

An MCAP chunk (https://mcap.dev/spec) is a run of records ``opcode u8, length u64, content``;
a Message record's content starts ``channel_id u16, sequence u32, log_time u64,
publish_time u64`` and the serialised message follows.  Walking ~3000 records per chunk in
Python costs more than everything the scorer does with them afterwards, so
:func:`record_table` walks them with a numba kernel (the same code runs in Python without
numba, tested equal) and returns numpy arrays: where every record starts, how long it is, and
for messages their channel and log time.  The decoders then read the message fields of a whole
chunk as strided numpy views (:mod:`kinetosis_ros.io.ros_messages`), never one message object
at a time.

Every length is checked against the bytes that are really there: the walk stops at the first
record that does not fit and says where (``stop``) and why (``error``), so a damaged chunk
yields the records before the damage and the reader reports the rest as damaged.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinetosis_ros.models.jit import njit, numba_wanted

OP_MESSAGE = 0x05
RECORD_HEAD_BYTES = 9      # opcode u8 + length u64
MESSAGE_HEAD_BYTES = 22    # channel_id u16, sequence u32, log_time u64, publish_time u64
MAX_RUNS = 64
"""Evenly spaced runs of messages stacked from strided views (a batch spans a few chunks);
beyond that the rows are gathered message by message."""

WALK_OK, WALK_CUT_HEADER, WALK_OVERRUN, WALK_SHORT_MESSAGE = 0, 1, 2, 3
WALK_ERRORS = {
    WALK_CUT_HEADER: "record header cut off",
    WALK_OVERRUN: "record length runs past the end of the chunk (cut off or damaged length)",
    WALK_SHORT_MESSAGE: "message record shorter than its 22-byte header",
}


def _walk_py(buf, end, fill, ops, starts, lengths, channels, log_times):
    """Walk the records of ``buf[:end]``; with ``fill`` also write their table.

    Returns ``(records, stop, error)``: the number of whole records, the offset just past the
    last of them and one of the ``WALK_*`` codes.  Called once to count and once to fill (the
    kernel allocates nothing).  Little-endian u64 fields are assembled byte by byte (records
    are not aligned)."""
    pos = 0
    n = 0
    while pos < end:
        if end - pos < 9:
            return n, pos, 1
        op = buf[pos]
        length = np.uint64(0)
        for i in range(8):
            length |= np.uint64(buf[pos + 1 + i]) << np.uint64(8 * i)
        start = pos + 9
        if length > np.uint64(end - start):
            return n, pos, 2
        size = np.int64(length)
        if op == 5 and size < 22:
            return n, pos, 3
        if fill:
            ops[n] = op
            starts[n] = start
            lengths[n] = size
            if op == 5:
                channels[n] = np.int64(buf[start]) | (np.int64(buf[start + 1]) << 8)
                t = np.uint64(0)
                for i in range(8):
                    t |= np.uint64(buf[start + 6 + i]) << np.uint64(8 * i)
                log_times[n] = np.int64(t)
        n += 1
        pos = start + size
    return n, pos, 0


_walk_kernel = njit(cache=True, readonly=(0,), signature=(
    "UniTuple(i8, 3)(u1[::1], i8, b1, u1[::1], i8[::1], i8[::1], i8[::1], i8[::1])"))(_walk_py)


@dataclass
class RecordTable:
    """The records of one chunk: arrays of equal length, one row per whole record.

    ``starts``/``lengths`` locate each record's content in the chunk buffer; for Message
    records (``ops == OP_MESSAGE``) ``channels`` and ``log_times_ns`` are filled (0 elsewhere).
    ``stop`` is the offset just past the last whole record, ``error`` None when the buffer
    ended exactly there, else why the walk stopped."""

    ops: np.ndarray
    starts: np.ndarray
    lengths: np.ndarray
    channels: np.ndarray
    log_times_ns: np.ndarray
    stop: int
    error: str | None


def record_table(buf, use_numba=None) -> RecordTable:
    """Walk the records of a decompressed chunk (``bytes``, ``memoryview`` or uint8 array)."""
    data = np.frombuffer(buf, dtype=np.uint8) if not isinstance(buf, np.ndarray) else buf
    walk = _walk_kernel if (numba_wanted() if use_numba is None else use_numba) else _walk_py
    end = data.size
    empty = np.zeros(0, np.int64)
    n, _, _ = walk(data, end, False, empty.astype(np.uint8), empty, empty, empty, empty)
    ops = np.zeros(n, np.uint8)
    starts, lengths = np.zeros(n, np.int64), np.zeros(n, np.int64)
    channels, log_times = np.zeros(n, np.int64), np.zeros(n, np.int64)
    n_filled, stop, code = walk(data, end, True, ops, starts, lengths, channels, log_times)
    assert n_filled == n
    return RecordTable(ops, starts, lengths, channels, log_times, int(stop),
                       WALK_ERRORS.get(int(code)) if code else None)


# --------------------------------------------------------------------------------------------
# batches of serialised messages
# --------------------------------------------------------------------------------------------
@dataclass
class MessageBatch:
    """Serialised messages of one or more topics, in file order, without a bytes object each.

    ``buffer`` is a uint8 array (a decompressed chunk, or several concatenated); message ``i``
    is ``buffer[starts[i]:starts[i] + sizes[i]]`` on topic ``topics[topic_index[i]]``, logged
    at ``log_ns[i]``.  Decoders read fixed-layout fields of all messages at once from
    :meth:`rows`; anything else takes :meth:`raws` to a generic deserialiser.

    A batch joined by :meth:`concatenate` keeps its ``parts``: a decoder that walks them
    (the Imu kernel) never needs the joined buffer, which is built on first use of ``buffer``
    or ``starts`` (copying every message's bytes once cost a seventh of the reading side)."""

    topics: tuple
    topic_index: np.ndarray
    log_ns: np.ndarray
    _buffer: np.ndarray   # None until joined from ``parts``
    _starts: np.ndarray
    sizes: np.ndarray
    parts: tuple = ()

    @property
    def buffer(self):
        if self._buffer is None:
            self._join()
        return self._buffer

    @property
    def starts(self):
        if self._starts is None:
            self._join()
        return self._starts

    def _join(self):
        """The parts' used bytes copied into one buffer."""
        chunks, starts, offset = [], [], 0
        for b in self.parts:
            lo, hi = int(b.starts.min()), int((b.starts + b.sizes).max())
            chunks.append(b.buffer[lo:hi])
            starts.append(b.starts - lo + offset)
            offset += hi - lo
        self._buffer, self._starts = np.concatenate(chunks), np.concatenate(starts)

    def __len__(self):
        return int(self.log_ns.shape[0])

    @staticmethod
    def empty(topics):
        z = np.zeros(0, np.int64)
        return MessageBatch(tuple(topics), z.astype(np.int16), z, np.zeros(0, np.uint8), z, z)

    @staticmethod
    def from_messages(items, topics):
        """From ``[(topic, log_ns, raw bytes), ...]`` (readers that yield messages one by one)."""
        topics = tuple(topics)
        if not items:
            return MessageBatch.empty(topics)
        index = {t: i for i, t in enumerate(topics)}
        raws = [bytes(i[2]) for i in items]
        sizes = np.fromiter((len(r) for r in raws), np.int64, len(raws))
        starts = np.zeros(len(raws), np.int64)
        np.cumsum(sizes[:-1], out=starts[1:])
        return MessageBatch(
            topics, np.fromiter((index[i[0]] for i in items), np.int16, len(items)),
            np.fromiter((i[1] for i in items), np.int64, len(items)),
            np.frombuffer(b"".join(raws), np.uint8), starts, sizes)

    def select(self, which):
        """The messages at ``which`` (boolean mask or indices), sharing the buffer."""
        return MessageBatch(self.topics, self.topic_index[which], self.log_ns[which],
                            self.buffer, self.starts[which], self.sizes[which])

    def of_topic(self, topic):
        return self.select(self.topic_index == self.topics.index(topic))

    def raws(self):
        """One ``bytes`` per message (for the generic deserialiser)."""
        data = self.buffer
        return [data[s:s + n].tobytes() for s, n in zip(self.starts.tolist(), self.sizes.tolist())]

    def rows(self):
        """Yield ``(indices, rows)`` per distinct message size: ``rows`` is an ``(n, size)``
        uint8 matrix, one message per row: a strided view without copying when the messages
        are evenly spaced (a chunk of one stream), else the evenly spaced runs stacked."""
        sizes = self.sizes
        if sizes.size == 0:
            return
        distinct = (sizes[:1] if np.all(sizes == sizes[0]) else np.unique(sizes)).tolist()
        for size in distinct:
            idx = np.flatnonzero(sizes == size) if len(distinct) > 1 else np.arange(sizes.size)
            yield idx, self._rows_at(self.starts[idx], int(size))

    def _rows_at(self, starts, size):
        step = np.diff(starts)
        stride = int(step[0]) if step.size else size
        # Runs of evenly spaced messages: split after every step that differs from the first.
        cuts = np.flatnonzero(step != stride) + 1 if step.size else step
        if stride < size or cuts.size > MAX_RUNS:
            return self.buffer[starts[:, None] + np.arange(size)]  # gathered row by row
        bounds = [0, *cuts.tolist(), starts.size]
        runs = [np.lib.stride_tricks.as_strided(
                    self.buffer[int(starts[lo]):], shape=(hi - lo, size),
                    strides=(stride if hi - lo > 1 else size, 1), writeable=False)
                for lo, hi in zip(bounds[:-1], bounds[1:])]
        return runs[0] if len(runs) == 1 else np.concatenate(runs)

    @staticmethod
    def concatenate(batches):
        """One batch of several: its ``parts``, their bytes joined only when asked for."""
        batches = [b for b in batches if len(b)]
        if len(batches) == 1:
            return batches[0]
        if not batches:
            raise ValueError("nothing to concatenate")
        first = batches[0]
        return MessageBatch(
            first.topics, np.concatenate([b.topic_index for b in batches]),
            np.concatenate([b.log_ns for b in batches]), None, None,
            np.concatenate([b.sizes for b in batches]), tuple(batches))


def rebatch(batches, size):
    """Regroup a stream of batches into batches of exactly ``size`` messages (the last one
    shorter), so that the consumer sees the same groups whatever the reader's chunking."""
    pending, held = [], 0
    for batch in batches:
        while len(batch):
            take = min(size - held, len(batch))
            pending.append(batch.select(slice(0, take)) if take < len(batch) else batch)
            batch = batch.select(slice(take, None)) if take < len(batch) else batch.select(
                slice(0, 0))
            held += take
            if held == size:
                yield MessageBatch.concatenate(pending)
                pending, held = [], 0
    if held:
        yield MessageBatch.concatenate(pending)


def chunk_messages(records, table: RecordTable, channel_topics, topics, part=slice(None)):
    """The wanted messages among the records ``part`` of one chunk, as a :class:`MessageBatch`.

    ``records`` is the decompressed chunk (uint8 array), ``table`` its :func:`record_table`,
    ``channel_topics`` maps channel id -> index into ``topics`` (channels not wanted absent)."""
    ops = table.ops[part]
    is_message = ops == OP_MESSAGE
    channels = table.channels[part][is_message]
    size = max(int(channels.max(initial=0)), max(channel_topics, default=0)) + 1
    lookup = np.full(size, -1, np.int16)
    for channel, topic in channel_topics.items():
        lookup[channel] = topic
    topic_index = lookup[channels]
    keep = topic_index >= 0
    starts = table.starts[part][is_message][keep] + MESSAGE_HEAD_BYTES
    return MessageBatch(tuple(topics), topic_index[keep],
                        table.log_times_ns[part][is_message][keep], records, starts,
                        table.lengths[part][is_message][keep] - MESSAGE_HEAD_BYTES)
