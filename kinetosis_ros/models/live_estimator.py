"""The live estimator's logic without ROS: samples in arrival order -> outputs and diagnostics.

:class:`LiveEstimator` is what ``kinetosis_estimator`` does with its input, apart from the
messages themselves (the node decodes them and publishes what this module hands its *sink*):

* every sample in the order it arrived: the diagnostics when its stamp closes a period, the
  checks of :class:`~kinetosis_ros.models.streaming.StreamingEstimator` (counted), the seats
  and IN1 when a ``seat_period_s`` of stamps is complete;
* the models run on the accepted samples as one batch per *wake-up* (every message the node
  found waiting when it woke, :meth:`LiveEstimator.end_batch`), through the compiled kernel;
  or after every sample (``batched=False``: the one-by-one path).  Whatever the batches, the
  sink receives the same calls with the same values in the same order (tested with hypothesis:
  ``test_models_live_estimator``), because a batch is cut wherever the one-by-one path would
  have published something else in between (diagnostics, seats, IN1, a restart);
* the content of the ``/diagnostics`` statuses (:meth:`LiveEstimator.statuses`).

Processing time is kept per message (a wake-up's time divided by its messages, each message
counted) and per wake-up (:attr:`LiveEstimator.per_message_s`, :attr:`~LiveEstimator.per_wakeup_s`).
"""
from __future__ import annotations

import time
from collections import deque

import numpy as np

from kinetosis_ros.contract import DIAG_ERROR, DIAG_OK, DIAG_WARN, IN1_MODEL, SCORED_MODEL_NAMES
from kinetosis_ros.errors import InputError
from kinetosis_ros.models.frames import specific_force_flu_from_accel_scalar
from kinetosis_ros.models.streaming import RingBuffer

INPUT_EVENTS = (
    # (counter, level, text): what the input diagnostics report when a counter grew since the
    # last diagnostics, most severe first.  One line per fault class of docs/faults.md.
    ("non_finite", "error", "{n} non-finite sample(s) dropped"),
    ("out_of_range", "error", "{n} sample(s) beyond the IMU full-scale range dropped"),
    ("model_restarts", "error", "{n} model restart(s) after a non-finite output"),
    ("held_outputs", "error", "{n} output(s) held (model output non-finite)"),
    ("bad_orientation", "error", "{n} sample(s) without a unit orientation dropped"),
    ("malformed", "error", "{n} undecodable message(s) dropped"),
    ("time_jumps", "error", "{n} time jump(s): the models restarted"),
    ("skipped", "error", "{n} sample(s) missing across the jumps (lost by the source or the "
     "transport)"),
    ("filled", "warn", "{n} sample(s) missing in {gaps} gap(s), bridged by holding the last "
     "one (lost by the source or the transport)"),
    ("out_of_order", "warn", "{n} out-of-order sample(s) dropped"),
    ("repeated", "warn", "{n} repeated stamp(s) dropped"),
    ("early", "warn", "{n} sample(s) less than half a nominal interval after the last one "
     "dropped (input faster than the nominal rate)"),
    ("foreign_frame", "warn", "{n} sample(s) in a frame other than {frame}, used as if in it "
     "(no tf2)"),
)


def input_status(counts, previous, stale=False, detail="", frame="base_link"):
    """``(level, message)`` of the input diagnostics from the counters' growth since the last
    report (``previous``): every fault of the period named with its count, most severe first,
    and the latest sample's reason as detail; OK "ok" when nothing happened in the period (the
    cumulative counters are in the status values)."""
    if counts["samples"] == 0:
        return DIAG_WARN, "no input yet"
    if stale:
        return DIAG_WARN, "no input during the last period"
    delta = {k: counts[k] - previous.get(k, 0) for k in counts}
    reasons, level = [], DIAG_OK
    for key, severity, text in INPUT_EVENTS:
        if delta.get(key, 0) > 0:
            reasons.append(text.format(n=delta[key], gaps=delta.get("gaps", 0), frame=frame))
            level = max(level, DIAG_ERROR if severity == "error" else DIAG_WARN)
    if not reasons:
        return DIAG_OK, "ok"
    message = "; ".join(reasons)
    return level, f"{message} (last: {detail})" if detail else message


