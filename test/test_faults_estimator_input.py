"""Input faults into the LIVE estimator (issue 14): one ``kinetosis_estimator`` process over
real DDS, fed hypothesis-generated IMU streams mixing normal samples with bursts, floods at
10x the rate, gaps, jumps both ways, repeated and out-of-order stamps, NaN, non-unit
quaternions and wrong frame ids.

The expected counters come from :class:`Reference`, a plain re-statement of the estimator's
defined behaviour per fault class (docs/faults.md) written from the table, not from the node's
code; the node's ``/diagnostics`` counters must equal it exactly, every fault class that
occurred must be named in a diagnostic message with the right level, and every accepted
sample must come out as a finite FMSS (never NaN, never silently missing).
"""
import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import record_case
from ros_fixtures import isolated_ros_env, reserve_domain_id  # noqa: F401

pytestmark = pytest.mark.faults

RATE_HZ = 100.0
DT_NS = 10_000_000
MAX_GAP_S = 1.0
DIAG_PERIOD_S = 0.2
COUNTERS = ("filled", "gaps", "skipped", "non_finite", "bad_orientation", "foreign_frame",
            "out_of_order", "repeated", "early", "time_jumps", "restarts")
ERROR_CLASSES = {"non_finite", "bad_orientation", "time_jumps", "skipped"}
NAMED_BY = {   # counter -> words its diagnostic message must contain
    "filled": "bridged by holding", "non_finite": "non-finite", "bad_orientation": "unit "
    "orientation", "foreign_frame": "frame other than", "out_of_order": "out-of-order",
    "repeated": "repeated stamp", "early": "faster than the nominal rate",
    "time_jumps": "time jump", "skipped": "missing across the jumps"}


class Reference:
    """The defined behaviour, per sample (nominal interval known, max_gap_s = 1 s)."""

    def __init__(self):
        self.last = None
        self.counts = {k: 0 for k in COUNTERS}
        self.counts.update(samples=0, processed=0)

    def push(self, stamp_ns, finite=True, unit_quaternion=True, frame_ok=True):
        c = self.counts
        c["samples"] += 1
        if not frame_ok:
            c["foreign_frame"] += 1          # used as if in base_link, counted
        if not finite:
            c["non_finite"] += 1
            return
        if not unit_quaternion:
            c["bad_orientation"] += 1
            return
        if self.last is not None:
            d = stamp_ns - self.last
            if d == 0:
                c["repeated"] += 1
                return
            if d < 0 and -d <= MAX_GAP_S * 1e9:
                c["out_of_order"] += 1
                return
            if d < 0:
                c["time_jumps"] += 1
                c["restarts"] += 1
            elif d < DT_NS / 2:
                c["early"] += 1
                return
            else:
                k = round(d / DT_NS)
                if k >= 2 and d > MAX_GAP_S * 1e9:
                    c["time_jumps"] += 1
                    c["restarts"] += 1
                    c["skipped"] += k - 1
                elif k >= 2:
                    c["gaps"] += 1
                    c["filled"] += k - 1
                    c["processed"] += k - 1
        c["processed"] += 1
        self.last = stamp_ns


# One segment of a stream: (kind, size).  Every stream is published as fast as the test can
# (a burst); at most ~950 messages, within the reliable queues' depth of 1000, so that DDS
# drops nothing and the counters can be compared exactly (the burst beyond the queue is
# test_burst_beyond_the_queue_is_reported_as_missing_samples).
SEGMENTS = st.one_of(
    st.tuples(st.just("normal"), st.integers(1, 40)),
    st.tuples(st.just("burst"), st.integers(50, 150)),      # back to back, nominal stamps
    st.tuples(st.just("flood"), st.integers(5, 60)),        # stamps at 10x the rate
    st.tuples(st.just("gap"), st.integers(2, 90)),          # missing samples (< max_gap)
    st.tuples(st.just("jump_forward"), st.integers(2, 30)), # seconds
    st.tuples(st.just("jump_back"), st.integers(2, 30)),    # seconds
    st.tuples(st.just("back_small"), st.integers(1, 50)),   # samples back (< max_gap)
    st.tuples(st.just("repeat"), st.integers(1, 5)),
    st.tuples(st.just("nan"), st.integers(1, 5)),
    st.tuples(st.just("bad_quaternion"), st.integers(1, 5)),
    st.tuples(st.just("wrong_frame"), st.integers(1, 5)),
)


