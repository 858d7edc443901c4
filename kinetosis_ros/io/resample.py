"""Streaming linear resampling onto a uniform time grid.

The kinetosis models integrate with a fixed step ``dt``; flight data are sampled unevenly
(jitter, dropped messages). :class:`UniformResampler` puts a stream onto the grid
``t_k = t0 + k dt`` by linear interpolation between the two neighbouring samples, chunk by
chunk, carrying the last sample over the chunk boundary, so the result does not depend on the
chunking. Quaternion columns are interpolated component-wise after a sign-continuity fix and
renormalised (normalised lerp: within 1e-4 rad of slerp for the < 0.1 rad steps of a 100 Hz
stream). Grid points outside the sampled interval are never produced (no extrapolation).
"""
from __future__ import annotations

import math

import numpy as np

from kinetosis_ros.models.frames import quaternion_make_continuous, quaternion_normalize
from kinetosis_ros.models.jit import njit, numba_wanted


class UniformResampler:
    """Linear interpolation of ``(t_ns, values)`` chunks onto ``t0_ns + k * dt_ns``.

    Parameters
    ----------
    t0_ns, dt_ns : int
        Grid origin and step, ns.
    quaternion_columns : slice, optional
        Columns holding an ``(x, y, z, w)`` quaternion.
    """

    def __init__(self, t0_ns: int, dt_ns: int, quaternion_columns=None):
        self.t0_ns = int(t0_ns)
        self.dt_ns = int(dt_ns)
        self.quaternion_columns = quaternion_columns
        self.next_k = 0
        self._last_t = None
        self._last_v = None

    def push(self, t_ns, values):
        """Add a chunk; return ``(k, grid_t_ns, grid_values)`` of the grid points it completes.

        ``t_ns`` must be strictly increasing and later than the previous chunk
        (:class:`~kinetosis_ros.io.quality.StreamQuality` checks that first).
        """
        t_ns = np.asarray(t_ns, dtype=np.int64)
        values = np.asarray(values, dtype=float)
        if t_ns.size == 0:
            return self._empty(values.shape[1:])
        if numba_wanted():
            t_ns, values = self._joined_compiled(t_ns, values)
        else:
            t_ns, values = self._joined(t_ns, values)
        self._last_t, self._last_v = int(t_ns[-1]), values[-1].copy()
        # First grid index not before the first sample (a later-starting stream skips ahead).
        k_first = max(self.next_k, -(-(int(t_ns[0]) - self.t0_ns) // self.dt_ns))
        k_last = (int(t_ns[-1]) - self.t0_ns) // self.dt_ns
        if k_last < k_first:
            return self._empty(values.shape[1:])
        k = np.arange(k_first, k_last + 1, dtype=np.int64)
        grid_t = self.t0_ns + k * self.dt_ns
        # Interpolate in float seconds relative to the chunk start (ns integers exceed the
        # exact range of float64 only after ~104 days, relative times never do).
        x = (t_ns - t_ns[0]) * 1e-9
        xg = (grid_t - t_ns[0]) * 1e-9
        out = np.empty((k.size, values.shape[1]))
        q = self.quaternion_columns
        if numba_wanted():
            _interp_columns(x, np.ascontiguousarray(values), xg, out,
                            *((q.start, q.stop) if q is not None else (0, 0)))
            return self._advanced(k_last, k, grid_t, out)
        for j in range(values.shape[1]):  # a handful of columns, each vectorised over time
            out[:, j] = np.interp(xg, x, values[:, j])
        if q is not None:
            out[:, q] = quaternion_normalize(out[:, q])
        return self._advanced(k_last, k, grid_t, out)

    def _joined(self, t_ns, values):
        """The chunk with its quaternion sign-continuous and the previous chunk's last sample
        first (when there is one)."""
        if self.quaternion_columns is not None:
            q = values[:, self.quaternion_columns]
            ref = None if self._last_v is None else self._last_v[self.quaternion_columns]
            values = values.copy()
            values[:, self.quaternion_columns] = quaternion_make_continuous(q, ref)
        if self._last_t is not None:
            t_ns = np.concatenate([[self._last_t], t_ns])
            values = np.concatenate([self._last_v[None, :], values])
        return t_ns, values

    def _joined_compiled(self, t_ns, values):
        """:meth:`_joined` with one copy of the values and the sign fix compiled (the same
        bits: tested)."""
        start = 0 if self._last_t is None else 1
        joined = np.empty((start + values.shape[0], values.shape[1]))
        if start:
            joined[0] = self._last_v
            t_ns = np.concatenate([[self._last_t], t_ns])
        joined[start:] = values
        q = self.quaternion_columns
        if q is not None:
            _make_continuous_kernel(joined, int(q.start), start)
        return t_ns, joined

    def _advanced(self, k_last, k, grid_t, out):
        self.next_k = int(k_last) + 1
        return k, grid_t, out

    @staticmethod
    def _empty(value_shape):
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0,) + tuple(value_shape))


