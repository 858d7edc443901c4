"""The live estimator without ROS: a batch per wake-up gives what one message per callback gives.

``LiveEstimator`` (the node's logic) is fed the same arrivals twice: one message per wake-up
(the one-by-one path: the models run after every sample) and in batches whose boundaries
hypothesis draws (the models run once per batch, through the compiled batch kernel).  What the
node would publish -- every output message (both models, every sample), every seat and IN1
message, every diagnostics status with its counters -- must be the same list, value for value
(exact floats, not a tolerance), in the same order.  The streams mix normal samples with the
fault classes of docs/faults.md (gaps, jumps both ways, repeated/out-of-order/early stamps,
NaN, out-of-range values, bad quaternions, undecodable messages), so batches are cut by
restarts, diagnostics, seat chunks and rejected samples.  Independently, the outputs equal one
offline run of the models over the accepted samples (``fmss_from_imu``).
"""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinetosis_ros.io.cabin import load_cabin
from kinetosis_ros.models.live_estimator import LiveEstimator, StampPeriods
from kinetosis_ros.models.pipeline import fmss_from_imu
from kinetosis_ros.models.streaming import StreamingEstimator
from motion import pitch_and_heave_motion

RATE_HZ = 100.0
DT_NS = 10_000_000
TIMING_KEYS = {"callback_ms_median", "callback_ms_p99", "wakeup_ms_p99",
               "messages_per_wakeup_max"}
CABIN = load_cabin("config/cabin.yaml")


class RecordingSink:
    """What the node would publish, one entry per message, in publication order."""

    def __init__(self):
        self.messages = []
        self.live = None

    def one(self, stamp, step):
        for m, (c, fmss, drive, norm) in step.items():
            self.messages.append(("conflict+fmss", m, int(stamp), *c, fmss, norm, drive))

    def outputs(self, out):
        if out is None:
            return
        names = [k for k in out if k != "stamp_ns"]
        for i, stamp in enumerate(out["stamp_ns"].tolist()):
            for m in names:
                r = out[m]
                self.messages.append(("conflict+fmss", m, stamp, *r["conflict"][i].tolist(),
                                      float(r["fmss"][i]), float(r["norm"][i]),
                                      float(r["drive"][i])))

    def seats(self, out):
        if out is not None:
            self.messages.append(("seats", int(out["stamp_ns"]), *(
                tuple(out[k][m].tolist()) for k in ("fmss", "norm", "drive")
                for m in sorted(out["fmss"]))))

    def in1(self, out):
        if out is None:
            return
        for row in zip(*(out[k].tolist() for k in ("stamp_ns", "msi_pct", "norm", "drive"))):
            self.messages.append(("in1", *row))

    def diagnostics(self, stamp, stale):
        statuses = self.live.statuses(stale, "imu", "base_link", 5.0, 10.0)
        self.messages.append(("diagnostics", int(stamp), stale, [
            (name, level, message, {k: v for k, v in values.items() if k not in TIMING_KEYS})
            for name, level, message, values, _ in statuses]))


def make_live(batch_size=1, cabin=True, in1=True):
    core = StreamingEstimator(sample_rate_hz=RATE_HZ, max_gap_s=1.0,
                              cabin=CABIN if cabin else None, in1=in1)
    core.warm_up()
    sink = RecordingSink()
    live = LiveEstimator(core, sink, diagnostics_period_s=0.2, seat_period_s=0.05,
                         batch_size=batch_size)
    sink.live = live
    return live, sink


# Arrivals: (kind, n).  Each kind is one fault class of docs/faults.md, or normal samples.
SEGMENTS = st.one_of(
    st.tuples(st.just("normal"), st.integers(1, 60)),
    st.tuples(st.just("gap"), st.integers(2, 30)),          # missing samples (< max_gap)
    st.tuples(st.just("jump_forward"), st.integers(2, 5)),  # seconds
    st.tuples(st.just("jump_back"), st.integers(2, 5)),     # seconds
    st.tuples(st.just("back_small"), st.integers(1, 20)),   # samples back (< max_gap)
    st.tuples(st.just("repeat"), st.integers(1, 3)),
    st.tuples(st.just("early"), st.integers(1, 3)),
    st.tuples(st.just("nan"), st.integers(1, 3)),
    st.tuples(st.just("out_of_range"), st.integers(1, 3)),
    st.tuples(st.just("bad_quaternion"), st.integers(1, 3)),
    st.tuples(st.just("malformed"), st.integers(1, 3)),
)


