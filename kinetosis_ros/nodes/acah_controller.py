"""``acah_controller`` node: the attitude-command/attitude-hold AFCS of one design.

Subscribes

* ``odom`` (``nav_msgs/Odometry``): the rigid-body state (body twist FLU, orientation FLU in
  ENU), turned into the FRD perturbation states u v w p q r phi theta psi of the flight core;
* ``command`` (``sensor_msgs/JointState``, optional): the ACAH command, names ``w`` (heave
  velocity, m/s, body z down), ``phi``, ``theta``, ``psi`` (rad, ZYX Euler angles of the FRD body
  in NED) as perturbations from hover; missing names keep their last value (default 0 = hold
  hover).

Publishes ``controls`` (``sensor_msgs/JointState``): names ``collective``, ``lateral``,
``longitudinal``, ``pedal``; ``position`` = control perturbation from the hover trim in % of
travel; stamped with the odometry sample it answers (lock-step relies on that).

The control law is the flight core's design (kinetosis_ros.flight.design.design_preset: PI/PID
per decoupled channel at PM 60 deg and the preset's DRBs, Falb-Wolovich decoupling), stepped
once per odometry sample (:class:`~kinetosis_ros.flight.sampled.DiscreteACAH`, Tustin at
``rate_hz``).
"""
from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node

from kinetosis_ros.contract import (AXES, COMMAND_NAMES, CONTROL_NAMES, PRESET_NAMES,
                                    TOPIC_COMMAND, TOPIC_CONTROLS, TOPIC_ODOM)
from kinetosis_ros.errors import InputError
from kinetosis_ros.flight.sampled import DiscreteACAH
from kinetosis_ros.models.frames import body_state_from_odometry_scalar
from kinetosis_ros.nodes.lifecycle import run_node
from kinetosis_ros.nodes.parameters import declare
from kinetosis_ros.nodes.qos import reliable_qos


class AcahController(Node):
    """ROS adapter of the ACAH law; see the module docstring."""

    def __init__(self, **node_kwargs):
        super().__init__("acah_controller", **node_kwargs)
        self.preset = declare(self, "preset", "new", "ACAH design: " + ", ".join(PRESET_NAMES))
        rate = declare(self, "rate_hz", 100.0, "odometry (= control) rate the law is "
                       "discretised for, Hz", low=1.0, high=10000.0)
        depth = declare(self, "qos_depth", 1000, "queue depth", low=1, high=100000)
        overrides = {}
        for name, unit in (("kp", "v per unit output"), ("ki", "per s"), ("kd", "times s")):
            overrides[name] = list(declare(
                self, name, [float("nan")] * 4,
                f"{name} per axis [heave, roll, pitch, yaw] ({unit}); NaN = the preset's"))
        if self.preset not in PRESET_NAMES:
            raise InputError(f"preset {self.preset!r}: use one of {', '.join(PRESET_NAMES)}")
        from kinetosis_ros.flight.design import design_preset

        design = design_preset(self.preset)
        gains = self._gains_with_overrides(design.gains, overrides)
        self.law = DiscreteACAH(design, 1.0 / rate, gains)
        self.command = np.zeros(4)
        self.last_stamp = None
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import JointState

        qos = reliable_qos(depth)
        self.pub_controls = self.create_publisher(JointState, TOPIC_CONTROLS, qos)
        self._msg_controls = JointState()
        self._msg_controls.name = list(CONTROL_NAMES)
        self.create_subscription(Odometry, TOPIC_ODOM, self.on_odometry, qos)
        self.create_subscription(JointState, TOPIC_COMMAND, self.on_command, qos)
        summary = ", ".join(f"{a} kp={g.kp:.3g} ki={g.ki:.3g}" + (f" kd={g.kd:.3g}" if g.kd else "")
                            for a, g in self.law.gains.items())
        self.get_logger().info(f"preset {self.preset} at {rate:g} Hz: {summary}")

    @staticmethod
    def _gains_with_overrides(preset_gains, overrides):
        from dataclasses import replace

        out = {}
        for i, axis in enumerate(AXES):
            changes = {}
            for name, values in overrides.items():
                if len(values) != 4:
                    raise InputError(f"parameter {name} needs 4 values [heave, roll, pitch, yaw]")
                if np.isfinite(values[i]):
                    changes[name] = float(values[i])
            out[axis] = replace(preset_gains[axis], **changes)
        return out

    def on_command(self, msg):
        from kinetosis_ros.io.ros_messages import joint_state_to_dict

        _, values = joint_state_to_dict(msg)
        for i, name in enumerate(COMMAND_NAMES):
            if name in values:
                if not np.isfinite(values[name]):
                    self.get_logger().error(f"non-finite command {name}; ignored")
                    continue
                self.command[i] = values[name]

    def on_odometry(self, msg):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        o, v, w = msg.pose.pose.orientation, msg.twist.twist.linear, msg.twist.twist.angular
        q, v_flu, w_flu = (o.x, o.y, o.z, o.w), (v.x, v.y, v.z), (w.x, w.y, w.z)
        if self.last_stamp is not None and stamp <= self.last_stamp:
            self.get_logger().warning(f"odometry stamp {stamp * 1e-9:.6f} s not after the last "
                                      "one; sample skipped (the law steps once per sample)")
            return
        x = body_state_from_odometry_scalar(v_flu, w_flu, q)
        if not np.all(np.isfinite(x)):
            self.get_logger().error(f"non-finite odometry at {stamp * 1e-9:.6f} s; skipped")
            return
        self.last_stamp = stamp
        u = self.law.step(x, self.command)
        out = self._msg_controls
        out.header.stamp = msg.header.stamp
        out.position = [float(c) for c in u]
        self.pub_controls.publish(out)


def main(args=None):
    return run_node(AcahController, args)


if __name__ == "__main__":
    sys.exit(main())
