"""CDR (the ROS 2 wire format) read and written directly, without message objects.

For the paths where rclpy's or rosbags' message objects cost more than the work: the live
estimator's raw subscription and publishers (a ``struct`` call per message instead of ~20 us of
object building), the recorder's header stamps, and the bag tools' batch decoding of long
``sensor_msgs/Imu`` streams (one numpy view per field).  Every function here has a generic
twin in :mod:`kinetosis_ros.io.ros_messages` (message objects) that the tests compare it with.

Layout: a 4-byte encapsulation header (``00 01`` little-endian CDR, ``00 00`` big-endian),
then the fields; a ``std_msgs/Header`` starts with ``int32 sec, uint32 nanosec`` and the
``frame_id`` string (uint32 length incl. NUL, bytes); 8-byte primitives are aligned relative to
the byte after the encapsulation header.
"""
from __future__ import annotations

import struct
from functools import partial

import numpy as np

from kinetosis_ros.contract import NS_PER_S
from kinetosis_ros.errors import InputError
from kinetosis_ros.io.ros_messages import IMU_FIELDS, ImuArrays, imu_to_arrays


def cdr_header_stamp_ns(data):
    """Stamp of a CDR-serialised message whose first field is a builtin_interfaces/Time.

    That is every message with a std_msgs/Header (Imu, Odometry, AccelStamped, JointState,
    Vector3Stamped, DiagnosticArray) and rosgraph_msgs/Clock: after the 4-byte encapsulation
    header come ``int32 sec`` and ``uint32 nanosec`` in the encoding's byte order.
    Returns None when the buffer is too short.
    """
    if len(data) < 12:
        return None
    order = "little" if data[1] & 1 else "big"
    sec = int.from_bytes(data[4:8], order, signed=True)
    nsec = int.from_bytes(data[8:12], order, signed=False)
    return sec * 1_000_000_000 + nsec


def cdr_header_frame_id(data):
    """``header.frame_id`` of a CDR-serialised message with a std_msgs/Header first (after the
    stamp: ``uint32`` length including the NUL, then the bytes); None when too short."""
    if len(data) < 16:
        return None
    order = "little" if data[1] & 1 else "big"
    n = int.from_bytes(data[12:16], order, signed=False)
    return bytes(data[16:16 + max(n - 1, 0)]).decode("utf-8", "replace")


def cdr_frame_id_other_than(frame_id):
    """``f(data)`` for CDR messages with a std_msgs/Header first: None when its
    ``header.frame_id`` is ``frame_id``, else the one it has (:func:`cdr_header_frame_id`).  The
    usual case, a little-endian message in the expected frame, is one bytes comparison: the live
    estimator checks every message."""
    name = frame_id.encode()
    expected = (len(name) + 1).to_bytes(4, "little") + name + b"\0"
    end = 12 + len(expected)

    def other(data):
        if data[1:2] == b"\x01" and data[12:end] == expected:
            return None
        found = cdr_header_frame_id(data)
        return None if found == frame_id else found
    return other


def cdr_batch_frame_ids(batch):
    """``header.frame_id`` of every message of a batch of CDR messages with a std_msgs/Header
    first (uint32 length incl. NUL at offset 12, the bytes after it), as
    ``(distinct frame ids, index into them per message)``: compared row-wise with numpy, a
    string is made only per distinct frame (the batch twin of :func:`cdr_header_frame_id`)."""
    frames, which = [], np.zeros(len(batch), np.int64)
    for idx, rows in batch.rows():
        lengths = np.ascontiguousarray(rows[:, 12:16]).view("<u4")[:, 0]
        for n in np.unique(lengths).tolist():
            at = np.flatnonzero(lengths == n)
            text = rows[at, 16:16 + max(int(n) - 1, 0)]
            uniq, inverse = np.unique(text, axis=0, return_inverse=True) \
                if not np.all(text == text[:1]) else (text[:1], np.zeros(len(at), np.int64))
            for row in uniq:
                frames.append(bytes(row).decode("utf-8", "replace"))
            which[idx[at]] = len(frames) - len(uniq) + np.asarray(inverse).reshape(-1)
    merged, remap = distinct(frames)  # the same frame id from groups of different sizes
    return merged, np.asarray(remap, np.int64)[which] if frames else which


def distinct(values):
    """``(distinct values in first-seen order, index into them per value)``."""
    index = {}
    which = [index.setdefault(v, len(index)) for v in values]
    return list(index), np.asarray(which, np.int64)


# One message at a time, for the live estimator's raw subscription and raw publishers: a
# struct call instead of rclpy's message objects (which cost more than the models, ~20 us each).
_CDR_ENCAPSULATION = {b"\x00\x01": "<", b"\x00\x00": ">"}   # CDR_LE, CDR_BE (plain CDR)
_CDR_HEADER = {e: struct.Struct(e + "iII") for e in "<>"}     # stamp sec, nanosec, len(frame_id)
# orientation (4), orientation_covariance[0], angular_velocity, linear_acceleration
_IMU_DOUBLES = {e: struct.Struct(e + "5d64x3d72x3d") for e in "<>"}
_IMU_DOUBLES_BYTES = 8 * 37


