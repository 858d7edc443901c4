"""Streaming kinetosis estimation, one IMU sample at a time (ROS-free core of the estimator).

:class:`StreamingEstimator` validates samples (non-finite values, bad orientation, stamp order:
:mod:`kinetosis_ros.models.intervals` classifies every interval), bridges short gaps by holding
the last sample, restarts the models after a time jump, and runs accepted samples through the
models chunk by chunk with their state passed on -- one sample through the compiled
:class:`~kinetosis_ros.models.online.OneSampleStep` on the hot path.  Every event is counted
(``counts``) for the node's diagnostics.
"""
from __future__ import annotations

from collections import deque
from itertools import repeat

import numpy as np

from kinetosis_ros.contract import IN1_MODEL, MODEL_NAMES
from kinetosis_ros.errors import InputError
from kinetosis_ros.models.frames import head_inputs_from_imu
from kinetosis_ros.models.intervals import IntervalClassifier, IntervalKind
from kinetosis_ros.models.online import OUT_COLUMNS, OneSampleStep
from kinetosis_ros.models.parameters import SVCParams
from kinetosis_ros.models.pipeline import make_model
from kinetosis_ros.models.severity import hill
from kinetosis_ros.models.validity import STATUS_NAMES, classify_sample, simulate_finite

MODEL_ROW = {"nonlinear": 0, "linear": 1}
"""Row of a model in the compiled kernel's output (:data:`~kinetosis_ros.models.online.OUT_COLUMNS`
per row)."""

N_RATE_ESTIMATE = 10
"""Intervals whose median fixes the nominal sample interval when ``sample_rate_hz`` is 0."""


