"""StreamingEstimator (the estimator node's ROS-free core): streaming equals one offline run;
gaps, bad samples and the nominal rate are handled and counted; the one-sample hot path equals
the vectorised path.

The expected FMSS always comes from the other path: the core models run once over the whole
array (kinetosis_ros.models.pipeline.fmss_from_imu).
"""
import numpy as np
import pytest

from kinetosis_ros.models.frames import imu_from_body_states
from kinetosis_ros.models.pipeline import fmss_from_imu
from kinetosis_ros.models.streaming import StreamingEstimator
from motion import pitch_and_heave_motion

DT = 0.01
T0_NS = 5_000_000_000


@pytest.mark.parametrize("batch", [1, 7, 100])
def test_streaming_estimator_equals_one_offline_run(batch):
    """Chunked streaming with state passing gives the one-shot FMSS (to 1e-9 relative)."""
    stamps, s, w, q = pitch_and_heave_motion(1500)
    est = StreamingEstimator(sample_rate_hz=1 / DT)
    fmss = {"nonlinear": [], "linear": []}
    for k in range(len(stamps)):
        assert est.push(stamps[k], s[k], w[k], q[k]) is None
        if est.pending >= batch:
            out = est.flush()
            for m in fmss:
                fmss[m].append(out[m]["fmss"])
    out = est.flush()
    if out:
        for m in fmss:
            fmss[m].append(out[m]["fmss"])
    for m in fmss:
        online = np.concatenate(fmss[m])
        offline = fmss_from_imu(s, w, q, DT, model=m).fmss
        assert online.shape == offline.shape
        np.testing.assert_allclose(online, offline, rtol=1e-9, atol=1e-12)
        assert offline[-1] > 1e-4  # the motion does drive the models (the lag is 720 s)


def test_gap_is_bridged_by_hold_and_counted():
    """Three missing samples are filled with the last sample and reported as one gap."""
    stamps, s, w, q = pitch_and_heave_motion(400)
    keep = np.ones(400, bool)
    keep[200:203] = False
    est = StreamingEstimator(sample_rate_hz=1 / DT)
    for k in np.flatnonzero(keep):
        est.push(stamps[k], s[k], w[k], q[k])
    online = est.flush()["nonlinear"]["fmss"]
    s_h, w_h, q_h = s.copy(), w.copy(), q.copy()
    s_h[200:203], w_h[200:203], q_h[200:203] = s[199], w[199], q[199]
    offline = fmss_from_imu(s_h, w_h, q_h, DT).fmss
    np.testing.assert_allclose(online, offline, rtol=1e-9, atol=1e-12)
    assert est.counts["gaps"] == 1 and est.counts["filled"] == 3


def test_bad_samples_are_dropped_and_counted():
    stamps, s, w, q = pitch_and_heave_motion(50)
    est = StreamingEstimator(sample_rate_hz=1 / DT, max_gap_s=0.5)
    for k in range(30):
        est.push(stamps[k], s[k], w[k], q[k])
    assert est.push(stamps[30], s[30] * np.nan, w[30], q[30]) == "non_finite"
    assert est.push(stamps[29], s[29], w[29], q[29]) == "repeated"
    assert est.push(stamps[20], s[20], w[20], q[20]) == "out_of_order"
    assert est.push(stamps[31], s[31], w[31], q[31] * 0) == "bad_orientation"
    # A jump back by more than max_gap_s is a restart of the source, not a bad sample.
    assert est.push(stamps[0] - 10**9, s[0], w[0], q[0]) is None
    c = est.counts
    assert (c["non_finite"], c["repeated"], c["out_of_order"], c["bad_orientation"],
            c["time_jumps"], c["restarts"]) == (1, 1, 1, 1, 1, 1)


def test_nominal_rate_estimated_from_first_intervals():
    stamps, s, w, q = pitch_and_heave_motion(40)
    est = StreamingEstimator(sample_rate_hz=0.0)
    for k in range(40):
        est.push(stamps[k], s[k], w[k], q[k])
    assert est.dt_s == pytest.approx(DT, rel=1e-9)
    assert est.flush()["stamp_ns"].shape == (40,)


def test_hot_path_equals_vectorised_path_sample_by_sample():
    stamps, s, w, q = pitch_and_heave_motion(800)
    fast, slow = StreamingEstimator(sample_rate_hz=100.0), StreamingEstimator(
        sample_rate_hz=100.0, fast=False)
    for k in range(800):
        fast.push(stamps[k], s[k], w[k], q[k])
        slow.push(stamps[k], s[k], w[k], q[k])
        a, b = fast.flush(), slow.flush()
        for m in ("nonlinear", "linear"):
            np.testing.assert_allclose(a[m]["conflict"], b[m]["conflict"], rtol=1e-9, atol=1e-15)
            np.testing.assert_allclose(a[m]["fmss"], b[m]["fmss"], rtol=1e-9, atol=1e-18)
    assert fast.fast is not None and slow.fast is None


def test_accel_plus_orientation_gives_the_imu_specific_force():
    """plant_sim's AccelStamped (v_b' + w x v_b, FLU) -> s = a - R^T g equals the IMU reading."""
    from kinetosis_ros.models.frames import head_from_body
    from kinetosis_ros.models.frames import specific_force_flu_from_accel_scalar

    rng = np.random.default_rng(5)
    x = rng.normal(size=(20, 9)) * [2, 2, 1, 0.3, 0.3, 0.3, 0.3, 0.3, 3]
    xdot = rng.normal(size=(20, 9))
    s_imu, _, q = imu_from_body_states(x, xdot)
    a_flu = head_from_body(xdot[:, 0:3] + np.cross(x[:, 3:6], x[:, 0:3]))
    for k in range(20):
        np.testing.assert_allclose(specific_force_flu_from_accel_scalar(a_flu[k], q[k]), s_imu[k],
                                   atol=1e-12)
