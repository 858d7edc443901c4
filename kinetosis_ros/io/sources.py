"""Input sources of ``kinetosis score``: which topics feed the models and how they decode.

Two kinds of source (SPEC section 1, REP-145):

* ``sensor_msgs/Imu`` with orientation, angular velocity and specific force (one topic);
* ``nav_msgs/Odometry`` (orientation in ENU, body angular velocity in FLU) plus an
  acceleration topic (``geometry_msgs/AccelStamped`` or ``AccelWithCovarianceStamped``) whose
  linear part is the kinematic acceleration of ``base_link``; in a body frame it is used as is,
  in a world frame (``odom``, ``map``, ``world``, ``earth``) it is rotated into the body first.
  The specific force is then ``s = a - R^T (0, 0, -g)`` (what an ideal IMU reads).

Topic auto-detection: with no topic option, the single Imu topic is used; with none, the single
Odometry (+ single Accel) pair; anything else is an InputError listing the candidates.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinetosis_ros import contract
from kinetosis_ros.contract import WORLD_FRAMES
from kinetosis_ros.errors import InputError
from kinetosis_ros.io import cdr
from kinetosis_ros.io.cdr import distinct
from kinetosis_ros.io import ros_messages as rm
from kinetosis_ros.models.jit import numba_wanted
from kinetosis_ros.models.validity import BAD_ORIENTATION, OK, WRONG_FRAME, classify

ACCEL_TYPES = (contract.ACCEL_STAMPED, contract.ACCEL_WITH_COVARIANCE_STAMPED)


@dataclass
class Decoded:
    """One decoded batch of a stream: stamps, value rows, validity.

    ``status`` is the :mod:`kinetosis_ros.models.validity` code of each row (0 = usable);
    ``finite`` is ``status == 0`` (the name predates the range checks).
    """

    t_ns: np.ndarray
    log_ns: np.ndarray
    values: np.ndarray
    finite: np.ndarray
    has_orientation: np.ndarray | None = None
    status: np.ndarray | None = None


@dataclass(frozen=True)
class StreamSpec:
    topic: str
    msgtype: str
    quaternion_columns: slice | None


@dataclass(frozen=True)
class SourceSpec:
    """The chosen source: its kind (``imu`` or ``odometry``) and its streams (primary first)."""

    kind: str
    streams: tuple

    @property
    def topics(self):
        return [s.topic for s in self.streams]

    @property
    def label(self):
        return self.streams[0].topic if len(self.streams) == 1 else " + ".join(self.topics)


# Value columns of each stream.
IMU_Q, IMU_W, IMU_S = slice(0, 4), slice(4, 7), slice(7, 10)
ODOM_Q, ODOM_W = slice(0, 4), slice(4, 7)


def _of_type(bag, types):
    return sorted(t for t, info in bag.topics.items() if info.msgtype in types)


def _candidates_text(bag):
    return ", ".join(f"{t} [{i.msgtype}]" for t, i in sorted(bag.topics.items())) or "none"


def select_source(bag, imu_topic=None, odom_topic=None, accel_topic=None) -> SourceSpec:
    """Pick the source topics (see module docstring); InputError names the candidates."""
    where = f"{bag.path}"
    if imu_topic is not None and odom_topic is not None:
        raise InputError("give either --imu-topic or --odom-topic, not both")
    if imu_topic is not None:
        return SourceSpec("imu", (_stream(bag, imu_topic, (contract.IMU,), IMU_Q),))
    if odom_topic is not None:
        return _odometry_source(bag, odom_topic, accel_topic)
    imus = _of_type(bag, (contract.IMU,))
    if len(imus) == 1:
        return SourceSpec("imu", (_stream(bag, imus[0], (contract.IMU,), IMU_Q),))
    if len(imus) > 1:
        raise InputError(f"{where}: {len(imus)} sensor_msgs/Imu topics ({', '.join(imus)}); "
                         "choose one with --imu-topic")
    odoms = _of_type(bag, (contract.ODOMETRY,))
    if len(odoms) == 1:
        return _odometry_source(bag, odoms[0], accel_topic)
    if len(odoms) > 1:
        raise InputError(f"{where}: {len(odoms)} nav_msgs/Odometry topics ({', '.join(odoms)}); "
                         "choose one with --odom-topic (and --accel-topic)")
    raise InputError(f"{where}: no sensor_msgs/Imu or nav_msgs/Odometry topic to score "
                     f"(topics: {_candidates_text(bag)})")


def _stream(bag, topic, types, quaternion_columns):
    info = bag.topics.get(topic)
    if info is None:
        raise InputError(f"{bag.path}: no topic {topic} (topics: {_candidates_text(bag)})")
    if info.msgtype not in types:
        raise InputError(f"{bag.path}: topic {topic} has type {info.msgtype}, expected "
                         f"{' or '.join(types)}")
    return StreamSpec(topic, info.msgtype, quaternion_columns)


def _odometry_source(bag, odom_topic, accel_topic):
    odom = _stream(bag, odom_topic, (contract.ODOMETRY,), ODOM_Q)
    if accel_topic is None:
        accels = _of_type(bag, ACCEL_TYPES)
        if len(accels) != 1:
            raise InputError(
                f"{bag.path}: nav_msgs/Odometry needs one acceleration topic "
                f"(geometry_msgs/AccelStamped or AccelWithCovarianceStamped); found "
                f"{len(accels)}{': ' + ', '.join(accels) if accels else ''}; use --accel-topic")
        accel_topic = accels[0]
    return SourceSpec("odometry", (odom, _stream(bag, accel_topic, ACCEL_TYPES, None)))


# --------------------------------------------------------------------------------------------
# decoding
# --------------------------------------------------------------------------------------------
def decode(bag, stream: StreamSpec, batch) -> Decoded:
    """Decode the messages of one stream, a :class:`~kinetosis_ros.io.mcap_batch.MessageBatch`
    (Imu: all at once from the CDR bytes; other types, other encodings and irregular layouts
    through the generic deserialiser)."""
    log_ns = batch.log_ns
    if stream.msgtype == contract.IMU:
        fused = _decode_imu_compiled(bag, stream, batch) \
            if bag.is_cdr and len(batch) and numba_wanted() else None
        if fused is not None:
            return fused
        arrays = cdr.imu_cdr_batch_to_arrays(batch) if bag.is_cdr else None
        if arrays is None:
            msgs, log_ns = _deserialize_all(bag, batch.raws(), log_ns, contract.IMU)
            arrays = rm.imu_messages_to_arrays(msgs)
            frames, which = distinct([m.header.frame_id for m in msgs])
        else:
            frames, which = cdr.cdr_batch_frame_ids(batch)
        values = np.concatenate([arrays.orientation_xyzw, arrays.angular_velocity_flu,
                                 arrays.specific_force_flu], axis=1)
        status = classify(values[:, IMU_Q], values[:, IMU_W], values[:, IMU_S])
        # REP-145 "no orientation" is handled by the --no-orientation policy, not here.
        no_q = ~np.asarray(arrays.has_orientation, bool)
        status[no_q & (status == BAD_ORIENTATION)] = OK
        if frames:
            # The stream's frame is its first message's; another one cannot be mixed in.
            expected = bag.stream_frames.setdefault(stream.topic, frames[which[0]])
            wrong = np.array([f != expected for f in frames], bool)[which]
            status[wrong & (status == OK)] = WRONG_FRAME
        return Decoded(arrays.stamp_ns, log_ns, values, status == OK, arrays.has_orientation,
                       status)
    msgs, log_ns = _deserialize_all(bag, batch.raws(), log_ns, stream.msgtype)
    if stream.msgtype == contract.ODOMETRY:
        rows = [rm.odometry_to_arrays(m) for m in msgs]
        t = np.array([r[0] for r in rows], dtype=np.int64)
        values = np.array([np.concatenate([r[2], r[4]]) for r in rows]).reshape(-1, 7)
        status = classify(values[:, ODOM_Q], values[:, ODOM_W])
    else:
        rows = [rm.accel_to_arrays(m) for m in msgs]
        t = np.array([r[0] for r in rows], dtype=np.int64)
        world = np.array([m.header.frame_id.lstrip("/") in WORLD_FRAMES for m in msgs], bool)
        values = np.column_stack([np.array([r[1] for r in rows]).reshape(-1, 3), world])
        status = classify(specific_force=values[:, :3])
    return Decoded(t, log_ns, values, status == OK, status=status)


def _decode_imu_compiled(bag, stream, batch):
    """:func:`decode` of a CDR Imu batch in one compiled pass (``io.imu_batch``), or None
    (not the plain layout: the numpy and generic paths decide).  The frame test compares
    bytes; a message whose bytes differ is compared as text, as the other paths do."""
    from kinetosis_ros.io.imu_batch import imu_cdr_batch_classified

    expected = bag.stream_frames.get(stream.topic)
    if expected is None:
        start, size = int(batch.starts[0]), int(batch.sizes[0])
        expected = cdr.cdr_header_frame_id(batch.buffer[start:start + size].tobytes())
        if expected is None:
            return None
    d = imu_cdr_batch_classified(batch, expected.encode("utf-8"))
    if d is None:
        return None
    bag.stream_frames.setdefault(stream.topic, expected)
    status = d.status
    status[~d.has_orientation & (status == BAD_ORIENTATION)] = OK   # REP-145: see decode
    other = np.flatnonzero(~d.frame_matches)
    if other.size:
        frames = [cdr.cdr_header_frame_id(raw) for raw in batch.select(other).raws()]
        wrong = other[np.array([f != expected for f in frames], bool)]
        status[wrong[status[wrong] == OK]] = WRONG_FRAME
    return Decoded(d.stamp_ns, batch.log_ns, d.values, status == OK, d.has_orientation, status)


def _deserialize_all(bag, raws, log_ns, msgtype):
    """Messages and their log times; an undecodable message (damaged payload) is dropped and
    counted on the bag (``bag.malformed``), which labels the result partial."""
    msgs, keep = [], []
    for i, raw in enumerate(raws):
        try:
            msgs.append(bag.deserialize(raw, msgtype))
            keep.append(i)
        except InputError as exc:
            bag.note_malformed(int(log_ns[i]), str(exc))
    return msgs, log_ns[keep]