def split_models(names):
    """The ``models`` parameter -> ``(the paper's models run per sample, whether IN1 runs)``;
    InputError naming an unknown model."""
    for m in names:
        if m not in SCORED_MODEL_NAMES:
            raise InputError(f"models: unknown model {m!r}; choose from {SCORED_MODEL_NAMES}")
    return [m for m in names if m != IN1_MODEL], IN1_MODEL in names


def check_thresholds(warn, error, changed="fmss_warn"):
    """FMSS thresholds: ``fmss_warn`` at most ``fmss_error``; InputError naming the ``changed``
    one otherwise."""
    if warn > error:
        raise InputError(f"fmss_warn {warn} above fmss_error {error}" if changed == "fmss_warn"
                         else f"fmss_error {error} below fmss_warn {warn}")


def threshold_level(fmss, warn, error):
    """Diagnostic level of an FMSS against the warn/error thresholds."""
    return DIAG_ERROR if fmss >= error else DIAG_WARN if fmss >= warn else DIAG_OK


def seat_messages(out, seats, models):
    """A seat chunk (:meth:`LiveCabin.flush <kinetosis_ros.models.cabin.LiveCabin.flush>`) as
    messages ``((seat, model), stamp_ns, FMSS, |dv|, P h)``, every seat and model, stamped
    with the chunk's last sample."""
    stamp = int(out["stamp_ns"])
    for i, seat in enumerate(seats):
        for m in models:
            yield ((seat, m), stamp, float(out["fmss"][m][i]), float(out["norm"][m][i]),
                   float(out["drive"][m][i]))


def in1_messages(out):
    """An IN1 chunk (:meth:`LiveIN1.flush <kinetosis_ros.models.streaming.LiveIN1.flush>`) as
    messages, two per sample in order: ``("msi", stamp_ns, MSI %, |dv|, P h)`` and
    ``("conflict", stamp_ns, dv x, y, z)``."""
    for stamp, msi, norm, drive, c in zip(*(out[k].tolist() for k in (
            "stamp_ns", "msi_pct", "norm", "drive", "conflict"))):
        yield "msi", stamp, msi, norm, drive
        yield "conflict", stamp, c[0], c[1], c[2]


