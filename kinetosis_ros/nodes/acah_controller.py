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

Fail-safe: when no odometry arrived for ``input_timeout_s`` (wall clock), the controller holds
neutral controls (0 % = the hover trim, stamped with the last odometry stamp, so that a
lock-step plant never takes them for a sample's answer) and reports ERROR on ``/diagnostics``
(status ``acah_controller: loop``, once a second) until odometry comes back, then OK once; a
source that starts again from an earlier stamp (plant restarted) restarts the control law.

The control law is the flight core's design (kinetosis_ros.flight.design.design_preset: PI/PID
per decoupled channel at PM 60 deg and the preset's DRBs, Falb-Wolovich decoupling), stepped
once per odometry sample (:class:`~kinetosis_ros.flight.sampled.DiscreteACAH`, Tustin at
``rate_hz``).
"""
from __future__ import annotations

from kinetosis_ros.nodes.signals import startup_guard

with startup_guard(__name__):   # Ctrl-C during the imports: exit 0 at once
    import sys
    import time

    import numpy as np
    from rclpy.node import Node

    from kinetosis_ros.contract import (AXES, COMMAND_NAMES, CONTROL_NAMES, PRESET_NAMES,
                                        TOPIC_COMMAND, TOPIC_CONTROLS, TOPIC_DIAGNOSTICS,
                                        TOPIC_ODOM)
    from kinetosis_ros.errors import InputError
    from kinetosis_ros.flight.sampled import DiscreteACAH, InputTimeout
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

        self.input_timeout_s = declare(self, "input_timeout_s", 0.5, "no odometry for this long "
                                       "(wall s): hold neutral controls, report ERROR",
                                       low=0.01, high=3600.0)
        self.odom_watch = InputTimeout(self.input_timeout_s)
        self._next_diag = 0.0
        self.stale = False
        self.counts = dict(odometry=0, skipped=0, non_finite=0, stale_periods=0, restarts=0)
        qos = reliable_qos(depth)
        self.pub_controls = self.create_publisher(JointState, TOPIC_CONTROLS, qos)
        self._msg_controls = JointState()
        self._msg_controls.name = list(CONTROL_NAMES)
        self.create_subscription(Odometry, TOPIC_ODOM, self.on_odometry, qos)
        self.create_subscription(JointState, TOPIC_COMMAND, self.on_command, qos)
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.clock import Clock, ClockType

        self.pub_diag = self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, qos)
        steady = Clock(clock_type=ClockType.STEADY_TIME)   # staleness is wall time, also in sim
        self.create_timer(min(0.1, self.input_timeout_s / 2), self.on_watchdog, clock=steady)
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
        if self.last_stamp is not None and stamp <= self.last_stamp and self.stale:
            # The source came back from an earlier time (plant restarted): start the law over.
            self.get_logger().warning(f"odometry restarted at {stamp * 1e-9:.6f} s: control "
                                      "law reset")
            self.law.reset()
            self.last_stamp = None
            self.counts["restarts"] += 1
        if self.last_stamp is not None and stamp <= self.last_stamp:
            self.counts["skipped"] += 1
            self.get_logger().warning(f"odometry stamp {stamp * 1e-9:.6f} s not after the last "
                                      "one; sample skipped (the law steps once per sample)")
            return
        x = body_state_from_odometry_scalar(v_flu, w_flu, q)
        if not np.all(np.isfinite(x)):
            self.counts["non_finite"] += 1
            self.get_logger().error(f"non-finite odometry at {stamp * 1e-9:.6f} s; skipped")
            return
        self.last_stamp = stamp
        self.counts["odometry"] += 1
        self.odom_watch.heard(time.monotonic())
        if self.stale:
            self.stale = False
            self.get_logger().info("odometry is back: control law active")
            self.publish_diagnostics()
        u = self.law.step(x, self.command)
        self._publish_controls(msg.header.stamp, u)

    def _publish_controls(self, stamp, u):
        out = self._msg_controls
        out.header.stamp = stamp
        out.position = [float(c) for c in u]
        self.pub_controls.publish(out)

    def on_watchdog(self):
        """Odometry stale: neutral controls (the trim) instead of the last answer."""
        if not self.odom_watch.stale(time.monotonic()):
            return      # fresh, or not started yet (the plant waits for us, nothing to hold)
        if not self.stale:
            self.stale = True
            self.counts["stale_periods"] += 1
            self.get_logger().error(f"no odometry for {self.input_timeout_s:g} s: holding "
                                    "neutral controls")
        if time.monotonic() >= self._next_diag:    # ERROR once a second while stale
            self._next_diag = time.monotonic() + 1.0
            self.publish_diagnostics()
        from builtin_interfaces.msg import Time

        sec, nanosec = divmod(int(self.last_stamp or 0), 1_000_000_000)
        self._publish_controls(Time(sec=sec, nanosec=nanosec), np.zeros(4))

    def publish_diagnostics(self):
        from kinetosis_ros.io.ros_messages import (DIAG_ERROR, DIAG_OK, build_diagnostic_array,
                                                   build_diagnostic_status, rclpy_types)

        if self.stale:
            age = self.odom_watch.age(time.monotonic())
            level, message = DIAG_ERROR, f"no odometry for {age:.1f} s: holding neutral controls"
        else:
            level, message = DIAG_OK, "ok"
        types = rclpy_types()
        status = build_diagnostic_status(types, "acah_controller: loop", level, message,
                                         {"preset": self.preset, **self.counts},
                                         hardware_id=self.preset)
        self.pub_diag.publish(build_diagnostic_array(
            types, self.get_clock().now().nanoseconds, [status]))


def main(args=None):
    return run_node(AcahController, args)


if __name__ == "__main__":
    from kinetosis_ros.nodes.lifecycle import exit_node_process

    exit_node_process(main())
