"""One interval classification for the live estimator, the bag scorer and the CSV tools.

The scalar path (the estimator's per-sample hot path) equals the vectorised one (the scorer's
chunks) for any interval; the thresholds hold at their boundaries; and the live and offline
consumers classify the same stamps the same way: hypothesis-generated stamp series (regular,
early, gaps, jumps both ways, repeated and backward stamps, every boundary) go through the
estimator and through the scorer, and every gap the scorer interpolates is one the estimator
bridges with the same number of missing samples, every stamp the scorer refuses is one the
estimator drops or restarts at, and nothing else.
"""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinetosis_ros.errors import InputError
from kinetosis_ros.io.quality import QualityPolicy, StreamQuality
from kinetosis_ros.models.intervals import IntervalClassifier, IntervalKind
from kinetosis_ros.models.streaming import StreamingEstimator
from kinetosis_ros.models.timeseries import check_stamps

DT_NS = 10_000_000
MAX_GAP_NS = 1_000_000_000
T0_NS = 100_000_000_000
LEVEL = ((0.0, 0.0, 9.80665), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))   # s, w, q of a hover

BOUNDARIES = (DT_NS // 2 - 1, DT_NS // 2, 3 * DT_NS // 2, 3 * DT_NS // 2 + 1, 5 * DT_NS // 2,
              MAX_GAP_NS, MAX_GAP_NS + 1, 0, -1, -MAX_GAP_NS, -MAX_GAP_NS - 1)
