"""bag_player -> kinetosis_estimator over real DDS gives the FMSS of ``kinetosis score`` on the
same bag (the offline path is the independent reference), and /clock carries the bag time."""
import json

import numpy as np
import pytest

from ros_fixtures import rclpy_context, ros_domain, ros_env, ros_processes, spin_until  # noqa: F401

from kinetosis_ros.cli.main import main as kinetosis
from kinetosis_ros.io.bags import open_bag
from kinetosis_ros.io.bags import playback_schedule
from kinetosis_ros.io.synthetic import SineMotion, write_imu_bag

pytest.importorskip("rclpy")

RATE_HZ = 50.0
MOTION = SineMotion(pitch_amp_rad=0.1, pitch_freq_hz=0.2, heave_amp_mps2=1.0, heave_freq_hz=0.16)


@pytest.fixture(scope="module")
def flight_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "flight"
    write_imu_bag(path, 30.0, RATE_HZ, MOTION)
    return path


def test_schedule_follows_rate_factor_and_offset(flight_bag):
    """Due times = (log time - first - offset) / rate, exactly (no wall clock involved)."""
    with open_bag(flight_bag) as bag:
        items = list(playback_schedule(bag, ["/imu"], rate=4.0, start_offset_s=10.0))
    assert len(items) == int(20.0 * RATE_HZ) + 1
    due = np.array([i[0] for i in items])
    np.testing.assert_allclose(np.diff(due), 1.0 / RATE_HZ / 4.0, atol=1e-9)
    assert due[0] == pytest.approx(0.0, abs=1e-9)
    assert items[0][2] == "sensor_msgs/msg/Imu"


def test_replay_into_estimator_equals_offline_score(flight_bag, ros_processes, rclpy_context, capsys):
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu

    from kinetosis_ros.io.ros_messages import stamp_to_ns
    from kinetosis_ros.nodes.qos import reliable_qos
    from kinetosis_ros.processes import node_command

    assert kinetosis(["score", str(flight_bag), "--json"]) == 0
    offline = json.loads(capsys.readouterr().out)

    est = ros_processes.start(node_command("kinetosis_ros.nodes.kinetosis_estimator", {
        "input_qos": "reliable", "use_sim_time": True}), name="estimator")
    node = Node("replay_probe", context=rclpy_context)
    fmss = {m: {} for m in ("nonlinear", "linear")}
    clock = []
    for m in fmss:
        node.create_subscription(
            Vector3Stamped, f"/kinetosis/fmss/{m}",
            lambda msg, m=m: fmss[m].__setitem__(stamp_to_ns(msg.header.stamp), msg.vector.x),
            reliable_qos(2000))
    node.create_subscription(Clock, "/clock", lambda c: clock.append(stamp_to_ns(c.clock)),
                             reliable_qos(2000))
    imu = []  # the probe listens to /imu too, so both topics have 2 subscribers before playing
    node.create_subscription(Imu, "/imu", imu.append, reliable_qos(2000))
    assert spin_until(node, lambda: node.count_publishers("/kinetosis/fmss/linear") >= 1, 30), est.log()
    player = ros_processes.start(node_command("kinetosis_ros.nodes.bag_player", {
        "bag": str(flight_bag), "rate": 10.0, "wait_for_subscribers": 2}), name="bag_player")
    n = offline["samples"]
    assert spin_until(node, lambda: all(len(v) >= n for v in fmss.values()) and len(clock) >= n
                      and len(imu) >= n, 90), (f"received {[len(v) for v in fmss.values()]} FMSS, {len(clock)} clock "
                            f"of {n}\n" + est.log() + player.log())
    with open_bag(flight_bag) as bag:
        log_times = [t for _, t, _ in bag.raw_messages(["/imu"])]
    assert clock == log_times  # /clock: the bag time of every message, in order
    assert len(imu) == n
    for m in fmss:
        last = fmss[m][max(fmss[m])]
        assert last == pytest.approx(offline["fmss_final"][m], rel=0.01), m
        assert max(fmss[m].values()) == pytest.approx(offline["fmss_max"][m], rel=0.01), m
    assert player.wait(30) == 0, player.log()
    node.destroy_node()
