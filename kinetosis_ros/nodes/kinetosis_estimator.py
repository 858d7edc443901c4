"""``kinetosis_estimator`` node: the nonlinear and the linear kinetosis model, online.

Input (parameter ``input``):

* ``imu`` (default): ``sensor_msgs/Imu`` on ``imu`` -- REP-145 specific force, angular rate
  and orientation in base_link FLU / world ENU (the IMU path of SPEC §1);
* ``odometry``: ``nav_msgs/Odometry`` on ``odom`` (orientation, body rates) plus
  ``geometry_msgs/AccelStamped`` on ``accel`` (kinematic acceleration of base_link, gravity
  excluded, FLU).  The pair is turned into what an IMU would read (``s = a - R^T g_ENU``) and
  goes through the same path; samples are paired by identical header stamps.

Outputs per model ``m`` in ``nonlinear``/``linear`` (stamps = input sample stamps):

* ``kinetosis/conflict/<m>``: ``geometry_msgs/Vector3Stamped``, conflict dv in base_link (= head
  frame E), m/s^2;
* ``kinetosis/fmss/<m>``: ``geometry_msgs/Vector3Stamped`` with ``x`` = FMSS (0..20),
  ``y`` = |dv| (m/s^2), ``z`` = the Hill drive ``P h`` (the FMSS the lag is heading for);
* ``/diagnostics``: ``diagnostic_msgs/DiagnosticArray`` (input rate, gaps, bad samples, FMSS
  against thresholds), every ``diagnostics_period_s`` of node time.

With a cabin (parameter ``cabin_file``, e.g. config/cabin.yaml: seats and the IMU position in
base_link), every seat too, moved from the IMU by rigid-body kinematics
(:mod:`kinetosis_ros.models.cabin`):

* ``kinetosis/seats/<seat>/fmss/<m>``: ``geometry_msgs/Vector3Stamped`` as ``kinetosis/fmss/<m>``,
  every ``seat_period_s`` of input stamps (the seats run as one batch per chunk, so their cost is
  not paid per message), stamped with the chunk's last sample;
* a ``kinetosis_estimator: cabin`` status in ``/diagnostics``: the worst seat's name and FMSS
  (level against the thresholds) and every seat's FMSS per model.

With ``in1`` in ``models``, the published IN1 model too (:class:`~kinetosis_ros.models.streaming.
LiveIN1`), in chunks of ``seat_period_s`` of input stamps through the batched IN1 kernel (the
paper's models keep their one-sample path), one message per sample, stamped with the sample:

* ``kinetosis/msi/in1``: ``geometry_msgs/Vector3Stamped`` with ``x`` = MSI (%), ``y`` = |dv|
  (m/s^2), ``z`` = the Hill drive ``P h`` (P = 85 %), as ``kinetosis score``'s result bags;
* ``kinetosis/conflict/in1``: IN1's conflict dv in base_link, m/s^2;
* a ``kinetosis_estimator: msi in1`` status in ``/diagnostics``: the latest MSI.

Streaming: the models run chunk by chunk with their state passed on (NonlinearSVC's per-step
kernel is numba-compiled when numba is installed).  The models assume uniform sampling at the
nominal rate (parameter ``sample_rate_hz``, or the median of the first intervals): a missing
stretch shorter than ``max_gap_s`` is filled by holding the last sample, a longer one or a
backwards jump restarts the models; NaN/Inf, repeated and out-of-order samples, and samples
less than half a nominal interval after the last one (input faster than the nominal rate) are
dropped; an IMU frame_id other than ``imu_frame_id`` is used as is, but counted.  Every such
event is counted and reported in the diagnostics, with its count in the period's message and
WARN/ERROR level (:data:`INPUT_EVENTS`), never silently absorbed.

Parameters: ``fmss_warn``, ``fmss_error`` (fmss_warn <= fmss_error), ``publish_every`` and
``batch_size`` take effect when set on the running node (``ros2 param set``); every other
parameter is read-only (refused with the reason, see :mod:`kinetosis_ros.nodes.parameters`).
"""
from __future__ import annotations

from kinetosis_ros.nodes.signals import startup_guard

