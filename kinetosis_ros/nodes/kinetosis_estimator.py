"""``kinetosis_estimator`` node: the kinetosis models online, on a live IMU stream.

Input: ``sensor_msgs/Imu`` on ``imu`` (REP-145), or ``nav_msgs/Odometry`` + ``geometry_msgs/
AccelStamped`` paired by stamp (parameter ``input``).  Outputs, stamped with the input samples:
``kinetosis/{conflict,fmss}/<model>``, every seat with ``cabin_file``, IN1 with ``in1`` in
``models``, and ``/diagnostics`` (docs/ros.md lists every topic, parameter and diagnostic).

A wake-up takes every IMU message waiting (raw CDR, up to ``max_batch``) and hands the samples
in order to :class:`~kinetosis_ros.models.live_estimator.LiveEstimator` (checks and counters:
docs/faults.md), which runs them as one batch through the compiled kernel and hands the outputs
back here in sample order: the same messages, stamps and order as one message per callback
(``max_batch`` 1; tested equal).  ``fmss_warn``, ``fmss_error``, ``publish_every`` and
``batch_size`` take effect when set on the running node; the others (docs/ros.md) are read-only.
"""
from __future__ import annotations

from kinetosis_ros.nodes.signals import startup_guard

with startup_guard(__name__):   # Ctrl-C during the imports: exit 0 at once
    import time

    from rclpy.node import Node

    from kinetosis_ros.contract import (FRAME_BODY, IN1_MODEL, MODEL_NAMES, TOPIC_ACCEL, TOPIC_CONFLICT, TOPIC_DIAGNOSTICS,
                                        TOPIC_FMSS, TOPIC_IMU, TOPIC_ODOM, model_topic,
                                        score_topic, seat_topic)
    from kinetosis_ros.errors import InputError
    from kinetosis_ros.io.cdr import Vector3StampedCdr, cdr_frame_id_other_than, imu_fields
    from kinetosis_ros.models.live_estimator import (LiveEstimator, check_thresholds,
                                                     in1_messages, seat_messages, split_models)
    from kinetosis_ros.models.streaming import StreamingEstimator
    from kinetosis_ros.nodes.lifecycle import run_node
    from kinetosis_ros.nodes.parameters import declare, declare_qos, declare_spinning, setter
    from kinetosis_ros.nodes.qos import heard, reliable_qos


