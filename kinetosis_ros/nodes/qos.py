"""QoS profiles of the kinetosis_ros nodes (rclpy)."""
from __future__ import annotations

from kinetosis_ros.errors import InputError


def reliable_qos(depth=100):
    """Reliable, volatile, keep-last ``depth``: for the closed loop and the model outputs."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=int(depth),
        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
    )


def sensor_qos(depth=100):
    """Best effort, volatile (ROS "sensor data"): matches every publisher, reliable or not."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=int(depth),
        reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
    )


def qos_named(name, depth=100):
    """``reliable`` or ``sensor_data`` -> QoSProfile (InputError otherwise)."""
    if name == "reliable":
        return reliable_qos(depth)
    if name in ("sensor_data", "best_effort"):
        return sensor_qos(depth)
    raise InputError(f"unknown QoS {name!r}: use 'reliable' or 'sensor_data'")
