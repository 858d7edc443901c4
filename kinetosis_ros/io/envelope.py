"""Min/max envelope of a long series, built while streaming, for display.

A 10 h flight at 100 Hz has 3.6 million samples per series; a browser plot needs a few
thousand.  Picking every n-th sample (what ``ScoreResult.series`` keeps for the PNG figure)
loses the peaks that matter most for a sickness score.  Here every sample is kept in its bin
as the bin's minimum and maximum, each with its own time, so the displayed line passes through
every extreme of the flight: the drawn max is the true max (tested).

Bins start one sample wide and double in width (adjacent pairs merged) whenever there are more
than ``2 * max_bins`` of them, so memory is bounded by ``2 * max_bins`` bins whatever the length
and the result has between ``max_bins`` and ``2 * max_bins`` bins.  Adjacent bins may differ in
width after a merge; that changes nothing for display (each bin still holds its own extremes).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kinetosis_ros.models.jit import njit, numba_wanted


@dataclass(frozen=True)
class Envelope:
    """Display points of one series: per column, time-ordered (t_s, value) pairs, two per bin
    (the bin's minimum and maximum), so a line through them keeps every peak."""

    t_s: np.ndarray  # (columns, points)
    values: np.ndarray  # (columns, points)
    samples: int  # samples the envelope covers


class EnvelopeBuilder:
    """Streams ``(t_s, values)`` chunks into a bounded min/max envelope.

    Parameters
    ----------
    max_bins : display bins kept at the least (the result has ``max_bins..2*max_bins``)
    """

    def __init__(self, max_bins: int = 2000):
        if max_bins < 1:
            raise ValueError("max_bins must be >= 1")
        self.max_bins = int(max_bins)
        self.width = 1  # samples per new bin
        self.samples = 0
        self._bins = []  # arrays (bins, 4, columns): t_lo, lo, t_hi, hi
        self._n_bins = 0
        self._pending_t = np.zeros(0)
        self._pending_v = None

    def push(self, t_s, values):
        """Add a chunk: ``t_s`` (N,), ``values`` (N,) or (N, columns)."""
        t = np.asarray(t_s, float)
        v = np.asarray(values, float)
        v = v[:, None] if v.ndim == 1 else v
        if len(t) != len(v):
            raise ValueError("t_s and values differ in length")
        self.samples += len(t)
        if self._pending_v is None:
            self._pending_v = np.zeros((0, v.shape[1]))
        t = np.concatenate([self._pending_t, t])
        v = np.concatenate([self._pending_v, v])
        full = (len(t) // self.width) * self.width
        if full:
            self._bins.append(_bin_extremes(t[:full], v[:full], self.width))
            self._n_bins += full // self.width
        self._pending_t, self._pending_v = t[full:], v[full:]
        if self._n_bins > 2 * self.max_bins:
            self._merge()

    def _merge(self):
        bins = np.concatenate(self._bins)
        while len(bins) > 2 * self.max_bins:
            bins = _merge_pairs(bins)
            self.width *= 2
        self._bins, self._n_bins = [bins], len(bins)

    def result(self) -> Envelope:
        bins = list(self._bins)
        if len(self._pending_t):
            bins.append(_bin_extremes(self._pending_t, self._pending_v, len(self._pending_t)))
        if not bins:
            return Envelope(np.zeros((0, 0)), np.zeros((0, 0)), 0)
        b = np.concatenate(bins)  # (bins, 4, columns)
        t_lo, lo, t_hi, hi = b[:, 0].T, b[:, 1].T, b[:, 2].T, b[:, 3].T  # (columns, bins)
        if self.width == 1:  # never merged: one sample per bin, the series itself
            return Envelope(t_lo, lo, self.samples)
        first_is_lo = t_lo <= t_hi
        t = np.stack([np.where(first_is_lo, t_lo, t_hi), np.where(first_is_lo, t_hi, t_lo)], -1)
        y = np.stack([np.where(first_is_lo, lo, hi), np.where(first_is_lo, hi, lo)], -1)
        cols = t.shape[0]
        return Envelope(t.reshape(cols, -1), y.reshape(cols, -1), self.samples)


def _bin_extremes(t, v, width):
    """(bins, 4, columns) = t of min, min, t of max, max of consecutive ``width``-sample bins.
    (Scored series are finite: the scorer rejects or drops NaN input before the models.)
    Compiled where numba is (:func:`_bin_extremes_kernel`, the same picks as numpy's
    argmin/argmax: the first extreme of a bin, a NaN first of all; tested equal)."""
    if numba_wanted() and width > 1:
        t = np.ascontiguousarray(t, dtype=np.float64)
        v = np.ascontiguousarray(v, dtype=np.float64)
        out = np.empty((len(t) // width, 4, v.shape[1]))
        _bin_extremes_kernel(t, v, int(width), out)
        return out
    return _bin_extremes_numpy(t, v, width)


@njit(cache=True, signature="void(f8[::1], f8[:, ::1], i8, f8[:, :, ::1])")
def _bin_extremes_kernel(t, v, width, out):
    """:func:`_bin_extremes_numpy` in one pass: per bin and column the first minimum and the
    first maximum (a NaN counts as both, as numpy's argmin/argmax take the first NaN)."""
    for b in range(out.shape[0]):
        first = b * width
        for c in range(v.shape[1]):
            lo = hi = first
            lo_v = hi_v = v[first, c]
            if not math.isnan(lo_v):
                for k in range(first + 1, first + width):
                    x = v[k, c]
                    if math.isnan(x):
                        lo = hi = k
                        lo_v = hi_v = x
                        break
                    if x < lo_v:
                        lo, lo_v = k, x
                    if x > hi_v:
                        hi, hi_v = k, x
            out[b, 0, c] = t[lo]
            out[b, 1, c] = lo_v
            out[b, 2, c] = t[hi]
            out[b, 3, c] = hi_v


def _bin_extremes_numpy(t, v, width):
    """The numpy twin of :func:`_bin_extremes_kernel`."""
    n_bins = len(t) // width
    tb = t[: n_bins * width].reshape(n_bins, width)
    vb = v[: n_bins * width].reshape(n_bins, width, -1)
    lo_i = np.argmin(vb, axis=1)  # (bins, columns)
    hi_i = np.argmax(vb, axis=1)
    rows = np.arange(n_bins)[:, None]
    cols = np.arange(vb.shape[2])[None, :]
    lo, hi = vb[rows, lo_i, cols], vb[rows, hi_i, cols]
    return np.stack([tb[rows, lo_i], lo, tb[rows, hi_i], hi], axis=1)


def _merge_pairs(bins):
    """Merge bins (2i, 2i+1); an odd last bin stays as it is."""
    n = len(bins) // 2 * 2
    a, b = bins[0:n:2], bins[1:n:2]
    take_b_lo = b[:, 1] < a[:, 1]
    take_b_hi = b[:, 3] > a[:, 3]
    merged = a.copy()
    merged[:, 0] = np.where(take_b_lo, b[:, 0], a[:, 0])
    merged[:, 1] = np.where(take_b_lo, b[:, 1], a[:, 1])
    merged[:, 2] = np.where(take_b_hi, b[:, 2], a[:, 2])
    merged[:, 3] = np.where(take_b_hi, b[:, 3], a[:, 3])
    return np.concatenate([merged, bins[n:]])
