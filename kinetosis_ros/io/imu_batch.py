"""Compiled batch decoding of ``sensor_msgs/Imu`` CDR messages for scoring long bags.

Kept apart from :mod:`kinetosis_ros.io.cdr` (which the recorder and the view import for header
stamps) so that only the scorer loads numba for it.  The twin of the fused pass here is
:func:`~kinetosis_ros.io.cdr.imu_cdr_batch_to_arrays` followed by
:func:`~kinetosis_ros.models.validity.classify` and the frame comparison of
:func:`~kinetosis_ros.io.cdr.cdr_batch_frame_ids` (test_io_imu_batch compares them).
"""
from __future__ import annotations

import math

import numpy as np

from kinetosis_ros.io.cdr import _IMU_DOUBLES_BYTES, _first_double_offset
from kinetosis_ros.models.jit import njit
from kinetosis_ros.models.validity import (BAD_ORIENTATION, NON_FINITE, OK, OUT_OF_RANGE,
                                           SENSOR_RANGE)

# The one CDR alignment rule of io/cdr.py, compiled for the kernel (not a second copy of it).
_first_double_offset_compiled = njit(cache=True)(_first_double_offset)


class ImuBatchDecoded:
    """What :func:`imu_cdr_batch_classified` returns: ``stamp_ns`` (N,), ``values`` (N, 10) =
    orientation xyzw, angular velocity, specific force; ``has_orientation`` (N,); ``status``
    (N,) :func:`~kinetosis_ros.models.validity.classify` codes; ``frame_matches`` (N,): the
    message's ``header.frame_id`` bytes are the expected ones."""

    __slots__ = ("stamp_ns", "values", "has_orientation", "status", "frame_matches")

    def __init__(self, n):
        self.stamp_ns = np.empty(n, np.int64)
        self.values = np.empty((n, 10))
        self.has_orientation = np.empty(n, np.bool_)
        self.status = np.empty(n, np.uint8)
        self.frame_matches = np.empty(n, np.bool_)


def imu_cdr_batch_classified(batch, frame_id_bytes, limits=SENSOR_RANGE):
    """Decode and classify every Imu message of a :class:`~kinetosis_ros.io.mcap_batch.
    MessageBatch` in one compiled pass over its buffer: the fused twin of
    :func:`imu_cdr_batch_to_arrays` + :func:`~kinetosis_ros.models.validity.classify` + the
    frame comparison of :func:`cdr_batch_frame_ids` (tested equal).  ``frame_id_bytes`` is the
    expected ``header.frame_id`` (UTF-8).  None when a message is not little-endian CDR with
    the Imu layout (the caller then takes the generic path)."""
    out = ImuBatchDecoded(len(batch))
    frame = np.frombuffer(frame_id_bytes, np.uint8)
    lo = 0
    for part in batch.parts or (batch,):   # a joined batch part by part, into its rows
        hi = lo + len(part)
        if not _imu_batch_kernel(part.buffer, part.starts, part.sizes, frame,
                                 float(limits.angular_velocity_radps),
                                 float(limits.specific_force_mps2),
                                 float(limits.quaternion_norm_sq_tolerance), out.stamp_ns[lo:hi],
                                 out.values[lo:hi], out.has_orientation[lo:hi],
                                 out.status[lo:hi], out.frame_matches[lo:hi]):
            return None
        lo = hi
    return out


@njit(cache=True, inline="always")
def _u32_le(buffer, i):
    """The little-endian uint32 at byte ``i`` of ``buffer`` (any alignment)."""
    return (np.uint32(buffer[i]) | (np.uint32(buffer[i + 1]) << 8)
            | (np.uint32(buffer[i + 2]) << 16) | (np.uint32(buffer[i + 3]) << 24))


@njit(cache=True, readonly=(0, 3), signature=(
    "b1(u1[::1], i8[::1], i8[::1], u1[::1], f8, f8, f8, i8[::1], f8[:, ::1], b1[::1], u1[::1],"
    " b1[::1])"))
def _imu_batch_kernel(buffer, starts, sizes, frame, rate_max, force_max, q_tol,
                      stamp_ns, values, has_orientation, status, frame_matches):
    """One pass per message: layout check, stamp, the 10 used doubles (orientation at double
    0, its covariance[0] at 4, angular velocity at 13, linear acceleration at 25), the status
    in classify's precedence (non-finite > out of range > bad orientation), the frame test.

    The doubles are read through eight float64 views of the buffer, one per byte phase (a
    message's doubles are 8-aligned within its CDR payload, not within the chunk): a view
    made per message cost half of the whole decoding."""
    phases = []
    for p in range(8):
        whole = (buffer.shape[0] - p) // 8
        phases.append(buffer[p:p + 8 * whole].view(np.float64))
    for i in range(starts.shape[0]):
        a, size = starts[i], sizes[i]
        if size < 16 or buffer[a] != 0 or buffer[a + 1] != 1:
            return False
        str_len = _u32_le(buffer, a + 12)
        first = _first_double_offset_compiled(str_len)
        if first + _IMU_DOUBLES_BYTES != size:   # the 37 doubles after the header
            return False
        stamp_ns[i] = (np.int64(np.int32(_u32_le(buffer, a + 4))) * 1_000_000_000
                       + np.int64(_u32_le(buffer, a + 8)))
        offset = a + first
        d = phases[offset % 8]
        j = offset // 8
        for k in range(4):
            values[i, k] = d[j + k]
        for k in range(3):
            values[i, 4 + k] = d[j + 13 + k]
            values[i, 7 + k] = d[j + 25 + k]
        has_orientation[i] = d[j + 4] != -1.0
        finite, in_range = True, True
        for k in range(10):
            finite = finite and math.isfinite(values[i, k])
        for k in range(3):
            in_range = in_range and abs(values[i, 4 + k]) <= rate_max \
                and abs(values[i, 7 + k]) <= force_max
        qx, qy, qz, qw = values[i, 0], values[i, 1], values[i, 2], values[i, 3]
        unit = abs(qx * qx + qy * qy + qz * qz + qw * qw - 1.0) <= q_tol
        status[i] = NON_FINITE if not finite else (
            OUT_OF_RANGE if not in_range else (BAD_ORIENTATION if not unit else OK))
        match = str_len == frame.shape[0] + 1
        if match:
            for k in range(frame.shape[0]):
                if buffer[a + 16 + k] != frame[k]:
                    match = False
                    break
        frame_matches[i] = match
    return True
