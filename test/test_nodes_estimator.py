"""kinetosis_estimator: streaming equals the offline core; bad samples reach the diagnostics.

The expected FMSS always comes from the other path: the core models run once over the whole
array (kinetosis_ros.models.pipeline.fmss_from_imu).
"""
import os
import sys

import numpy as np
import pytest

from ros_fixtures import (estimator_feed, rclpy_context, ros_domain, ros_env,  # noqa: F401
                          ros_processes, spin_until)

from kinetosis_ros.models.frames import imu_from_body_states
from kinetosis_ros.models.pipeline import fmss_from_imu
from motion import pitch_and_heave_motion

DT = 0.01
T0_NS = 5_000_000_000


def test_estimator_node_over_dds_matches_offline_and_reports_nan(estimator_feed):
    """The node's FMSS on 600 IMU messages equals the offline run; one NaN is diagnosed."""
    from kinetosis_ros.io.ros_messages import build_imu, stamp_to_ns

    feed = estimator_feed("test_imu_source", diagnostics_period_s=0.2)
    est, diags = feed.process, feed.diags
    n = 600
    stamps, s, w, q = pitch_and_heave_motion(n)
    fmss = {}
    frame_ids = set()

    def on_fmss(m):
        fmss[stamp_to_ns(m.header.stamp)] = m.vector.x
        frame_ids.add(m.header.frame_id)
    feed.collect("kinetosis/fmss/nonlinear", on_fmss)
    types = feed.publish(stamps, s, w, q)
    nan = build_imu(types, int(stamps[-1]) + 10**7, "base_link", q[0], w[0], s[0] * np.nan)
    feed.pub.publish(nan)

    def nan_reported():
        for d in diags:
            for st in d.status:
                if st.name == "kinetosis_estimator: input":
                    v = {kv.key: kv.value for kv in st.values}
                    if v.get("non_finite") == "1" and v.get("processed") == str(n):
                        return True
        return False

    assert feed.spin_until(lambda: len(fmss) >= n and nan_reported(), 60.0), est.log()
    assert frame_ids == {"base_link"}     # the node publishes serialised bytes: check the header
    offline = fmss_from_imu(s, w, q, DT).fmss
    online = np.array([fmss[int(t)] for t in stamps])
    np.testing.assert_allclose(online, offline, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("executor", ["auto", "single_threaded"])
def test_without_input_the_diagnostics_timer_reports_it(executor, ros_processes, rclpy_context):
    """The node-clock timer (the only timer) fires under both executors: 'auto' is the events
    executor without use_sim_time."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    from kinetosis_ros.io.ros_messages import DIAG_WARN, level_to_int
    from kinetosis_ros.nodes.qos import reliable_qos

    est = ros_processes.python_module(
        "kinetosis_ros.nodes.kinetosis_estimator", "--ros-args", "-p", f"executor:={executor}",
        "-p", "diagnostics_period_s:=0.1", name="kinetosis_estimator")
    node = Node("test_diag_listener", context=rclpy_context)
    warnings = []

    def on_diag(msg):
        warnings.extend(st.message for st in msg.status
                        if st.name == "kinetosis_estimator: input"
                        and level_to_int(st.level) == DIAG_WARN)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, reliable_qos(100))
    assert spin_until(node, lambda: warnings.count("no input yet") >= 3, 30.0), est.log()
    expected = "events" if executor == "auto" else "single_threaded"
    assert f"spinning with the {expected} executor" in est.log()
    node.destroy_node()


def test_imu_bytes_that_do_not_decode_are_counted_and_diagnosed(rclpy_context):
    """The raw subscription's bytes: truncated or undecodable ones are counted as malformed
    (and named in the diagnostics' reason), never run; good messages around them are."""
    from rclpy.parameter import Parameter

    from kinetosis_ros.contract import IMU
    from kinetosis_ros.io.ros_messages import build_imu, default_typestore, typestore_types
    from kinetosis_ros.nodes.kinetosis_estimator import KinetosisEstimator

    ts = default_typestore()
    node = KinetosisEstimator(context=rclpy_context, parameter_overrides=[
        Parameter("sample_rate_hz", value=100.0)])
    try:
        stamps, s, w, q = pitch_and_heave_motion(3)
        raw = [bytes(ts.serialize_cdr(build_imu(typestore_types(ts), int(stamps[k]), "base_link",
                                                q[k], w[k], s[k]), IMU)) for k in range(3)]
        node.on_imu(raw[0])
        node.on_imu(raw[1][:60])                      # truncated
        assert "malformed sensor_msgs/Imu: 60 bytes" in node.live.last_reason
        node.on_imu(b"\x00\x07\x00\x00" + b"\xff" * 7)  # not plain CDR, and not decodable
        assert "undecodable sensor_msgs/Imu" in node.live.last_reason
        node.on_imu(raw[2])
        c = node.core.counts
        # the lost middle sample is then a one-sample gap, bridged by holding (and counted)
        assert (c["samples"], c["malformed"], c["gaps"], c["filled"], c["processed"]) == \
            (4, 2, 1, 1, 3), c
    finally:
        node.destroy_node()


def test_estimator_odometry_input_over_dds_matches_imu_path(ros_processes, rclpy_context):
    """input: odometry (Odometry + AccelStamped paired by stamp) = the IMU path offline."""
    from geometry_msgs.msg import AccelStamped, Vector3Stamped
    from nav_msgs.msg import Odometry
    from rclpy.node import Node

    from kinetosis_ros.io.ros_messages import build_accel_stamped, build_odometry, rclpy_types
    from kinetosis_ros.io.ros_messages import stamp_to_ns
    from kinetosis_ros.models.frames import head_from_body
    from kinetosis_ros.nodes.qos import reliable_qos

    est = ros_processes.python_module(
        "kinetosis_ros.nodes.kinetosis_estimator", "--ros-args", "-p", "input:=odometry",
        "-p", "input_qos:=reliable", "-p", "sample_rate_hz:=100.0", name="kinetosis_estimator")
    n = 300
    t = np.arange(n) * DT
    x = np.zeros((n, 9))
    xdot = np.zeros((n, 9))
    x[:, 6] = 0.1 * np.sin(2 * np.pi * 0.3 * t)                 # roll
    x[:, 3] = xdot[:, 6] = 0.1 * 2 * np.pi * 0.3 * np.cos(2 * np.pi * 0.3 * t)
    xdot[:, 3] = -0.1 * (2 * np.pi * 0.3) ** 2 * np.sin(2 * np.pi * 0.3 * t)
    x[:, 0] = 2.0                                               # flying forward at 2 m/s
    s, w, q = imu_from_body_states(x, xdot)
    a_flu = head_from_body(xdot[:, 0:3] + np.cross(x[:, 3:6], x[:, 0:3]))
    stamps = T0_NS + (t * 1e9).round().astype(np.int64)
    node = Node("test_odom_source", context=rclpy_context)
    pub_odom = node.create_publisher(Odometry, "odom", reliable_qos(1000))
    pub_accel = node.create_publisher(AccelStamped, "accel", reliable_qos(1000))
    fmss = {}
    node.create_subscription(Vector3Stamped, "kinetosis/fmss/nonlinear",
                             lambda m: fmss.__setitem__(stamp_to_ns(m.header.stamp), m.vector.x),
                             reliable_qos(1000))
    assert spin_until(node, lambda: pub_odom.get_subscription_count() >= 1
                      and pub_accel.get_subscription_count() >= 1, 30.0), est.log()
    types = rclpy_types()
    for k in range(n):
        pub_odom.publish(build_odometry(types, int(stamps[k]), np.zeros(3), q[k],
                                        head_from_body(x[k, 0:3]), w[k]))
        pub_accel.publish(build_accel_stamped(types, int(stamps[k]), "base_link", a_flu[k]))
    assert spin_until(node, lambda: len(fmss) >= n, 60.0), est.log()
    offline = fmss_from_imu(s, w, q, DT).fmss
    np.testing.assert_allclose([fmss[int(k)] for k in stamps], offline, rtol=1e-9, atol=1e-15)
    node.destroy_node()


def test_output_qos_sensor_data_publishes_best_effort_the_same_fmss(estimator_feed):
    """``output_qos: sensor_data``: the model outputs are best effort (a reliable writer costs
    Fast DDS timer work per sample, docs/bench.md), /diagnostics stays reliable, and the FMSS
    are the offline core's, sample by sample."""
    import time

    from geometry_msgs.msg import Vector3Stamped
    from rclpy.qos import ReliabilityPolicy

    from kinetosis_ros.io.ros_messages import build_imu, rclpy_types, stamp_to_ns
    from kinetosis_ros.nodes.qos import sensor_qos

    feed = estimator_feed("test_imu_best_effort", output_qos="sensor_data")
    fmss = {}
    feed.node.create_subscription(
        Vector3Stamped, "kinetosis/fmss/nonlinear",
        lambda m: fmss.__setitem__(stamp_to_ns(m.header.stamp), m.vector.x), sensor_qos(1000))
    assert feed.spin_until(lambda: feed.pub.get_subscription_count() >= 1 and feed.node
                           .count_publishers("kinetosis/fmss/nonlinear") >= 1, 30.0), \
        feed.process.log()

    def reliability(topic):
        return {i.qos_profile.reliability
                for i in feed.node.get_publishers_info_by_topic(topic)}
    assert reliability("/kinetosis/fmss/nonlinear") == {ReliabilityPolicy.BEST_EFFORT}
    assert reliability("/diagnostics") == {ReliabilityPolicy.RELIABLE}
    n = 300
    stamps, s, w, q = pitch_and_heave_motion(n)
    types = rclpy_types()
    for k in range(n):   # paced like a sensor: best effort keeps no backlog for a burst
        feed.pub.publish(build_imu(types, int(stamps[k]), "base_link", q[k], w[k], s[k]))
        time.sleep(0.002)
    assert feed.spin_until(lambda: len(fmss) >= n, 60.0), (len(fmss), feed.process.log())
    offline = fmss_from_imu(s, w, q, DT).fmss
    np.testing.assert_allclose([fmss[int(t)] for t in stamps], offline, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("parameter", ["output_qos", "input_qos"])
def test_a_qos_it_does_not_know_stops_the_estimator_with_exit_2(parameter, ros_processes):
    proc = ros_processes.python_module("kinetosis_ros.nodes.kinetosis_estimator", "--ros-args",
                                       "-p", f"{parameter}:=fastest", name="kinetosis_estimator")
    assert proc.wait(60.0) == 2, proc.log()
    log = proc.log()
    assert f"{parameter} 'fastest' is not a QoS" in log and "Traceback" not in log, log


def _threads_cpus(pid):
    """{thread id: Cpus_allowed_list} of every thread of process ``pid`` (Linux /proc)."""
    from pathlib import Path

    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            status = (task / "status").read_text()
        except OSError:   # the thread ended
            continue
        out[task.name] = next(line.split(":", 1)[1].strip() for line in status.splitlines()
                              if line.startswith("Cpus_allowed_list:"))
    return out


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs Linux and two CPUs to tell a pinned node from one that is not")
def test_cpu_affinity_puts_every_thread_of_the_node_on_its_cpu(estimator_feed):
    """``cpu_affinity`` (the real-time layout, docs/bench.md) pins every thread of the node --
    DDS's, which exist before the parameter is read, and the executor's, started after -- and
    the node still computes what the offline core does."""
    cpu = max(os.sched_getaffinity(0))
    feed = _feed_on_cpu(estimator_feed, "test_imu_pinned", cpu)
    assert f"every thread on CPU(s) {cpu}" in feed.process.log()
    threads = _threads_cpus(feed.process.pid)
    assert len(threads) > 2, threads   # the main thread, DDS's, the executor's
    # Without busy_poll the node sleeps while no input comes (the contrast to the test below).
    assert _idle_cpu_fraction(feed.process.pid) < 0.3


def _feed_on_cpu(estimator_feed, name, cpu, **params):
    """An estimator with ``cpu_affinity`` ``cpu`` (and ``params``) fed 300 samples: every
    thread on that CPU, FMSS equal to the offline core's; returns its feed."""
    feed = _fed(estimator_feed, name, cpu_affinity=f"'{cpu}'", **params)
    threads = _threads_cpus(feed.process.pid)
    assert set(threads.values()) == {str(cpu)}, threads
    return feed


def _fed(estimator_feed, name, **params):
    """An estimator with ``params`` fed 300 samples, its FMSS equal to the offline core's."""
    from kinetosis_ros.io.ros_messages import stamp_to_ns

    feed = estimator_feed(name, **params)
    n = 300
    stamps, s, w, q = pitch_and_heave_motion(n)
    fmss = {}
    feed.collect("kinetosis/fmss/nonlinear",
                 lambda m: fmss.__setitem__(stamp_to_ns(m.header.stamp), m.vector.x))
    feed.publish(stamps, s, w, q)
    assert feed.spin_until(lambda: len(fmss) >= n, 60.0), feed.process.log()
    offline = fmss_from_imu(s, w, q, DT).fmss
    np.testing.assert_allclose([fmss[int(t)] for t in stamps], offline, rtol=1e-9, atol=1e-12)
    return feed


def _idle_cpu_fraction(pid, wall_s=2.0):
    """CPU time of process ``pid`` (all its threads, /proc) over ``wall_s`` of wall time, as a
    fraction of one CPU."""
    import time
    from pathlib import Path

    def cpu_s():
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")   # utime, stime

    c0, t0 = cpu_s(), time.monotonic()
    time.sleep(wall_s)
    return (cpu_s() - c0) / (time.monotonic() - t0)


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs Linux and two CPUs to keep one for the polling node")
def test_busy_poll_polls_on_its_cpu_and_computes_the_same(estimator_feed):
    """``busy_poll`` with ``cpu_affinity`` (the real-time layout, bench/ case
    ``estimator_dds_realtime``): the executor is polled, so the node keeps its CPU busy even
    without input -- it never sleeps -- and still computes what the offline core does."""
    feed = _feed_on_cpu(estimator_feed, "test_imu_polled", max(os.sched_getaffinity(0)),
                        busy_poll="true")
    log = feed.process.log()
    assert "spinning with the single_threaded executor" in log, log   # auto: the one that polls
    assert _idle_cpu_fraction(feed.process.pid) > 0.6     # polling with no input at all


def _may_use_sched_fifo():
    """True when this process may put a thread under SCHED_FIFO (CAP_SYS_NICE or rtprio)."""
    import threading

    from kinetosis_ros.processes import set_thread_priority

    allowed = []

    def attempt():   # a thread of its own, which then ends: this process keeps its policy
        try:
            set_thread_priority(1)
            allowed.append(True)
        except PermissionError:
            allowed.append(False)
    thread = threading.Thread(target=attempt)
    thread.start()
    thread.join()
    return allowed[0]


@pytest.mark.skipif(not hasattr(os, "sched_getscheduler"), reason="needs Linux (SCHED_FIFO)")
def test_thread_priority_puts_the_spinning_thread_alone_under_sched_fifo(estimator_feed,
                                                                         ros_processes):
    """``thread_priority`` (bench/ case ``estimator_dds_priority``): the thread that spins the
    node runs under SCHED_FIFO at that priority, every other thread of the process (DDS's, the
    executor's) stays under the normal scheduler, the node still sleeps without input and
    computes what the offline core does."""
    if not _may_use_sched_fifo():
        pytest.skip("this process may not use SCHED_FIFO (no CAP_SYS_NICE, ulimit -r 0): the "
                    "refusal is the next test's")
    feed = _fed(estimator_feed, "test_imu_fifo", thread_priority="50")
    pid = feed.process.pid
    assert "spinning at SCHED_FIFO priority 50" in feed.process.log()
    policies = {}
    for task in os.listdir(f"/proc/{pid}/task"):   # the events executor's thread included
        try:
            policies[int(task)] = (os.sched_getscheduler(int(task)) & ~os.SCHED_RESET_ON_FORK,
                                   os.sched_getparam(int(task)).sched_priority)
        except OSError:   # the thread ended
            continue
    assert policies.pop(pid) == (os.SCHED_FIFO, 50)      # the main thread spins the node
    other = {t: v for t, v in policies.items() if v != (os.SCHED_OTHER, 0)}
    assert policies and not other, (other, sorted(policies))
    assert _idle_cpu_fraction(pid) < 0.3


def test_a_thread_priority_the_system_refuses_stops_the_node_with_exit_2(ros_processes):
    """Without CAP_SYS_NICE or an rtprio limit, ``thread_priority`` is refused with what to
    change; where this process may use SCHED_FIFO (root), the node runs without it (setpriv)."""
    import shutil

    argv = [sys.executable, "-m", "kinetosis_ros.nodes.kinetosis_estimator", "--ros-args",
            "-p", "thread_priority:=50"]
    if _may_use_sched_fifo():
        if shutil.which("setpriv") is None:
            pytest.skip("may use SCHED_FIFO and has no setpriv to run the node without it")
        argv = ["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice", *argv]
    proc = ros_processes.start(argv, name="kinetosis_estimator")
    assert proc.wait(60.0) == 2, proc.log()
    log = proc.log()
    assert "thread_priority 50: not permitted" in log and "ulimit -r" in log, log
    assert "Traceback" not in log, log


@pytest.mark.parametrize("node", ["kinetosis_estimator", "foxglove_view"])
@pytest.mark.parametrize("param, says", [("cpu_affinity:='999'", "may run on CPUs"),
                                         ("cpu_affinity:='1-0'", "runs backwards"),
                                         ("cpu_affinity:='one'", "not a CPU number"),
                                         ("executor:=fast", "choose from"),
                                         ("busy_poll:=true|executor:=events",
                                          "busy_poll needs executor"),
                                         ("thread_priority:=100", "thread_priority"),
                                         ("thread_priority:=50|busy_poll:=true",
                                          "starves the node's own DDS threads")])
def test_a_cpu_affinity_or_executor_it_cannot_use_stops_the_node_with_exit_2(
        node, param, says, ros_processes):
    """The two nodes that spin at a high rate share these parameters (lifecycle's
    declare_spinning); a value they cannot use is refused at start, never a traceback."""
    params = [arg for p in param.split("|") for arg in ("-p", p)]
    if node == "foxglove_view":
        params += ["-p", "port:=0"]
    proc = ros_processes.python_module(f"kinetosis_ros.nodes.{node}", "--ros-args", *params,
                                       name=node)
    assert proc.wait(60.0) == 2, proc.log()
    log = proc.log()
    assert param.split(":=")[0] in log and says in log and "Traceback" not in log, log
