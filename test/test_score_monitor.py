"""``kinetosis monitor --once`` renders what a (fake) estimator publishes over real DDS.

The expected values are the ones the fake publisher sends; the frame renderer is also checked
without ROS on a hand-filled state.
"""
import sys
import time

import pytest

from ros_fixtures import rclpy_context, ros_domain, ros_env, ros_processes  # noqa: F401

from kinetosis_ros import contract
from kinetosis_ros.cli.monitor import MonitorState, render_to_text


def test_frame_shows_fmss_conflict_rate_and_diagnostics():
    state = MonitorState(["nonlinear", "linear"])
    state.on_fmss("nonlinear", 12_500_000_000, (3.25, 0.5, 10.0))
    state.on_conflict("nonlinear", 12_500_000_000, (0.1, -0.2, 0.3))
    state.on_diagnostics([{"name": "kinetosis_estimator: input", "level": 1, "message": "2 gap(s)",
                           "hardware_id": "imu", "values": {"rate_hz": "99.5", "gaps": "2"}}])
    text = render_to_text(state, width=140)
    for expected in ("3.2500", "+0.1000", "-0.2000", "+0.3000", "12.50", "input rate 99.50 Hz",
                     "WARN", "2 gap(s)", "gaps=2"):
        assert expected in text, (expected, text)
    assert not state.complete()  # the linear model has not reported


@pytest.mark.parametrize("values", [
    {"nonlinear": (4.125, 0.75, 13.0), "linear": (5.5, 0.875, 15.0)},
    {"nonlinear": (4.125, 0.75, 13.0), "in1": (5.5, 0.875, 15.0)},   # IN1: MSI % on msi/in1
], ids=["paper", "nonlinear+in1"])
def test_monitor_once_over_dds(ros_processes, rclpy_context, values):
    pytest.importorskip("rclpy")
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from kinetosis_ros.io import ros_messages as rm
    from kinetosis_ros.nodes.qos import reliable_qos

    models_arg = [] if "linear" in values else ["--models", ",".join(values)]
    monitor = ros_processes.start([sys.executable, "-m", "kinetosis_ros.cli.main", "monitor",
                                   "--once", "--duration", "60", "--width", "160", *models_arg],
                                  name="monitor")
    node = Node("fake_estimator", context=rclpy_context)
    types = rm.rclpy_types()
    pubs = {}
    for m in values:
        pubs[f"f{m}"] = node.create_publisher(Vector3Stamped, contract.score_topic(m),
                                              reliable_qos())
        pubs[f"c{m}"] = node.create_publisher(Vector3Stamped, f"kinetosis/conflict/{m}",
                                              reliable_qos())
    diag = node.create_publisher(DiagnosticArray, "/diagnostics", reliable_qos())
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    k = 0
    deadline = time.monotonic() + 60
    while monitor.poll() is None and time.monotonic() < deadline:
        stamp = 7 * contract.NS_PER_S + k * 10_000_000
        for m, v in values.items():
            pubs[f"f{m}"].publish(rm.build_vector3_stamped(types, stamp, "base_link", v))
            pubs[f"c{m}"].publish(rm.build_vector3_stamped(types, stamp, "base_link",
                                                           (0.25, -0.125, v[0] / 100)))
        diag.publish(rm.build_diagnostic_array(types, stamp, [rm.build_diagnostic_status(
            types, "kinetosis_estimator: input", rm.DIAG_OK, "ok", {"rate_hz": 100.0})]))
        executor.spin_once(timeout_sec=0.02)
        k += 1
    executor.shutdown()
    node.destroy_node()
    assert monitor.wait(10) == 0, monitor.log()
    text = monitor.log()
    for expected in ("4.1250", "5.5000", "0.7500", "+0.2500", "-0.1250", "+0.0550",
                     "input rate 100.00 Hz", "OK", *values):
        assert expected in text, (expected, text)


def test_monitor_once_without_a_graph_says_what_is_missing(ros_processes):
    """No estimator in the domain: --once gives up at --timeout with the missing topics named."""
    pytest.importorskip("rclpy")
    t0 = time.monotonic()
    monitor = ros_processes.start([sys.executable, "-m", "kinetosis_ros.cli.main", "monitor",
                                   "--once", "--timeout", "3"], name="monitor")
    assert monitor.wait(60) == 1, monitor.log()
    elapsed = time.monotonic() - t0
    text = monitor.log()
    assert elapsed < 45, elapsed  # 3 s of waiting plus start-up on a loaded machine
    for expected in ("no message within 3 s", "kinetosis/fmss/nonlinear",
                     "kinetosis/conflict/linear", "ROS_DOMAIN_ID=", "is kinetosis_estimator running"):
        assert expected in text, (expected, text)
    assert "Traceback" not in text


def test_output_rate_waits_for_a_second_of_messages():
    """Two messages of one burst give no rate (it used to show 'out Hz 2265.8')."""
    state = MonitorState(["nonlinear"])
    state.on_fmss("nonlinear", 0, (0.0, 0.0, 0.0))
    state.on_fmss("nonlinear", 10_000_000, (0.0, 0.0, 0.0))
    assert state.output_rate_hz("nonlinear") is None
    state.first_wall["nonlinear"] -= 2.0  # the same two messages, 2 s apart
    assert abs(state.output_rate_hz("nonlinear") - 0.5) < 0.01
    assert "-" in render_to_text(MonitorState(["nonlinear"]), width=120)
