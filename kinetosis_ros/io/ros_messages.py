"""Conversions between ROS messages and numpy arrays, shared by the nodes and the bag tools.

Every function here works on two kinds of message object without importing rclpy:

* rclpy messages (``sensor_msgs.msg.Imu`` ...), as the nodes receive and publish them, and
* ``rosbags`` dataclasses (``typestore.types['sensor_msgs/msg/Imu']``), as the bag tools read
  and write them.

Readers use duck typing (attribute access only). Builders take a *type resolver* -- a callable
``name -> message class`` such as :func:`rclpy_types` or :func:`typestore_types` -- and always
pass every field explicitly, which both kinds of class accept.

Frames and units (SPEC section 1, REP-103, REP-145)
---------------------------------------------------
* body vectors in ``base_link`` = FLU (x forward, y left, z up) = the model's head frame E;
* world frame ENU (``odom``/``map``); orientations are quaternions ``(x, y, z, w)`` that rotate
  body FLU vectors into world ENU;
* ``sensor_msgs/Imu.linear_acceleration`` is the specific force (the accelerometer reading,
  +g up at rest) in m/s^2, ``angular_velocity`` in rad/s, both in FLU;
* ``orientation_covariance[0] == -1`` means "no orientation" (REP-145 / sensor_msgs/Imu docs).
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass

import numpy as np

from kinetosis_ros.contract import (ACCEL_STAMPED, CLOCK, DIAG_ERROR, DIAG_OK,  # noqa: F401
                                    DIAG_STALE, DIAG_WARN, DIAGNOSTIC_ARRAY, DIAGNOSTIC_STATUS,
                                    FLOAT64, IMU, JOINT_STATE, KEY_VALUE, NS_PER_S, ODOMETRY,
                                    VECTOR3_STAMPED)


# --------------------------------------------------------------------------------------------
# type resolvers
# --------------------------------------------------------------------------------------------
def message_class(msgtype):
    """``pkg/msg/Type`` -> the rosidl (rclpy) message class (InputError when not installed)."""
    from kinetosis_ros.errors import InputError

    pkg, _, name = msgtype.partition("/msg/")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise InputError(f"message type {msgtype} is not available: {exc}") from None


def rclpy_types():
    """Resolver ``'pkg/msg/Name' -> rclpy message class`` (imports ``pkg.msg`` lazily)."""
    cache = {}

    def resolve(name: str):
        if name not in cache:
            cache[name] = message_class(name)
        return cache[name]

    return resolve


def typestore_types(typestore):
    """Resolver ``'pkg/msg/Name' -> rosbags dataclass`` from a rosbags typestore."""

    def resolve(name: str):
        return typestore.types[name]

    return resolve


def jazzy_typestore():
    """A new ROS 2 Jazzy rosbags typestore (for a caller that registers types of its own)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def default_typestore():
    """The ROS 2 Jazzy rosbags typestore (one per process; creating it costs ~50 ms)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = jazzy_typestore()
    return _TYPESTORE


_TYPESTORE = None


def message_type_name(msg) -> str:
    """``'pkg/msg/Name'`` of an rclpy message or a rosbags dataclass."""
    name = getattr(msg, "__msgtype__", None)
    if name:
        return name
    module = type(msg).__module__.split(".")[0]
    return f"{module}/msg/{type(msg).__name__}"


# --------------------------------------------------------------------------------------------
# stamps
# --------------------------------------------------------------------------------------------
def stamp_to_ns(stamp) -> int:
    """``builtin_interfaces/Time`` (``.sec``, ``.nanosec``) -> integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_sec_nanosec(ns: int) -> tuple[int, int]:
    """Integer nanoseconds -> ``(sec, nanosec)`` with ``0 <= nanosec < 1e9``."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return int(sec), int(nanosec)


def seconds_to_ns(t_s: float) -> int:
    """Seconds (float) -> integer nanoseconds, rounded to the nearest ns."""
    return int(round(float(t_s) * NS_PER_S))


def build_time(types, ns: int):
    sec, nanosec = ns_to_sec_nanosec(ns)
    return types("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def build_header(types, ns: int, frame_id: str):
    cls = types("std_msgs/msg/Header")
    extra = {"seq": 0} if "seq" in getattr(cls, "__dataclass_fields__", {}) else {}  # ROS 1 store
    return cls(stamp=build_time(types, ns), frame_id=str(frame_id), **extra)


def build_clock(types, ns: int):
    """``rosgraph_msgs/Clock`` at ``ns``."""
    return types(CLOCK)(clock=build_time(types, ns))


# --------------------------------------------------------------------------------------------
# small geometry builders
# --------------------------------------------------------------------------------------------
def _xyz(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=float)


def _xyzw(q) -> np.ndarray:
    return np.array([q.x, q.y, q.z, q.w], dtype=float)


def set_stamp(stamp, ns):
    """Fill a ``builtin_interfaces/Time`` in place (preallocated messages on the hot paths)."""
    stamp.sec, stamp.nanosec = divmod(int(ns), NS_PER_S)


def set_xyz(v, xyz):
    """Fill a Vector3 / Point in place."""
    v.x, v.y, v.z = float(xyz[0]), float(xyz[1]), float(xyz[2])


def set_xyzw(q, xyzw):
    """Fill a Quaternion in place."""
    q.x, q.y, q.z, q.w = (float(c) for c in xyzw)


def fill_odometry(msg, stamp_ns, position_enu, orientation_xyzw, linear_velocity_flu,
                  angular_velocity_flu):
    """Fill a preallocated ``nav_msgs/Odometry`` in place (frames set by the caller)."""
    set_stamp(msg.header.stamp, stamp_ns)
    set_xyz(msg.pose.pose.position, position_enu)
    set_xyzw(msg.pose.pose.orientation, orientation_xyzw)
    set_xyz(msg.twist.twist.linear, linear_velocity_flu)
    set_xyz(msg.twist.twist.angular, angular_velocity_flu)


def fill_imu(msg, stamp_ns, specific_force_flu, angular_velocity_flu, orientation_xyzw):
    """Fill a preallocated ``sensor_msgs/Imu`` in place (covariances untouched)."""
    set_stamp(msg.header.stamp, stamp_ns)
    set_xyzw(msg.orientation, orientation_xyzw)
    set_xyz(msg.angular_velocity, angular_velocity_flu)
    set_xyz(msg.linear_acceleration, specific_force_flu)


def fill_accel_stamped(msg, stamp_ns, linear, angular):
    """Fill a preallocated ``geometry_msgs/AccelStamped`` in place."""
    set_stamp(msg.header.stamp, stamp_ns)
    set_xyz(msg.accel.linear, linear)
    set_xyz(msg.accel.angular, angular)


def build_vector3(types, xyz):
    x, y, z = (float(c) for c in np.asarray(xyz, dtype=float).reshape(3))
    return types("geometry_msgs/msg/Vector3")(x=x, y=y, z=z)


def build_point(types, xyz):
    x, y, z = (float(c) for c in np.asarray(xyz, dtype=float).reshape(3))
    return types("geometry_msgs/msg/Point")(x=x, y=y, z=z)


def build_quaternion(types, xyzw):
    x, y, z, w = (float(c) for c in np.asarray(xyzw, dtype=float).reshape(4))
    return types("geometry_msgs/msg/Quaternion")(x=x, y=y, z=z, w=w)


def _covariance(values, n: int) -> np.ndarray:
    if values is None:
        return np.zeros(n * n, dtype=np.float64)
    out = np.asarray(values, dtype=np.float64).reshape(-1)
    if out.size == 1:  # scalar -> that variance on the diagonal
        return (np.eye(n) * float(out[0])).reshape(-1)
    if out.size == n:  # per-axis variances
        return np.diag(out).reshape(-1)
    if out.size != n * n:
        raise ValueError(f"covariance needs 1, {n} or {n * n} values, got {out.size}")
    return out.copy()


# --------------------------------------------------------------------------------------------
# sensor_msgs/Imu
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ImuArrays:
    """IMU samples as arrays, time axis first.

    Attributes
    ----------
    stamp_ns : (T,) int64, header stamps in ns
    orientation_xyzw : (T, 4) body FLU -> world ENU
    angular_velocity_flu : (T, 3) rad/s
    specific_force_flu : (T, 3) m/s^2 (accelerometer reading, +g up at rest)
    has_orientation : (T,) bool, False where ``orientation_covariance[0] == -1`` (REP-145)
    """

    stamp_ns: np.ndarray
    orientation_xyzw: np.ndarray
    angular_velocity_flu: np.ndarray
    specific_force_flu: np.ndarray
    has_orientation: np.ndarray

    def __len__(self):
        return int(self.stamp_ns.shape[0])

    @staticmethod
    def concatenate(parts):
        parts = list(parts)
        if not parts:
            return ImuArrays(
                np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros((0, 3)), np.zeros((0, 3)),
                np.zeros(0, bool),
            )
        return ImuArrays(*(np.concatenate([getattr(p, f) for p in parts]) for f in IMU_FIELDS))


IMU_FIELDS = ("stamp_ns", "orientation_xyzw", "angular_velocity_flu", "specific_force_flu",
               "has_orientation")


def imu_to_arrays(msg):
    """One Imu message -> ``(stamp_ns, orientation_xyzw, angular_velocity_flu,
    specific_force_flu, has_orientation)``."""
    has_orientation = float(msg.orientation_covariance[0]) != -1.0
    return (
        stamp_to_ns(msg.header.stamp),
        _xyzw(msg.orientation),
        _xyz(msg.angular_velocity),
        _xyz(msg.linear_acceleration),
        has_orientation,
    )


def imu_messages_to_arrays(msgs) -> ImuArrays:
    """A sequence of Imu messages (rclpy or rosbags) -> :class:`ImuArrays`."""
    rows = [imu_to_arrays(m) for m in msgs]
    if not rows:
        return ImuArrays.concatenate([])
    stamp, q, w, s, ok = zip(*rows)
    return ImuArrays(
        np.asarray(stamp, dtype=np.int64), np.asarray(q, float).reshape(-1, 4),
        np.asarray(w, float).reshape(-1, 3), np.asarray(s, float).reshape(-1, 3),
        np.asarray(ok, dtype=bool),
    )


def build_imu(types, stamp_ns, frame_id, orientation_xyzw, angular_velocity_flu,
              specific_force_flu, orientation_covariance=None, angular_velocity_covariance=None,
              linear_acceleration_covariance=None):
    """``sensor_msgs/Imu`` from arrays (FLU body, ENU world; see module docstring).

    ``orientation_xyzw=None`` writes the REP-145 "no orientation" marker
    (``orientation_covariance[0] = -1``, identity quaternion).
    """
    if orientation_xyzw is None:
        orientation_xyzw = (0.0, 0.0, 0.0, 1.0)
        orientation_cov = np.zeros(9)
        orientation_cov[0] = -1.0
    else:
        orientation_cov = _covariance(orientation_covariance, 3)
    return types(IMU)(
        header=build_header(types, stamp_ns, frame_id),
        orientation=build_quaternion(types, orientation_xyzw),
        orientation_covariance=orientation_cov,
        angular_velocity=build_vector3(types, angular_velocity_flu),
        angular_velocity_covariance=_covariance(angular_velocity_covariance, 3),
        linear_acceleration=build_vector3(types, specific_force_flu),
        linear_acceleration_covariance=_covariance(linear_acceleration_covariance, 3),
    )


# --------------------------------------------------------------------------------------------
# nav_msgs/Odometry, geometry_msgs/Accel*
# --------------------------------------------------------------------------------------------
def odometry_to_arrays(msg):
    """Odometry -> ``(stamp_ns, position_enu, orientation_xyzw, linear_velocity_flu,
    angular_velocity_flu)``.

    Per nav_msgs/Odometry the pose is in ``header.frame_id`` (world, ENU) and the twist in
    ``child_frame_id`` (body, FLU).
    """
    pose, twist = msg.pose.pose, msg.twist.twist
    return (
        stamp_to_ns(msg.header.stamp), _xyz(pose.position), _xyzw(pose.orientation),
        _xyz(twist.linear), _xyz(twist.angular),
    )


def build_odometry(types, stamp_ns, position_enu, orientation_xyzw, linear_velocity_flu,
                   angular_velocity_flu, frame_id="odom", child_frame_id="base_link",
                   pose_covariance=None, twist_covariance=None):
    """``nav_msgs/Odometry``: pose in ``frame_id`` (ENU), twist in ``child_frame_id`` (FLU)."""
    pose = types("geometry_msgs/msg/Pose")(
        position=build_point(types, position_enu),
        orientation=build_quaternion(types, orientation_xyzw),
    )
    twist = types("geometry_msgs/msg/Twist")(
        linear=build_vector3(types, linear_velocity_flu),
        angular=build_vector3(types, angular_velocity_flu),
    )
    return types(ODOMETRY)(
        header=build_header(types, stamp_ns, frame_id),
        child_frame_id=str(child_frame_id),
        pose=types("geometry_msgs/msg/PoseWithCovariance")(
            pose=pose, covariance=_covariance(pose_covariance, 6)),
        twist=types("geometry_msgs/msg/TwistWithCovariance")(
            twist=twist, covariance=_covariance(twist_covariance, 6)),
    )


def accel_to_arrays(msg):
    """AccelStamped or AccelWithCovarianceStamped -> ``(stamp_ns, linear, angular)``."""
    accel = msg.accel
    accel = getattr(accel, "accel", accel)  # WithCovariance nests one level deeper
    return stamp_to_ns(msg.header.stamp), _xyz(accel.linear), _xyz(accel.angular)


def build_accel_stamped(types, stamp_ns, frame_id, linear, angular=(0.0, 0.0, 0.0)):
    """``geometry_msgs/AccelStamped`` (m/s^2, rad/s^2) in ``frame_id``."""
    return types(ACCEL_STAMPED)(
        header=build_header(types, stamp_ns, frame_id),
        accel=types("geometry_msgs/msg/Accel")(
            linear=build_vector3(types, linear), angular=build_vector3(types, angular)),
    )


# --------------------------------------------------------------------------------------------
# geometry_msgs/Vector3Stamped, std_msgs/Float64
# --------------------------------------------------------------------------------------------
def vector3_stamped_to_array(msg):
    """Vector3Stamped -> ``(stamp_ns, xyz, frame_id)``."""
    return stamp_to_ns(msg.header.stamp), _xyz(msg.vector), str(msg.header.frame_id)


def build_vector3_stamped(types, stamp_ns, frame_id, xyz):
    return types(VECTOR3_STAMPED)(
        header=build_header(types, stamp_ns, frame_id), vector=build_vector3(types, xyz))


def build_float64(types, value):
    return types(FLOAT64)(data=float(value))


# --------------------------------------------------------------------------------------------
# sensor_msgs/JointState (named control channels)
# --------------------------------------------------------------------------------------------
def joint_state_to_dict(msg):
    """JointState -> ``(stamp_ns, {name: position})``."""
    positions = np.asarray(msg.position, dtype=float)
    return stamp_to_ns(msg.header.stamp), dict(zip(list(msg.name), positions.tolist()))


def controls_from_joint_state(msg, names):
    """JointState -> ``(stamp_ns, u (len(names),) or None, problem)``: the named channels'
    positions; None and the reason when one is missing or not finite."""
    stamp, values = joint_state_to_dict(msg)
    try:
        u = np.array([values[name] for name in names], float)
    except KeyError as exc:
        return stamp, None, f"controls message without channel {exc}"
    if not np.all(np.isfinite(u)):
        return stamp, None, f"non-finite control input at {stamp * 1e-9:.3f} s"
    return stamp, u, None


def build_joint_state(types, stamp_ns, names, positions, velocities=None, efforts=None,
                      frame_id=""):
    """``sensor_msgs/JointState`` with named channels (empty velocity/effort when not given)."""
    positions = np.asarray(positions, dtype=np.float64).reshape(-1)
    if len(names) != positions.size:
        raise ValueError(f"{len(names)} names but {positions.size} positions")

    def as_array(values):
        return (np.zeros(0, np.float64) if values is None
                else np.asarray(values, dtype=np.float64).reshape(-1))

    return types(JOINT_STATE)(
        header=build_header(types, stamp_ns, frame_id),
        name=[str(n) for n in names],
        position=positions,
        velocity=as_array(velocities),
        effort=as_array(efforts),
    )


# --------------------------------------------------------------------------------------------
# diagnostic_msgs/DiagnosticArray
# --------------------------------------------------------------------------------------------
def _level_field(cls, level: int):
    # rclpy represents the ``byte`` field as a length-1 bytes object, rosbags as an int.
    return bytes([int(level)]) if isinstance(getattr(cls, "OK", 0), bytes) else int(level)


def level_to_int(level) -> int:
    """DiagnosticStatus.level (bytes in rclpy, int in rosbags) -> int."""
    if isinstance(level, (bytes, bytearray)):
        return int(level[0])
    return int(level)


def build_diagnostic_status(types, name, level, message, values=None, hardware_id=""):
    """``diagnostic_msgs/DiagnosticStatus``; ``values`` is a dict, stringified per key."""
    cls = types(DIAGNOSTIC_STATUS)
    key_value = types(KEY_VALUE)
    items = [key_value(key=str(k), value=_format_value(v)) for k, v in (values or {}).items()]
    return cls(level=_level_field(cls, level), name=str(name), message=str(message),
               hardware_id=str(hardware_id), values=items)


def _format_value(value) -> str:
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.6g}"
    return str(value)


def build_diagnostic_array(types, stamp_ns, statuses):
    return types(DIAGNOSTIC_ARRAY)(header=build_header(types, stamp_ns, ""), status=list(statuses))


def diagnostic_array_to_dicts(msg):
    """DiagnosticArray -> list of ``{"name", "level", "message", "hardware_id", "values"}``."""
    return [
        {
            "name": str(s.name),
            "level": level_to_int(s.level),
            "message": str(s.message),
            "hardware_id": str(s.hardware_id),
            "values": {str(kv.key): str(kv.value) for kv in s.values},
        }
        for s in msg.status
    ]


DIAGNOSTIC_TEXT_KEYS = frozenset({"worst_seat"})
"""DiagnosticStatus keys whose values stay text even when they look like numbers (names)."""


def typed_diagnostic_value(key, text):
    """One DiagnosticStatus value (always text on the wire) as the JSON-typed value it encodes:
    'true'/'false' -> bool, '100' -> int, '99.5'/'nan' -> float, anything else as it is."""
    text = str(text)
    if key in DIAGNOSTIC_TEXT_KEYS:
        return text
    lowered = text.strip().lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    try:
        return int(lowered)
    except ValueError:
        pass
    try:
        return float(lowered)
    except ValueError:
        return text


def typed_diagnostic_values(values):
    """``{key: text}`` of a DiagnosticStatus (e.g. from :func:`diagnostic_array_to_dicts`), typed
    by :func:`typed_diagnostic_value`: the one place diagnostics become numbers for ``--json``."""
    return {str(k): typed_diagnostic_value(str(k), v) for k, v in values.items()}