@njit(cache=True, signature="void(f8[:, ::1], i8, i8)")
def _make_continuous_kernel(values, q0, start):
    """:func:`~kinetosis_ros.models.frames.quaternion_make_continuous` in place on the
    quaternion in columns ``q0:q0 + 4`` of rows ``start:``, row ``start - 1`` (already
    continuous) the reference when ``start`` is 1: each sample's dot product with its original
    predecessor in numpy's order of additions, the sign flipped where it is negative."""
    ref = start - 1 if start > 0 else 0
    p0, p1, p2, p3 = values[ref, q0], values[ref, q0 + 1], values[ref, q0 + 2], values[ref, q0 + 3]
    sign = 1.0
    for t in range(start, values.shape[0]):
        c0, c1, c2, c3 = values[t, q0], values[t, q0 + 1], values[t, q0 + 2], values[t, q0 + 3]
        dot = c0 * p0
        dot += c1 * p1
        dot += c2 * p2
        dot += c3 * p3
        if dot < 0.0:
            sign = -sign
        values[t, q0] = c0 * sign
        values[t, q0 + 1] = c1 * sign
        values[t, q0 + 2] = c2 * sign
        values[t, q0 + 3] = c3 * sign
        p0, p1, p2, p3 = c0, c1, c2, c3


@njit(cache=True, signature="void(f8[::1], f8[:, ::1], f8[::1], f8[:, ::1], i8, i8)")
def _interp_columns(x, values, xg, out, q_start, q_stop):
    """``out[:, j] = np.interp(xg, x, values[:, j])`` for every column in one walk (``x``
    strictly increasing, ``xg`` non-decreasing), then columns ``q_start:q_stop`` (a quaternion)
    divided by their norm: the compiled twin of the numpy path of
    :meth:`UniformResampler.push`, in numpy's own operation order (tested bit for bit)."""
    n, width = values.shape
    j = 0
    for i in range(xg.shape[0]):
        xi = xg[i]
        while j < n - 1 and x[j + 1] <= xi:
            j += 1
        if j == n - 1 or x[j] == xi or xi < x[0]:
            for c in range(width):            # on a sample (or past the last): its value
                out[i, c] = values[j, c]
            continue
        for c in range(width):                # numpy's interp, its NaN fallbacks included
            y0, y1 = values[j, c], values[j + 1, c]
            slope = (y1 - y0) / (x[j + 1] - x[j])
            r = slope * (xi - x[j]) + y0
            if math.isnan(r):
                r = slope * (xi - x[j + 1]) + y1
                if math.isnan(r) and y0 == y1:
                    r = y0
            out[i, c] = r
    if q_stop > q_start:
        for i in range(xg.shape[0]):
            sq = 0.0
            for c in range(q_start, q_stop):
                sq += out[i, c] * out[i, c]
            norm = math.sqrt(sq)
            for c in range(q_start, q_stop):
                out[i, c] = out[i, c] / norm


class GridAligner:
    """Join several resampled streams on their common grid indices (e.g. Odometry + Accel)."""

    def __init__(self, n_streams: int):
        self._k = [np.zeros(0, np.int64) for _ in range(n_streams)]
        self._t = [np.zeros(0, np.int64) for _ in range(n_streams)]
        self._v = [None] * n_streams

    def push(self, stream: int, k, t_ns, values):
        self._k[stream] = np.concatenate([self._k[stream], k])
        self._t[stream] = np.concatenate([self._t[stream], t_ns])
        self._v[stream] = values if self._v[stream] is None else np.concatenate(
            [self._v[stream], values])

    def pop(self):
        """Grid points every stream has: ``(t_ns, [values per stream])``; keeps the rest."""
        if any(v is None or not len(k) for k, v in zip(self._k, self._v)):
            return None
        lo = max(int(k[0]) for k in self._k)
        hi = min(int(k[-1]) for k in self._k)
        if hi < lo:
            # Streams do not overlap yet: drop the points no other stream can still match.
            for s in range(len(self._k)):
                keep = self._k[s] >= lo
                self._k[s], self._t[s], self._v[s] = self._k[s][keep], self._t[s][keep], self._v[s][keep]
            return None
        out_v = []
        t_out = None
        for s in range(len(self._k)):
            k = self._k[s]
            take = (k >= lo) & (k <= hi)
            out_v.append(self._v[s][take])
            t_out = self._t[s][take] if t_out is None else t_out
            rest = k > hi
            self._k[s], self._t[s], self._v[s] = k[rest], self._t[s][rest], self._v[s][rest]
        return t_out, out_v
