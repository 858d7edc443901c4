"""The recorder node over real DDS: clean close on SIGINT/SIGTERM, readable data after SIGKILL.

The publisher is an in-test rclpy node on the test's own domain; the recorder runs as its own
process (``python -m kinetosis_ros.nodes.recorder``).  Expected values are what the test
published: message count and the exact header stamps.
"""
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from ros_fixtures import rclpy_context, ros_domain, ros_env, ros_processes, spin_until  # noqa: F401

N_MESSAGES = 200
T0_NS = 1_000_000_000_000  # arbitrary, to see the header stamps come back unchanged
DT_NS = 10_000_000


def _publish_imu(context, topic, n, subscribers=1):
    """Publish ``n`` sensor_msgs/Imu with stamps T0 + k*DT once the recorder has matched."""
    from rclpy.node import Node
    from sensor_msgs.msg import Imu

    from kinetosis_ros.io.ros_messages import build_time, rclpy_types
    from kinetosis_ros.nodes.qos import reliable_qos

    node = Node("test_publisher", context=context)
    pub = node.create_publisher(Imu, topic, reliable_qos(1000))
    assert spin_until(node, lambda: pub.get_subscription_count() >= subscribers, 30.0), \
        "recorder never subscribed"
    for k in range(n):
        msg = Imu()
        msg.header.stamp = build_time(rclpy_types(), T0_NS + k * DT_NS)
        msg.header.frame_id = "base_link"
        msg.linear_acceleration.z = 9.81 + k
        pub.publish(msg)
    return node


def _read_bag(path):
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(path)]) as reader:
        rows = [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]
    return rows


def _recorder(ros_processes, bag, *params):
    args = ["--ros-args", "-p", f"output:={bag}", "-p", "stamp_source:=header",
            "-p", "discovery_period_s:=0.1", "-p", "flush_period_s:=0.1", *params]
    return ros_processes.python_module("kinetosis_ros.nodes.recorder", *args, name="recorder")


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM])
def test_recorder_discovers_topic_and_closes_bag_with_every_message(
        ros_processes, rclpy_context, tmp_path, stop_signal):
    """All N published messages, their header stamps and metadata.yaml survive a SIGINT/TERM."""
    bag = tmp_path / "bag"
    rec = _recorder(ros_processes, bag)
    node = _publish_imu(rclpy_context, "/imu", N_MESSAGES)
    # Wait until the data is on disk, so the stop below tests closing, not delivery speed.
    from kinetosis_ros.io.bags import scan_mcap

    def on_disk():
        mcap = bag / "bag.mcap"
        return mcap.exists() and len(scan_mcap(mcap)[1]) >= N_MESSAGES

    spin_until(node, on_disk, 30.0)
    rec.signal(stop_signal)
    assert rec.wait(timeout=30) == 0, rec.log()
    node.destroy_node()
    assert (bag / "metadata.yaml").exists()
    rows = _read_bag(bag)
    imu = [r for r in rows if r[0] == "/imu"]
    assert len(imu) == N_MESSAGES
    assert [t for _, t, _ in imu] == [T0_NS + k * DT_NS for k in range(N_MESSAGES)]
    assert imu[-1][2].linear_acceleration.z == pytest.approx(9.81 + N_MESSAGES - 1)
    # The independent reader (mcap tooling) sees the same messages.
    from mcap.reader import make_reader

    with open(bag / "bag.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    imu_ids = [c.id for c in summary.channels.values() if c.topic == "/imu"]
    assert summary.statistics.channel_message_counts[imu_ids[0]] == N_MESSAGES


def test_sigkilled_recorder_leaves_mcap_that_repair_makes_readable(
        ros_processes, rclpy_context, tmp_path):
    """After SIGKILL the flushed chunks are readable by mcap; repair restores the whole bag."""
    from mcap.exceptions import EndOfFile
    from mcap.reader import NonSeekingReader

    from kinetosis_ros.io.bags import scan_mcap
    from kinetosis_ros.io.recording import bag_is_readable

    bag = tmp_path / "bag"
    rec = _recorder(ros_processes, bag, "-p", "topics:=['/imu']")
    node = _publish_imu(rclpy_context, "/imu", N_MESSAGES)
    mcap = bag / "bag.mcap"
    spin_until(node, lambda: mcap.exists() and len(scan_mcap(mcap)[1]) >= N_MESSAGES,
               30.0)
    rec.signal(signal.SIGKILL)
    rec.wait(timeout=30)
    node.destroy_node()
    assert not (bag / "metadata.yaml").exists()
    assert not bag_is_readable(bag)
    n_stream = 0
    with open(mcap, "rb") as f:
        try:  # the streaming reader yields every flushed message, then hits the missing footer
            for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                n_stream += 1
        except EndOfFile:
            pass
    assert n_stream == N_MESSAGES
    out = subprocess.run([sys.executable, "-m", "kinetosis_ros.nodes.recorder", "--repair",
                          str(bag)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    rows = _read_bag(bag)
    assert [t for _, t, _ in rows] == [T0_NS + k * DT_NS for k in range(N_MESSAGES)]
    assert (bag / "bag.mcap.orig").exists()