INTERVALS = st.one_of(
    st.integers(DT_NS // 2, 3 * DT_NS // 2),            # regular, with jitter
    st.integers(DT_NS // 2, 3 * DT_NS // 2),
    st.integers(1, DT_NS // 2 - 1),                     # early
    st.integers(3 * DT_NS // 2 + 1, 30 * DT_NS),        # short gaps
    st.integers(30 * DT_NS, MAX_GAP_NS),                # long gaps
    st.integers(MAX_GAP_NS + 1, 5 * MAX_GAP_NS),        # jumps forward
    st.just(0),                                         # repeated
    st.integers(-MAX_GAP_NS, -1),                       # backwards
    st.integers(-5 * MAX_GAP_NS, -MAX_GAP_NS - 1),      # jumps back
    st.sampled_from(BOUNDARIES),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.integers(min_value=-3 * MAX_GAP_NS, max_value=3 * MAX_GAP_NS),
                min_size=1, max_size=50),
       st.one_of(st.none(), st.integers(min_value=1, max_value=MAX_GAP_NS)))
def test_scalar_classification_equals_array_classification(intervals, nominal):
    classifier = IntervalClassifier(nominal, MAX_GAP_NS)
    kinds = classifier.classify_array(np.array(intervals, dtype=np.int64))
    assert [classifier.classify(d) for d in intervals] == [IntervalKind(k) for k in kinds]
    gaps = [d for d in intervals if classifier.classify(d) is IntervalKind.GAP]
    if gaps:
        assert [classifier.missing(d) for d in gaps] == list(classifier.missing_array(gaps))
        assert min(classifier.missing_array(gaps)) >= 1      # a gap misses a whole sample


@pytest.mark.parametrize("d, kind", [
    (DT_NS, IntervalKind.REGULAR),
    (DT_NS // 2, IntervalKind.REGULAR),                # half an interval: still one sample
    (DT_NS // 2 - 1, IntervalKind.EARLY),
    (1, IntervalKind.EARLY),
    (3 * DT_NS // 2, IntervalKind.REGULAR),            # not yet a whole missing sample
    (3 * DT_NS // 2 + 1, IntervalKind.GAP),
    (MAX_GAP_NS, IntervalKind.GAP),                    # the longest gap still bridged
    (MAX_GAP_NS + 1, IntervalKind.JUMP),
    (0, IntervalKind.REPEATED),
    (-1, IntervalKind.BACKWARDS),
    (-MAX_GAP_NS, IntervalKind.BACKWARDS),
    (-MAX_GAP_NS - 1, IntervalKind.JUMP_BACK),
])
def test_thresholds_at_their_boundaries(d, kind):
    assert IntervalClassifier(DT_NS, MAX_GAP_NS).classify(d) is kind


def test_without_a_nominal_interval_every_positive_interval_is_regular():
    classifier = IntervalClassifier(None, MAX_GAP_NS)
    assert classifier.classify(1) is IntervalKind.REGULAR
    assert classifier.classify(10 * MAX_GAP_NS) is IntervalKind.REGULAR
    assert classifier.classify(-2 * MAX_GAP_NS) is IntervalKind.JUMP_BACK


def test_a_jump_needs_a_gap_even_when_max_gap_is_shorter_than_a_gap():
    """An interval is only a jump when at least a sample is missing (no jitter 'jumps')."""
    classifier = IntervalClassifier(DT_NS, DT_NS // 2)
    assert classifier.classify(DT_NS + DT_NS // 4) is IntervalKind.REGULAR
    assert classifier.classify(2 * DT_NS) is IntervalKind.JUMP


def _live(stamps):
    """Push every stamp into a live estimator; returns it and the stamps it accepted."""
    est = StreamingEstimator(sample_rate_hz=1e9 / DT_NS, max_gap_s=MAX_GAP_NS / 1e9,
                             models=("linear",), fast=False)
    results = [est.push(int(t), *LEVEL) for t in stamps]
    accepted = [int(t) for t, r in zip(stamps, results) if r is None]
    return est, results, accepted


def _scored(stamps, chunk):
    """The scorer's quality checks over ``stamps`` in chunks of ``chunk``: (quality, error)."""
    quality = StreamQuality("imu", QualityPolicy(max_gap_s=MAX_GAP_NS / 1e9), DT_NS)
    t = np.asarray(stamps, dtype=np.int64)
    try:
        for i in range(0, t.size, chunk):
            quality.check(t[i:i + chunk], np.ones(min(chunk, t.size - i), bool))
    except InputError as e:
        return quality, str(e)
    return quality, None


def _segments(accepted):
    """The accepted stamps split where the estimator restarted (a jump either way)."""
    kinds = IntervalClassifier(DT_NS, MAX_GAP_NS).classify_array(np.diff(accepted))
    cuts = np.flatnonzero((kinds == IntervalKind.JUMP) | (kinds == IntervalKind.JUMP_BACK)) + 1
    return np.split(np.asarray(accepted, dtype=np.int64), cuts)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(INTERVALS, min_size=1, max_size=120), st.integers(1, 40))
def test_live_and_offline_classify_the_same_stamps_the_same_way(intervals, chunk):
    stamps = T0_NS + np.cumsum([0] + intervals)
    est, results, accepted = _live(stamps)
    quality, error = _scored(stamps, chunk)
    assert est.intervals == quality.intervals        # one classifier, the same thresholds
    c = est.counts

    # The scorer refuses a series exactly when the live estimator met a bad stamp or a jump
    # (when it dropped early samples it measured later intervals from an older stamp).
    refused_live = c["repeated"] + c["out_of_order"] + c["time_jumps"]
    if c["early"] == 0:
        assert (error is not None) == (refused_live > 0), (error, c, intervals)

    # Every stamp the estimator dropped, measured from the last one it accepted, is one the
    # scorer refuses for the same reason (early ones it resamples: its own policy).
    message = {"repeated": "repeated stamp", "out_of_order": "non-monotonic stamps"}
    last = None
    for t, problem in zip(stamps, results):
        if problem is None:
            last = int(t)
            continue
        _, why = _scored([last, int(t)], 2)
        if problem == "early":
            assert why is None
        else:
            assert why is not None and message[problem] in why, (problem, why)

    # On the stamps the estimator accepted, between its restarts, the scorer finds exactly
    # the gaps the estimator bridged, and as many missing samples as the estimator filled.
    segments = _segments(accepted)
    assert len(segments) - 1 == c["time_jumps"] == c["restarts"]
    gaps = dropped = 0
    for segment in segments:
        q, why = _scored(segment, chunk)
        assert why is None, why
        gaps += q.gaps
        dropped += q.dropped_samples
    assert (gaps, dropped) == (c["gaps"], c["filled"]), (c, intervals)
    # The samples a forward jump passed over, counted as the scorer's classifier counts them.
    d = np.diff(accepted)
    classifier = quality.intervals
    jumps = d[classifier.classify_array(d) == IntervalKind.JUMP]
    assert c["skipped"] == int(classifier.missing_array(jumps).sum())


def _regular(n, holes=()):
    """n stamps at DT_NS; every (index, missing samples) hole removes samples."""
    t = T0_NS + np.arange(n, dtype=np.int64) * DT_NS
    keep = np.ones(n, bool)
    for index, missing in holes:
        keep[index:index + missing] = False
    return t[keep]


def test_a_jump_the_scorer_refuses_is_a_restart_live_and_refused_by_the_csv_tools():
    t = _regular(400, [(200, 150)])                  # 1.5 s missing > max_gap 1 s
    est, _, _ = _live(t)
    assert est.counts["time_jumps"] == 1 and est.counts["restarts"] == 1
    assert est.counts["filled"] == 0 and est.counts["skipped"] == 150
    assert "time jump" in _scored(t, 1000)[1]
    with pytest.raises(InputError, match="time jump"):     # ten median intervals
        check_stamps(t * 1e-9)


def test_bad_stamps_are_dropped_live_and_refused_by_the_scorer_and_the_csv_tools():
    t = _regular(50)
    for bad, problem, message, csv_message in (
            (np.insert(t, 21, t[20]), "repeated", "repeated stamp", "repeated stamp"),
            (np.insert(t, 21, t[20] - DT_NS // 2), "out_of_order", "non-monotonic",
             "backwards")):
        est, results, _ = _live(bad)
        assert results.count(problem) == 1 and est.counts[problem] == 1
        assert message in _scored(bad, 1000)[1]
        with pytest.raises(InputError, match=csv_message):
            check_stamps(bad * 1e-9)


def test_csv_tools_interpolate_a_gap_shorter_than_ten_intervals():
    t = _regular(100, [(50, 5)])
    assert check_stamps(t * 1e-9) == pytest.approx(DT_NS * 1e-9)
