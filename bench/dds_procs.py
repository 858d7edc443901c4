#!/usr/bin/env python3
"""Processes of the DDS benchmark (case ``estimator_dds``), one per role::

    python bench/dds_procs.py publisher OUT.json --duration S --rate HZ --ready FILE
    python bench/dds_procs.py listener OUT.json --ready FILE
    python bench/dds_procs.py estimator OUT.json [--ros-args ...]

* publisher: ``sensor_msgs/Imu`` on ``imu`` (reliable), stamps on the nominal grid
  ``t0 + k / rate`` (system clock), each published as soon as its time has come; it records
  how late every publish was;
* listener: ``kinetosis/fmss/{nonlinear,linear}`` and ``/diagnostics``; records each FMSS
  message's stamp, value and receive time (system clock);

  both as light as a driver and a consumer in C++ would be (``--harness light``, the default:
  the IMU messages serialised before the run, the FMSS taken in bulk every 20 ms with the
  times Fast DDS received them), because on two cores their Python per message competes with
  the node that is measured; ``--harness callbacks`` is the harness until 2026-12-17 (an rclpy
  ``Imu`` per message, a Python callback per FMSS that reads the clock);
* estimator: the ros helper's ``KinetosisEstimator`` node, unchanged except that a subclass
  times every ``on_imu`` callback (the whole per-message processing: conversion, both models,
  four publishes), records when each began (system clock: how long after its first message's
  stamp the node got to run) and writes them when the node closes.

Each writes ``OUT.json`` at its end; the environment (ROS_DOMAIN_ID, discovery range) comes from
the parent (bench/case_estimator.py).
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import struct
import sys
import time

if __package__ in (None, ""):
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

FMSS_TOPICS = {"nonlinear": "kinetosis/fmss/nonlinear", "linear": "kinetosis/fmss/linear"}


def _cpu_s():
    """CPU time of this process so far (all threads: DDS's included), s."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _write(path, doc):
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        json.dump(doc, f)
    os.replace(tmp, path)


# ---------------------------------------------------------------------------------------------
def publisher(out, duration_s, rate_hz, ready, depth, harness="light"):
    """``harness`` 'light': every message serialised before the run, published as CDR bytes
    (what a driver in C++ costs: a copy); 'callbacks': an rclpy ``Imu`` filled and converted
    per message, as until 2026-12-17."""
    import rclpy
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Imu

    from bench.common import imu_arrays
    from kinetosis_ros.nodes.qos import reliable_qos

    _, s, w, q = imu_arrays(duration_s, rate_hz)
    n = s.shape[0]
    rclpy.init()
    node = rclpy.create_node("bench_imu_publisher")
    pub = node.create_publisher(Imu, "imu", reliable_qos(depth))
    deadline = time.monotonic() + 120.0
    while (pub.get_subscription_count() < 1 or not os.path.exists(ready)) \
            and time.monotonic() < deadline:
        time.sleep(0.05)
    if pub.get_subscription_count() < 1 or not os.path.exists(ready):
        _write(out, {"error": "estimator or listener never matched"})
        node.destroy_node()
        rclpy.try_shutdown()
        return 1
    time.sleep(1.0)  # let the estimator's outputs finish matching the listener too
    msg = Imu()
    msg.header.frame_id = "base_link"
    step_ns = int(round(1e9 / rate_hz))
    t0_ns = (time.time_ns() // step_ns + 50) * step_ns
    stamps = t0_ns + np.arange(n, dtype=np.int64) * step_ns
    late_ns = np.empty(n, dtype=np.int64)
    s_l, w_l, q_l = s.tolist(), w.tolist(), q.tolist()

    def fill(k):
        sec, nsec = divmod(int(stamps[k]), 1_000_000_000)
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
        o, a, lin = msg.orientation, msg.angular_velocity, msg.linear_acceleration
        o.x, o.y, o.z, o.w = q_l[k]
        a.x, a.y, a.z = w_l[k]
        lin.x, lin.y, lin.z = s_l[k]
        return msg

    serialised = None
    if harness == "light":   # serialised with t0 as above; the stamps (sec, nanosec at bytes
        serialised = [serialize_message(fill(k)) for k in range(n)]   # 4-12) set again below
        t0_ns = (time.time_ns() // step_ns + 500) * step_ns   # 0.5 s for the stamps below
        stamps = t0_ns + np.arange(n, dtype=np.int64) * step_ns
        stamp_field = struct.Struct("<iI")
        serialised = [data[:4] + stamp_field.pack(*divmod(int(t), 1_000_000_000)) + data[12:]
                      for data, t in zip(serialised, stamps.tolist())]
        first = deserialize_message(serialised[0], Imu).header.stamp
        assert first.sec * 1_000_000_000 + first.nanosec == t0_ns, "Imu stamp not at bytes 4-12"
    for k in range(n):
        target = int(stamps[k])
        now = time.time_ns()
        if target > now:
            time.sleep((target - now) * 1e-9)
        data = serialised[k] if serialised is not None else fill(k)
        late_ns[k] = time.time_ns() - target
        pub.publish(data)
    time.sleep(0.5)
    _write(out, {"n": n, "t0_ns": t0_ns, "step_ns": step_ns, "late_ns": late_ns.tolist(),
                 "cpu_s": _cpu_s(), "harness": harness})
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# ---------------------------------------------------------------------------------------------
def listener(out, ready, depth, harness="light", output_qos="reliable"):
    """``harness`` 'light': the FMSS subscriptions belong to a second node that no executor
    spins; a 20 ms timer takes what they hold, each message with the time Fast DDS received it
    (``received_timestamp``, system clock), so the listener wakes 50 times a second instead of
    at every message.  'callbacks' (as until 2026-12-17): a Python callback per message, which
    reads the clock itself.  ``output_qos``: the QoS the FMSS subscriptions ask for, the
    estimator's parameter of that name (a reliable subscription matches no best-effort
    publisher)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.executors import ExternalShutdownException

    from kinetosis_ros.nodes.qos import qos_named, reliable_qos

    rclpy.init()
    node = rclpy.create_node("bench_fmss_listener")
    records = {m: ([], [], []) for m in FMSS_TOPICS}   # stamp_ns, recv_ns, fmss
    diagnostics = []

    from kinetosis_ros.io.cdr import Vector3StampedCdr

    decode = Vector3StampedCdr.decode

    def on_fmss(model):
        stamps, recv, values = records[model]

        def callback(raw):   # raw CDR: no message object per sample (the harness stays light)
            recv.append(time.time_ns())
            stamp, x, _, _ = decode(raw)
            stamps.append(stamp)
            values.append(x)
        return callback

    def take_all():
        for model, sub in subs.items():
            stamps, recv, values = records[model]
            with sub.handle:
                while (taken := sub.handle.take_message(Vector3Stamped, True)) is not None:
                    stamp, x, _, _ = decode(taken[0])
                    recv.append(taken[1]["received_timestamp"])
                    stamps.append(stamp)
                    values.append(x)

    def on_diag(msg):
        for status in msg.status:
            if status.name.endswith(": input"):
                diagnostics.append({kv.key: kv.value for kv in status.values})

    takes = harness == "light"
    owner = rclpy.create_node("bench_fmss_taker") if takes else node
    subs = {m: owner.create_subscription(Vector3Stamped, topic, on_fmss(m),
                                         qos_named(output_qos, depth), raw=True)
            for m, topic in FMSS_TOPICS.items()}
    if takes:
        node.create_timer(0.02, take_all)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, reliable_qos(100))

    def check_ready():
        if all(sub.get_publisher_count() > 0 for sub in subs.values()) and not os.path.exists(ready):
            with open(ready, "w") as f:
                f.write("ready\n")
        # Progress for the parent, which stops the graph once everything has arrived.
        counts = {m: len(r[0]) for m, r in records.items()}
        with open(f"{ready}.progress.tmp", "w") as f:
            json.dump(counts, f)
        os.replace(f"{ready}.progress.tmp", f"{ready}.progress")

    node.create_timer(0.2, check_ready)
    try:
        # The harness must stay light so that its own backlog does not add to the latency
        # measured: rclpy's C++ events executor where it exists.
        from kinetosis_ros.nodes.lifecycle import Lifecycle, make_executor

        executor = make_executor(node, "events")[0]
        executor.add_node(node)
        while rclpy.ok(context=node.context):   # rclpy's signal handling: Ctrl-C ends it
            executor.spin_once(timeout_sec=Lifecycle.SPIN_TIMEOUT_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if takes:
            take_all()
        _write(out, {m: {"stamp_ns": r[0], "recv_ns": r[1], "fmss": r[2]}
                     for m, r in records.items()} | {"diagnostics": diagnostics,
                                                     "cpu_s": _cpu_s(), "harness": harness})
        if takes:
            owner.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# ---------------------------------------------------------------------------------------------
def estimator(out, ros_args, executor="auto", breakdown=False, variant="as-shipped"):
    """The node as shipped, started by its own ``run_node`` main loop; ``executor`` is its
    ``executor`` parameter (``auto`` as shipped)."""
    from kinetosis_ros.nodes.kinetosis_estimator import KinetosisEstimator
    from kinetosis_ros.nodes.lifecycle import run_node

    class TimedEstimator(KinetosisEstimator):
        """The node, with every IMU callback (a wake-up: the messages it took) timed from entry
        to return (perf_counter), and the system time of every nonlinear FMSS publish."""

        def __init__(self, **kwargs):
            self._durations = np.zeros(2_000_000)   # wall time per callback, s
            self._cpu = np.zeros(2_000_000)         # CPU time of this thread per callback, s
            self._messages = np.zeros(2_000_000, np.int64)   # messages taken per callback
            self._entry_ns = np.zeros(2_000_000, np.int64)   # system time at callback entry
            self._n_cb = 0
            super().__init__(**kwargs)
            gc.callbacks.append(self._on_gc)        # garbage-collector pauses, by generation
            self._gc, self._gc_t0 = {}, 0.0
            self._published_ns = np.zeros((2_000_000, 2), np.int64)   # (stamp, publish time)
            self._n_pub = 0
            pub = self.pub_fmss.get("nonlinear")
            if pub is not None:
                publish, header = pub.publish, struct.Struct("<iI")

                def timed_publish(data):
                    publish(data)
                    if self._n_pub < self._published_ns.shape[0]:
                        sec, nsec = header.unpack_from(data, 4)
                        self._published_ns[self._n_pub] = (sec * 1_000_000_000 + nsec,
                                                           time.time_ns())
                    self._n_pub += 1
                pub.publish = timed_publish

        def _on_gc(self, phase, info):
            if phase == "start":
                self._gc_t0 = time.perf_counter()
            else:
                self._gc.setdefault(str(info["generation"]), []).append(
                    time.perf_counter() - self._gc_t0)

        def on_imu(self, msg):
            if self._n_cb == 0:
                self._cpu_at_first = _cpu_s()
            c0 = time.thread_time()
            if self._n_cb < self._entry_ns.size:
                self._entry_ns[self._n_cb] = time.time_ns()
            t0 = time.perf_counter()
            before = self.core.counts["samples"]
            super().on_imu(msg)
            t1 = time.perf_counter()
            if self._n_cb < self._durations.size:
                self._durations[self._n_cb] = t1 - t0
                self._cpu[self._n_cb] = time.thread_time() - c0
                self._messages[self._n_cb] = self.core.counts["samples"] - before
            self._n_cb += 1

        if variant == "gc-freeze":
            def on_diagnostics_timer(self):
                super().on_diagnostics_timer()
                if not getattr(self, "_frozen", False):   # after start-up: imports are done
                    import gc

                    gc.collect()
                    gc.freeze()
                    self._frozen = True

        if variant == "fmss-only":
            def outputs(self, out):
                """Proposal measured: the FMSS topics per sample, no conflict topics."""
                if out is None:
                    return
                for i, stamp in enumerate(out["stamp_ns"].tolist()):
                    for m in self.core.model_names:
                        r = out[m]
                        self.pub_fmss[m].publish(self._cdr_out.encode(
                            stamp, float(r["fmss"][i]), float(r["norm"][i]),
                            float(r["drive"][i])))

            def one(self, stamp, step):
                for m, (_, fmss, drive, norm) in step.items():
                    self.pub_fmss[m].publish(self._cdr_out.encode(stamp, fmss, norm, drive))

        def close(self):
            super().close()
            n_pub = min(self._n_pub, self._published_ns.shape[0])
            doc = {"callback_s": self._durations[:self._n_cb].tolist(),
                   "callback_cpu_s": self._cpu[:self._n_cb].tolist(),
                   "callback_messages": self._messages[:self._n_cb].tolist(),
                   "callback_entry_ns": self._entry_ns[:self._n_cb].tolist(),
                   "published_stamp_ns": self._published_ns[:n_pub, 0].tolist(),
                   "published_ns": self._published_ns[:n_pub, 1].tolist(),
                   "counts": dict(self.core.counts), "cpu_s": _cpu_s(),
                   "cpu_s_before_first_message": getattr(self, "_cpu_at_first", None),
                   "gc": {g: {"count": len(v), "max_ms": 1e3 * max(v), "total_ms": 1e3 * sum(v)}
                          for g, v in self._gc.items()}}
            if breakdown:
                doc["breakdown_s"] = {k: v for k, v in parts.items()}
            _write(out, doc)

    parts = {}
    if breakdown:   # time the pieces of the callback too (~1 us of overhead each)
        from rclpy.publisher import Publisher

        import kinetosis_ros.nodes.kinetosis_estimator as ke

        def timed(name, fn):
            times = parts.setdefault(name, [])

            def wrapper(*a, **k):
                t0 = time.perf_counter()
                try:
                    return fn(*a, **k)
                finally:
                    times.append(time.perf_counter() - t0)
            return wrapper

        ke.imu_fields = timed("imu_fields (decode)", ke.imu_fields)
        Publisher.publish = timed("Publisher.publish (each)", Publisher.publish)
        base_init = TimedEstimator.__init__

        def init(self, **kwargs):
            base_init(self, **kwargs)
            self.core.push = timed("StreamingEstimator.push", self.core.push)
            self.core.flush_one = timed("StreamingEstimator.flush_one (models, one sample)",
                                        self.core.flush_one)
            self.core.flush = timed("StreamingEstimator.flush (models, batch)", self.core.flush)
            self.one = timed("KinetosisEstimator.one (4 messages)", self.one)
            self.outputs = timed("KinetosisEstimator.outputs (a batch, 4 per sample)",
                                 self.outputs)

        TimedEstimator.__init__ = init

    args = [sys.argv[0], "--ros-args", *ros_args, "-p", f"executor:={executor}"]
    return run_node(TimedEstimator, args)


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i + 1:]
    p = argparse.ArgumentParser(prog="bench/dds_procs.py")
    p.add_argument("role", choices=("publisher", "listener", "estimator"))
    p.add_argument("out")
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--ready", default="")
    p.add_argument("--depth", type=int, default=10000)
    p.add_argument("--executor", choices=("auto", "events", "single_threaded"), default="auto",
                   help="estimator only: the node's executor parameter (as shipped: auto)")
    p.add_argument("--variant", choices=("as-shipped", "fmss-only", "gc-freeze"), default="as-shipped",
                   help="estimator only: 'fmss-only' measures a proposal (no conflict topics)")
    p.add_argument("--harness", choices=("light", "callbacks"), default="light",
                   help="publisher and listener: 'light' (CDR bytes serialised before the run; "
                        "FMSS taken every 20 ms with Fast DDS's receive times) or 'callbacks' "
                        "(an Imu object per message; a Python callback per FMSS)")
    p.add_argument("--output-qos", choices=("reliable", "sensor_data"), default="reliable",
                   help="listener only: the QoS of its FMSS subscriptions (the estimator's "
                        "output_qos)")
    p.add_argument("--breakdown", action="store_true",
                   help="estimator only: also time the pieces of the IMU callback")
    p.add_argument("--cpus", default="",
                   help="publisher and listener: run on these CPUs only (taskset's list form; "
                        "the isolated layout keeps the estimator's core free of them)")
    a = p.parse_args(argv)
    if a.cpus:
        from kinetosis_ros.processes import parse_cpu_list, pin_threads

        pin_threads(parse_cpu_list(a.cpus))   # before rclpy: every thread it starts inherits
    if a.role == "publisher":
        return publisher(a.out, a.duration, a.rate, a.ready, a.depth, a.harness)
    if a.role == "listener":
        return listener(a.out, a.ready, a.depth, a.harness, a.output_qos)
    return estimator(a.out, ros_args, a.executor, a.breakdown, a.variant)


if __name__ == "__main__":
    sys.exit(main())
