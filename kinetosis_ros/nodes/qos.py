"""QoS profiles of the kinetosis_ros nodes (rclpy), and what volatile delivery allows a
publisher to skip (:func:`heard`)."""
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


def qos_named(name, depth=100, parameter="QoS"):
    """``reliable`` or ``sensor_data`` -> QoSProfile (InputError naming ``parameter``
    otherwise)."""
    if name == "reliable":
        return reliable_qos(depth)
    if name in ("sensor_data", "best_effort"):
        return sensor_qos(depth)
    raise InputError(f"{parameter} {name!r} is not a QoS: use 'reliable' or 'sensor_data'")


def _nobody(_message):
    pass


def heard(publisher):
    """``publisher.publish`` while it has subscribers, else a function that does nothing: a
    volatile topic nobody matched drops the message anyway, and asking costs 0.7 us where
    publishing to nobody costs 6 us of Fast DDS (both measured 2026-12-17, docs/bench.md)."""
    return publisher.publish if publisher.get_subscription_count() else _nobody
