"""``ros2 param set`` on a running node: every parameter is either applied or refused.

No node ignores a parameter change silently.  Each node declares the parameters that can take
effect while it runs with an apply hook (nodes.parameters.declare(..., apply=...)), and every
other parameter read-only; the real ``ros2 param set`` (vendored ros2cli, see ros_fixtures)
then gets "successful" and the node behaves by the new value, or a refusal naming the
parameter.
"""
import subprocess
import time
from pathlib import Path

import pytest

from ros_fixtures import (close_node, rclpy_context, ros2_cli, ros_domain, ros_env,  # noqa: F401
                          ros_processes, spin_until)

NODES = {
    "plant_sim": ("kinetosis_ros.nodes.plant_sim", "PlantSim", {}),
    "acah_controller": ("kinetosis_ros.nodes.acah_controller", "AcahController", {}),
    "kinetosis_estimator": ("kinetosis_ros.nodes.kinetosis_estimator", "KinetosisEstimator", {}),
    "recorder": ("kinetosis_ros.nodes.recorder", "Recorder", {}),
    "bag_player": ("kinetosis_ros.nodes.bag_player", "BagPlayer", {"bag": "BAG"}),
    "foxglove_view": ("kinetosis_ros.nodes.foxglove_view", "FoxgloveViewNode",
                      {"port": 0, "compat_port": -1}),
}
"""node -> (module, class, parameters it needs to start)."""

LIVE = {"kinetosis_estimator": {"fmss_warn", "fmss_error", "publish_every", "batch_size"}}
"""Parameters applied while the node runs; all others are read-only."""

NODES["kinetosis_estimator (cabin)"] = ("kinetosis_ros.nodes.kinetosis_estimator",
                                        "KinetosisEstimator", {"cabin_file": "CABIN"})
LIVE["kinetosis_estimator (cabin)"] = LIVE["kinetosis_estimator"]


REPO = Path(__file__).resolve().parents[1]
FILES = {"BAG": REPO / "bags" / "graph_new_seed1_lockstep_60s", "CABIN": REPO / "config" / "cabin.yaml"}
"""Placeholders in NODES' parameters -> files of the repository."""


@pytest.mark.parametrize("name", sorted(NODES))
def test_every_parameter_is_read_only_or_applied(name, ros_env, ros_domain, tmp_path,
                                                 monkeypatch):
    """In-process: the descriptors say read-only for every parameter without an apply hook,
    and setting a read-only one is refused (rclpy's own check, the one ros2 param set meets)."""
    import importlib

    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    monkeypatch.chdir(tmp_path)
    module, cls, needed = NODES[name]
    args = ["test", "--ros-args"]
    for key, value in needed.items():
        args += ["-p", f"{key}:={FILES.get(value, value)}"]
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain, args=args)
    node = None
    try:
        node = getattr(importlib.import_module(module), cls)(context=context)
        declared = set(node._parameters) - {"use_sim_time", "start_type_description_service"}
        live = LIVE.get(name, set())
        assert live <= declared
        for param in sorted(declared):
            descriptor = node.describe_parameter(param)
            assert descriptor.read_only == (param not in live), param
        for param in sorted(declared - live):
            value = node.get_parameter(param).value
            result = node.set_parameters([Parameter(param, value=value)])[0]
            assert not result.successful and "read-only" in result.reason, (param, result)
    finally:
        close_node(node, context)


def _ros2(ros2_cli, env, verb, *args):
    """``ros2 param <verb> --no-daemon --timeout 30 ...``: no daemon left behind, and time for
    discovery on a loaded machine (the CLI's default is 1 s)."""
    return subprocess.run([str(ros2_cli), "param", verb, "--no-daemon", "--timeout", "30", *args],
                          env=env, capture_output=True, text=True, timeout=120)


def _fmss_warn_in_diagnostics(msg):
    for status in msg.status:
        if status.name.endswith("fmss nonlinear"):
            values = {kv.key: kv.value for kv in status.values}
            return float(values["fmss_warn"])
    return None