class KinetosisEstimator(Node):
    """ROS adapter: IMU messages -> :class:`LiveEstimator` -> conflict, FMSS, diagnostics."""

    def __init__(self, **node_kwargs):
        super().__init__("kinetosis_estimator", **node_kwargs)
        self.input_kind = declare(self, "input", "imu", "input messages: 'imu' or 'odometry' "
                                  "(nav_msgs/Odometry + geometry_msgs/AccelStamped)")
        if self.input_kind not in ("imu", "odometry"):
            raise InputError(f"input {self.input_kind!r}: use 'imu' or 'odometry'")
        depth = declare(self, "qos_depth", 1000, "queue depth of inputs and outputs",
                        low=1, high=100000)
        qos_in = declare_qos(self, "input_qos", "sensor_data", depth, "QoS of the inputs: "
                             "'sensor_data' (best effort, matches any publisher) or "
                             "'reliable' (lock-step: no sample may be lost)")
        qos_out = declare_qos(self, "output_qos", "reliable", depth, "QoS of the model "
                              "outputs: 'reliable' (matches every subscriber) or 'sensor_data' "
                              "(best effort: less CPU per sample; a reliable subscriber gets "
                              "nothing); /diagnostics stays reliable")
        models = [m for m in declare(self, "models", list(MODEL_NAMES),
                                     "models to run: nonlinear, linear (the paper's, "
                                     "per sample), in1 (IN1's MSI, in chunks of "
                                     "seat_period_s)") if m]
        rate = declare(self, "sample_rate_hz", 0.0, "nominal input rate, Hz (0 = from the "
                       "median of the first intervals)", low=0.0, high=100000.0)
        max_gap = declare(self, "max_gap_s", 1.0, "longest gap bridged by holding the last "
                          "sample, s; longer gaps restart the models", low=0.0, high=3600.0)
        batch_size = declare(self, "batch_size", 1, "fewest samples per model call (1 = every "
                             "wake-up runs what it took; larger amortises the per-call cost)",
                             low=1, high=10000, apply=self._set_batch_size)
        self.max_batch = declare(self, "max_batch", 256, "most IMU messages taken per wake-up "
                                 "and run as one batch (1 = one message per callback, the "
                                 "one-by-one path)", low=1, high=100000)
        self.publish_every = declare(self, "publish_every", 1, "publish outputs for every n-th "
                                     "sample (the models always run on every sample)",
                                     low=1, high=10000, apply=setter(self, "publish_every"))
        self.fmss_warn = declare(self, "fmss_warn", 5.0, "FMSS above which diagnostics warn "
                                 "(at most fmss_error)", low=0.0, high=20.0,
                                 apply=setter(self, "fmss_warn", lambda v: check_thresholds(
                                     v, self.fmss_error)))
        self.fmss_error = declare(self, "fmss_error", 10.0, "FMSS above which diagnostics "
                                  "report an error (at least fmss_warn)", low=0.0, high=20.0,
                                  apply=setter(self, "fmss_error", lambda v: check_thresholds(
                                      self.fmss_warn, v, "fmss_error")))
        check_thresholds(self.fmss_warn, self.fmss_error)
        self.cpus = declare_spinning(self)   # executor, busy_poll, thread_priority, cpu_affinity
        self.frame_id = declare(self, "imu_frame_id", FRAME_BODY, "frame_id the IMU samples "
                                "must have (base_link = head frame); others are used as if in "
                                "it, counted and diagnosed (no tf2); '' accepts any")
        self._other_frame = cdr_frame_id_other_than(self.frame_id)
        diag_period = declare(self, "diagnostics_period_s", 1.0, "diagnostics period, s of "
                              "input stamps (node clock while no input arrives)",
                              low=0.01, high=3600.0)
        models, run_in1 = split_models(models)
        cabin_file = declare(self, "cabin_file", "", "cabin YAML (seats and IMU position, "
                             "base_link m; e.g. config/cabin.yaml): also every seat; '' = none")
        self.seat_period_s = declare(self, "seat_period_s", 0.1, "with a cabin or in1: seat "
                                     "and IN1 outputs every this many s of input stamps (run "
                                     "in chunks)", low=0.001, high=3600.0)
        cabin = None
        if cabin_file:
            from kinetosis_ros.io.cabin import load_cabin

            cabin = load_cabin(cabin_file)
        self.core = StreamingEstimator(models, rate, max_gap, cabin=cabin, in1=run_in1)
        self.core.warm_up()
        self.live = LiveEstimator(self.core, self, diag_period, self.seat_period_s, batch_size)
        self._create_outputs(models, cabin, run_in1, qos_out, reliable_qos(depth))
        from geometry_msgs.msg import AccelStamped
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import Imu

        if self.input_kind == "imu":   # raw: CDR bytes, no rclpy Imu object per message
            self._imu_type = Imu
            self._imu_sub = self.create_subscription(Imu, TOPIC_IMU, self.on_imu, qos_in,
                                                     raw=True)
        else:   # the two halves of a sample, paired by stamp in LiveEstimator
            from kinetosis_ros.io.ros_messages import accel_to_arrays, odometry_to_arrays

            self.create_subscription(Odometry, TOPIC_ODOM, lambda m: self._half(
                self.live.odometry, *(odometry_to_arrays(m)[i] for i in (0, 2, 4))), qos_in)
            self.create_subscription(AccelStamped, TOPIC_ACCEL, lambda m: self._half(
                self.live.accel, *accel_to_arrays(m)[0:2]), qos_in)
        self._n_published = 0
        self.create_timer(diag_period, self.on_diagnostics_timer)

    def _create_outputs(self, models, cabin, run_in1, qos, diagnostics_qos):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Vector3Stamped

        from kinetosis_ros.io.ros_messages import rclpy_types

        self.types = rclpy_types()
        pub = (lambda topic: self.create_publisher(Vector3Stamped, topic, qos))
        self.pub_conflict = {m: pub(TOPIC_CONFLICT[m]) for m in models}
        self.pub_fmss = {m: pub(TOPIC_FMSS[m]) for m in models}
        self.pub_diag = self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS,
                                              diagnostics_qos)
        self.pub_seat = {(seat, m): pub(seat_topic(seat, m))
                         for seat in (cabin.names if cabin else ()) for m in models}
        self.pub_in1 = {"msi": pub(score_topic(IN1_MODEL)),
                        "conflict": pub(model_topic("conflict", IN1_MODEL))} if run_in1 else {}
        # Outputs are serialised by one struct call and published as bytes (a Vector3Stamped
        # on the wire): cheaper than filling rclpy message objects for rclpy to convert.
        self._cdr_out = Vector3StampedCdr(FRAME_BODY)

    def _set_batch_size(self, value):
        self.live.batch_size = value

    # -- inputs -------------------------------------------------------------------------------
    def on_imu(self, msg):
        """A wake-up: this ``sensor_msgs/Imu`` (CDR bytes or a message object) and every one
        waiting behind it (when its successor is due: ``behind``), up to ``max_batch``."""
        t0 = time.perf_counter()
        batched = self.max_batch > 1
        self._take_imu(msg, batched)
        n = 1
        if batched and self.live.behind(time.time_ns()):
            handle = self._imu_sub.handle
            with handle:
                while n < self.max_batch:
                    taken = handle.take_message(self._imu_type, True)
                    if taken is None:
                        break
                    self._take_imu(taken[0], True)
                    n += 1
        self.live.end_batch(t0, n)

    def _take_imu(self, msg, batched):
        try:
            fields = imu_fields(msg, self._imu_type)
        except InputError as exc:
            self.live.reject("malformed", str(exc))
            return
        frame = self._other_frame(msg) if self.frame_id and isinstance(msg, bytes) else None
        self.live.accept_imu(fields, frame, self.frame_id, batched)

    def _half(self, accept, *fields):
        """Odometry (stamp, q, w) or AccelStamped (stamp, a): a sample once both are in."""
        t0 = time.perf_counter()
        if accept(*fields):
            self.live.end_batch(t0)

    def on_diagnostics_timer(self):   # diagnostics on the node clock when no input came
        self.live.timer(lambda: self.get_clock().now().nanoseconds,
                        self.get_parameter("use_sim_time").value)

    # -- outputs (LiveEstimator's sink) -------------------------------------------------------
    def one(self, stamp, step):
        """One sample of the hot path, without building arrays."""
        self._n_published += 1
        if (self._n_published - 1) % self.publish_every:
            return
        encode = self._cdr_out.encoder(stamp)
        for m, (c, fmss, drive, norm) in step.items():
            heard(self.pub_conflict[m])(encode(c[0], c[1], c[2]))
            heard(self.pub_fmss[m])(encode(fmss, norm, drive))

    def outputs(self, out):
        """A batch of samples, in order: the same messages as :meth:`one` for each."""
        if out is None:
            return
        encode = self._cdr_out.encode
        rows = [(heard(self.pub_conflict[m]), heard(self.pub_fmss[m]),
                 out[m]["conflict"].tolist(), out[m]["fmss"].tolist(), out[m]["norm"].tolist(),
                 out[m]["drive"].tolist()) for m in self.core.model_names]
        for i, stamp in enumerate(out["stamp_ns"].tolist()):
            self._n_published += 1
            if (self._n_published - 1) % self.publish_every:
                continue
            for publish_conflict, publish_fmss, conflict, fmss, norm, drive in rows:
                publish_conflict(encode(stamp, *conflict[i]))
                publish_fmss(encode(stamp, fmss[i], norm[i], drive[i]))

    def seats(self, out):
        if out is not None and self.pub_seat:
            self._send(self.pub_seat, seat_messages(out, self.core.cabin.names,
                                                    self.core.model_names))

    def in1(self, out):
        if out is not None and self.pub_in1:
            self._send(self.pub_in1, in1_messages(out))

    def _send(self, publishers, messages):
        encode = self._cdr_out.encode
        for key, stamp, x, y, z in messages:
            heard(publishers[key])(encode(stamp, x, y, z))

    def diagnostics(self, stamp_ns, stale=False):
        from kinetosis_ros.io.ros_messages import build_diagnostic_array, build_diagnostic_status

        statuses = [build_diagnostic_status(self.types, name, level, message, values,
                                            hardware_id=hardware_id)
                    for name, level, message, values, hardware_id in self.live.statuses(
                        stale, self.input_kind, self.frame_id or FRAME_BODY, self.fmss_warn,
                        self.fmss_error)]
        self.pub_diag.publish(build_diagnostic_array(self.types, int(stamp_ns), statuses))

    def close(self):
        """Run (and, while the context is up, publish) the samples still batched."""
        out, seats, in1 = self.live.close()
        if self.context.ok():
            self.outputs(out)
            self.seats(seats)
            self.in1(in1)


def main(args=None):
    return run_node(KinetosisEstimator, args)


if __name__ == "__main__":
    from kinetosis_ros.nodes.lifecycle import exit_node_process

    exit_node_process(main())
