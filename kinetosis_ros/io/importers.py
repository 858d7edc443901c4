"""Flight-log importers: PX4 ULog (``pyulog``) and ArduPilot DataFlash (``pymavlink``) ->
rosbag2 MCAP with ``sensor_msgs/Imu`` in ROS frames, ready for ``kinetosis score``.

Frames (see :mod:`kinetosis_ros.models.frames`)
-------------------------------------------
Both autopilots log body vectors in FRD and attitudes as FRD relative to NED. The bag holds
REP-103/REP-145 data:

* ``angular_velocity`` = ``(p, -q, -r)`` (FRD -> FLU);
* ``linear_acceleration`` = specific force ``(x, -y, -z)`` (level at rest: ``+g`` on z);
* ``orientation`` = ``q_enu_flu = q_enu_ned * q_ned_frd * q_frd_flu`` (base_link FLU in ENU).

Timing: the IMU messages follow the gyro samples (PX4 ``vehicle_angular_velocity`` or
``sensor_combined``; ArduPilot ``IMU`` of the chosen instance); the accelerometer (when logged
separately) and the attitude are linearly interpolated onto those instants (attitude by
normalised lerp). Stamps are the autopilot's time since boot (``timestamp``/``TimeUS``, us)
plus ``start_ns`` (default 0), so that relative timing is kept exactly.

PX4 sources used: ``vehicle_angular_velocity.xyz`` (rad/s), ``vehicle_acceleration.xyz``
(m/s^2, includes gravity = specific force), ``vehicle_attitude.q`` (w, x, y, z); or, when the
first two are missing, ``sensor_combined.gyro_rad`` / ``accelerometer_m_s2``.
ArduPilot: ``IMU`` (GyrX..Z rad/s, AccX..Z m/s^2, instance ``I``/``Instance``) and ``ATT``
(Roll, Pitch, Yaw in degrees).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinetosis_ros import contract
from kinetosis_ros.errors import InputError
from kinetosis_ros.io import cdr
from kinetosis_ros.io import ros_messages as rm
from kinetosis_ros.models import frames


@dataclass
class ImuLog:
    """IMU samples in log frames: time (us since boot), FRD rates/specific force, q_ned_frd."""

    t_us: np.ndarray
    gyro_frd: np.ndarray
    accel_frd: np.ndarray
    attitude_t_us: np.ndarray
    q_ned_frd_xyzw: np.ndarray
    sources: dict


def _interp_columns(t_new, t, values):
    return np.column_stack([np.interp(t_new, t, values[:, j]) for j in range(values.shape[1])])


def to_ros_imu(log: ImuLog):
    """``(t_us, specific_force_flu, angular_velocity_flu, orientation_xyzw)`` of an ImuLog."""
    t = np.asarray(log.t_us, np.int64)
    order_ok = np.all(np.diff(t) > 0)
    if not order_ok:
        keep = np.concatenate([[True], np.diff(t) > 0])
        t, gyro, accel = t[keep], log.gyro_frd[keep], log.accel_frd[keep]
    else:
        gyro, accel = log.gyro_frd, log.accel_frd
    # Only the span where attitude is known (no extrapolation).
    inside = (t >= log.attitude_t_us[0]) & (t <= log.attitude_t_us[-1])
    if not inside.any():
        raise InputError("the attitude and the IMU samples do not overlap in time")
    t, gyro, accel = t[inside], gyro[inside], accel[inside]
    q_att = frames.quaternion_make_continuous(log.q_ned_frd_xyzw)
    q = frames.quaternion_normalize(_interp_columns(t, log.attitude_t_us, q_att))
    return (t, frames.vector_flu_from_frd(accel), frames.vector_flu_from_frd(gyro),
            frames.quaternion_enu_flu_from_ned_frd(q))


def write_imu_bag(out_path, log: ImuLog, topic="/imu", frame_id="base_link", start_ns=0):
    """Write the log as a rosbag2 MCAP directory (atomically); return a summary dict."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from kinetosis_ros.io.bags import atomic_output

    t_us, s, w, q = to_ros_imu(log)
    if t_us.size < 2:
        raise InputError("fewer than two IMU samples inside the attitude time span")
    stamps = int(start_ns) + t_us * 1000
    store = rm.default_typestore()
    with atomic_output(out_path) as tmp:
        with Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conn = writer.add_connection(topic, contract.IMU, typestore=store)
            for lo in range(0, stamps.size, 50_000):
                sl = slice(lo, lo + 50_000)
                raws = cdr.imu_cdr_from_arrays(stamps[sl], frame_id, q[sl], w[sl], s[sl])
                for stamp, raw in zip(stamps[sl].tolist(), raws):
                    writer.write(conn, stamp, raw)
    duration = (t_us[-1] - t_us[0]) * 1e-6
    return {"bag": str(out_path), "topic": topic, "samples": int(t_us.size),
            "duration_s": float(duration), "rate_hz": float((t_us.size - 1) / duration),
            "sources": log.sources}


