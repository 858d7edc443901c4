"""One classification of the interval between consecutive sample stamps.

The models integrate with a fixed step, so every consumer of time-stamped samples has to decide
what an irregular interval means.  The live estimator
(:class:`~kinetosis_ros.models.streaming.StreamingEstimator`), the bag scorer
(:class:`~kinetosis_ros.io.quality.StreamQuality`) and the CSV tools
(:func:`~kinetosis_ros.models.timeseries.check_stamps`) all classify with
:class:`IntervalClassifier`, so they agree on what is a gap, a jump or a bad stamp.  Each keeps
its own action (a live stream cannot stop, a file can be refused): the table of kinds and of
what each caller does with them is in docs/data.md, "Stamp intervals".

For an interval ``d`` to the previous sample, a nominal interval ``nominal`` and the caller's
``max_gap`` (all three in one unit: ns or s):

- ``REPEATED``: ``d == 0``;
- ``BACKWARDS``: ``-max_gap <= d < 0``; ``JUMP_BACK``: ``d < -max_gap``;
- ``EARLY``: ``0 < d < EARLY_FACTOR * nominal`` (faster than the nominal rate);
- ``REGULAR``: up to ``GAP_FACTOR * nominal``;
- ``GAP``: longer (at least one whole sample missing: :meth:`~IntervalClassifier.missing`
  = ``round(d / nominal) - 1``), up to ``max_gap``; ``JUMP``: a gap longer than ``max_gap``.

Without a nominal interval yet (the estimator's first samples, while it estimates the rate)
every positive interval is ``REGULAR``.
"""
from __future__ import annotations

import enum
import math

import numpy as np


class IntervalKind(enum.IntEnum):
    """What the interval to the previous sample is (see the module's list)."""

    REGULAR = 0
    EARLY = 1
    GAP = 2
    JUMP = 3
    REPEATED = 4
    BACKWARDS = 5
    JUMP_BACK = 6


GAP_FACTOR = 1.5
"""An interval longer than this many nominal intervals is a gap: a whole sample is missing."""
EARLY_FACTOR = 0.5
"""An interval shorter than this many nominal intervals is early (input faster than nominal)."""


class IntervalClassifier:
    """Classify intervals ``d`` (ns or s: the same unit for ``d``, ``nominal`` and ``max_gap``).

    Parameters
    ----------
    nominal : float or None
        Nominal sample interval; None while it is not known (no early, gap or jump then).
    max_gap : float
        Longest gap that is still bridged; longer ones (either direction) are jumps.
    gap_factor : float
        Intervals longer than ``gap_factor * nominal`` are gaps.
    """

    __slots__ = ("nominal", "max_gap", "gap_factor", "_early", "_gap")

    def __init__(self, nominal, max_gap, gap_factor=GAP_FACTOR):
        self.nominal = None if nominal is None else float(nominal)
        self.max_gap = float(max_gap)
        self.gap_factor = float(gap_factor)
        # The thresholds, once: classify() runs per sample on the estimator's hot path.
        self._early = 0.0 if nominal is None else EARLY_FACTOR * self.nominal
        self._gap = math.inf if nominal is None else self.gap_factor * self.nominal

    def __eq__(self, other):
        return isinstance(other, IntervalClassifier) and (
            (self.nominal, self.max_gap, self.gap_factor)
            == (other.nominal, other.max_gap, other.gap_factor))

    def __repr__(self):
        return (f"IntervalClassifier(nominal={self.nominal!r}, max_gap={self.max_gap!r}, "
                f"gap_factor={self.gap_factor!r})")

    def classify(self, d):
        """The :class:`IntervalKind` of one interval (plain comparisons: the live hot path)."""
        if d > 0:
            if d < self._early:
                return IntervalKind.EARLY
            if d <= self._gap:
                return IntervalKind.REGULAR
            return IntervalKind.JUMP if d > self.max_gap else IntervalKind.GAP
        if d == 0:
            return IntervalKind.REPEATED
        return IntervalKind.JUMP_BACK if -d > self.max_gap else IntervalKind.BACKWARDS

    def classify_array(self, d):
        """Kinds (int8 array of :class:`IntervalKind` values) of the intervals ``d``, vectorised
        (equal to :meth:`classify` element by element: tested)."""
        d = np.asarray(d)
        kinds = np.full(d.shape, IntervalKind.REGULAR, dtype=np.int8)
        kinds[(d > 0) & (d < self._early)] = IntervalKind.EARLY
        gap = d > self._gap
        kinds[gap] = IntervalKind.GAP
        kinds[gap & (d > self.max_gap)] = IntervalKind.JUMP
        kinds[d == 0] = IntervalKind.REPEATED
        back = d < 0
        kinds[back] = IntervalKind.BACKWARDS
        kinds[back & (-d > self.max_gap)] = IntervalKind.JUMP_BACK
        return kinds

    def missing(self, d):
        """Samples missing in one gap ``d``: ``round(d / nominal) - 1`` (half to even)."""
        return int(round(d / self.nominal)) - 1

    def missing_array(self, d):
        """:meth:`missing` of each gap in ``d`` (numpy's rounding: half to even too)."""
        return np.rint(np.asarray(d) / self.nominal).astype(np.int64) - 1