def build_stream(segments, t0_ns):
    """``[(stamp_ns, finite, unit quaternion, frame_id)]`` for the segments, from ``t0_ns``."""
    out = []
    t = t0_ns

    def sample(stamp, finite=True, unit=True, frame="base_link"):
        out.append((stamp, finite, unit, frame))

    for kind, n in segments:
        if kind in ("normal", "burst"):
            for _ in range(n):
                t += DT_NS
                sample(t)
        elif kind == "flood":
            for _ in range(n):
                t += DT_NS // 10
                sample(t)
        elif kind == "gap":
            t += n * DT_NS
            sample(t)
        elif kind == "jump_forward":
            t += n * 1_000_000_000
            sample(t)
        elif kind == "jump_back":
            t -= n * 1_000_000_000
            sample(t)
        elif kind == "back_small":
            sample(t - n * DT_NS)
        elif kind == "repeat":
            for _ in range(n):
                sample(t)
        elif kind in ("nan", "bad_quaternion", "wrong_frame"):
            for _ in range(n):
                t += DT_NS
                sample(t, finite=kind != "nan", unit=kind != "bad_quaternion",
                       frame="imu_link" if kind == "wrong_frame" else "base_link")
    return out, t


class LiveEstimator:
    """The estimator process and a test node that feeds it and reads its outputs."""

    def __init__(self, tmp_path):
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node

        from kinetosis_ros.io.ros_messages import rclpy_types
        from kinetosis_ros.nodes.qos import reliable_qos
        from kinetosis_ros.processes import ManagedProcess, node_command

        self.domain, self._lock = reserve_domain_id()
        env = isolated_ros_env(self.domain)
        argv = node_command("kinetosis_ros.nodes.kinetosis_estimator", {
            "input_qos": "reliable", "sample_rate_hz": RATE_HZ, "max_gap_s": MAX_GAP_S,
            "diagnostics_period_s": DIAG_PERIOD_S, "models": ["nonlinear"]})
        self.proc = ManagedProcess(argv, env, tmp_path / "estimator.log", "kinetosis_estimator")
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain)
        self.node = Node("fault_feeder", context=self.context)
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Vector3Stamped
        from sensor_msgs.msg import Imu

        self.types = rclpy_types()
        self.pub = self.node.create_publisher(Imu, "imu", reliable_qos(1000))
        self.fmss = []          # (stamp ns, value)
        self.diags = []         # (level, message, values)
        self.node.create_subscription(
            Vector3Stamped, "kinetosis/fmss/nonlinear",
            lambda m: self.fmss.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                                        m.vector.x)), reliable_qos(10000))
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag,
                                      reliable_qos(1000))
        from rclpy.executors import SingleThreadedExecutor

        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.spin_until(lambda: self.pub.get_subscription_count() >= 1
                        and self.proc.poll() is None and "spinning" in self.proc.log(), 120.0,
                        "the estimator to start")

    def _on_diag(self, msg):
        from kinetosis_ros.io.ros_messages import level_to_int

        for s in msg.status:
            if s.name == "kinetosis_estimator: input":
                self.diags.append((level_to_int(s.level), s.message,
                                   {kv.key: kv.value for kv in s.values}))

    def spin_until(self, predicate, timeout_s, what):
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting for {what}\n{self.proc.tail(20)}")
            self.executor.spin_once(timeout_sec=0.02)

    def publish(self, stream):
        from kinetosis_ros.io.ros_messages import build_imu

        s_good, w, q = np.array([0.3, -0.2, 9.81]), np.array([0.01, 0.02, -0.01]), \
            np.array([0.0, 0.0, 0.0, 1.0])
        for stamp, finite, unit, frame in stream:
            s = s_good if finite else s_good * np.nan
            qq = q if unit else q * 1.5
            self.pub.publish(build_imu(self.types, int(stamp), frame, qq, w, s))
            self.executor.spin_once(timeout_sec=0)

    def counters(self):
        return {k: int(v) for k, v in self.diags[-1][2].items() if k in COUNTERS
                or k in ("samples", "processed")} if self.diags else None

    def close(self):
        try:
            self.proc.stop(timeout=5.0)
            self.executor.shutdown()
            self.node.destroy_node()
            self.context.try_shutdown()
        finally:
            self._lock.close()


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    est = LiveEstimator(tmp_path_factory.mktemp("estimator_faults"))
    est.reference = Reference()
    est.t_ns = 10_000 * 10**9
    try:
        yield est
    finally:
        est.close()