def arrivals(segments, n_motion=4000):
    """``[(kind, stamp_ns, s, w, q)]``: the messages in arrival order, on a pitch/heave motion
    (every sample different, so that a misplaced sample shows)."""
    stamps, s, w, q = pitch_and_heave_motion(n_motion)
    out, t, k = [], int(stamps[0]), 0

    def sample(kind, stamp, scale_s=1.0, scale_q=1.0):
        nonlocal k
        j = k % n_motion
        k += 1
        out.append((kind, int(stamp), s[j] * scale_s, w[j], q[j] * scale_q))

    for kind, n in segments:
        if kind == "normal":
            for _ in range(n):
                t += DT_NS
                sample("imu", t)
        elif kind == "gap":
            t += n * DT_NS
            sample("imu", t)
        elif kind in ("jump_forward", "jump_back"):
            t += (1 if kind == "jump_forward" else -1) * n * 1_000_000_000
            sample("imu", t)
        elif kind == "back_small":
            sample("imu", t - n * DT_NS)
        elif kind == "repeat":
            for _ in range(n):
                sample("imu", t)
        elif kind == "early":
            for _ in range(n):
                sample("imu", t + DT_NS // 5)
        else:
            for _ in range(n):
                t += DT_NS
                sample("malformed" if kind == "malformed" else "imu", t,
                       scale_s=np.nan if kind == "nan" else 1e4 if kind == "out_of_range"
                       else 1.0, scale_q=1.5 if kind == "bad_quaternion" else 1.0)
    return out


def feed(live, messages, boundaries=None, close=True):
    """One wake-up per message (``boundaries`` None: the one-by-one path) or per batch (the
    sizes in ``boundaries``, cycled); then the node's close (``close``)."""
    sizes = iter(boundaries * (len(messages) + 1) if boundaries else [1] * len(messages))
    at = 0
    while at < len(messages):
        n = next(sizes)
        batch = messages[at:at + n]
        at += len(batch)
        for kind, stamp, s, w, q in batch:
            if kind == "malformed":
                live.reject("malformed", "malformed sensor_msgs/Imu: 60 bytes")
            else:
                live.accept(stamp, s, w, q, batched=boundaries is not None)
        live.end_batch(0.0, len(batch), clock=lambda: 1e-4)
    if not close:
        return
    out, seats, in1 = live.close()
    live.sink.outputs(out)
    live.sink.seats(seats)
    live.sink.in1(in1)


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(segments=st.lists(SEGMENTS, min_size=1, max_size=8),
       boundaries=st.lists(st.integers(1, 70), min_size=1, max_size=6))
def test_batches_publish_what_one_by_one_publishes(segments, boundaries):
    messages = arrivals([("normal", 15)] + segments + [("normal", 25)])
    (one_by_one, _), (batched, _) = make_live(), make_live()
    feed(one_by_one, messages)
    feed(batched, messages, boundaries)
    assert batched.sink.messages == one_by_one.sink.messages
    assert batched.core.counts == one_by_one.core.counts
    # every processed sample came out once per model, never NaN
    outputs = [m for m in batched.sink.messages if m[0] == "conflict+fmss"]
    assert len(outputs) == 2 * batched.core.counts["processed"]
    assert all(math.isfinite(v) for m in outputs for v in m[3:])


@pytest.mark.parametrize("batch", [1, 3, 64, 1000])
def test_batched_outputs_equal_one_offline_run(batch):
    """Independent path: the published FMSS of a clean stream (and of one with a gap bridged
    by holding) equals the vectorised models run once over the same samples."""
    stamps, s, w, q = pitch_and_heave_motion(1200)
    keep = np.ones(len(stamps), bool)
    keep[500:507] = False                       # 7 missing samples: held across the gap
    messages = [("imu", int(stamps[k]), s[k], w[k], q[k]) for k in np.flatnonzero(keep)]
    live, sink = make_live(cabin=False, in1=False)
    feed(live, messages, [batch])
    got = {m: np.array([x[6] for x in sink.messages if x[0] == "conflict+fmss" and x[1] == m])
           for m in ("nonlinear", "linear")}
    held = np.arange(len(stamps))
    held[500:507] = 499
    for m in got:
        offline = fmss_from_imu(s[held], w[held], q[held], 1 / RATE_HZ, model=m).fmss
        np.testing.assert_allclose(got[m], offline, rtol=1e-9, atol=1e-15)
    assert live.core.counts["filled"] == 7 and live.core.counts["processed"] == len(stamps)


def test_batch_kernel_is_the_one_sample_kernel_sample_after_sample():
    """OneSampleStep.run over N rows gives exactly (bit for bit) N calls of step."""
    stamps, s, w, q = pitch_and_heave_motion(300)
    a, b = StreamingEstimator(sample_rate_hz=RATE_HZ), StreamingEstimator(sample_rate_hz=RATE_HZ)
    for core in (a, b):
        core.warm_up()
        core.push(int(stamps[0]), s[0], w[0], q[0])
        core.flush()                             # starts the states (the vectorised path)
    steps = [a.fast.step(s[k], w[k], q[k], a.states) for k in range(1, 300)]
    rows = np.empty((299, 2, 6))
    values = np.hstack([s[1:], w[1:], q[1:]])
    assert b.fast.run(values, b.states, rows) == 299
    for k, step in enumerate(steps):
        for i, m in enumerate(("nonlinear", "linear")):
            c, fmss, drive, norm = step[m]
            assert rows[k, i].tolist() == [*c, fmss, drive, norm]


def test_a_non_finite_output_in_a_batch_restarts_the_models_as_one_by_one():
    """The output guard inside the batch kernel: the models start over at the sample whose
    output is not finite, as the one-sample path does, and nothing non-finite comes out."""
    stamps, s, w, q = pitch_and_heave_motion(400)
    results = []
    for batch in (None, [37]):
        live, sink = make_live()
        messages = [("imu", int(stamps[k]), s[k], w[k], q[k]) for k in range(400)]
        feed(live, messages[:111], batch, close=False)
        live.core.states["nonlinear"].x[:] = np.nan      # the models diverged
        feed(live, messages[111:], batch)
        results.append((sink.messages, live.core.counts))
    (one, c_one), (many, c_many) = results
    assert many == one and c_many == c_one
    assert c_one["model_restarts"] == 1
    assert all(math.isfinite(v) for m in one if m[0] == "conflict+fmss" for v in m[3:])


def test_guard_restart_buffers_the_sample_once_for_seats_and_in1():
    """StreamingEstimator.flush_one, output non-finite: the sample goes to the seats and IN1
    once (it used to be buffered twice: there and again by the array path)."""
    stamps, s, w, q = pitch_and_heave_motion(60)
    core = StreamingEstimator(sample_rate_hz=RATE_HZ, cabin=CABIN, in1=True)
    core.warm_up()
    for k in range(60):
        if k == 30:
            core.states["linear"].zi[:] = np.inf    # the next step's output is not finite
        assert core.push(int(stamps[k]), s[k], w[k], q[k]) is None
        if core.flush_one() is None:
            core.flush()
    assert core.counts["model_restarts"] == 1
    for stream in (core.live_in1, core.seats):
        assert stream.pending == 60
        buffered = stream.take()[0]
        np.testing.assert_array_equal(buffered, stamps)


def test_stamp_periods():
    p = StampPeriods(0.1)
    due = [p.due(t) for t in (0, 50_000_000, 100_000_000, 150_000_000, 450_000_000,
                              460_000_000, 500_000_000, 100_000_000)]
    # first stamp starts; 0.1 s later due; a skip of several periods is one; back > a period
    # starts over
    assert due == [False, False, True, False, True, False, True, False]
    assert p.next_ns == 200_000_000


def test_the_callback_time_includes_the_models_and_every_publish():
    """The time a wake-up reports runs until its outputs are published: a sink whose publishing
    takes 3 ms (a clock it advances) makes a one-message wake-up count >= 3 ms.  The node used
    to pass the time before the models ran: its diagnostics said 0.16 ms where the bench
    measured 0.67 ms for the same wake-ups."""
    live, sink = make_live(cabin=False, in1=False)
    now = [0.0]
    publish_one = sink.one

    def slow_one(stamp, step):
        publish_one(stamp, step)
        now[0] += 3e-3
    sink.one = slow_one
    stamps, s, w, q = pitch_and_heave_motion(6)
    for k in range(6):
        started = now[0]
        live.accept(int(stamps[k]), s[k], w[k], q[k], batched=True)
        live.end_batch(started, 1, clock=lambda: now[0])
    times = live.per_wakeup_s.values()
    assert times[0] == 0.0 and np.allclose(times[1:], 3e-3)   # the first sample starts the models
    values = live.statuses(False, "imu", "base_link", 5.0, 10.0)[0][3]
    assert values["callback_ms_p99"] == pytest.approx(3.0)


def test_a_wakeup_looks_for_waiting_samples_once_the_next_is_due():
    """``behind``: another message can be waiting only once the next sample's nominal stamp
    has passed (or while the rate and the last stamp are not known)."""
    live, _ = make_live(cabin=False, in1=False)
    stamps, s, w, q = pitch_and_heave_motion(2)
    assert live.behind(0)                                  # nothing accepted yet
    live.accept(int(stamps[0]), s[0], w[0], q[0], batched=True)
    step_ns = int(1e9 / RATE_HZ)
    assert not live.behind(int(stamps[0]) + step_ns - 1)   # keeping up: nothing to look for
    assert live.behind(int(stamps[0]) + step_ns)           # the next one is due
    assert live.behind(int(stamps[0]) + 100 * step_ns)     # fallen behind


def test_a_lagging_sim_clock_reports_no_silence_but_real_silence_is_reported():
    """The node-clock timer reports "no input" for a period without samples.  In simulated
    time the clock can lag the samples (the lock-step graph: one wake-up takes every sample
    waiting; /clock is best effort, depth 1), so a timer that catches up after the last sample
    must not call that silence (the likely cause of one CI run's 61 diagnostics in 60 s of
    lock-step, test_nodes_graph); real silence still is reported, and on the system clock the
    rule is the arrival of samples, as before."""
    stamps, s, w, q = pitch_and_heave_motion(101)
    for clock_is_stamps, expect in ((True, [True]), (False, [True, True])):
        live, sink = make_live(cabin=False, in1=False)
        for k, t in enumerate(stamps):
            live.accept(int(t), s[k], w[k], q[k])
        last = int(stamps[-1])
        live.timer(lambda: last - 400_000_000, clock_is_stamps)   # samples came: never stale
        sink.messages.clear()
        live.timer(lambda: last, clock_is_stamps)      # no sample since; the clock caught up
        live.timer(lambda: last + 200_000_000, clock_is_stamps)   # a whole period of silence
        stale = [m[2] for m in sink.messages if m[0] == "diagnostics"]
        assert stale == expect, (clock_is_stamps, stale)
    # A simulation restarted: the clock jumped back 10 s, and no input followed.
    live, sink = make_live(cabin=False, in1=False)
    for k, t in enumerate(stamps):
        live.accept(int(t), s[k], w[k], q[k])
    live.timer(lambda: last, True)                      # samples came: never stale
    sink.messages.clear()
    live.timer(lambda: last - 10_000_000_000, True)
    assert [m[2] for m in sink.messages if m[0] == "diagnostics"] == [True]
