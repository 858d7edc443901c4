"""``foxglove_view`` over real DDS, as the Foxglove app sees it.

* ``kinetosis graph --view --record BAG``: a WebSocket client (foxglove.sdk.v1) connected while
  the graph runs sees every graph topic advertised with its ros2msg schema, subscribes to
  ``/kinetosis/fmss/nonlinear`` and gets messages whose CDR decodes to the recorder's bag of
  the same run, stamp by stamp (log time = stamp).
* The node alone with a publisher: a stalled legacy client makes the node report dropped
  frames in ``/diagnostics`` (WARN), while a reading client keeps getting messages.
"""
import asyncio
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from ros_fixtures import isolated_ros_env, reserve_domain_id
from test_io_foxglove_ws import (
    FMSS, LEGACY_SUBPROTOCOL, SDK_SUBPROTOCOL, _stalled_client, assert_equal_to_bag,
    bag_messages, free_port_pair, sdk_client)

pytest.importorskip("rclpy")


def test_graph_view_serves_the_graph_equal_to_its_recorded_bag(tmp_path, monkeypatch):
    from kinetosis_ros import contract
    from kinetosis_ros.io.foxglove_ws import ros2msg_definition

    import test_io_foxglove_ws as ws_tests

    domain, lock = reserve_domain_id()
    port = free_port_pair()
    bag = tmp_path / "bag"
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "kinetosis_ros.cli.main", "graph", "--duration", "20",
             "--lockstep", "--record", str(bag), "--view", "--view-port", str(port), "--json"],
            env=isolated_ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, start_new_session=True)
        try:
            negotiated, channels, messages = asyncio.run(
                sdk_client(port, FMSS, 1000, timeout=240.0, connect_tries=400))
            out, err = proc.communicate(timeout=300)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
                proc.wait(30)
    finally:
        lock.close()
    assert proc.returncode == 0, err[-3000:]
    assert json.loads(out)["ok"]
    assert negotiated == SDK_SUBPROTOCOL
    graph = contract.graph_topics()
    assert set(graph) <= set(channels)
    for topic, msgtype in graph.items():
        c = channels[topic]
        assert (c["encoding"], c["schemaEncoding"], c["schemaName"]) == ("cdr", "ros2msg", msgtype)
        assert c["schema"] == ros2msg_definition(msgtype)
    monkeypatch.setattr(ws_tests, "BAG", bag)
    want, _ = bag_messages(FMSS)
    assert len(messages) == 1000
    assert_equal_to_bag(messages, want)


def test_stalled_client_is_counted_in_diagnostics_and_does_not_delay_ctrl_c(tmp_path):
    """A stalled legacy client shows up as dropped frames (WARN) on /diagnostics; with it and a
    stalled SDK client still connected, their sockets full, Ctrl-C stops the node at once
    (exit 0; foxglove-sdk's own stop() would wait for them for ever) and it says it cut them."""
    import rclpy
    from rclpy.node import Node

    from kinetosis_ros.io.ros_messages import diagnostic_array_to_dicts
    from kinetosis_ros.nodes.qos import reliable_qos

    domain, lock = reserve_domain_id()
    port = free_port_pair()
    env = isolated_ros_env(domain)
    node_proc = subprocess.Popen(
        [sys.executable, "-m", "kinetosis_ros.nodes.foxglove_view", "--ros-args",
         "-p", f"port:={port}", "-p", f"topics:=['{FMSS}', '/diagnostics']", "-p", "backlog:=32",
         "-p", "diagnostics_period_s:=0.2"], env=env, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE, text=True, start_new_session=True)
    saved = dict(os.environ)
    os.environ.update(env)
    context = rclpy.Context()
    rclpy.init(context=context)
    statuses = []
    try:
        node = Node("view_test_publisher", context=context)
        from geometry_msgs.msg import Vector3Stamped
        from diagnostic_msgs.msg import DiagnosticArray

        node.create_subscription(DiagnosticArray, "/diagnostics",
                                 lambda m: statuses.extend(diagnostic_array_to_dicts(m)), 100)
        pub = node.create_publisher(Vector3Stamped, FMSS, reliable_qos(100))
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 60
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert pub.get_subscription_count() >= 1, node_proc.stderr.read() if node_proc.poll() else ""
        stalled = []
        for client_port, protocol in ((port + 1, LEGACY_SUBPROTOCOL), (port, SDK_SUBPROTOCOL)):
            for _ in range(100):
                try:
                    stalled.append(_stalled_client(client_port, protocol, FMSS))
                    break
                except OSError:
                    time.sleep(0.2)
        big = "base_link" + "x" * 60_000
        msg = Vector3Stamped()
        msg.header.frame_id = big
        for i in range(1500):
            msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + i // 100, (i % 100) * 10_000_000
            pub.publish(msg)
            executor.spin_once(timeout_sec=0.005)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
            views = [s for s in statuses if s["name"] == "foxglove_view"]
            if views and int(views[-1]["values"]["dropped_frames"]) > 0:
                break
        assert node_proc.poll() is None, node_proc.stderr.read()
        os.killpg(node_proc.pid, signal.SIGINT)  # the stalled clients are still connected
        t0 = time.monotonic()
        try:
            _, stderr = node_proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(node_proc.pid, signal.SIGKILL)
            raise AssertionError("the view node still runs 20 s after Ctrl-C") from None
        stop_s = time.monotonic() - t0
    finally:
        for sock in stalled:
            sock.close()
        rclpy.try_shutdown(context=context)
        os.environ.clear()
        os.environ.update(saved)
        if node_proc.poll() is None:
            os.killpg(node_proc.pid, signal.SIGKILL)
            node_proc.wait(20)
        lock.close()
    views = [s for s in statuses if s["name"] == "foxglove_view"]
    assert views, "no foxglove_view status on /diagnostics"
    dropping = [s for s in views if int(s["values"]["dropped_frames"]) > 0]
    assert dropping, views[-1]
    assert int(dropping[0]["values"]["published"]) > 0
    assert dropping[0]["level"] == 1 and "stalled" in dropping[0]["message"]
    assert node_proc.returncode == 0, stderr
    assert stop_s < 5.0, stop_s  # within 2 s on a quiet machine (nodes/lifecycle.py)
    assert "connections were cut" in stderr and "Traceback" not in stderr, stderr
