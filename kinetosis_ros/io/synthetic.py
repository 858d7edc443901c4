"""Synthetic flight data with known motion, written as bags: for tests, demos and benchmarks.

The motion is an analytic pitch oscillation plus a heave oscillation, so the rigid-body states
and their derivatives are known exactly; the IMU samples are what an ideal IMU at the head reads
(:func:`kinetosis_ros.models.frames.imu_from_body_states`). Bags are written in chunks (memory
stays flat for any duration) with the vectorised CDR encoder.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinetosis_ros import contract
from kinetosis_ros.io import cdr
from kinetosis_ros.io import ros_messages as rm


@dataclass(frozen=True)
class SineMotion:
    """theta(t) = pitch_amp sin(2 pi f t), heave acceleration wdot = heave_amp sin(2 pi f_h t).

    Attributes in rad, Hz, m/s^2 (body FRD, as the state vector ``u v w p q r phi theta psi``).
    """

    pitch_amp_rad: float = 0.05
    pitch_freq_hz: float = 0.2
    heave_amp_mps2: float = 0.5
    heave_freq_hz: float = 0.2

    def states(self, t_s):
        """``(states, state_derivatives)`` (T, 9) at times ``t_s`` (s)."""
        t = np.asarray(t_s, float)
        wp, wh = 2 * np.pi * self.pitch_freq_hz, 2 * np.pi * self.heave_freq_hz
        x = np.zeros(t.shape + (9,))
        xdot = np.zeros_like(x)
        x[..., 7] = self.pitch_amp_rad * np.sin(wp * t)          # theta
        x[..., 4] = self.pitch_amp_rad * wp * np.cos(wp * t)     # q = theta_dot (phi = 0)
        xdot[..., 7] = x[..., 4]
        xdot[..., 4] = -self.pitch_amp_rad * wp**2 * np.sin(wp * t)
        x[..., 2] = -self.heave_amp_mps2 / wh * np.cos(wh * t)   # w
        xdot[..., 2] = self.heave_amp_mps2 * np.sin(wh * t)      # wdot
        return x, xdot

    def imu(self, t_s):
        """Ideal IMU ``(specific_force_flu, angular_velocity_flu, orientation_xyzw)``."""
        from kinetosis_ros.models.frames import imu_from_body_states

        return imu_from_body_states(*self.states(t_s))


def write_imu_bag(path, duration_s, rate_hz=100.0, motion=SineMotion(), topic="/imu",
                  frame_id="base_link", storage="mcap", start_ns=1_700_000_000 * contract.NS_PER_S,
                  stamps_ns=None, chunk=50_000, transform=None, ros1=False, log_ns=None):
    """Write an IMU bag of ``motion`` and return the sample stamps' count.

    Parameters
    ----------
    path : output (rosbag2 directory; a ``.bag`` file when ``ros1``)
    duration_s, rate_hz : uniform sampling ``start_ns + k / rate_hz`` (ignored when
        ``stamps_ns`` is given)
    storage : ``mcap`` or ``sqlite3``
    stamps_ns : explicit stamps (int64), e.g. with jitter, gaps or faults
    transform : optional ``f(t_ns, s, w, q) -> (t_ns, s, w, q, has_orientation)`` applied per
        chunk to inject faults (NaN, missing orientation, ...)
    log_ns : bag log (receive) times; default the stamps. Readers return messages in log-time
        order, so faulty header stamps need their own monotonic log times.
    """
    path = Path(path)
    if stamps_ns is None:
        n = int(round(duration_s * rate_hz)) + 1
        stamps_ns = start_ns + np.rint(np.arange(n) * (1e9 / rate_hz)).astype(np.int64)
    stamps_ns = np.asarray(stamps_ns, np.int64)
    t0 = int(stamps_ns[0])
    log_ns = stamps_ns if log_ns is None else np.asarray(log_ns, np.int64)
    typestore = rm.default_typestore()
    if ros1:
        return _write_ros1(path, stamps_ns, motion, topic, frame_id, transform)
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conn = writer.add_connection(topic, contract.IMU, typestore=typestore)
        for lo in range(0, stamps_ns.size, chunk):
            t_ns, t_log = stamps_ns[lo:lo + chunk], log_ns[lo:lo + chunk]
            s, w, q = motion.imu((t_ns - t0) * 1e-9)
            has_q = np.ones(t_ns.size, bool)
            if transform is not None:
                t_ns, s, w, q, has_q = transform(t_ns, s, w, q)
            for stamp, raw in zip(t_log.tolist(),
                                  cdr.imu_cdr_from_arrays(t_ns, frame_id, q, w, s, has_q)):
                writer.write(conn, stamp, raw)
    return int(stamps_ns.size)


def _write_ros1(path, stamps_ns, motion, topic, frame_id, transform):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    types = rm.typestore_types(store)
    t0 = int(stamps_ns[0])
    with Writer(path) as writer:
        conn = writer.add_connection(topic, contract.IMU, typestore=store)
        s, w, q = motion.imu((stamps_ns - t0) * 1e-9)
        has_q = np.ones(stamps_ns.size, bool)
        if transform is not None:
            stamps_ns, s, w, q, has_q = transform(stamps_ns, s, w, q)
        for i, stamp in enumerate(stamps_ns.tolist()):
            msg = rm.build_imu(types, stamp, frame_id, q[i] if has_q[i] else None, w[i], s[i])
            writer.write(conn, stamp, store.serialize_ros1(msg, contract.IMU))
    return int(stamps_ns.size)


def rewrite_mcap(src_file, out_file, compression="zstd", chunk_size=1024 * 1024,
                 library="kinetosis_ros"):
    """Copy an MCAP file with other chunking: schemas, channels (their QoS metadata), messages
    and metadata records carried over, chunks compressed with ``compression`` ("zstd", "lz4"
    or "" ) of ``chunk_size`` bytes -- e.g. as ``ros2 bag record --storage-preset-profile
    zstd_fast`` writes them (the ``mcap`` writer)."""
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
            "": CompressionType.NONE}[compression]
    with open(src_file, "rb") as fin, open(out_file, "wb") as fout:
        writer = Writer(fout, compression=kind, chunk_size=chunk_size)
        writer.start(profile="ros2", library=library)
        for record in StreamReader(fin, skip_magic=False).records:
            if isinstance(record, Schema):
                writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel):
                writer.register_channel(record.topic, record.message_encoding, record.schema_id,
                                        record.metadata)
            elif isinstance(record, Message):
                writer.add_message(record.channel_id, record.log_time, record.data,
                                   record.publish_time, record.sequence)
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, record.metadata)
        writer.finish()