def feed_and_compare(live, segments):
    """Publish one stream (then a clean tail that triggers the diagnostics) and compare."""
    ref = live.reference
    before = dict(ref.counts)
    n_fmss_before, n_diag_before = len(live.fmss), len(live.diags)
    # Start every stream 100 s after the last one: one forward jump, counted on both sides.
    body, t_end = build_stream([("jump_forward", 100)] + list(segments), live.t_ns)
    tail, t_end = build_stream([("normal", int(3 * DIAG_PERIOD_S * RATE_HZ))], t_end)
    for stamp, finite, unit, frame in body + tail:
        ref.push(stamp, finite, unit, frame == "base_link")
    live.t_ns = t_end
    live.publish(body + tail)
    # The last diagnostics of the tail were triggered after the whole body was counted.
    body_samples = before["samples"] + len(body)
    live.spin_until(lambda: live.diags and int(live.diags[-1][2]["samples"]) >= body_samples
                    + int(DIAG_PERIOD_S * RATE_HZ) and len(live.fmss) - n_fmss_before
                    >= ref.counts["processed"] - before["processed"], 60.0,
                    "the stream's diagnostics and outputs")
    got = live.counters()
    expected = {k: ref.counts[k] for k in COUNTERS}
    assert {k: got[k] for k in COUNTERS} == expected, segments
    # Outputs: one finite FMSS per processed sample (filled ones included), none else.
    new_fmss = live.fmss[n_fmss_before:]
    assert len(new_fmss) == ref.counts["processed"] - before["processed"], segments
    assert all(math.isfinite(v) for _, v in new_fmss)
    # Diagnostics: every fault class that happened is named, at its level.
    messages = live.diags[n_diag_before:]
    delta = {k: ref.counts[k] - before[k] for k in COUNTERS}
    for key, n in delta.items():
        if n and key in NAMED_BY:
            named = [(lvl, msg) for lvl, msg, _ in messages if NAMED_BY[key] in msg]
            assert named, (key, n, [m for _, m, _ in messages])
            want = 2 if key in ERROR_CLASSES else 1
            assert max(lvl for lvl, _ in named) >= want, (key, named)
    # ... and nothing is claimed that did not happen.
    for lvl, msg, _ in messages:
        for key, words in NAMED_BY.items():
            if words in msg:
                assert delta[key] > 0, (msg, delta)
    return delta


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.lists(SEGMENTS, min_size=1, max_size=6))
def test_live_estimator_faults_have_defined_counted_and_named_behaviour(live, segments):
    delta = feed_and_compare(live, segments)
    kinds = sorted({k for k, _ in segments})
    record_case("estimator input (live, hypothesis)", "+".join(kinds), True, 0,
                 "")
    assert live.proc.poll() is None


def test_burst_beyond_the_queue_is_reported_as_missing_samples(live):
    """A 20,000-message burst into a reliable depth-1000 queue: DDS drops what does not fit
    (keep-last); the estimator cannot know why, but says how many samples are missing, how
    many gaps it bridged and how often it restarted, instead of "gaps bridged" alone."""
    ref = live.reference
    n_before = len(live.diags)
    # The node's counters before the burst: the reference's, which equal them after every
    # earlier stream (its last diagnostics may be up to one period behind).
    c0 = dict(ref.counts)
    body, t_end = build_stream([("burst", 20_000)], live.t_ns)   # continues the last stream
    tail, t_end = build_stream([("normal", 60)], t_end)
    live.t_ns = t_end
    live.publish(body + tail)
    sent = len(body) + len(tail)
    in_flight = int(DIAG_PERIOD_S * RATE_HZ) + 1   # at most one diagnostics period behind
    settled = {"accounted": -1, "since": time.monotonic()}

    def received_and_missing(c):
        return (c["samples"] - c0["samples"],
                (c["filled"] - c0["filled"]) + (c["skipped"] - c0["skipped"]))

    def accounted():
        return sum(received_and_missing(live.counters()))

    def settled_down():
        # Every stamp received or reported missing, or the counters still for 15 s.  Reliable
        # DDS resends what a full reader queue turned away only after heartbeats: the last
        # few hundred samples of the burst arrived after stalls of 1-5.3 s on a quiet machine
        # (either executor), so the 1 s wait this test had read the counters mid-way (18160
        # of 20060).  Complete, it returns at once; 15 s is spent only when something is lost.
        if not live.diags or len(live.diags) == n_before:
            return False
        n = accounted()
        if n >= sent - in_flight:
            return True
        if n != settled["accounted"]:
            settled.update(accounted=n, since=time.monotonic())
        return time.monotonic() - settled["since"] > 15.0
    live.spin_until(settled_down, 120.0, "the burst's diagnostics")
    c = live.counters()
    received, missing = received_and_missing(c)
    # The reference cannot know what DDS dropped: resynchronise it on the node's counters
    # and on the last stamp (the tail's; at most one diagnostics period is in flight).
    ref.counts.update(c)
    ref.last = t_end
    # Every one of the 20,061 stamps is either received or reported missing, give or take the
    # samples still in flight when the last diagnostics went out.
    assert received + missing <= sent
    assert received + missing >= sent - in_flight, (received, missing)
    texts = [m for _, m, _ in live.diags[n_before:]]
    if missing:
        assert any("missing" in t for t in texts), texts
    assert not any(t == "bad samples" for t in texts)
    record_case("estimator input (live)", "20,000-message burst, depth 1000", True, 0,
                 f"{received} received, {missing} reported missing (DDS keep-last dropped "
                 f"them), {c['restarts'] - c0['restarts']} restarts")
