"""Writing rosbag2 bags that survive a crash, and repairing the ones a killed writer left.

:class:`BagWriter` writes rosbag2 (format version 9, MCAP storage, ROS 2 Jazzy types) through
``rosbags``, so ``rosbags``, the ``mcap`` tooling and ``ros2 bag info`` read it.  It closes the
pending MCAP chunk and flushes the file whenever asked (the recorder node does it every
``flush_period_s``) and whenever the chunk exceeds ``chunk_bytes``: a killed writer (SIGKILL,
power loss) leaves a file whose complete chunks hold everything up to the last flush; only the
summary section and metadata.yaml are missing.  :func:`repair_bag` rebuilds both from the
readable records (read by :mod:`kinetosis_ros.io.mcap_records`, the same scan the bag
reader falls back to); :func:`repair_main` is ``recorder --repair`` on top of it.
"""
from __future__ import annotations

import os
import shutil
import struct
import zlib
from pathlib import Path

from kinetosis_ros.errors import InputError
from kinetosis_ros.io.bags import scan_mcap
from kinetosis_ros.io.ros_messages import default_typestore, jazzy_typestore

TYPESTORE_NAME = "ROS2_JAZZY"
"""The message definitions a bag is written with (io.ros_messages.default_typestore)."""


class BagWriter:
    """rosbag2 (MCAP) writer that keeps what it wrote readable if the process dies.

    Parameters
    ----------
    path : path-like
        Bag directory to create (must not exist).
    chunk_bytes : int
        Close the pending MCAP chunk when it grows beyond this size (bytes).
    typestore : rosbags Typestore, optional
        Message definitions (default: ROS 2 Jazzy).
    compression : str
        ``none`` or ``zstd`` (compressed MCAP chunks).
    """

    def __init__(self, path, chunk_bytes=256 * 1024, typestore=None, compression="none"):
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        self.path = Path(path)
        if self.path.exists():
            raise InputError(f"bag directory {self.path} exists already (not overwriting)")
        self.typestore = typestore or default_typestore()
        self.chunk_bytes = int(chunk_bytes)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compression == "zstd":
            # MCAP chunk compression: every reader of MCAP (rosbags, mcap, ros2 bag) handles it.
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        elif compression != "none":
            raise InputError(f"compression {compression!r}: use 'none' or 'zstd'")
        self._writer.open()
        _write_chunk_crcs(self._writer.storage)
        self._connections = {}
        self.counts = {}

    @property
    def mcap_path(self):
        return self.path / f"{self.path.name}.mcap"

    def has_type(self, msgtype):
        return msgtype in self.typestore.fielddefs

    def add_topic(self, topic, msgtype, offered_qos_profiles=()):
        """Register ``topic`` of ROS type ``msgtype`` (e.g. ``sensor_msgs/msg/Imu``)."""
        if topic in self._connections:
            return
        if not self.has_type(msgtype):
            raise InputError(f"topic {topic}: message type {msgtype} unknown to the "
                             f"{TYPESTORE_NAME} typestore, cannot record it")
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore,
            offered_qos_profiles=list(offered_qos_profiles))
        self.counts[topic] = 0

    def write(self, topic, t_ns, data):
        """Append one CDR-serialised message with log time ``t_ns`` (ns)."""
        self._writer.write(self._connections[topic], int(t_ns), bytes(data))
        self.counts[topic] += 1
        if self._writer.storage.chunk.bio.tell() > self.chunk_bytes:
            self.flush()

    def flush(self):
        """Close the pending chunk (if it holds messages) and push the file to the OS."""
        storage = self._writer.storage
        if storage is None:
            return
        if storage.chunk.msgs:
            storage.close_chunk()
        storage.bio.flush()
        os.fsync(storage.bio.fileno())

    def close(self):
        """Write the MCAP summary and metadata.yaml."""
        if self._writer.storage is not None:
            self._writer.close()


_CHUNK_CRC_AT = 1 + 8 + 8 + 8 + 8
"""Byte offset of ``uncompressed_crc`` in an MCAP Chunk record: opcode (1), record length (8),
message start and end time (8 + 8), uncompressed size (8)."""


def _write_chunk_crcs(storage):
    """Make the rosbags MCAP storage write every chunk's CRC-32 of its uncompressed records.

    rosbags writes 0 ("not computed"), so a flipped bit in an uncompressed chunk, or one zstd
    still decompresses, would change a value unseen.  The CRC is patched into the record that
    rosbags has just written, at the field's place in the MCAP format, so nothing else about
    the file changes; the scan (:mod:`kinetosis_ros.io.mcap_records`), the ``mcap`` package and
    rosbags read it.
    """
    close_chunk = storage.close_chunk

    def close_chunk_with_crc():
        crc = zlib.crc32(storage.chunk.bio.getbuffer())
        start = storage.bio.tell()
        close_chunk()
        end = storage.bio.tell()
        storage.bio.seek(start + _CHUNK_CRC_AT)
        storage.bio.write(struct.pack("<I", crc))
        storage.bio.seek(end)

    storage.close_chunk = close_chunk_with_crc


# ---------------------------------------------------------------------------------------------
# Repair of a bag whose recorder was killed
# ---------------------------------------------------------------------------------------------
def bag_is_readable(path):
    """True when rosbags opens the bag directory and iterates all its messages."""
    from rosbags.highlevel import AnyReader

    try:
        with AnyReader([Path(path)]) as reader:
            for _ in reader.messages():
                pass
    except Exception:  # noqa: BLE001 - any failure means "needs repair"
        return False
    return True


