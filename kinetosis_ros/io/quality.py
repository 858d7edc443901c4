"""Data-quality checks of a sampled input stream, chunk by chunk (memory stays flat).

Policy (also in docs/data.md)
-----------------------------
Samples are timed by their header stamps (log time only if every header stamp is zero).  The
intervals are classified by :class:`kinetosis_ros.models.intervals.IntervalClassifier`, the
classification the live estimator and the CSV tools use too (docs/data.md, "Stamp intervals",
says what each of them does with each kind).

=========================  ===================================================================
finding                    what happens
=========================  ===================================================================
NaN / Inf in a used field  InputError (exit 2), unless ``drop_invalid``: the sample is dropped,
                           counted, and the hole interpolated like any other gap
value beyond the IMU       the same (counted as ``out_of_range_samples``): limits and sources
full-scale range           in :class:`kinetosis_ros.models.validity.SensorRange`
non-unit quaternion        the same (``bad_orientation_samples``; | |q|^2 - 1 | > 2e-3)
other ``frame_id`` than    the same (``wrong_frame_samples``): an IMU stream is in one frame
the stream's first         (REP-145 base_link); there is no transform to mix another in
repeated stamp (dt = 0)    InputError: two samples claim the same instant (duplicated
                           messages or a stuck clock); the model cannot use either
stamp going backwards      InputError: non-monotonic time (clock reset, merged bags)
time jump > ``max_gap_s``  InputError (default 1 s): too long to interpolate honestly; raise
                           ``max_gap_s`` to accept it (the hole is then interpolated)
gap > 1.5 nominal dt       accepted; counted as a gap, its missing samples counted as dropped,
                           and bridged by linear interpolation on the uniform grid
=========================  ===================================================================

The nominal sample interval is the median interval of the first chunk (up to ``chunk_size``
samples): the models need a uniform dt before the whole stream has been read. The report gives
the median of the per-chunk medians too, and says when it differs by more than 1 %.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinetosis_ros.contract import NS_PER_S
from kinetosis_ros.errors import InputError
from kinetosis_ros.models.intervals import GAP_FACTOR, IntervalClassifier, IntervalKind


@dataclass(frozen=True)
class QualityPolicy:
    """Thresholds of the checks above.

    Attributes
    ----------
    max_gap_s : longest gap that is still interpolated, s (longer -> InputError)
    gap_factor : an interval longer than ``gap_factor`` nominal intervals is a gap
    drop_invalid : drop NaN/Inf samples instead of rejecting the input
    """

    max_gap_s: float = 1.0
    gap_factor: float = GAP_FACTOR
    drop_invalid: bool = False


def nominal_interval_ns(t_ns, what):
    """Median positive sample interval of ``t_ns`` (ns); InputError when there is none."""
    d = np.diff(np.asarray(t_ns, dtype=np.int64))
    d = d[d > 0]
    if d.size == 0:
        raise InputError(f"{what}: fewer than two distinct stamps: cannot find the sample rate")
    return int(np.median(d))


class StreamQuality:
    """Check one stream chunk by chunk and accumulate its quality report."""

    def __init__(self, what, policy: QualityPolicy, nominal_dt_ns: int):
        self.what = what
        self.policy = policy
        self.nominal_dt_ns = int(nominal_dt_ns)
        self.intervals = IntervalClassifier(self.nominal_dt_ns, policy.max_gap_s * NS_PER_S,
                                            policy.gap_factor)
        self.samples = 0
        self.first_ns = None
        self.last_ns = None
        self.dropped_invalid = 0          # non-finite samples dropped
        self.dropped_by_status = {}       # validity status name -> samples dropped
        self.gaps = 0
        self.dropped_samples = 0
        self.longest_gap_s = 0.0
        self.gap_list = []  # first few (t_s, length_s)
        self.chunk_medians_ns = []

    def _t(self, t_ns):
        return (int(t_ns) - int(self.first_ns)) / NS_PER_S

    def check(self, t_ns, finite, status=None):
        """Check a chunk; return the boolean mask of samples to keep.

        Parameters
        ----------
        t_ns : (N,) int64 stamps
        finite : (N,) bool, False where a sample may not be used (NaN/Inf, out of range,
            bad orientation)
        status : (N,) uint8 validity codes (:mod:`kinetosis_ros.models.validity`) naming why;
            None: every unusable sample counts as non-finite
        """
        t_ns = np.asarray(t_ns, dtype=np.int64)
        if t_ns.size == 0:
            return np.zeros(0, bool)
        if self.first_ns is None:
            self.first_ns = int(t_ns[0])
        keep = np.asarray(finite, dtype=bool).copy()
        n_bad = int((~keep).sum())
        if n_bad:
            self._invalid(t_ns, keep, status)
        t_kept = t_ns[keep]
        base = self.samples
        self.samples += int(t_ns.size)
        if t_kept.size == 0:
            return keep
        prev = t_kept[:1] if self.last_ns is None else np.array([self.last_ns], np.int64)
        d = np.diff(np.concatenate([prev, t_kept]))
        if self.last_ns is None:
            d = d[1:]
            t_after = t_kept[1:]
        else:
            t_after = t_kept
        kinds = self.intervals.classify_array(d)
        self._check_order(d, kinds, t_after, base)
        self._count_gaps(d, kinds, t_after)
        if d.size:
            self.chunk_medians_ns.append(int(np.median(d)))
        self.last_ns = int(t_kept[-1])
        return keep

    def _invalid(self, t_ns, keep, status):
        from kinetosis_ros.models.validity import NON_FINITE, SENSOR_RANGE, STATUS_NAMES

        bad = np.flatnonzero(~keep)
        codes = np.full(bad.size, NON_FINITE, np.uint8) if status is None else \
            np.where(np.asarray(status)[bad] == 0, NON_FINITE, np.asarray(status)[bad])
        if not self.policy.drop_invalid:
            first = int(codes[0])
            i = int(bad[0])
            what = "contain NaN or Inf" if first == NON_FINITE else \
                f"are invalid: {SENSOR_RANGE.describe(first)}"
            raise InputError(
                f"{self.what}: {int((codes == first).sum())} sample(s) in this chunk {what} "
                f"(first at t = {self._t(t_ns[i]):.3f} s, sample #{self.samples + i}); pass "
                "--drop-invalid to drop them (they then count as dropped samples)")
        for code in np.unique(codes):
            name = STATUS_NAMES[int(code)]
            self.dropped_by_status[name] = self.dropped_by_status.get(name, 0) + int(
                (codes == code).sum())
        self.dropped_invalid = self.dropped_by_status.get("non_finite", 0)

    def _check_order(self, d, kinds, t_after, base):
        repeated = np.flatnonzero(kinds == IntervalKind.REPEATED)
        if repeated.size:
            i = int(repeated[0])
            raise InputError(
                f"{self.what}: repeated stamp: {repeated.size} sample(s) share the stamp of "
                f"their predecessor (first at t = {self._t(t_after[i]):.6f} s, near sample "
                f"#{base + i}); duplicated messages or a stuck clock")
        backwards = np.flatnonzero((kinds == IntervalKind.BACKWARDS)
                                   | (kinds == IntervalKind.JUMP_BACK))
        if backwards.size:
            i = int(backwards[0])
            raise InputError(
                f"{self.what}: non-monotonic stamps: time goes back by {-d[i] / NS_PER_S:.6f} s "
                f"at t = {self._t(t_after[i] - d[i]):.6f} s (near sample #{base + i}); "
                f"{backwards.size} backward step(s) in this chunk")
        jumps = np.flatnonzero(kinds == IntervalKind.JUMP)
        if jumps.size:
            i = int(jumps[0])
            raise InputError(
                f"{self.what}: time jump of {d[i] / NS_PER_S:.3f} s at t = "
                f"{self._t(t_after[i] - d[i]):.3f} s (longer than --max-gap "
                f"{self.policy.max_gap_s:g} s); raise --max-gap to interpolate across it")

    def _count_gaps(self, d, kinds, t_after):
        gap = np.flatnonzero(kinds == IntervalKind.GAP)
        if not gap.size:
            return
        self.gaps += int(gap.size)
        self.dropped_samples += int(np.sum(self.intervals.missing_array(d[gap])))
        self.longest_gap_s = max(self.longest_gap_s, float(d[gap].max()) / NS_PER_S)
        for i in gap[: max(0, 10 - len(self.gap_list))]:
            self.gap_list.append((round(self._t(t_after[i] - d[i]), 6), float(d[i]) / NS_PER_S))

    def report(self):
        """Quality numbers (JSON-friendly)."""
        nominal_rate = NS_PER_S / self.nominal_dt_ns
        median_ns = float(np.median(self.chunk_medians_ns)) if self.chunk_medians_ns else np.nan
        duration = 0.0 if self.first_ns is None else (self.last_ns - self.first_ns) / NS_PER_S
        out = {
            "samples": self.samples,
            "duration_s": duration,
            "rate_hz": nominal_rate,
            "median_rate_hz": NS_PER_S / median_ns if median_ns > 0 else None,
            "mean_rate_hz": (self.samples - 1) / duration if duration > 0 else None,
            "gaps": self.gaps,
            "longest_gap_s": self.longest_gap_s,
            # Missing samples estimated from the gaps (NaN samples dropped leave gaps too).
            "dropped_samples": self.dropped_samples,
            "nonfinite_samples": self.dropped_invalid,
            "out_of_range_samples": self.dropped_by_status.get("out_of_range", 0),
            "bad_orientation_samples": self.dropped_by_status.get("bad_orientation", 0),
            "wrong_frame_samples": self.dropped_by_status.get("wrong_frame", 0),
            "repeated_stamps": 0,  # nonzero never gets here: rejected
            "out_of_order": 0,
            "first_gaps": [{"t_s": t, "length_s": length} for t, length in self.gap_list],
        }
        if median_ns > 0 and abs(median_ns / self.nominal_dt_ns - 1.0) > 0.01:
            out["warning"] = (f"sample rate changed: the grid uses {nominal_rate:.4g} Hz (first "
                              f"chunk) but the median over the bag is {NS_PER_S / median_ns:.4g} Hz")
        return out
