"""The live estimator seat by seat (parameter ``cabin_file``): the streamed seats equal the
offline seat path (:class:`kinetosis_ros.models.cabin.CabinStream` on the whole array), over
real DDS too; a bad cabin file stops the node with exit 2 and the key named."""
import numpy as np

from ros_fixtures import (estimator_feed, rclpy_context, ros_domain, ros_env,  # noqa: F401
                          ros_processes)

from kinetosis_ros.io.cabin import load_cabin
from kinetosis_ros.models.cabin import CabinStream
from kinetosis_ros.models.frames import head_inputs_from_imu
from kinetosis_ros.models.streaming import StreamingEstimator
from kinetosis_ros.models.svc_linear import LinearSVC
from kinetosis_ros.models.svc_nonlinear import NonlinearSVC
from motion import pitch_and_heave_motion

DT = 0.01
CABIN = "config/cabin.yaml"


def _offline_seats(s, w, q):
    cabin = load_cabin(CABIN)
    stream = CabinStream(cabin, cabin.imu_position_m, DT,
                         {"nonlinear": NonlinearSVC(), "linear": LinearSVC()})
    return cabin, stream.update(head_inputs_from_imu(s, w, q))


def test_streaming_estimator_seats_equal_the_offline_seats():
    n = 700
    stamps, s, w, q = pitch_and_heave_motion(n)
    cabin, expected = _offline_seats(s, w, q)
    core = StreamingEstimator(sample_rate_hz=100.0, cabin=cabin)
    core.warm_up()
    seen = {}
    for k in range(n):
        assert core.push(int(stamps[k]), s[k], w[k], q[k]) is None
        core.flush_one() or core.flush()
        if k % 13 == 12 or k == n - 1:
            out = core.flush_seats()
            seen[int(out["stamp_ns"])] = out
    index = {int(t): i for i, t in enumerate(stamps)}
    for stamp, out in seen.items():
        for m in ("nonlinear", "linear"):
            np.testing.assert_allclose(out["fmss"][m], expected[m].fmss[:, index[stamp]],
                                       rtol=1e-9, atol=1e-15)
    assert core.flush_seats() is None
    name, fmss = core.seats.worst()
    assert name == cabin.names[int(np.argmax(expected["nonlinear"].fmss[:, -1]))]


def test_estimator_node_publishes_every_seat_and_the_worst_in_diagnostics(estimator_feed):
    from kinetosis_ros.contract import seat_topic
    from kinetosis_ros.io.ros_messages import DIAG_OK

    feed = estimator_feed("test_cabin_source", diagnostics_period_s=0.5, cabin_file=CABIN,
                          seat_period_s=0.1)
    est, diags = feed.process, feed.diags
    n = 600
    stamps, s, w, q = pitch_and_heave_motion(n)
    cabin, expected = _offline_seats(s, w, q)
    seats = {(seat, m): feed.collect(seat_topic(seat, m))
             for seat in cabin.names for m in ("nonlinear", "linear")}
    feed.publish(stamps, s, w, q)

    def cabin_status():
        return feed.status("kinetosis_estimator: cabin", DIAG_OK)

    expected_msgs = (n - 1) // 10   # one per 0.1 s of stamps after the first period
    assert feed.spin_until(lambda: all(len(seats.get((seat, "nonlinear"), {})) >= expected_msgs
                                       for seat in cabin.names) and cabin_status(), 60.0), (
        {k: len(v) for k, v in seats.items()}, [st.name for d in diags[-1:] for st in d.status],
        est.log())
    index = {int(t): i for i, t in enumerate(stamps)}
    for (seat, m), msgs in seats.items():
        i = cabin.names.index(seat)
        for stamp, msg in msgs.items():
            k = index[stamp]
            assert msg.header.frame_id == "base_link"
            np.testing.assert_allclose(msg.vector.x, expected[m].fmss[i, k], rtol=1e-9, atol=1e-15)
            np.testing.assert_allclose(
                msg.vector.y, np.linalg.norm(expected[m].conflict_head[i, k]), rtol=1e-9)
    status = cabin_status()
    fmss_at = {seat: float(status[f"fmss {seat} nonlinear"]) for seat in cabin.names}
    assert status["worst_seat"] == max(fmss_at, key=fmss_at.get)
    assert float(status["worst_fmss"]) == max(fmss_at.values())
    # the monitor shows the seats from the same diagnostics
    from kinetosis_ros.cli.monitor import MonitorState, render_to_text
    from kinetosis_ros.io.ros_messages import diagnostic_array_to_dicts

    monitor = MonitorState(["nonlinear", "linear"])
    for d in diags:
        monitor.on_diagnostics(diagnostic_array_to_dicts(d))
    text = render_to_text(monitor, width=140)
    assert f"cabin: worst seat {status['worst_seat']}" in text
    for seat in cabin.names:
        assert seat in text


def test_bad_cabin_file_stops_the_node_with_exit_2(ros_processes, tmp_path):
    bad = tmp_path / "cabin.yaml"
    bad.write_text("imu_position_m: [0, 0, 0]\nseats: [{name: a, position_m: [0, 0]}]\n")
    est = ros_processes.python_module(
        "kinetosis_ros.nodes.kinetosis_estimator", "--ros-args", "-p", f"cabin_file:={bad}",
        name="kinetosis_estimator")
    assert est.wait(60.0) == 2
    assert "seats[0].position_m" in est.log()