def test_ros2_param_set_is_applied_or_refused_on_the_running_estimator(
        ros2_cli, ros_processes, rclpy_context, ros_env):
    """The real CLI: fmss_warn 5 -> 3.5 takes effect (the next diagnostics report 3.5);
    max_gap_s (read-only) is refused with the reason and keeps its value."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    from kinetosis_ros.nodes.qos import reliable_qos

    ros_processes.python_module("kinetosis_ros.nodes.kinetosis_estimator", "--ros-args",
                                "-p", "diagnostics_period_s:=0.2", name="estimator")
    node = Node("test_param_set", context=rclpy_context)
    seen = []
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: seen.append(_fmss_warn_in_diagnostics(m)), reliable_qos())
    assert spin_until(node, lambda: 5.0 in seen, 60.0), f"no diagnostics from the node: {seen}"

    done = _ros2(ros2_cli, ros_env, "set", "/kinetosis_estimator", "fmss_warn", "3.5")
    assert done.returncode == 0 and "Set parameter successful" in done.stdout, done
    seen.clear()
    assert spin_until(node, lambda: 3.5 in seen, 30.0), f"fmss_warn not applied: {seen}"

    refused = _ros2(ros2_cli, ros_env, "set", "/kinetosis_estimator", "max_gap_s", "2.0")
    assert "Setting parameter failed" in refused.stderr and "read-only" in refused.stderr, refused
    got = _ros2(ros2_cli, ros_env, "get", "/kinetosis_estimator", "max_gap_s")
    assert got.returncode == 0 and "1.0" in got.stdout, got

    out_of_range = _ros2(ros2_cli, ros_env, "set", "/kinetosis_estimator", "fmss_warn", "25.0")
    assert "Setting parameter failed" in out_of_range.stderr, out_of_range
    crossed = _ros2(ros2_cli, ros_env, "set", "/kinetosis_estimator", "fmss_error", "2.0")
    assert "Setting parameter failed" in crossed.stderr and "below fmss_warn" in crossed.stderr, \
        crossed
    time.sleep(0.5)
    seen.clear()
    assert spin_until(node, lambda: len(seen) >= 2, 30.0)
    assert seen[-1] == 3.5          # the refused value did not reach the node
    node.destroy_node()


def test_ros2_param_set_batch_size_and_publish_every_take_effect(ros2_cli, ros_processes,
                                                                 rclpy_context, ros_env):
    """The real CLI on a running estimator fed over DDS: batch_size 1 -> 10 holds the outputs
    until ten samples are in; publish_every 1 -> 5 then publishes every fifth sample only."""
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.node import Node
    from sensor_msgs.msg import Imu

    from kinetosis_ros.io.ros_messages import build_imu, rclpy_types, stamp_to_ns
    from kinetosis_ros.nodes.qos import reliable_qos
    from motion import pitch_and_heave_motion

    est = ros_processes.python_module(
        "kinetosis_ros.nodes.kinetosis_estimator", "--ros-args", "-p", "input_qos:=reliable",
        "-p", "sample_rate_hz:=100.0", "-p", "diagnostics_period_s:=1000.0", name="estimator")
    stamps, s, w, q = pitch_and_heave_motion(40)
    node = Node("test_param_set_feed", context=rclpy_context)
    pub = node.create_publisher(Imu, "imu", reliable_qos(1000))
    out = []
    node.create_subscription(Vector3Stamped, "kinetosis/fmss/nonlinear",
                             lambda m: out.append(stamp_to_ns(m.header.stamp)), reliable_qos(1000))
    assert spin_until(node, lambda: pub.get_subscription_count() >= 1 and
                      node.count_publishers("kinetosis/fmss/nonlinear") >= 1, 60.0), est.log()
    types = rclpy_types()

    def feed(first, last):
        for k in range(first, last):
            pub.publish(build_imu(types, int(stamps[k]), "base_link", q[k], w[k], s[k]))

    feed(0, 10)                                      # defaults: one output per sample
    assert spin_until(node, lambda: len(out) >= 10, 30.0), (out, est.log())
    assert out == [int(t) for t in stamps[:10]]

    done = _ros2(ros2_cli, ros_env, "set", "/kinetosis_estimator", "batch_size", "10")
    assert done.returncode == 0 and "Set parameter successful" in done.stdout, done
    feed(10, 15)                                     # half a batch: held by the node
    assert not spin_until(node, lambda: len(out) > 10, 3.0), out
    feed(15, 20)                                     # the batch is full: all ten come out
    assert spin_until(node, lambda: len(out) >= 20, 30.0), (out, est.log())
    assert out[10:] == [int(t) for t in stamps[10:20]]

    done = _ros2(ros2_cli, ros_env, "set", "/kinetosis_estimator", "publish_every", "5")
    assert done.returncode == 0 and "Set parameter successful" in done.stdout, done
    # One batch at a time: batch_size is the fewest samples per model call, so twenty at once
    # may run as 12 + 8 (the 8 held) when one wake-up takes twelve (it failed so in CI).
    feed(20, 30)                                     # every fifth sample published
    assert spin_until(node, lambda: len(out) >= 22, 30.0), (out, est.log())
    feed(30, 40)
    assert spin_until(node, lambda: len(out) >= 24, 30.0), (out, est.log())
    assert not spin_until(node, lambda: len(out) > 24, 2.0), out
    assert out[20:] == [int(stamps[k]) for k in (20, 25, 30, 35)]
    node.destroy_node()


def test_a_refused_value_undoes_the_others_of_the_same_call(ros_env, ros_domain):
    """set_parameters_atomically(fmss_warn 8, fmss_error 7): 8 alone is valid, 7 is below it;
    the call is refused and fmss_warn stays 5 in the node as in its parameter."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from kinetosis_ros.nodes.kinetosis_estimator import KinetosisEstimator

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain, args=["test"])
    node = None
    try:
        node = KinetosisEstimator(context=context)
        result = node.set_parameters_atomically([Parameter("fmss_warn", value=8.0),
                                                 Parameter("fmss_error", value=7.0)])
        assert not result.successful and "below fmss_warn" in result.reason, result
        assert (node.fmss_warn, node.fmss_error) == (5.0, 10.0)
        assert node.get_parameter("fmss_warn").value == 5.0
        result = node.set_parameters_atomically([Parameter("fmss_error", value=12.0),
                                                 Parameter("fmss_warn", value=11.0)])
        assert result.successful, result
        assert (node.fmss_warn, node.fmss_error) == (11.0, 12.0)
    finally:
        close_node(node, context)