# --------------------------------------------------------------------------------------------
# PX4 ULog
# --------------------------------------------------------------------------------------------
PX4_TOPICS = ("vehicle_attitude", "vehicle_angular_velocity", "vehicle_acceleration",
              "sensor_combined")


def _require(module, extra):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise InputError(f"this importer needs {module}: pip install 'kinetosis_ros[{extra}]'") \
            from None


def read_ulog(path) -> ImuLog:
    """Read the IMU and attitude topics of a PX4 ULog file."""
    _require("pyulog", "logs")
    from pyulog import ULog

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such ULog file")
    try:
        ulog = ULog(str(path), message_name_filter_list=list(PX4_TOPICS))
    except Exception as exc:  # pyulog raises ULogException, struct/Index errors on bad files
        raise InputError(f"{path}: not a readable ULog file ({type(exc).__name__}: {exc})") \
            from None
    data = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    if "vehicle_attitude" not in data:
        raise InputError(f"{path}: no vehicle_attitude topic (found: {sorted(data) or 'none'})")
    att = data["vehicle_attitude"]
    q_wxyz = np.column_stack([att[f"q[{i}]"] for i in range(4)])
    if "vehicle_angular_velocity" in data and "vehicle_acceleration" in data:
        gyro_d, acc_d = data["vehicle_angular_velocity"], data["vehicle_acceleration"]
        t = gyro_d["timestamp"].astype(np.int64)
        gyro = np.column_stack([gyro_d[f"xyz[{i}]"] for i in range(3)]).astype(float)
        acc = _interp_columns(t, acc_d["timestamp"].astype(np.int64),
                              np.column_stack([acc_d[f"xyz[{i}]"] for i in range(3)]).astype(float))
        sources = {"gyro": "vehicle_angular_velocity", "accel": "vehicle_acceleration"}
    elif "sensor_combined" in data:
        sc = data["sensor_combined"]
        t = sc["timestamp"].astype(np.int64)
        gyro = np.column_stack([sc[f"gyro_rad[{i}]"] for i in range(3)]).astype(float)
        acc = np.column_stack([sc[f"accelerometer_m_s2[{i}]"] for i in range(3)]).astype(float)
        sources = {"gyro": "sensor_combined", "accel": "sensor_combined"}
    else:
        raise InputError(f"{path}: no vehicle_angular_velocity + vehicle_acceleration or "
                         f"sensor_combined topic (found: {sorted(data)})")
    sources["attitude"] = "vehicle_attitude"
    return ImuLog(t, gyro, acc, att["timestamp"].astype(np.int64),
                  frames.wxyz_to_xyzw(q_wxyz.astype(float)), sources)


# --------------------------------------------------------------------------------------------
# ArduPilot DataFlash
# --------------------------------------------------------------------------------------------
def read_dataflash(path, imu_instance=0) -> ImuLog:
    """Read ``IMU`` (one instance) and ``ATT`` messages of an ArduPilot DataFlash .bin log."""
    _require("pymavlink", "logs")
    from pymavlink import DFReader

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such DataFlash file")
    try:
        reader = DFReader.DFReader_binary(str(path), zero_time_base=True)
    except Exception as exc:
        raise InputError(f"{path}: not a readable DataFlash log ({type(exc).__name__}: {exc})") \
            from None
    imu, att = [], []
    while True:
        try:
            msg = reader.recv_match(type=["IMU", "ATT"])
        except Exception as exc:  # damaged tail: keep what was read
            raise InputError(f"{path}: DataFlash log damaged ({type(exc).__name__}: {exc})") \
                from None
        if msg is None:
            break
        d = msg.to_dict()
        if msg.get_type() == "IMU":
            inst = d.get("I", d.get("Instance", 0))
            if int(inst) == imu_instance:
                imu.append((d["TimeUS"], d["GyrX"], d["GyrY"], d["GyrZ"],
                            d["AccX"], d["AccY"], d["AccZ"]))
        else:
            att.append((d["TimeUS"], d["Roll"], d["Pitch"], d["Yaw"]))
    if not imu:
        raise InputError(f"{path}: no IMU messages of instance {imu_instance}")
    if not att:
        raise InputError(f"{path}: no ATT messages (attitude)")
    imu, att = np.array(imu, float), np.array(att, float)
    roll, pitch, yaw = np.radians(att[:, 1:4]).T
    return ImuLog(imu[:, 0].astype(np.int64), imu[:, 1:4], imu[:, 4:7],
                  att[:, 0].astype(np.int64), frames.quaternion_from_euler_zyx(roll, pitch, yaw),
                  {"imu": f"IMU[{imu_instance}]", "attitude": "ATT"})