with startup_guard(__name__):   # Ctrl-C during the imports: exit 0 at once
    import sys
    import time
    from collections import deque

    import numpy as np
    from rclpy.node import Node

    from kinetosis_ros.contract import (FRAME_BODY, IN1_MODEL, MODEL_NAMES, SCORED_MODEL_NAMES,
                                        TOPIC_ACCEL, TOPIC_CONFLICT, TOPIC_DIAGNOSTICS,
                                        TOPIC_FMSS, TOPIC_IMU, TOPIC_ODOM, model_topic,
                                        score_topic, seat_topic)
    from kinetosis_ros.errors import InputError
    from kinetosis_ros.io.cdr import Vector3StampedCdr, cdr_header_frame_id, imu_from_cdr
    from kinetosis_ros.io.ros_messages import imu_to_arrays
    from kinetosis_ros.models.frames import specific_force_flu_from_accel_scalar
    from kinetosis_ros.models.streaming import RingBuffer, StreamingEstimator
    from kinetosis_ros.nodes.lifecycle import EXECUTORS, run_node
    from kinetosis_ros.nodes.parameters import declare, setter
    from kinetosis_ros.nodes.qos import qos_named, reliable_qos


INPUT_EVENTS = (
    # (counter, level, text): what the input diagnostics report when a counter grew since the
    # last diagnostics, most severe first.  One line per fault class of docs/faults.md.
    ("non_finite", "error", "{n} non-finite sample(s) dropped"),
    ("out_of_range", "error", "{n} sample(s) beyond the IMU full-scale range dropped"),
    ("model_restarts", "error", "{n} model restart(s) after a non-finite output"),
    ("held_outputs", "error", "{n} output(s) held (model output non-finite)"),
    ("bad_orientation", "error", "{n} sample(s) without a unit orientation dropped"),
    ("malformed", "error", "{n} undecodable message(s) dropped"),
    ("time_jumps", "error", "{n} time jump(s): the models restarted"),
    ("skipped", "error", "{n} sample(s) missing across the jumps (lost by the source or the "
     "transport)"),
    ("filled", "warn", "{n} sample(s) missing in {gaps} gap(s), bridged by holding the last "
     "one (lost by the source or the transport)"),
    ("out_of_order", "warn", "{n} out-of-order sample(s) dropped"),
    ("repeated", "warn", "{n} repeated stamp(s) dropped"),
    ("early", "warn", "{n} sample(s) less than half a nominal interval after the last one "
     "dropped (input faster than the nominal rate)"),
    ("foreign_frame", "warn", "{n} sample(s) in a frame other than {frame}, used as if in it "
     "(no tf2)"),
)


def input_status(counts, previous, stale=False, detail="", frame="base_link"):
    """``(level, message)`` of the input diagnostics from the counters' growth since the last
    report (``previous``): every fault of the period named with its count, most severe first,
    and the latest sample's reason as detail; OK "ok" when nothing happened in the period (the
    cumulative counters are in the status values)."""
    from kinetosis_ros.io.ros_messages import DIAG_ERROR, DIAG_OK, DIAG_WARN

    if counts["samples"] == 0:
        return DIAG_WARN, "no input yet"
    if stale:
        return DIAG_WARN, "no input during the last period"
    delta = {k: counts[k] - previous.get(k, 0) for k in counts}
    reasons, level = [], DIAG_OK
    for key, severity, text in INPUT_EVENTS:
        if delta.get(key, 0) > 0:
            reasons.append(text.format(n=delta[key], gaps=delta.get("gaps", 0), frame=frame))
            level = max(level, DIAG_ERROR if severity == "error" else DIAG_WARN)
    if not reasons:
        return DIAG_OK, "ok"
    message = "; ".join(reasons)
    return level, f"{message} (last: {detail})" if detail else message


