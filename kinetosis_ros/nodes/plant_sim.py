"""``plant_sim`` node: the hover rotorcraft with CETI turbulence, as ROS sensor streams.

Per sample ``t_k``: ``odom`` (nav_msgs/Odometry, base_link FLU in odom ENU, REP-103), ``imu``
(sensor_msgs/Imu, REP-145 specific force), ``accel`` (geometry_msgs/AccelStamped, kinematic,
gravity excluded) and, in lock-step mode, ``/clock``; the streams and their frames are
:class:`~kinetosis_ros.flight.sampled.HoverSensors` (ROS-free), the physics is
:class:`~kinetosis_ros.flight.sampled.HoverSimulation` (the Lynx hover model, zero-order hold,
the same CETI turbulence realisation per seed as ``kinetosis study``).

Timing (parameter ``lockstep``): real time (default) runs a wall-clock timer at ``rate_hz`` and
holds the latest control input; lock-step owns time: it publishes ``/clock`` = ``t_k`` and the
odometry of ``x_k``, waits for the ``controls`` stamped ``t_k`` (``acah_controller``), then
publishes IMU and acceleration of sample ``k`` (they depend on ``u_k``) and advances, as fast as
the loop runs -- deterministic: the same seed gives the same run (docs/ros.md).
"""
from __future__ import annotations

from kinetosis_ros.nodes.signals import startup_guard

with startup_guard(__name__):   # Ctrl-C during the imports: exit 0 at once
    import time

    import numpy as np
    from rclpy.node import Node

    from kinetosis_ros.contract import (CONTROL_NAMES, FRAME_BODY, FRAME_WORLD, TOPIC_ACCEL,
                                        TOPIC_CLOCK, TOPIC_CONTROLS, TOPIC_IMU, TOPIC_ODOM,
                                        TURBULENCE_LEVELS)
    from kinetosis_ros.flight.sampled import HoverSensors, InputTimeout, LockstepWatch, SampledRun
    from kinetosis_ros.io.ros_messages import (controls_from_joint_state, fill_accel_stamped,
                                               fill_imu, fill_odometry, set_stamp)
    from kinetosis_ros.nodes.lifecycle import run_node
    from kinetosis_ros.nodes.parameters import declare, parse_topic_counts
    from kinetosis_ros.nodes.qos import reliable_qos