def repair_bag(path):
    """Make a bag left by a killed recorder, or damaged later, readable again (MCAP summary +
    metadata.yaml).

    Every complete record of the ``.mcap`` file up to the first damage is kept (read by
    :mod:`kinetosis_ros.io.mcap_records`); a partly written or damaged chunk and everything
    after it are dropped.  A bag that lost data that way is labelled partial in its
    ``custom_data`` (:data:`kinetosis_ros.io.bags.PARTIAL_KEY`, in metadata.yaml and the MCAP
    copy of it), so ``kinetosis score`` still reports it partial after the repair.  The original
    file is kept as ``<name>.mcap.orig``; the new one is written beside it and moved in place.

    Parameters
    ----------
    path : path-like
        The bag directory.

    Returns
    -------
    dict
        ``{"repaired": bool, "messages": int, "topics": {topic: count}, "truncated": bool,
        "reason": str | None}``; ``truncated`` means data was lost (the bag is partial).

    Raises
    ------
    InputError
        No .mcap file, not MCAP, nothing readable in it, or the directory is not writable.
    """
    path = Path(path)
    if not path.is_dir():
        raise InputError(f"{path}: not a bag directory")
    mcaps = sorted(path.glob("*.mcap"))
    if not mcaps:
        raise InputError(f"{path}: no .mcap file to repair")
    if (path / "metadata.yaml").exists() and bag_is_readable(path):
        return {"repaired": False, "messages": None, "topics": None, "truncated": False,
                "reason": None}
    if not os.access(path, os.W_OK | os.X_OK):
        raise InputError(f"{path}: cannot repair: directory not writable (permission denied)")
    src = mcaps[0]
    scan, messages = scan_mcap(src)
    if scan is None:
        raise InputError(f"{src}: the MCAP file ends inside its magic: nothing to repair")
    schemas, channels, report = scan.schemas, scan.channels, scan.report
    if not channels:
        raise InputError(f"{src}: no readable channel in the MCAP file"
                         + (f" ({report.error})" if report.error else ""))
    reason = report.describe() if report.damaged else None
    tmp = path.with_name(path.name + ".repair-tmp")
    try:
        if tmp.exists():
            shutil.rmtree(tmp)
        counts = _write_repaired(tmp, schemas, channels, messages, reason)
        os.replace(src, src.with_name(src.name + ".orig"))
        os.replace(tmp / f"{tmp.name}.mcap", path / src.name)
        meta = (tmp / "metadata.yaml").read_text().replace(f"{tmp.name}.mcap", src.name)
        (tmp / "metadata.yaml").write_text(meta)
        os.replace(tmp / "metadata.yaml", path / "metadata.yaml")
    except OSError as exc:
        raise InputError(f"{path}: cannot repair: {exc.strerror or exc}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"repaired": True, "messages": sum(counts.values()), "topics": counts,
            "truncated": reason is not None, "reason": reason}


def _write_repaired(tmp, schemas, channels, messages, reason):
    """The readable messages into a new bag at ``tmp``; label it partial with ``reason``."""
    from kinetosis_ros.io.bags import PARTIAL_KEY

    typestore = jazzy_typestore()   # a copy of its own: the bag's own types get registered
    writer = BagWriter(tmp, chunk_bytes=1 << 20, typestore=typestore)
    topic_of = {}
    for cid, channel in channels.items():
        schema = schemas.get(channel.schema_id)
        msgtype = schema.name if schema is not None else None
        if msgtype is None:
            continue
        if not writer.has_type(msgtype) and schema.data:
            from rosbags.typesys import get_types_from_msg

            typestore.register(get_types_from_msg(schema.data.decode(), msgtype))
        writer.add_topic(channel.topic, msgtype)
        topic_of[cid] = channel.topic
    messages.sort(key=lambda m: m[1])
    for cid, t_ns, data in messages:
        if cid in topic_of:
            writer.write(topic_of[cid], t_ns, data)
    if reason:
        writer._writer.set_custom_data(PARTIAL_KEY, reason)
    writer.close()
    return dict(writer.counts)


def repair_main(argv, prog="recorder"):
    """``<prog> --repair BAG_DIR`` (the recorder's repair mode, ROS-free): :func:`repair_bag`,
    its result as one JSON line on stdout; returns the exit code: 0 repaired (nothing lost), 1
    repaired but data was lost to damage (the bag is labelled partial), 2 bad input, 3 internal
    error, each with one line on stderr, never a traceback."""
    import argparse
    import json
    import sys

    parser = argparse.ArgumentParser(prog=f"{prog} --repair",
                                     description="rebuild summary and metadata.yaml")
    parser.add_argument("--repair", required=True, metavar="BAG_DIR")
    ns = parser.parse_args(argv)
    try:
        result = repair_bag(ns.repair)
    except InputError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - last resort: a clear line, not a traceback
        print(f"{prog}: internal error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 3
    print(json.dumps(result))
    if result["truncated"]:
        # Exit 1: partial result, labelled in the bag (custom_data kinetosis.partial).
        print(f"{prog}: {ns.repair}: repaired, but data was lost: {result['reason']} "
              "(the bag is labelled partial)", file=sys.stderr)
        return 1
    return 0


def rosbags_qos(profile):
    """rclpy QoSProfile -> rosbags Qos (for metadata.yaml offered_qos_profiles)."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    def t(duration):
        ns = getattr(duration, "nanoseconds", 0)
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

    return Qos(QosHistory(int(profile.history)), int(profile.depth),
               QosReliability(int(profile.reliability)), QosDurability(int(profile.durability)),
               t(profile.deadline), t(profile.lifespan), QosLiveliness(int(profile.liveliness)),
               t(profile.liveliness_lease_duration), bool(profile.avoid_ros_namespace_conventions))