class KinetosisEstimator(Node):
    """ROS adapter: messages -> :class:`StreamingEstimator` -> conflict, FMSS, diagnostics."""

    def __init__(self, **node_kwargs):
        super().__init__("kinetosis_estimator", **node_kwargs)
        self.input_kind = declare(self, "input", "imu", "input messages: 'imu' or 'odometry' "
                                  "(nav_msgs/Odometry + geometry_msgs/AccelStamped)")
        if self.input_kind not in ("imu", "odometry"):
            raise InputError(f"input {self.input_kind!r}: use 'imu' or 'odometry'")
        input_qos = declare(self, "input_qos", "sensor_data",
                            "QoS of the inputs: 'sensor_data' (best effort, matches any "
                            "publisher) or 'reliable' (lock-step: no sample may be lost)")
        depth = declare(self, "qos_depth", 1000, "queue depth of inputs and outputs",
                        low=1, high=100000)
        models = [m for m in declare(self, "models", list(MODEL_NAMES),
                                     "models to run: nonlinear, linear (the paper's, "
                                     "per sample), in1 (IN1's MSI, in chunks of "
                                     "seat_period_s)") if m]
        rate = declare(self, "sample_rate_hz", 0.0, "nominal input rate, Hz (0 = from the "
                       "median of the first intervals)", low=0.0, high=100000.0)
        max_gap = declare(self, "max_gap_s", 1.0, "longest gap bridged by holding the last "
                          "sample, s; longer gaps restart the models", low=0.0, high=3600.0)
        self.batch_size = declare(self, "batch_size", 1, "samples per model call (1 = lowest "
                                  "latency; larger amortises the per-call cost)", low=1, high=10000,
                                  apply=setter(self, "batch_size"))
        self.publish_every = declare(self, "publish_every", 1, "publish outputs for every n-th "
                                     "sample (the models always run on every sample)",
                                     low=1, high=10000, apply=setter(self, "publish_every"))
        self.fmss_warn = declare(self, "fmss_warn", 5.0, "FMSS above which diagnostics warn "
                                 "(at most fmss_error)", low=0.0, high=20.0,
                                 apply=setter(self, "fmss_warn", self._check_fmss_warn))
        self.fmss_error = declare(self, "fmss_error", 10.0, "FMSS above which diagnostics "
                                  "report an error (at least fmss_warn)", low=0.0, high=20.0,
                                  apply=setter(self, "fmss_error", self._check_fmss_error))
        self._check_fmss_warn(self.fmss_warn)
        self.executor_kind = declare(
            self, "executor", "auto", "executor that spins the node: 'events' (rclpy's C++ "
            "events executor, least CPU per message), 'single_threaded', or 'auto' = events "
            "unless use_sim_time (its timers do not follow /clock)")
        if self.executor_kind not in EXECUTORS:
            raise InputError(f"executor {self.executor_kind!r}: choose from {EXECUTORS}")
        self.frame_id = declare(self, "imu_frame_id", FRAME_BODY, "frame_id the IMU samples "
                                "must have (base_link = head frame); others are used as if in "
                                "it, counted and diagnosed (no tf2); '' accepts any")
        diag_period = declare(self, "diagnostics_period_s", 1.0, "diagnostics period, s of "
                              "input stamps (node clock while no input arrives)",
                              low=0.01, high=3600.0)
        for m in models:
            if m not in SCORED_MODEL_NAMES:
                raise InputError(f"models: unknown model {m!r}; choose from "
                                 f"{SCORED_MODEL_NAMES}")
        run_in1 = IN1_MODEL in models
        models = [m for m in models if m != IN1_MODEL]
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
        qos_in = qos_named(input_qos, depth)
        qos_out = reliable_qos(depth)
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import AccelStamped, Vector3Stamped
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import Imu

        from kinetosis_ros.io.ros_messages import rclpy_types

        self.types = rclpy_types()
        self.pub_conflict = {m: self.create_publisher(Vector3Stamped, TOPIC_CONFLICT[m], qos_out)
                             for m in models}
        self.pub_fmss = {m: self.create_publisher(Vector3Stamped, TOPIC_FMSS[m], qos_out)
                         for m in models}
        self.pub_diag = self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, qos_out)
        self.pub_seat = {(seat, m): self.create_publisher(Vector3Stamped, seat_topic(seat, m),
                                                          qos_out)
                         for seat in (cabin.names if cabin else ()) for m in models}
        self.pub_in1 = (self.create_publisher(Vector3Stamped, score_topic(IN1_MODEL), qos_out),
                        self.create_publisher(Vector3Stamped, model_topic("conflict", IN1_MODEL),
                                              qos_out)) if run_in1 else None
        self._next_seat_ns = None
        if self.input_kind == "imu":
            # raw: the callback gets the CDR bytes and decodes the few fields it needs
            # (ros_messages.imu_from_cdr) instead of rclpy building a whole Imu object.
            self._imu_type = Imu
            self.create_subscription(Imu, TOPIC_IMU, self.on_imu, qos_in, raw=True)
        else:
            self._odom_by_stamp = {}
            self._accel_by_stamp = {}
            self.create_subscription(Odometry, TOPIC_ODOM, self.on_odometry, qos_in)
            self.create_subscription(AccelStamped, TOPIC_ACCEL, self.on_accel, qos_in)
        self._n_published = 0
        # Outputs are serialised by one struct call and published as bytes (a Vector3Stamped on
        # the wire): cheaper than filling rclpy message objects for rclpy to convert.
        self._cdr_out = Vector3StampedCdr(FRAME_BODY)
        self._window = deque(maxlen=4096)     # (stamp_ns) of recent accepted samples
        self._latency = RingBuffer(4096)      # seconds spent per callback
        self._last_reason = ""
        self._counts_at_diag = dict(self.core.counts)   # counters at the last diagnostics
        # Diagnostics follow the input stamps (one per period of data, deterministic in
        # lock-step and in replay); the node-clock timer reports only when input stops.
        self.diag_period_ns = int(round(diag_period * 1e9))
        self._next_diag_ns = None
        self._samples_since_timer = 0
        self.create_timer(diag_period, self.on_diagnostics_timer)

    def _check_fmss_warn(self, value):
        if value > self.fmss_error:
            raise InputError(f"fmss_warn {value} above fmss_error {self.fmss_error}")

    def _check_fmss_error(self, value):
        if value < self.fmss_warn:
            raise InputError(f"fmss_error {value} below fmss_warn {self.fmss_warn}")

    # -- inputs -------------------------------------------------------------------------------
    def on_imu(self, msg):
        """One ``sensor_msgs/Imu``: CDR bytes from the raw subscription, or a message object."""
        t0 = time.perf_counter()
        try:
            fields = imu_from_cdr(msg) if isinstance(msg, bytes) else imu_to_arrays(msg)
            if fields is None:       # not plain CDR: let rclpy deserialise it
                fields = imu_to_arrays(self._deserialize(msg))
        except InputError as exc:
            self.core.counts["samples"] += 1
            self.core.counts["malformed"] += 1
            self._last_reason = str(exc)
            self._latency.append(time.perf_counter() - t0)
            return
        stamp, q, w, s, has_orientation = fields
        if self.frame_id and isinstance(msg, bytes) and \
                cdr_header_frame_id(msg) != self.frame_id:
            self.core.counts["foreign_frame"] += 1
            frame = cdr_header_frame_id(msg) or ""
            self._last_reason = (f"IMU frame_id {frame!r}, expected "
                                 f"{self.frame_id!r}")
        if not has_orientation:
            self.core.counts["samples"] += 1
            self.core.counts["bad_orientation"] += 1
            self._last_reason = "IMU without orientation (orientation_covariance[0] = -1)"
        else:
            self._accept(stamp, s, w, q)
        self._latency.append(time.perf_counter() - t0)

    def _deserialize(self, raw):
        from rclpy.serialization import deserialize_message

        try:
            return deserialize_message(raw, self._imu_type)
        except Exception as exc:   # rclpy raises plain exceptions for undecodable buffers
            raise InputError(f"undecodable sensor_msgs/Imu ({len(raw)} bytes): {exc}") from None

    def on_odometry(self, msg):
        from kinetosis_ros.io.ros_messages import odometry_to_arrays

        stamp, _, q, _, w = odometry_to_arrays(msg)
        self._odom_by_stamp[stamp] = (q, w)
        self._pair(stamp)

    def on_accel(self, msg):
        from kinetosis_ros.io.ros_messages import accel_to_arrays

        stamp, linear, _ = accel_to_arrays(msg)
        self._accel_by_stamp[stamp] = linear
        self._pair(stamp)

    def _pair(self, stamp):
        if stamp in self._odom_by_stamp and stamp in self._accel_by_stamp:
            t0 = time.perf_counter()
            q, w = self._odom_by_stamp.pop(stamp)
            a = self._accel_by_stamp.pop(stamp)
            # Unpaired halves older than this stamp never get a partner: count and drop them.
            for book in (self._odom_by_stamp, self._accel_by_stamp):
                for old in [t for t in book if t < stamp]:
                    del book[old]
                    self.core.counts["samples"] += 1
                    self.core.counts["out_of_order"] += 1
            s = specific_force_flu_from_accel_scalar(a, q, self.core.params.g_mps2) \
                if np.all(np.isfinite(q)) and abs(np.dot(q, q) - 1) < 2e-3 else a * np.nan
            self._accept(stamp, s, w, q)
            self._latency.append(time.perf_counter() - t0)

    def _accept(self, stamp, s, w, q):
        self._samples_since_timer += 1
        self._diagnostics_on_data(stamp)
        problem = self.core.push(stamp, s, w, q)
        if problem is not None:
            self._last_reason = f"{problem} sample at stamp {stamp * 1e-9:.6f} s dropped"
            return
        self._window.append(stamp)
        if self.core.pending >= self.batch_size:
            one = self.core.flush_one()
            if one is not None:
                self._publish_one(*one)
            else:
                self._publish(self.core.flush())
        if (self.pub_seat or self.pub_in1) and self._seat_due(stamp):
            self._publish(self.core.flush())
            self._publish_seats(self.core.flush_seats())
            self._publish_in1(self.core.flush_in1())

    def _seat_due(self, stamp):
        period = int(round(self.seat_period_s * 1e9))
        if self._next_seat_ns is None or stamp < self._next_seat_ns - period:
            self._next_seat_ns = stamp + period   # first sample or source restart
            return False
        if stamp < self._next_seat_ns:
            return False
        self._next_seat_ns += ((stamp - self._next_seat_ns) // period + 1) * period
        return True

    def _publish_seats(self, out):
        if out is None:
            return
        encode = self._cdr_out.encode
        stamp = out["stamp_ns"]
        for i, seat in enumerate(self.core.cabin.names):
            for m in self.core.model_names:
                self.pub_seat[(seat, m)].publish(encode(stamp, float(out["fmss"][m][i]),
                                                        float(out["norm"][m][i]),
                                                        float(out["drive"][m][i])))

    def _publish_in1(self, out):
        """IN1's chunk, one message per sample: MSI (%), |dv|, P h; and the conflict."""
        if out is None:
            return
        encode = self._cdr_out.encode
        pub_msi, pub_conflict = self.pub_in1
        for stamp, msi, norm, drive, c in zip(out["stamp_ns"].tolist(), out["msi_pct"].tolist(),
                                              out["norm"].tolist(), out["drive"].tolist(),
                                              out["conflict"].tolist()):
            pub_msi.publish(encode(stamp, msi, norm, drive))
            pub_conflict.publish(encode(stamp, *c))

    # -- outputs ------------------------------------------------------------------------------
    def _publish_one(self, stamp, step):
        """:meth:`_publish` for one sample of the hot path, without building arrays."""
        self._n_published += 1
        if (self._n_published - 1) % self.publish_every:
            return
        encode = self._cdr_out.encode
        for m, (c, fmss, drive, norm) in step.items():
            self.pub_conflict[m].publish(encode(stamp, c[0], c[1], c[2]))
            self.pub_fmss[m].publish(encode(stamp, fmss, norm, drive))

    def _publish(self, out):
        if out is None:
            return
        encode = self._cdr_out.encode
        stamps = out["stamp_ns"].tolist()
        rows = {m: (out[m]["conflict"].tolist(), out[m]["fmss"].tolist(), out[m]["norm"].tolist(),
                    out[m]["drive"].tolist()) for m in self.core.model_names}
        for i, stamp in enumerate(stamps):
            self._n_published += 1
            if (self._n_published - 1) % self.publish_every:
                continue
            for m, (conflict, fmss, norm, drive) in rows.items():
                self.pub_conflict[m].publish(encode(stamp, *conflict[i]))
                self.pub_fmss[m].publish(encode(stamp, fmss[i], norm[i], drive[i]))

    def _diagnostics_on_data(self, stamp):
        if self._next_diag_ns is None or stamp < self._next_diag_ns - self.diag_period_ns:
            self._next_diag_ns = stamp + self.diag_period_ns     # first sample or source restart
        elif stamp >= self._next_diag_ns:
            self._publish(self.core.flush())
            self.publish_diagnostics(stamp)
            periods = (stamp - self._next_diag_ns) // self.diag_period_ns + 1
            self._next_diag_ns += periods * self.diag_period_ns

    def on_diagnostics_timer(self):
        """No input for a whole period (or none yet): report it on the node clock."""
        if self._samples_since_timer == 0:
            self.publish_diagnostics(self.get_clock().now().nanoseconds, stale=True)
        self._samples_since_timer = 0

    def publish_diagnostics(self, stamp_ns, stale=False):
        from kinetosis_ros.io.ros_messages import (DIAG_ERROR, DIAG_OK, DIAG_WARN,
                                                   build_diagnostic_array,
                                                   build_diagnostic_status)

        c = self.core.counts
        window = self._window
        rate = (len(window) - 1) / ((window[-1] - window[0]) * 1e-9) \
            if len(window) > 1 and window[-1] > window[0] else 0.0
        lat_median, lat_p99 = (np.percentile(self._latency.values(), [50.0, 99.0]) * 1e3
                               if len(self._latency) else (0.0, 0.0))
        level, message = input_status(c, self._counts_at_diag, stale, self._last_reason,
                                      self.frame_id or FRAME_BODY)
        self._counts_at_diag = dict(c)
        self._last_reason = ""     # the detail belongs to this period's report only
        input_values = {
            "input": self.input_kind, "rate_hz": rate,
            "nominal_rate_hz": (1.0 / self.core.dt_s) if self.core.dt_s else 0.0,
            "max_interval_s": self.core.max_interval_s, **c,
            "callback_ms_median": float(lat_median), "callback_ms_p99": float(lat_p99),
        }
        statuses = [build_diagnostic_status(self.types, "kinetosis_estimator: input", level,
                                            message, input_values, hardware_id=self.input_kind)]
        for m in self.core.model_names:
            last = self.core.last[m]
            fmss = last[2] if last else 0.0
            lvl = DIAG_ERROR if fmss >= self.fmss_error else DIAG_WARN if fmss >= self.fmss_warn \
                else DIAG_OK
            msg = {DIAG_OK: "below thresholds", DIAG_WARN: f"FMSS {fmss:.2f} >= {self.fmss_warn}",
                   DIAG_ERROR: f"FMSS {fmss:.2f} >= {self.fmss_error}"}[lvl]
            statuses.append(build_diagnostic_status(
                self.types, f"kinetosis_estimator: fmss {m}", lvl, msg,
                {"fmss": fmss, "conflict_norm_mps2": float(np.linalg.norm(last[1])) if last else 0.0,
                 "fmss_warn": self.fmss_warn, "fmss_error": self.fmss_error}))
        if self.pub_seat:
            statuses.append(self._cabin_status(build_diagnostic_status))
        if self.pub_in1:
            statuses.append(self._in1_status(build_diagnostic_status))
        self.pub_diag.publish(build_diagnostic_array(self.types, int(stamp_ns), statuses))

    def _cabin_status(self, build_diagnostic_status):
        """Worst seat (name, FMSS) against the thresholds, and every seat's FMSS per model."""
        from kinetosis_ros.io.ros_messages import DIAG_ERROR, DIAG_OK, DIAG_WARN

        seats = self.core.seats
        worst = seats.worst() if seats is not None else None
        if worst is None:
            return build_diagnostic_status(self.types, "kinetosis_estimator: cabin", DIAG_WARN,
                                           "no seat output yet",
                                           {"seats": len(self.core.cabin.seats)})
        name, fmss = worst
        level = DIAG_ERROR if fmss >= self.fmss_error else DIAG_WARN if fmss >= self.fmss_warn \
            else DIAG_OK
        values = {"worst_seat": name, "worst_fmss": fmss, "worst_model": seats.stream.worst_model(),
                  "seats": len(self.core.cabin.seats),
                  "stamp_s": seats.last["stamp_ns"] * 1e-9}
        for i, seat in enumerate(self.core.cabin.names):
            for m in self.core.model_names:
                values[f"fmss {seat} {m}"] = float(seats.last["fmss"][m][i])
        return build_diagnostic_status(self.types, "kinetosis_estimator: cabin", level,
                                       f"worst seat {name}: FMSS {fmss:.3g}", values)

    def _in1_status(self, build_diagnostic_status):
        """IN1's latest MSI (%): informational (the FMSS thresholds do not apply to MSI)."""
        from kinetosis_ros.io.ros_messages import DIAG_OK, DIAG_WARN

        live = self.core.live_in1
        if live is None or live.last is None:
            return build_diagnostic_status(self.types, "kinetosis_estimator: msi in1", DIAG_WARN,
                                           "no IN1 output yet", {"msi_pct": 0.0})
        stamp, msi, norm, _ = live.last
        level = DIAG_WARN if live.restarts else DIAG_OK
        message = f"MSI {msi:.3g} %" + (f"; {live.restarts} chunk(s) dropped (IN1 diverged)"
                                       if live.restarts else "")
        return build_diagnostic_status(self.types, "kinetosis_estimator: msi in1", level, message,
                                       {"msi_pct": msi, "conflict_norm_mps2": norm,
                                        "stamp_s": stamp * 1e-9, "restarts": live.restarts})

    def close(self):
        """Run (and, while the context is up, publish) the samples still batched."""
        out = self.core.flush()
        seats = self.core.flush_seats() if self.pub_seat else None
        in1 = self.core.flush_in1() if self.pub_in1 else None
        if self.context.ok():
            self._publish(out)
            self._publish_seats(seats)
            self._publish_in1(in1)


def main(args=None):
    return run_node(KinetosisEstimator, args)


if __name__ == "__main__":
    from kinetosis_ros.nodes.lifecycle import exit_node_process

    exit_node_process(main())