class PlantSim(Node):
    """ROS adapter of the hover plant; see the module docstring."""

    def __init__(self, **node_kwargs):
        super().__init__("plant_sim", **node_kwargs)
        self.rate_hz = declare(self, "rate_hz", 100.0, "sample rate, Hz", low=1.0, high=10000.0)
        duration_s = declare(self, "duration_s", 0.0, "simulated duration, s (0 = run until "
                             "stopped); the node exits when it is reached", low=0.0, high=1e7)
        self.lockstep = declare(self, "lockstep", False, "lock-step mode: publish /clock, wait "
                                "for the control input of every sample (deterministic)")
        self.seed = declare(self, "seed", 1, "turbulence random seed", low=0, high=2**31 - 1)
        self.turbulence = declare(self, "turbulence", "medium", "CETI turbulence level: "
                                  + ", ".join(TURBULENCE_LEVELS))
        scale = declare(self, "turbulence_scale", 1.0, "factor on the CETI gains",
                        low=0.0, high=100.0)
        x0 = declare(self, "initial_state", [0.0] * 9, "initial perturbation state u v w p q r "
                     "phi theta psi (FRD, m/s, rad/s, rad)")
        depth = declare(self, "qos_depth", 1000, "publisher queue depth", low=1, high=100000)
        self.wait = parse_topic_counts(declare(
            self, "wait_subscribers", [""], "lock-step start: 'topic:count' entries, wait until "
            "each of these own topics has that many matched subscriptions"), "wait_subscribers")
        self.lockstep_timeout_s = declare(self, "lockstep_timeout_s", 30.0, "lock-step: give "
                                          "up when a control input is this late (wall s)",
                                          low=0.1, high=3600.0)
        self.resend_after_s = declare(self, "resend_after_s", 5.0, "lock-step: send the "
                                      "odometry of a sample again after this long without its "
                                      "control input (a restarted controller answers it)",
                                      low=0.1, high=3600.0)
        self.controls_timeout_s = declare(self, "controls_timeout_s", 0.5, "real time: no "
                                          "control input for this long (wall s) -> neutral "
                                          "controls (the trim) until it comes back",
                                          low=0.01, high=3600.0)
        self.controls_watch = InputTimeout(self.controls_timeout_s)
        self.run = SampledRun(self.rate_hz, duration_s)     # k, stamps, end, exit code
        self.sensors = HoverSensors.lynx(self.run.dt_s, self.turbulence, self.seed, scale, x0)

        from geometry_msgs.msg import AccelStamped
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu, JointState

        self.u = np.zeros(4)            # latest control input, % (held in real time)
        qos = reliable_qos(depth)
        self.pub_odom = self.create_publisher(Odometry, TOPIC_ODOM, qos)
        self.pub_imu = self.create_publisher(Imu, TOPIC_IMU, qos)
        self.pub_accel = self.create_publisher(AccelStamped, TOPIC_ACCEL, qos)
        self.publishers_by_topic = {TOPIC_ODOM: self.pub_odom, TOPIC_IMU: self.pub_imu,
                                    TOPIC_ACCEL: self.pub_accel}
        self.create_subscription(JointState, TOPIC_CONTROLS, self.on_controls, qos)
        # Messages are preallocated and filled in place (publish serialises synchronously).
        self._msg_odom = Odometry()
        self._msg_odom.header.frame_id, self._msg_odom.child_frame_id = FRAME_WORLD, FRAME_BODY
        self._msg_imu = Imu()
        self._msg_imu.header.frame_id = FRAME_BODY
        self._msg_accel = AccelStamped()
        self._msg_accel.header.frame_id = FRAME_BODY
        self._msg_clock = Clock()
        if self.lockstep:
            self.pub_clock = self.create_publisher(Clock, TOPIC_CLOCK, qos)
            self.publishers_by_topic[TOPIC_CLOCK.lstrip("/")] = self.pub_clock
        self.watch = LockstepWatch(self.resend_after_s, self.lockstep_timeout_s)
        self._start_timer = self.create_timer(0.02, self.on_start_timer)
        self.get_logger().info(
            f"{'lock-step' if self.lockstep else 'real-time'} at {self.rate_hz:g} Hz, "
            f"turbulence {self.turbulence} x{scale:g}, seed {self.seed}, "
            f"duration {duration_s:g} s")

    # -- one sample ---------------------------------------------------------------------------
    def publish_state(self, t_ns):
        """Odometry of x_k (does not depend on u_k)."""
        fill_odometry(self._msg_odom, t_ns, *self.sensors.odometry())
        self.pub_odom.publish(self._msg_odom)

    def publish_motion_and_advance(self, t_ns):
        """IMU and acceleration of sample k with input u_k, then x_{k+1}."""
        (s_flu, w_flu, q), (linear, angular) = self.sensors.motion(self.u)
        fill_imu(self._msg_imu, t_ns, s_flu, w_flu, q)
        self.pub_imu.publish(self._msg_imu)
        fill_accel_stamped(self._msg_accel, t_ns, linear, angular)
        self.pub_accel.publish(self._msg_accel)
        finite = self.sensors.advance(self.u)
        reached_end = self.run.advance()
        if not finite:
            self.fail(f"plant state diverged at sample {self.run.k}")
        if reached_end:
            self.finish()

    @property
    def exit_code(self):
        """The run's (:attr:`kinetosis_ros.flight.sampled.SampledRun.exit_code`)."""
        return self.run.exit_code

    # -- real time ----------------------------------------------------------------------------
    def on_realtime_timer(self):
        if self.run.done:
            return
        t_ns = self.get_clock().now().nanoseconds
        if self.run.t0_ns is None:
            self.run.t0_ns = t_ns
        if self.controls_watch.stale(time.monotonic()) and self.u.any():
            # The controller is gone: fly the trim rather than its last answer for ever.
            self.get_logger().error(f"no control input for {self.controls_timeout_s:g} s: "
                                    "neutral controls")
            self.u = np.zeros(4)
        self.publish_state(t_ns)
        self.publish_motion_and_advance(t_ns)

    # -- lock-step ----------------------------------------------------------------------------
    def on_start_timer(self):
        """Start once the peers in ``wait_subscribers`` are matched (no sample goes unheard);
        lock-step also needs the controller (a subscriber of the odometry)."""
        ready = all(pub.get_subscription_count() >= self.wait.get(topic, 0)
                    for topic, pub in self.publishers_by_topic.items())
        if self.lockstep:
            ready = ready and self.pub_odom.get_subscription_count() >= 1
        if not ready:
            return
        self._start_timer.cancel()
        if self.lockstep:
            self.run.t0_ns = 0
            self.get_logger().info("lock-step loop starts")
            self.start_sample()
        else:
            self.get_logger().info("real-time loop starts")
            self.create_timer(self.run.dt_s, self.on_realtime_timer)

    def start_sample(self):
        t_ns = self.run.stamp_ns(self.run.k)
        set_stamp(self._msg_clock.clock, t_ns)
        self.pub_clock.publish(self._msg_clock)
        self.publish_state(t_ns)
        self.watch.start(time.monotonic())
        if self._watchdog is None:
            self._watchdog = self.create_timer(1.0, self.on_watchdog)

    _watchdog = None

    def on_watchdog(self):
        if self.run.done:
            return
        resend, give_up, waited = self.watch.poll(time.monotonic())
        if resend:      # a controller restarted since odometry k went out never saw it
            self.get_logger().warning(f"no control input for sample {self.run.k} after "
                                      f"{waited:.1f} s: odometry sent again")
            self.pub_clock.publish(self._msg_clock)
            self.pub_odom.publish(self._msg_odom)
        if give_up:
            k = self.run.k
            self.fail(f"no control input for sample {k} (t = {self.run.stamp_ns(k) * 1e-9:.3f}"
                      f" s) within {self.lockstep_timeout_s:g} s: is acah_controller running?")

    def on_controls(self, msg):
        stamp, u, problem = controls_from_joint_state(msg, CONTROL_NAMES)
        if problem:
            self.get_logger().error(f"{problem}; ignored")
            return
        if not self.lockstep:
            self.u = u
            now = time.monotonic()
            if not self.controls_watch.active(now):     # first, or back after a silence
                self.get_logger().info("control input active")
            self.controls_watch.heard(now)
            return
        run = self.run
        if run.done or run.t0_ns is None or stamp != run.stamp_ns(run.k):
            return  # a stale or foreign input: lock-step only takes the one for sample k
        self.u = u
        self.watch.answered()
        self.publish_motion_and_advance(stamp)
        if not self.run.done:
            self.start_sample()

    # -- end ----------------------------------------------------------------------------------
    def finish(self):
        k = self.run.k
        self.get_logger().info(f"done: {k} samples, t = {k * self.run.dt_s:.3f} s simulated")

    def fail(self, reason):
        self.get_logger().error(reason)
        self.run.fail(reason)

    def wait_delivered(self, timeout_s=5.0):
        """Before exiting: let reliable subscribers acknowledge the last samples (at most
        ``timeout_s`` in all)."""
        from kinetosis_ros.nodes.lifecycle import wait_for_acks

        wait_for_acks(self.publishers_by_topic.values(), timeout_s)


def wait_delivered_when_done(node, lifecycle):
    """Drain: once the duration is reached, the last samples reach the reliable subscribers
    before the publishers go away (not after Ctrl-C: then nobody waits for them).  A run with
    a duration stopped by a signal before its end says so (exit code 128 + signal)."""
    run = node.run
    if run.done:
        node.wait_delivered()
    elif lifecycle.signalled and run.interrupt(lifecycle.flag.signum):
        node.get_logger().warning(
            f"interrupted at sample {run.k} of {run.n_samples} "
            f"(t = {run.k * run.dt_s:.3f} s of {run.duration_s:g} s)")


def main(args=None):
    return run_node(PlantSim, args, stop=lambda node: node.run.done,
                    drain=wait_delivered_when_done)


if __name__ == "__main__":
    from kinetosis_ros.nodes.lifecycle import exit_node_process

    exit_node_process(main())