def _first_double_offset(frame_id_bytes_with_nul: int) -> int:
    """Offset of the first float64 after a Header: CDR aligns 8-byte primitives relative to
    the start of the payload (after the 4-byte encapsulation header)."""
    return 4 + ((12 + frame_id_bytes_with_nul + 7) // 8) * 8


def imu_cdr_to_arrays(raw_messages) -> ImuArrays | None:
    """Decode many CDR-serialised (ROS 2) Imu messages at once with numpy.

    All float64 fields of ``sensor_msgs/Imu`` follow the header at fixed offsets, so when every
    message of the batch has the same size (same ``frame_id`` length, the usual case) the batch
    is one ``(N, size)`` byte matrix and each field a strided view: ~50x faster than
    deserialising message by message, which matters for 10-hour bags. Returns ``None`` when the
    batch is not uniform or not little-endian CDR; the caller then falls back to the generic
    deserialiser.
    """
    raw_messages = list(raw_messages)
    if not raw_messages:
        return None
    size = len(raw_messages[0])
    if size < 16 or any(len(r) != size for r in raw_messages):
        return None
    buf = np.frombuffer(b"".join(bytes(r) for r in raw_messages), dtype=np.uint8).reshape(-1, size)
    return imu_cdr_rows_to_arrays(buf)


def imu_cdr_rows_to_arrays(rows) -> ImuArrays | None:
    """The core of :func:`imu_cdr_to_arrays`: ``rows`` is an ``(N, size)`` uint8 matrix (any
    strides, e.g. a view into a decompressed MCAP chunk), one serialised message per row.

    Returns ``None`` unless every row is little-endian CDR with the same ``frame_id`` length
    and exactly the Imu's 37 doubles after the header."""
    n, size = rows.shape
    if n == 0 or size < 16:
        return None
    # Encapsulation header: 0x00 0x01 = CDR little endian; everything else -> generic path.
    if not (np.all(rows[:, 0] == 0) and np.all(rows[:, 1] == 1)):
        return None
    sec = np.ascontiguousarray(rows[:, 4:8]).view("<i4")[:, 0].astype(np.int64)  # Time.sec
    nanosec = np.ascontiguousarray(rows[:, 8:12]).view("<u4")[:, 0].astype(np.int64)
    str_len = np.ascontiguousarray(rows[:, 12:16]).view("<u4")[:, 0]
    if np.any(str_len != str_len[0]):
        return None
    # CDR aligns 8-byte primitives relative to the start of the payload (after the 4-byte
    # encapsulation header).
    first_double = _first_double_offset(int(str_len[0]))
    if first_double + _IMU_DOUBLES_BYTES != size:
        return None

    def doubles(first, count):  # only the fields used are copied out of the rows
        lo = first_double + 8 * first
        return np.ascontiguousarray(rows[:, lo:lo + 8 * count]).view("<f8")

    orientation_cov0 = doubles(4, 1)[:, 0]
    return ImuArrays(
        sec * NS_PER_S + nanosec, doubles(0, 4), doubles(13, 3), doubles(25, 3),
        orientation_cov0 != -1.0,
    )


def imu_cdr_batch_to_arrays(batch) -> ImuArrays | None:
    """All Imu messages of a :class:`~kinetosis_ros.io.mcap_batch.MessageBatch` at once.

    Messages of one size share one layout and are decoded together from a strided view of the
    batch's buffer (:func:`imu_cdr_rows_to_arrays`); a batch with several sizes (``frame_id``
    changing length) is decoded size by size and put back in order.  Returns ``None`` when any
    group is not plain little-endian CDR: the caller then deserialises message by message."""
    n = len(batch)
    groups = []
    for idx, rows in batch.rows():
        arrays = imu_cdr_rows_to_arrays(rows)
        if arrays is None:
            return None
        groups.append((idx, arrays))
    if not groups:
        return None
    if len(groups) == 1:
        return groups[0][1]
    out = ImuArrays(np.zeros(n, np.int64), np.zeros((n, 4)), np.zeros((n, 3)), np.zeros((n, 3)),
                    np.zeros(n, bool))
    for idx, arrays in groups:
        for name in IMU_FIELDS:
            getattr(out, name)[idx] = getattr(arrays, name)
    return out


def imu_cdr_from_arrays(stamp_ns, frame_id, orientation_xyzw, angular_velocity_flu,
                        specific_force_flu, has_orientation=None):
    """Serialise many Imu messages to CDR at once (inverse of :func:`imu_cdr_to_arrays`).

    Covariances are zero except ``orientation_covariance[0] = -1`` where ``has_orientation``
    is False. Returns a list of ``bytes``; used to write long synthetic bags quickly.
    """
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    n = stamp_ns.size
    frame = str(frame_id).encode() + b"\0"
    end_of_string = 16 + len(frame)
    first_double = _first_double_offset(len(frame))
    size = first_double + 8 * 37
    buf = np.zeros((n, size), dtype=np.uint8)
    buf[:, 1] = 1  # CDR little endian
    sec, nanosec = np.divmod(stamp_ns, NS_PER_S)
    buf[:, 4:8] = sec.astype("<i4").view(np.uint8).reshape(n, 4)
    buf[:, 8:12] = nanosec.astype("<u4").view(np.uint8).reshape(n, 4)
    buf[:, 12:16] = np.frombuffer(np.uint32(len(frame)).astype("<u4").tobytes(), np.uint8)
    buf[:, 16:end_of_string] = np.frombuffer(frame, np.uint8)
    doubles = np.zeros((n, 37))
    doubles[:, 0:4] = orientation_xyzw
    if has_orientation is not None:
        doubles[:, 4] = np.where(np.asarray(has_orientation, bool), 0.0, -1.0)
    doubles[:, 13:16] = angular_velocity_flu
    doubles[:, 25:28] = specific_force_flu
    buf[:, first_double:] = doubles.astype("<f8").view(np.uint8).reshape(n, 8 * 37)
    return [row.tobytes() for row in buf]


def imu_from_cdr(raw):
    """One CDR-serialised ``sensor_msgs/Imu`` -> ``(stamp_ns, orientation_xyzw,
    angular_velocity_flu, specific_force_flu, has_orientation)`` (tuples of floats), like
    :func:`imu_to_arrays` on the deserialised message.

    Returns ``None`` for an encapsulation other than plain CDR (the caller deserialises such a
    message generically); raises :class:`~kinetosis_ros.errors.InputError` for a buffer too
    short for its own header and fields.
    """
    endian = _CDR_ENCAPSULATION.get(bytes(raw[0:2]))
    if endian is None and len(raw) >= 4:
        return None
    try:
        if endian is None:
            raise struct.error("no encapsulation header")
        sec, nanosec, n = _CDR_HEADER[endian].unpack_from(raw, 4)
        first = _first_double_offset(n)
        if len(raw) < first + _IMU_DOUBLES_BYTES:
            raise struct.error("short buffer")
        v = _IMU_DOUBLES[endian].unpack_from(raw, first)
    except struct.error:
        raise InputError(f"malformed sensor_msgs/Imu: {len(raw)} bytes") from None
    return (sec * NS_PER_S + nanosec, v[0:4], v[5:8], v[8:11], v[4] != -1.0)


def imu_fields(msg, imu_class):
    """One ``sensor_msgs/Imu`` as a raw subscription delivers it (CDR bytes) or as a message
    object -> :func:`imu_from_cdr`'s tuple; bytes in another encapsulation than plain CDR are
    deserialised by rclpy (``imu_class``).  Raises :class:`~kinetosis_ros.errors.InputError`
    for bytes that do not decode."""
    if not isinstance(msg, bytes):
        return imu_to_arrays(msg)
    fields = imu_from_cdr(msg)
    if fields is not None:
        return fields
    from rclpy.serialization import deserialize_message

    try:
        return imu_to_arrays(deserialize_message(msg, imu_class))
    except Exception as exc:   # rclpy raises plain exceptions for undecodable buffers
        raise InputError(f"undecodable sensor_msgs/Imu ({len(msg)} bytes): {exc}") from None


class Vector3StampedCdr:
    """Serialise ``geometry_msgs/Vector3Stamped`` with a fixed ``frame_id`` to CDR (little
    endian) in one ``struct`` call; ``rclpy`` publishers take the bytes as they are."""

    def __init__(self, frame_id: str):
        frame = frame_id.encode() + b"\0"
        pad = _first_double_offset(len(frame)) - (16 + len(frame))
        self.frame_id = frame_id
        self._frame = frame
        self._struct = struct.Struct(f"<4siII{len(frame)}s{pad}x3d")

    @staticmethod
    def decode(data) -> tuple:
        """CDR bytes of a ``geometry_msgs/Vector3Stamped`` (any frame_id, either byte order)
        -> ``(stamp_ns, x, y, z)``; InputError when they do not hold one."""
        endian = _CDR_ENCAPSULATION.get(bytes(data[0:2]))
        try:
            if endian is None:
                raise struct.error("not plain CDR")
            sec, nanosec, n = _CDR_HEADER[endian].unpack_from(data, 4)
            x, y, z = struct.unpack_from(endian + "3d", data, _first_double_offset(n))
        except struct.error:
            raise InputError(f"malformed geometry_msgs/Vector3Stamped: {len(data)} bytes") \
                from None
        return sec * NS_PER_S + nanosec, x, y, z

    def encode(self, stamp_ns: int, x: float, y: float, z: float) -> bytes:
        sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
        return self._struct.pack(b"\x00\x01\x00\x00", sec, nanosec, len(self._frame),
                                 self._frame, x, y, z)

    def encoder(self, stamp_ns: int):
        """``f(x, y, z) -> bytes``: :meth:`encode` for one stamp, the stamp split once (the
        live estimator publishes four messages per sample with the same stamp)."""
        sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
        return partial(self._struct.pack, b"\x00\x01\x00\x00", sec, nanosec,
                       len(self._frame), self._frame)
