"""Checks and resampling of time-stamped samples before they reach a model.

The models need uniform sampling.  Slightly jittery stamps are resampled onto a uniform grid at
the median interval (linear interpolation); anything that would be silently mis-integrated is
rejected with a message naming the problem: non-finite values, stamps that go backwards or
repeat, and gaps (time jumps) longer than ``max_gap_factor`` median intervals -- the intervals
classified by :class:`kinetosis_ros.models.intervals.IntervalClassifier`, as the live estimator
and the bag scorer do (docs/data.md, "Stamp intervals").
"""
from dataclasses import dataclass

import numpy as np

from kinetosis_ros.errors import InputError
from kinetosis_ros.models.intervals import IntervalClassifier, IntervalKind

JITTER_TOLERANCE = 0.01
"""Relative deviation of intervals from the median below which sampling counts as uniform."""
MAX_GAP_FACTOR = 10.0
"""An interval longer than this many median intervals is a time jump, not jitter."""


@dataclass
class UniformSeries:
    t_s: np.ndarray
    values: np.ndarray
    dt_s: float
    resampled: bool
    max_interval_s: float


def check_stamps(t_s, what="time stamps", max_gap_factor=MAX_GAP_FACTOR):
    """Validate stamps (T,); returns the median interval.  Raises InputError on bad stamps."""
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"{what}: need at least two samples, got {t.size}")
    if not np.all(np.isfinite(t)):
        raise InputError(f"{what}: {int((~np.isfinite(t)).sum())} non-finite stamp(s)")
    dt = np.diff(t)
    median = float(np.median(dt))
    kinds = IntervalClassifier(median, max_gap_factor * median).classify_array(dt)
    backwards = (kinds == IntervalKind.BACKWARDS) | (kinds == IntervalKind.JUMP_BACK)
    if np.any(backwards):
        k = int(np.flatnonzero(backwards)[0])
        raise InputError(f"{what}: time goes backwards at sample {k + 1} ({t[k]:.6f} s -> {t[k + 1]:.6f} s)")
    if np.any(kinds == IntervalKind.REPEATED):
        k = int(np.flatnonzero(kinds == IntervalKind.REPEATED)[0])
        raise InputError(f"{what}: repeated stamp {t[k]:.6f} s at samples {k} and {k + 1}")
    if np.any(kinds == IntervalKind.JUMP):
        k = int(np.argmax(dt))
        raise InputError(
            f"{what}: time jump of {dt[k]:.3f} s at {t[k]:.3f} s ({dt[k] / median:.0f}x the median "
            f"interval {median:.4g} s); split the data at the gap"
        )
    return median


def to_uniform(t_s, values, what="samples", max_gap_factor=MAX_GAP_FACTOR):
    """Uniformly sampled copy of ``values`` (T, ...) taken at stamps ``t_s`` (T,)."""
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(values, dtype=float)
    if v.shape[0] != t.shape[0]:
        raise InputError(f"{what}: {v.shape[0]} values for {t.shape[0]} stamps")
    bad = ~np.isfinite(v.reshape(v.shape[0], -1)).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(f"{what}: {int(bad.sum())} sample(s) with NaN/Inf values, first at t = {t[k]:.6f} s")
    dt = check_stamps(t, what, max_gap_factor)
    intervals = np.diff(t)
    uniform = bool(np.all(np.abs(intervals / dt - 1.0) <= JITTER_TOLERANCE))
    if uniform:
        return UniformSeries(t, v, float(np.mean(intervals)), False, float(intervals.max()))
    n = int(np.floor((t[-1] - t[0]) / dt)) + 1
    grid = t[0] + dt * np.arange(n)
    flat = v.reshape(v.shape[0], -1)
    resampled = np.stack([np.interp(grid, t, flat[:, j]) for j in range(flat.shape[1])], axis=-1)
    return UniformSeries(grid, resampled.reshape((n,) + v.shape[1:]), dt, True, float(intervals.max()))
