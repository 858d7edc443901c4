"""The live estimator with IN1 (parameter ``models`` with ``in1``): the chunked IN1 stream equals
one offline IN1 run on the same IMU samples, in the core and over real DDS on
``/kinetosis/msi/in1``, with an IN1 status in ``/diagnostics``; the paper's models still
publish every sample."""
import numpy as np

from ros_fixtures import (estimator_feed, rclpy_context, ros_domain, ros_env,  # noqa: F401
                          ros_processes)

from kinetosis_ros.models.frames import head_inputs_from_imu
from kinetosis_ros.models.parameters import IN1Params
from kinetosis_ros.models.streaming import StreamingEstimator
from kinetosis_ros.models.svc_in1 import IN1SVC
from motion import pitch_and_heave_motion

DT = 0.01


def _offline_in1(s, w, q):
    result = IN1SVC().simulate(head_inputs_from_imu(s, w, q), DT)
    sev = IN1Params().severity
    norm = np.linalg.norm(result.conflict_head, axis=-1)
    ratio = (norm / sev.b_mps2) ** sev.n
    return result, norm, sev.P * ratio / (1.0 + ratio)


def test_streaming_estimator_in1_chunks_equal_one_offline_run():
    n = 700
    stamps, s, w, q = pitch_and_heave_motion(n)
    expected, norm, drive = _offline_in1(s, w, q)
    assert expected.msi_pct[-1] > 1e-3       # the motion makes IN1 move
    core = StreamingEstimator(sample_rate_hz=100.0, in1=True)
    core.warm_up()
    seen, hot = [], 0
    for k in range(n):
        assert core.push(int(stamps[k]), s[k], w[k], q[k]) is None
        one = core.flush_one()
        hot += one is not None
        one or core.flush()
        if k % 13 == 12 or k == n - 1:
            seen.append(core.flush_in1())
    stamp = np.concatenate([o["stamp_ns"] for o in seen])
    np.testing.assert_array_equal(stamp, stamps)
    for key, want in (("msi_pct", expected.msi_pct), ("norm", norm), ("drive", drive)):
        np.testing.assert_allclose(np.concatenate([o[key] for o in seen]), want,
                                   rtol=1e-9, atol=1e-12)
    assert hot == n - 1     # the paper's one-sample hot path after the first sample, as before
    assert core.flush_in1() is None
    assert core.live_in1.last[1] == seen[-1]["msi_pct"][-1]


def test_estimator_node_publishes_in1_msi_equal_to_offline(estimator_feed):
    from kinetosis_ros.contract import IN1_MODEL, model_topic, score_topic
    from kinetosis_ros.io.ros_messages import DIAG_OK

    feed = estimator_feed("test_in1_source", diagnostics_period_s=0.5,
                          models="[nonlinear,in1]", seat_period_s=0.1)
    est = feed.process
    n = 600
    stamps, s, w, q = pitch_and_heave_motion(n)
    expected, norm, drive = _offline_in1(s, w, q)
    msi = feed.collect(score_topic(IN1_MODEL))
    conflict = feed.collect(model_topic("conflict", IN1_MODEL))
    fmss = feed.collect("kinetosis/fmss/nonlinear")
    feed.publish(stamps, s, w, q)

    def in1_status():
        return feed.status("kinetosis_estimator: msi in1", DIAG_OK)

    # IN1 runs every 0.1 s of stamps after the first period: all but the last partial chunk
    expected_msgs = (n - 1) // 10 * 10
    # (both IN1 topics complete: the last chunk's two messages travel on different writers)
    assert feed.spin_until(lambda: len(msi) >= expected_msgs and len(fmss) >= n
                           and set(conflict) == set(msi) and in1_status(), 60.0), \
        (len(msi), len(fmss), est.log())
    assert len(fmss) == n          # the paper's model: every sample, as before
    index = {int(t): i for i, t in enumerate(stamps)}
    assert set(msi) <= set(index) and set(conflict) == set(msi)
    for stamp, msg in msi.items():
        k = index[stamp]
        assert msg.header.frame_id == "base_link"
        np.testing.assert_allclose(msg.vector.x, expected.msi_pct[k], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(msg.vector.y, norm[k], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(msg.vector.z, drive[k], rtol=1e-9, atol=1e-12)
        c = conflict[stamp].vector
        np.testing.assert_allclose([c.x, c.y, c.z], expected.conflict_head[k], rtol=1e-9,
                                   atol=1e-12)
    status = in1_status()
    k = index[int(round(float(status["stamp_s"]) * 1e9 / 1e6)) * 1_000_000]
    np.testing.assert_allclose(float(status["msi_pct"]), expected.msi_pct[k], rtol=1e-6)


def test_unknown_model_stops_the_node_with_exit_2(ros_processes):
    est = ros_processes.python_module(
        "kinetosis_ros.nodes.kinetosis_estimator", "--ros-args", "-p", "models:=[in2]",
        name="kinetosis_estimator")
    assert est.wait(60.0) == 2
    assert "in2" in est.log()