class StreamingEstimator:
    """Sample validation, gap handling and chunked streaming of the models (ROS-free).

    Parameters
    ----------
    models : sequence of str
        Model names (``nonlinear``, ``linear``).
    sample_rate_hz : float
        Nominal input rate; 0 estimates it from the first :data:`N_RATE_ESTIMATE` intervals.
    max_gap_s : float
        Longest stretch of missing samples that is bridged by holding the last sample, s.
    params : SVCParams, optional
    cabin : :class:`~kinetosis_ros.models.cabin.Cabin`, optional
        Also every seat: accepted samples (filled ones too) are buffered for a
        :class:`~kinetosis_ros.models.cabin.LiveCabin`, run by :meth:`flush_seats`.
    in1 : bool
        Also the IN1 model (MSI %): accepted samples are buffered the same way for a
        :class:`LiveIN1`, run by :meth:`flush_in1` (the paper's one-sample hot path is unchanged).
    """

    def __init__(self, models=MODEL_NAMES, sample_rate_hz=0.0, max_gap_s=1.0, params=None,
                 fast=True, cabin=None, in1=False):
        self.params = params or SVCParams()
        self.model_names = tuple(models)
        self.models = {m: make_model(m, self.params) for m in self.model_names}
        self.dt_s = 1.0 / sample_rate_hz if sample_rate_hz > 0 else None
        self.max_gap_s = float(max_gap_s)
        self.intervals = self._classifier()
        # filled: samples inserted by holding across a gap; skipped: samples the stamps say
        # are missing but that a restart passed over (a gap longer than max_gap_s); early:
        # samples less than half a nominal interval after the last one (input faster than the
        # nominal rate); foreign_frame: counted by the node (frame ids are not seen here).
        self.counts = dict(samples=0, processed=0, filled=0, gaps=0, skipped=0, non_finite=0,
                           out_of_range=0, bad_orientation=0, malformed=0, foreign_frame=0,
                           out_of_order=0, repeated=0, early=0, time_jumps=0, restarts=0,
                           model_restarts=0, held_outputs=0)
        self.max_interval_s = 0.0
        self._pending = []          # (stamp_ns, s, w, q) accepted, not yet run through the models
        self._ready = []            # outputs run at a restart, handed out by the next flush
        self._startup = []          # samples held back until the nominal rate is known
        self._last_stamp_ns = None
        self._last_sample = None
        self.states = {m: None for m in self.model_names}
        self.last = {m: None for m in self.model_names}   # (stamp_ns, conflict (3,), fmss, drive)
        self.use_fast = bool(fast)
        self._fast = None
        self.cabin = cabin
        self._seats = None          # LiveCabin, once the nominal rate is known
        self.in1 = bool(in1)
        self._in1 = None            # LiveIN1, once the nominal rate is known
        self._chunked = None        # (seats, IN1) that exist, once the nominal rate is known

    def warm_up(self):
        """Run the models once on a level-hover sample and discard the result.

        The first call compiles (or loads from numba's cache) the kernel and designs the
        discrete filters; doing it at start keeps the first real samples fast.
        """
        s = np.array([[0.0, 0.0, self.params.g_mps2]] * 2)
        w = np.zeros((2, 3))
        q = np.array([[0.0, 0.0, 0.0, 1.0]] * 2)
        inputs = head_inputs_from_imu(s, w, q, g=self.params.g_mps2)
        states = {}
        for name, model in self.models.items():
            result = model.simulate(inputs.take(slice(0, 1)), self.dt_s or 0.01)
            states[name] = model.simulate(inputs.take(slice(1, 2)), self.dt_s or 0.01,
                                          result.state).state
        # The one-sample step too: its compiled kernel loads (or compiles) on the first call.
        step = OneSampleStep(self.params, self.dt_s or 0.01, self.model_names,
                             self.models.get("nonlinear"))
        if self.use_fast and step.usable(states):
            step.step(s[0], w[0], q[0], states)
            if self.dt_s is not None:
                self._fast = step
        if self.dt_s is not None:
            self._warm_paths()

    def _warm_paths(self):
        """Run a few level-hover samples through a throwaway twin, as the live estimator does:
        the fresh models' array path, the one-sample path and a batch of several, so that each
        loads its compiled code here and not on the first real samples (without this, the
        node's first wake-up took ~40 ms of CPU: 1 kHz input waited behind it)."""
        twin = StreamingEstimator(self.model_names, 1.0 / self.dt_s, self.max_gap_s,
                                  self.params, fast=self.use_fast)
        step_ns = int(round(self.dt_s * 1e9))
        level = ((0.0, 0.0, self.params.g_mps2), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        for k in range(6):
            twin.push(k * step_ns, *level)
            if k < 3:          # the first: fresh models (arrays); then one sample at a time
                twin.flush()
        twin.flush()           # three at once: the batch kernel

    # -- acceptance ---------------------------------------------------------------------------
    def push(self, stamp_ns, specific_force_flu, angular_velocity_flu, orientation_xyzw):
        """Accept one IMU sample (sequences of 3, 3, 4 floats: FLU m/s^2, FLU rad/s, xyzw);
        returns the name of the problem if it was dropped, else None."""
        self.counts["samples"] += 1
        # Scalar checks on a tuple: for 10 values math.isfinite beats numpy ~5x.
        values = tuple(map(float, (*specific_force_flu, *angular_velocity_flu,
                                   *orientation_xyzw)))
        if len(values) != 10:
            raise ValueError("an IMU sample has 3 + 3 + 4 values, got %d" % len(values))
        status = classify_sample(values)   # models.validity: the scorer's rules, one home
        if status:
            problem = STATUS_NAMES[status]
            self.counts[problem] += 1
            return problem
        sample = (int(stamp_ns), values[0:3], values[3:6], values[6:10])
        if self._last_stamp_ns is not None:
            interval_ns = stamp_ns - self._last_stamp_ns
            kind = self.intervals.classify(interval_ns)   # models.intervals: one home
            if kind is IntervalKind.REPEATED:
                self.counts["repeated"] += 1
                return "repeated"
            if kind is IntervalKind.BACKWARDS:
                self.counts["out_of_order"] += 1
                return "out_of_order"
            if kind is IntervalKind.JUMP_BACK:
                # A restart of the source (bag loop, simulation reset): start over.
                self.counts["time_jumps"] += 1
                self._restart()
            elif kind is IntervalKind.EARLY:
                # Faster than the nominal rate (a flood, a source at a higher rate): the
                # models' fixed step would stretch time, so keep one sample per interval.
                self.counts["early"] += 1
                return "early"
            else:
                self.max_interval_s = max(self.max_interval_s, interval_ns * 1e-9)
                if kind is IntervalKind.GAP:
                    self._bridge(interval_ns)
                elif kind is IntervalKind.JUMP:
                    self.counts["time_jumps"] += 1
                    self.counts["skipped"] += self.intervals.missing(interval_ns)
                    self._restart()
        if self.dt_s is None:
            self._startup.append(sample)
            if len(self._startup) > N_RATE_ESTIMATE:
                stamps = np.array([x[0] for x in self._startup], dtype=np.int64)
                self.dt_s = float(np.median(np.diff(stamps))) * 1e-9
                self.intervals = self._classifier()
                self._pending.extend(self._startup)
                self._startup = []
        else:
            self._pending.append(sample)
        self._last_stamp_ns = int(stamp_ns)
        self._last_sample = sample
        return None

    def flush_one(self):
        """The hot path: run the single pending sample, if that is what is pending and the
        one-sample step can take it.  Returns ``(stamp_ns, {model: (conflict (3,), fmss,
        drive, |conflict|)})`` or None (then :meth:`flush` does the work)."""
        fast = self.fast
        if len(self._pending) != 1 or self._ready or fast is None or \
                not fast.usable(self.states):
            return None
        stamp, s, w, q = self._pending[0]
        step = fast.step(s, w, q, self.states)
        if not fast.finite:
            # Output guard: never publish NaN; the array path restarts the model (flush).  The
            # sample stays pending, not yet handed to the seats/IN1: flush hands it over once.
            self._restart_models()
            return None
        self._pending = []
        for chunked in self.chunked:
            chunked.add(stamp, s, w, q)
        for name, (c, fmss, drive, _) in step.items():
            self.last[name] = (stamp, c, fmss, drive)
        self.counts["processed"] += 1
        return stamp, step

    @staticmethod
    def _one_as_arrays(stamp, step):
        """The hot path's result in :meth:`flush`'s array layout."""
        out = {"stamp_ns": np.array([stamp], dtype=np.int64)}
        for name, (c, fmss, drive, norm) in step.items():
            out[name] = {"conflict": np.asarray(c, dtype=float)[None], "fmss": np.array([fmss]),
                         "drive": np.array([drive]), "norm": np.array([norm])}
        return out

    def _classifier(self):
        """Intervals in ns against the nominal one (none yet: no gaps while estimating it)."""
        return IntervalClassifier(None if self.dt_s is None else self.dt_s * 1e9,
                                  self.max_gap_s * 1e9)

    def _bridge(self, interval_ns):
        """Fill a gap of whole missing samples by holding the last one."""
        k = self.intervals.missing(interval_ns) + 1
        self.counts["gaps"] += 1
        stamp, s, w, q = self._last_sample
        step_ns = int(round(self.dt_s * 1e9))
        for j in range(1, k):
            self._pending.append((stamp + j * step_ns, s, w, q))
        self.counts["filled"] += k - 1

    def _restart_models(self):
        """After a non-finite output of the one-sample path: the models start over (fresh
        states) at that sample, counted."""
        self.states = {m: None for m in self.model_names}
        self.counts["model_restarts"] += 1

    def _restart(self):
        out = self.flush()
        if out is not None:       # the samples before the jump: their outputs still count
            self._ready.append(out)
        for chunked in (self._seats, self._in1):
            if chunked is not None:
                chunked.flush()       # the last values before the restart stay readable
                chunked.restart()
        self.states = {m: None for m in self.model_names}
        self.counts["restarts"] += 1

    # -- models -------------------------------------------------------------------------------
    @property
    def fast(self):
        """The one-sample hot path (None until the nominal rate is known, or when disabled)."""
        if self._fast is None and self.use_fast and self.dt_s is not None:
            self._fast = OneSampleStep(self.params, self.dt_s, self.model_names,
                                       self.models.get("nonlinear"))
        return self._fast

    @property
    def last_stamp_ns(self):
        """Stamp of the last accepted sample, ns (None before the first)."""
        return self._last_stamp_ns

    @property
    def pending(self):
        return len(self._pending)

    @property
    def seats(self):
        """The :class:`~kinetosis_ros.models.cabin.LiveCabin` (None without a cabin or before the
        nominal rate is known)."""
        if self._seats is None and self.cabin is not None and self.dt_s is not None:
            from kinetosis_ros.models.cabin import LiveCabin

            self._seats = LiveCabin(self.cabin, self.dt_s, self.model_names, self.params)
        return self._seats

    @property
    def live_in1(self):
        """The :class:`LiveIN1` (None without IN1 or before the nominal rate is known)."""
        if self._in1 is None and self.in1 and self.dt_s is not None:
            self._in1 = LiveIN1(self.dt_s)
        return self._in1

    @property
    def chunked(self):
        """The streams fed accepted samples to run in chunks: the seats, IN1 (kept once the
        nominal rate is known: both exist from then on; this is read per sample)."""
        if self._chunked is not None:
            return self._chunked
        streams = tuple(c for c in (self.seats, self.live_in1) if c is not None)
        if self.dt_s is not None:
            self._chunked = streams
        return streams

    def flush_in1(self):
        """Run IN1 on the samples processed since the last call; returns :meth:`LiveIN1.flush`."""
        return None if self.live_in1 is None else self.live_in1.flush()

    def flush_seats(self):
        """Run the seats on the samples processed since the last call; returns
        :attr:`LiveCabin.last <kinetosis_ros.models.cabin.LiveCabin.flush>` or None."""
        return None if self.seats is None else self.seats.flush()

    def flush(self):
        """Run the accepted samples through the models, as one batch.

        Samples run through the compiled per-sample kernel in one call
        (:meth:`OneSampleStep.run`: the same arithmetic as :meth:`flush_one` sample after
        sample, so any split of a stream into batches gives the same outputs), except where the
        one-sample path would not run either: the first sample of fresh models (their states
        start from a first ``simulate``) and everything when the fast path is off (``fast=False``
        or no numba), which take the vectorised models with their output guard
        (:func:`~kinetosis_ros.models.validity.simulate_finite`).  A non-finite output of the
        kernel restarts the models at that sample, as :meth:`flush_one` does.

        Returns
        -------
        dict or None
            ``{"stamp_ns": (N,), model: {"conflict": (N, 3), "fmss", "drive", "norm": (N,)}}``
        """
        out = self._run_pending()
        if self._ready:    # outputs run at a restart come first (they are older)
            out = concatenate_outputs(self._ready + ([out] if out is not None else []))
            self._ready = []
        return out

    def _run_pending(self):
        if not self._pending:
            return None
        one = self.flush_one()
        if one is not None:
            return self._one_as_arrays(*one)
        samples, self._pending = self._pending, []
        for chunked in self.chunked:
            for sample in samples:
                chunked.add(*sample)
        n = len(samples)
        stamp = np.fromiter((x[0] for x in samples), dtype=np.int64, count=n)
        values = np.array([x[1] + x[2] + x[3] for x in samples], dtype=np.float64)
        rows = np.empty((n, 2, len(OUT_COLUMNS)))     # nonlinear, linear (OneSampleStep)
        at = 0
        while at < n:
            fast = self.fast
            if fast is not None and fast.usable(self.states):
                at += fast.run(values[at:], self.states, rows[at:])
                if at < n:            # non-finite output: start over at this sample
                    self._restart_models()
                continue
            end = n if fast is None or not fast.compiled else at + 1
            self._run_arrays(values[at:end], rows[at:end])
            at = end
        out = {"stamp_ns": stamp}
        for name in self.model_names:
            r = rows[:, MODEL_ROW[name]]
            out[name] = {"conflict": r[:, 0:3], "fmss": r[:, 3], "drive": r[:, 4],
                         "norm": r[:, 5]}
            self.last[name] = (int(stamp[-1]), r[-1, 0:3].copy(), float(r[-1, 3]),
                               float(r[-1, 4]))
        self.counts["processed"] += n
        return out

    def _run_arrays(self, values, rows):
        """The vectorised models with their output guard on ``values`` (N, 10) from the current
        states; their outputs into ``rows`` (N, 2, 6) as the kernel lays them out."""
        inputs = head_inputs_from_imu(values[:, 0:3], values[:, 3:6], values[:, 6:10],
                                      g=self.params.g_mps2)
        sev = self.params.severity
        for name, model in self.models.items():
            result, guard = simulate_finite(model, inputs, self.dt_s, self.states[name])
            self.counts["model_restarts"] += len(guard.restarts)
            self.counts["held_outputs"] += guard.held
            self.states[name] = result.state
            norm = np.linalg.norm(result.conflict_head, axis=-1)
            r = rows[:, MODEL_ROW[name]]
            r[:, 0:3] = result.conflict_head
            r[:, 3] = result.fmss
            r[:, 4] = sev.P * hill(norm, sev.b_mps2, sev.n)
            r[:, 5] = norm


def concatenate_outputs(outs):
    """Outputs of :meth:`StreamingEstimator.flush` one after the other, as one."""
    joined = {"stamp_ns": np.concatenate([o["stamp_ns"] for o in outs])}
    for name in outs[0]:
        if name != "stamp_ns":
            joined[name] = {k: np.concatenate([o[name][k] for o in outs]) for k in outs[0][name]}
    return joined


class ChunkedSamples:
    """Accepted IMU samples buffered for a stream run in chunks (the seats, IN1): :meth:`add`
    one ``(stamp_ns, s, w, q)`` at a time, :meth:`take` them as arrays."""

    _samples = ()

    def add(self, stamp_ns, specific_force_flu, angular_velocity_flu, orientation_xyzw):
        self._samples.append((int(stamp_ns), specific_force_flu, angular_velocity_flu,
                              orientation_xyzw))

    @property
    def pending(self):
        return len(self._samples)

    def take(self):
        """``(stamp_ns (N,), s, w, q (N, 3|3|4))`` of the buffered samples, emptying it."""
        stamp = np.fromiter((x[0] for x in self._samples), dtype=np.int64,
                            count=len(self._samples))
        s, w, q = (np.array([x[i] for x in self._samples], dtype=float) for i in (1, 2, 3))
        self._samples = []
        return stamp, s, w, q


class LiveIN1(ChunkedSamples):
    """The IN1 model (MSI %) on a live, one-sample-at-a-time IMU stream, run in chunks.

    Like :class:`~kinetosis_ros.models.cabin.LiveCabin`: accepted samples (REP-145, base_link
    FLU / ENU) are buffered by :meth:`add` and run through the batched IN1 kernel with its
    state passed on by :meth:`flush`; chunking changes only when the outputs appear (tested
    equal to one offline run).  :meth:`restart` starts over adapted to the next sample.
    """

    def __init__(self, dt_s, params=None):
        from kinetosis_ros.models.parameters import IN1Params

        self.dt_s = float(dt_s)
        self.params = params or IN1Params()
        self.model = make_model(IN1_MODEL, self.params)
        self.last = None      # (stamp_ns, MSI %, |dv|, P h) of the last sample run
        self.restarts = 0     # chunks dropped because the model diverged
        self.restart()

    def restart(self):
        self._samples = []
        self.state = None

    def flush(self):
        """Run the buffered samples.  Returns ``{"stamp_ns": (N,), "msi_pct", "norm", "drive":
        (N,), "conflict": (N, 3)}`` (y, z of ``kinetosis/msi/in1``: |dv|, ``P h``) or None."""
        if not self._samples:
            return None
        stamp, s, w, q = self.take()
        try:
            result = self.model.simulate(head_inputs_from_imu(s, w, q, g=self.params.g_mps2),
                                         self.dt_s, self.state)
        except InputError:     # diverged on motion far outside physics: start over, counted
            self.restarts += 1
            self.state = None
            return None
        self.state = result.state
        sev = self.params.severity
        norm = np.linalg.norm(result.conflict_head, axis=-1)
        out = {"stamp_ns": stamp, "msi_pct": result.msi_pct, "norm": norm,
               "drive": sev.P * hill(norm, sev.b_mps2, sev.n), "conflict": result.conflict_head}
        self.last = (int(stamp[-1]), float(out["msi_pct"][-1]), float(norm[-1]),
                     float(out["drive"][-1]))
        return out


class RingBuffer:
    """The last ``size`` floats (a deque: an append per message on the live path costs no numpy
    call; :meth:`values` makes the array when the diagnostics summarise them)."""

    def __init__(self, size):
        self._data = deque(maxlen=int(size))

    def append(self, value, count=1):
        """Append ``value`` ``count`` times (a batch's per-message time, once per message)."""
        if count == 1:
            self._data.append(value)
        else:
            self._data.extend(repeat(value, min(count, self._data.maxlen)))

    def __len__(self):
        return len(self._data)

    def values(self):
        return np.fromiter(self._data, float, len(self._data))