class StampPeriods:
    """Every ``period_s`` of input stamps: :meth:`due` is true for the first stamp at or past
    the end of the current period (several periods skipped at once count as one); a first
    stamp, or one more than a period before the current one (the source restarted), starts
    the periods over from it."""

    def __init__(self, period_s):
        self.period_ns = int(round(period_s * 1e9))
        self.next_ns = None

    def due(self, stamp_ns):
        period = self.period_ns
        if self.next_ns is None or stamp_ns < self.next_ns - period:
            self.next_ns = stamp_ns + period
            return False
        if stamp_ns < self.next_ns:
            return False
        self.next_ns += ((stamp_ns - self.next_ns) // period + 1) * period
        return True


class StampPairs:
    """The two halves of a sample that arrive as two messages (Odometry + AccelStamped), paired
    by identical header stamps: :meth:`add` returns both halves once the second arrives.
    Halves older than a completed pair never get a partner: dropped (the caller counts them
    as out of order)."""

    def __init__(self):
        self._books = ({}, {})

    def add(self, which, stamp_ns, value):
        """``which`` 0 or 1 (the half); returns ``(pair or None, halves dropped now)``, pair =
        ``(first half, second half)``."""
        self._books[which][stamp_ns] = value
        first, second = self._books
        if stamp_ns not in first or stamp_ns not in second:
            return None, 0
        pair = first.pop(stamp_ns), second.pop(stamp_ns)
        dropped = 0
        for book in self._books:
            for old in [t for t in book if t < stamp_ns]:
                del book[old]
                dropped += 1
        return pair, dropped


class LiveEstimator:
    """One live input stream through a :class:`StreamingEstimator`, in arrival order.

    Parameters
    ----------
    core : StreamingEstimator
    sink : object
        What the node publishes, called in output order: ``outputs(out)`` (a
        :meth:`StreamingEstimator.flush` dict), ``one(stamp_ns, step)`` (one sample,
        :meth:`StreamingEstimator.flush_one`), ``seats(out)``, ``in1(out)`` (each may get
        None: nothing to publish), ``diagnostics(stamp_ns, stale)``.
    diagnostics_period_s, seat_period_s : float
        Diagnostics, and seats/IN1, every this many s of input stamps.
    batch_size : int
        Fewest accepted samples per model call (1: every wake-up runs what it took); a live
        attribute.
    """

    def __init__(self, core, sink, diagnostics_period_s=1.0, seat_period_s=0.1, batch_size=1):
        self.core = core
        self.sink = sink
        self.batch_size = int(batch_size)
        self.diagnostics_periods = StampPeriods(diagnostics_period_s)
        chunked = core.cabin is not None or core.in1
        self.seat_periods = StampPeriods(seat_period_s) if chunked else None
        self.window = deque(maxlen=4096)      # stamps of recent accepted samples (input rate)
        self.per_message_s = RingBuffer(4096)   # wake-up time / its messages, per message
        self.per_wakeup_s = RingBuffer(4096)    # wall time of each wake-up
        self.most_per_wakeup = 0                # most messages one wake-up took, since start
        self.last_reason = ""
        self.samples_since_timer = 0
        self.counts_at_diagnostics = dict(core.counts)
        self.pairs = StampPairs()

    # -- input --------------------------------------------------------------------------------
    def accept(self, stamp_ns, s, w, q, batched=False):
        """One IMU sample (FLU m/s^2, FLU rad/s, xyzw).  ``batched``: part of a wake-up whose
        models run at :meth:`end_batch` (else at once, when ``batch_size`` samples wait)."""
        self.samples_since_timer += 1
        if self.diagnostics_periods.due(stamp_ns):
            self.run_models()
            self.sink.diagnostics(stamp_ns, False)
        problem = self.core.push(stamp_ns, s, w, q)
        if problem is not None:
            self.last_reason = f"{problem} sample at stamp {stamp_ns * 1e-9:.6f} s dropped"
            return
        self.window.append(stamp_ns)
        if not batched and self.core.pending >= self.batch_size:
            self.run_models()
        if self.seat_periods is not None and self.seat_periods.due(stamp_ns):
            self.run_models()
            self.sink.seats(self.core.flush_seats())
            self.sink.in1(self.core.flush_in1())

    def accept_imu(self, fields, frame_id=None, expected_frame="", batched=False):
        """One decoded ``sensor_msgs/Imu``: ``(stamp_ns, q xyzw, w, s, has_orientation)``;
        ``frame_id`` (None: not checked) other than ``expected_frame`` is counted, used as is."""
        stamp, q, w, s, has_orientation = fields
        if frame_id is not None and frame_id != expected_frame:
            self.foreign_frame(frame_id, expected_frame)
        if not has_orientation:
            self.reject("bad_orientation",
                        "IMU without orientation (orientation_covariance[0] = -1)")
        else:
            self.accept(stamp, s, w, q, batched)

    def reject(self, counter, reason):
        """A message that is no sample (undecodable, no orientation): counted, never run."""
        self.core.counts["samples"] += 1
        self.core.counts[counter] += 1
        self.last_reason = reason

    def foreign_frame(self, frame_id, expected):
        """A sample in another frame than ``expected``: used as is (no tf2), counted."""
        self.core.counts["foreign_frame"] += 1
        self.last_reason = f"IMU frame_id {frame_id!r}, expected {expected!r}"

    def behind(self, now_ns):
        """Whether another sample may already be waiting: the next one's nominal stamp is not
        after ``now_ns`` (a clock like the stamps'), or the rate is not known yet.  A node that
        keeps up finds nothing waiting behind the message that woke it, and looking costs a take
        per wake-up; if the source's clock runs ahead of ``now_ns``, each message comes in a
        wake-up of its own, which gives the same outputs (the one-by-one path)."""
        last, dt_s = self.core.last_stamp_ns, self.core.dt_s
        return last is None or dt_s is None or now_ns >= last + dt_s * 1e9

    def end_batch(self, started_s=None, n_messages=1, clock=time.perf_counter):
        """The wake-up is over: run its samples (when ``batch_size`` wait), then keep its
        processing time for ``n_messages`` messages: from ``started_s`` (a ``clock()`` reading
        at the wake-up's start) to now, the models and every publish included.  (Until
        2026-12-16 the node passed the time before this call, so the callback p99 in its
        diagnostics left out the models and the publishing: 0.16 ms reported where the
        whole wake-up took 0.67 ms.)"""
        if self.core.pending >= self.batch_size:
            self.run_models()
        if started_s is not None and n_messages > 0:
            wall_s = clock() - started_s
            self.most_per_wakeup = max(self.most_per_wakeup, n_messages)
            self.per_wakeup_s.append(wall_s)
            self.per_message_s.append(wall_s / n_messages, n_messages)

    def run_models(self):
        """Run what is pending and hand it to the sink (one sample: the one-sample path)."""
        one = self.core.flush_one()
        if one is not None:
            self.sink.one(*one)
        else:
            self.sink.outputs(self.core.flush())

    def timer(self, now_ns, clock_is_stamps=False):
        """The node-clock timer (``now_ns()``: the clock): diagnostics on the clock when no
        input came for a whole period.  ``clock_is_stamps`` (simulated time: the clock and the
        stamps are one time base): input whose newest stamp is not a period older than the
        clock is no silence, however it arrived -- the clock (``/clock``, best effort, depth
        1) can lag the samples, which a wake-up takes all at once, and without this rule a
        timer that caught up after the last sample reported "no input" that did come.  A
        clock more than a period behind the newest stamp jumped back (a restarted simulation):
        silence then is silence."""
        if self.samples_since_timer == 0:
            now = now_ns()
            last = self.core.last_stamp_ns
            if not (clock_is_stamps and last is not None and
                    abs(now - last) < self.diagnostics_periods.period_ns):
                self.sink.diagnostics(now, True)
        self.samples_since_timer = 0

    def odometry(self, stamp_ns, q, w):
        """The Odometry half of a sample (orientation xyzw, FLU rates); True when it completed
        a pair (then accepted)."""
        return self._half(0, stamp_ns, (q, w))

    def accel(self, stamp_ns, a_flu):
        """The AccelStamped half (kinematic acceleration, FLU m/s^2, gravity excluded)."""
        return self._half(1, stamp_ns, a_flu)

    def _half(self, which, stamp_ns, value):
        pair, dropped = self.pairs.add(which, stamp_ns, value)
        self.core.counts["samples"] += dropped
        self.core.counts["out_of_order"] += dropped
        if pair is None:
            return False
        (q, w), a = pair
        # What an IMU would read (s = a - R^T g); without a unit orientation, a NaN sample
        # (dropped and counted as non-finite by the core).
        s = specific_force_flu_from_accel_scalar(a, q, self.core.params.g_mps2) \
            if np.all(np.isfinite(q)) and abs(np.dot(q, q) - 1) < 2e-3 else a * np.nan
        self.accept(stamp_ns, s, w, q)
        return True

    def close(self):
        """``(outputs, seats, in1)`` still buffered (each None when empty)."""
        core = self.core
        return (core.flush(), core.flush_seats() if self.seat_periods and core.cabin else None,
                core.flush_in1() if self.seat_periods and core.in1 else None)

    # -- diagnostics --------------------------------------------------------------------------
    def statuses(self, stale, input_kind, frame, fmss_warn, fmss_error):
        """The statuses of one ``/diagnostics`` message: ``[(name, level, message, values,
        hardware_id)]`` -- input, one per model, cabin and IN1 when they run.  The period's
        reason and counters start over."""
        core = self.core
        c = core.counts
        window = self.window
        rate = (len(window) - 1) / ((window[-1] - window[0]) * 1e-9) \
            if len(window) > 1 and window[-1] > window[0] else 0.0
        per_message = self.per_message_s.values()
        median, p99 = (np.percentile(per_message, [50.0, 99.0]) * 1e3
                       if per_message.size else (0.0, 0.0))
        wakeup_p99 = float(np.percentile(self.per_wakeup_s.values(), 99.0)) * 1e3 \
            if len(self.per_wakeup_s) else 0.0
        level, message = input_status(c, self.counts_at_diagnostics, stale, self.last_reason,
                                      frame)
        self.counts_at_diagnostics = dict(c)
        self.last_reason = ""     # the detail belongs to this period's report only
        values = {"input": input_kind, "rate_hz": rate,
                  "nominal_rate_hz": (1.0 / core.dt_s) if core.dt_s else 0.0,
                  "max_interval_s": core.max_interval_s, **c,
                  "callback_ms_median": float(median), "callback_ms_p99": float(p99),
                  "wakeup_ms_p99": wakeup_p99, "messages_per_wakeup_max": self.most_per_wakeup}
        out = [("kinetosis_estimator: input", level, message, values, input_kind)]
        for m in core.model_names:
            last = core.last[m]
            fmss = last[2] if last else 0.0
            lvl = threshold_level(fmss, fmss_warn, fmss_error)
            text = {DIAG_OK: "below thresholds", DIAG_WARN: f"FMSS {fmss:.2f} >= {fmss_warn}",
                    DIAG_ERROR: f"FMSS {fmss:.2f} >= {fmss_error}"}[lvl]
            out.append((f"kinetosis_estimator: fmss {m}", lvl, text, {
                "fmss": fmss, "conflict_norm_mps2": float(np.linalg.norm(last[1])) if last
                else 0.0, "fmss_warn": fmss_warn, "fmss_error": fmss_error}, ""))
        if core.cabin is not None:
            out.append(self._cabin_status(fmss_warn, fmss_error))
        if core.in1:
            out.append(self._in1_status())
        return out

    def _cabin_status(self, fmss_warn, fmss_error):
        """Worst seat (name, FMSS) against the thresholds, and every seat's FMSS per model."""
        core = self.core
        name = "kinetosis_estimator: cabin"
        seats = core.seats
        worst = seats.worst() if seats is not None else None
        if worst is None:
            return name, DIAG_WARN, "no seat output yet", {"seats": len(core.cabin.seats)}, ""
        seat, fmss = worst
        values = {"worst_seat": seat, "worst_fmss": fmss,
                  "worst_model": seats.stream.worst_model(), "seats": len(core.cabin.seats),
                  "stamp_s": seats.last["stamp_ns"] * 1e-9}
        for i, each in enumerate(core.cabin.names):
            for m in core.model_names:
                values[f"fmss {each} {m}"] = float(seats.last["fmss"][m][i])
        return (name, threshold_level(fmss, fmss_warn, fmss_error),
                f"worst seat {seat}: FMSS {fmss:.3g}", values, "")

    def _in1_status(self):
        """IN1's latest MSI (%): informational (the FMSS thresholds do not apply to MSI)."""
        name = "kinetosis_estimator: msi in1"
        live = self.core.live_in1
        if live is None or live.last is None:
            return name, DIAG_WARN, "no IN1 output yet", {"msi_pct": 0.0}, ""
        stamp, msi, norm, _ = live.last
        message = f"MSI {msi:.3g} %" + (f"; {live.restarts} chunk(s) dropped (IN1 diverged)"
                                       if live.restarts else "")
        return (name, DIAG_WARN if live.restarts else DIAG_OK, message,
                {"msi_pct": msi, "conflict_norm_mps2": norm, "stamp_s": stamp * 1e-9,
                 "restarts": live.restarts}, "")
