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
    ok = _imu_batch_kernel(batch.buffer, batch.starts, batch.sizes,
                           np.frombuffer(frame_id_bytes, np.uint8),
                           float(limits.angular_velocity_radps), float(limits.specific_force_mps2),
                           float(limits.quaternion_norm_sq_tolerance), out.stamp_ns, out.values,
                           out.has_orientation, out.status, out.frame_matches)
    return out if ok else None


@njit(cache=True)
def _imu_batch_kernel(buffer, starts, sizes, frame, rate_max, force_max, q_tol,
                      stamp_ns, values, has_orientation, status, frame_matches):
    """One pass per message: layout check, stamp, the 10 used doubles (orientation at double
    0, its covariance[0] at 4, angular velocity at 13, linear acceleration at 25), the status
    in classify's precedence (non-finite > out of range > bad orientation), the frame test."""
    for i in range(starts.shape[0]):
        a, size = starts[i], sizes[i]
        if size < 16 or buffer[a] != 0 or buffer[a + 1] != 1:
            return False
        str_len = buffer[a + 12:a + 16].view(np.uint32)[0]
        first = _first_double_offset_compiled(str_len)
        if first + _IMU_DOUBLES_BYTES != size:   # the 37 doubles after the header
            return False
        stamp_ns[i] = (np.int64(buffer[a + 4:a + 8].view(np.int32)[0]) * 1_000_000_000
                       + np.int64(buffer[a + 8:a + 12].view(np.uint32)[0]))
        d = buffer[a + first:a + size].view(np.float64)
        for k in range(4):
            values[i, k] = d[k]
        for k in range(3):
            values[i, 4 + k] = d[13 + k]
            values[i, 7 + k] = d[25 + k]
        has_orientation[i] = d[4] != -1.0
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
