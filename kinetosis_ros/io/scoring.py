"""Offline FMSS scoring of a bag, streamed chunk by chunk (``kinetosis score``).

Data flow (memory stays flat however long the bag is)::

    bag --batches of serialised messages--> decode (numpy views over the CDR bytes for Imu)
        --> StreamQuality.check (NaN, repeated/backward stamps, time jumps, gaps)
        --> UniformResampler (linear interpolation onto t0 + k dt, dt = median interval)
        --> HeadInputs (lead's models.frames) --> NonlinearSVC / LinearSVC .simulate(state=...)
        --> MsdvAccumulator (ISO 2631-1 W_f on a_z of the head frame)
        --> sinks (CSV / Parquet / result bag) and a decimated series for plots and JSON

Every model call continues the previous one through its ``state``; the chunk size therefore
changes nothing but speed and memory (tested).
"""
from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field

import numpy as np

from kinetosis_ros.contract import (
    IN1_MODEL, MODEL_NAMES, NS_PER_S, SCORED_MODEL_NAMES, STANDARD_GRAVITY_MPS2)
from kinetosis_ros.errors import InputError
from kinetosis_ros.io import sources as src
from kinetosis_ros.io.bags import open_bag
from kinetosis_ros.io.envelope import Envelope, EnvelopeBuilder
from kinetosis_ros.io.quality import QualityPolicy, StreamQuality, nominal_interval_ns
from kinetosis_ros.io.read_ahead import read_ahead
from kinetosis_ros.io.resample import GridAligner, UniformResampler
from kinetosis_ros.models.validity import simulate_finite



@dataclass(frozen=True)
class ScoreOptions:
    """What to score and how.

    Attributes
    ----------
    imu_topic, odom_topic, accel_topic : explicit topics (None: auto-detect)
    models : model names to run ("nonlinear", "linear")
    chunk_size : messages read per chunk
    policy : data-quality thresholds
    no_orientation : "error" (default) or "gyro": for an IMU without orientation
        (REP-145 ``orientation_covariance[0] == -1``) integrate the gravity direction from the
        angular velocity (Eq. 3), levelled by the mean specific force of the first second
    series_rate_hz : rate of the series kept in memory for plots/JSON (decimated by picking)
    cabin : :class:`kinetosis_ros.models.cabin.Cabin` or None: also score every seat (the IMU
        data moved from the cabin's IMU position, odometry from base_link's origin)
    display_bins : bins of the min/max envelope of every series kept for the HTML report
        (``io.envelope``: peaks survive; 2 points per bin, between 1x and 2x this many bins)
    threads : read an MCAP bag beside the models (decompression, decoding, checks and
        resampling in two more threads; the same batches, the same bits).  A fleet of several
        bags turns it off: its workers (one per core) are its parallelism, and the hand-offs
        would only add CPU time
    """

    imu_topic: str | None = None
    odom_topic: str | None = None
    accel_topic: str | None = None
    models: tuple = MODEL_NAMES
    chunk_size: int = 20_000
    policy: QualityPolicy = field(default_factory=QualityPolicy)
    no_orientation: str = "error"
    series_rate_hz: float = 10.0
    cabin: object = None
    display_bins: int = 2000
    threads: bool = True


MAX_SERIES_POINTS = 50_000
"""Longest FMSS/conflict series kept in memory for --plot and JSON (a 10 Hz series covers
1.4 h; longer bags keep a coarser one)."""


@dataclass
class ScoreResult:
    summary: dict
    series: dict  # "t_s", "fmss/<model>" or "msi/in1" (N,), "conflict/<model>" (N, 3): decimated
    envelope: dict = field(default_factory=dict)  # same keys but "t_s": io.envelope.Envelope


class _Stream:
    """Per-topic state: quality checks, resampler, stamp source, decoded batches not yet used."""

    def __init__(self, spec, what):
        self.spec = spec
        self.what = what
        self.quality = None
        self.resampler = None
        self.use_log_time = False
        self.pending = []


def series_key(model_name):
    """Key of a model's score series: ``fmss/<model>``, or ``msi/in1`` for IN1."""
    return f"{'msi' if model_name == IN1_MODEL else 'fmss'}/{model_name}"


def _make_models(names):
    from kinetosis_ros.models.pipeline import make_model

    bad = [n for n in names if n not in SCORED_MODEL_NAMES]
    if bad or not names:
        raise InputError(f"unknown model(s) {bad}; choose from {list(SCORED_MODEL_NAMES)}")
    return {name: make_model(name) for name in names}


class BagScorer:
    """Streams one bag through quality checks, resampling and the models."""

    def __init__(self, bag, options: ScoreOptions, sinks=()):
        self.bag = bag
        self.options = options
        self.sinks = list(sinks)
        self.source = src.select_source(bag, options.imu_topic, options.odom_topic,
                                        options.accel_topic)
        self.streams = [_Stream(s, f"{bag.path} {s.topic}") for s in self.source.streams]
        self.models = _make_models(tuple(options.models))
        self.model_state = {name: None for name in self.models}
        self.aligner = GridAligner(len(self.streams))
        self.dt_ns = None
        self.t0_ns = None
        self.msdv = None
        self.gyro = None  # (last s, last omega, last gravity) when integrating the gravity direction
        self.notes = list(bag.notes)
        self.grid_samples = 0
        self.fmss_max = {n: -np.inf for n in self.models}
        self.fmss_final = {n: np.nan for n in self.models}
        self.conflict_final = {n: np.full(3, np.nan) for n in self.models}
        self.conflict_sq = {n: np.zeros(3) for n in self.models}
        self.conflict_max_norm = {n: 0.0 for n in self.models}
        self.series = {"t_s": []}
        for n in self.models:
            self.series[series_key(n)] = []
            self.series[f"conflict/{n}"] = []
        self.series_step = None
        self.cabin = None  # CabinStream once the grid is known
        # Output guard (models.validity.simulate_finite): restarts after non-finite output.
        self.guard = {n: {"restarts": 0, "held_samples": 0, "first_t_s": None} for n in self.models}
        self.envelopes = {}  # series key -> EnvelopeBuilder, fed every grid sample

    # ---- main loop ------------------------------------------------------------------------
    def run(self, progress=None) -> ScoreResult:
        """Score the bag; ``progress(messages, total)`` after each chunk (total from the
        bag's index, 0 when it has none).  The reading side (:meth:`_grid_batches`) runs in a
        worker thread beside the models where the bag allows it (MCAP): the same batches in
        the same order, so the same bits."""
        total = sum(self.bag.topics[t].count for t in self.source.topics if t in self.bag.topics)
        grid = self._grid_batches
        beside = self.options.threads and self.bag.reads_in_any_thread
        batches = read_ahead(grid) if beside else grid()
        with contextlib.closing(batches):   # an error here stops the reader at once
            for joined, messages in batches:
                if progress is not None and messages:
                    progress(messages, total)
                if joined is not None and joined[0].size:
                    self._score(*joined)
        if self.grid_samples == 0:
            raise InputError(f"{self.bag.path}: {self.source.label}: no samples to score "
                             "(empty topic, or the streams never overlap in time)")
        return ScoreResult(self._summary(), self._series_arrays(), self._envelope_results())

    def _grid_batches(self):
        """The reading side: each batch of the bag decoded, checked, resampled onto the grid
        and joined across streams; ``(joined or None, messages read)`` per batch."""
        by_topic = {s.spec.topic: s for s in self.streams}
        for batch in self.bag.batches(self.source.topics, self.options.chunk_size,
                                      threads=self.options.threads):
            for topic, stream in by_topic.items():
                items = batch.of_topic(topic) if len(by_topic) > 1 else batch
                if len(items):
                    stream.pending.append(src.decode(self.bag, stream.spec, items))
            yield self._advance(), len(batch)
        if self.dt_ns is None:
            self._start(force=True)  # short bag: fewer samples than the first-chunk minimum
            yield self._advance(), 0

    def _advance(self):
        """Check and resample what the streams have pending; the joined grid samples (or
        None while the grid is not fixed yet)."""
        if self.dt_ns is None and not self._start():
            return None
        for index, stream in enumerate(self.streams):
            if stream.quality is None:
                self._init_stream(stream)
                if stream.quality is None:
                    continue
            while stream.pending:
                batch = stream.pending.pop(0)
                t_ns = batch.log_ns if stream.use_log_time else batch.t_ns
                keep = stream.quality.check(t_ns, batch.finite & self._orientation_ok(batch),
                                            batch.status)
                k, grid_t, values = stream.resampler.push(t_ns[keep], batch.values[keep])
                if k.size:
                    self.aligner.push(index, k, grid_t, values)
        return self.aligner.pop()

    def _start(self, force=False):
        """Fix the grid (dt from the primary stream's first batch) once enough data is there."""
        primary = self.streams[0]
        n = sum(len(b.t_ns) for b in primary.pending)
        if n < 2 or (n < min(self.options.chunk_size, 1000) and not force):
            if not force:
                return False
            raise InputError(f"{primary.what}: {n} sample(s): at least two are needed to score")
        first = _concat_decoded(primary.pending)
        primary.pending = [first]
        self._choose_stamps(primary, first)
        t = first.log_ns if primary.use_log_time else first.t_ns
        self.dt_ns = nominal_interval_ns(t[first.finite], primary.what)
        self.t0_ns = int(t[first.finite][0]) if first.finite.any() else int(t[0])
        self._check_orientation(first)
        return True

    def _init_stream(self, stream):
        if not stream.pending or sum(len(b.t_ns) for b in stream.pending) < 2:
            return
        first = _concat_decoded(stream.pending)
        stream.pending = [first]
        self._choose_stamps(stream, first)
        t = first.log_ns if stream.use_log_time else first.t_ns
        nominal = self.dt_ns if stream is self.streams[0] else nominal_interval_ns(t, stream.what)
        stream.quality = StreamQuality(stream.what, self.options.policy, nominal)
        stream.resampler = UniformResampler(self.t0_ns, self.dt_ns, stream.spec.quaternion_columns)

    def _choose_stamps(self, stream, first):
        if stream.quality is None and np.all(first.t_ns == 0):
            stream.use_log_time = True
            self.notes.append(f"{stream.spec.topic}: header stamps are all zero; "
                              "using the bag's log time instead")

    # ---- orientation ----------------------------------------------------------------------
    def _check_orientation(self, first):
        if first.has_orientation is None:
            return
        if not first.has_orientation.any():
            if self.options.no_orientation != "gyro":
                raise InputError(
                    f"{self.streams[0].what}: the IMU has no orientation "
                    "(orientation_covariance[0] == -1, REP-145); pass --no-orientation gyro to "
                    "integrate the gravity direction from the angular velocity (levelled by the "
                    "first second of specific force)")
            self.gyro = "pending"
            self.notes.append("IMU without orientation: gravity direction integrated from the "
                              "angular velocity, levelled by the first second of specific force")

    def _orientation_ok(self, batch):
        if batch.has_orientation is None:
            return True
        if self.gyro is not None:
            return np.ones(len(batch.t_ns), bool)
        missing = ~batch.has_orientation
        if missing.any() and not self.options.policy.drop_invalid:
            raise InputError(
                f"{self.streams[0].what}: {int(missing.sum())} sample(s) without orientation "
                "(orientation_covariance[0] == -1) among samples with orientation; pass "
                "--drop-invalid to drop them")
        return batch.has_orientation

    # ---- model inputs ---------------------------------------------------------------------
    def _head_inputs(self, values):
        from kinetosis_ros.models.frames import head_inputs_from_imu, specific_force_flu_from_accel

        if self.source.kind == "imu":
            v = values[0]
            s, w = v[:, src.IMU_S], v[:, src.IMU_W]
            if self.gyro is not None:
                return self._head_inputs_gyro(s, w)
            return head_inputs_from_imu(s, w, v[:, src.IMU_Q])
        odom, accel = values
        q = odom[:, src.ODOM_Q]
        s = specific_force_flu_from_accel(accel[:, :3], accel[:, 3] > 0.5, q)
        return head_inputs_from_imu(s, odom[:, src.ODOM_W], q)

    def _head_inputs_gyro(self, s, omega):
        from kinetosis_ros.models.frames import head_inputs_from_rates

        dt = self.dt_ns / NS_PER_S
        if isinstance(self.gyro, str):
            n = max(1, min(len(s), int(round(1.0 / dt))))
            mean_s = s[:n].mean(axis=0)
            g0 = -STANDARD_GRAVITY_MPS2 * mean_s / np.linalg.norm(mean_s)
            inputs = head_inputs_from_rates(s, omega, dt, g0, STANDARD_GRAVITY_MPS2)
        else:
            last_s, last_w, last_g = self.gyro
            inputs = head_inputs_from_rates(np.vstack([last_s, s]), np.vstack([last_w, omega]), dt,
                                            last_g, STANDARD_GRAVITY_MPS2).take(slice(1, None))
        self.gyro = (s[-1], omega[-1], inputs.gravity_head[-1])
        return inputs

    # ---- models ---------------------------------------------------------------------------
    def _score(self, t_ns, values):
        from kinetosis_ros.models.iso2631 import MsdvAccumulator

        dt = self.dt_ns / NS_PER_S
        inputs = self._head_inputs(values)
        if self.msdv is None:
            self.msdv = MsdvAccumulator(dt)
            self.series_step = max(1, int(round(1.0 / (dt * self.options.series_rate_hz))))
        self.msdv.update(inputs.a_head[:, 2])
        if self.options.cabin is not None:
            self._score_seats(inputs, dt, (t_ns - self.t0_ns) / NS_PER_S)
        fmss, conflict = {}, {}   # the models' scores: FMSS, or MSI % for IN1
        for name, model in self.models.items():
            res, guard = simulate_finite(model, inputs, dt, state=self.model_state[name])
            if guard:
                self._count_guard(name, guard, t_ns)
            self.model_state[name] = res.state
            fmss[name], conflict[name] = res.score, res.conflict_head
            self.fmss_max[name] = max(self.fmss_max[name], float(np.max(res.score)))
            self.fmss_final[name] = float(res.score[-1])
            self.conflict_final[name] = res.conflict_head[-1].copy()
            squares = res.conflict_head * res.conflict_head
            self.conflict_sq[name] += np.sum(squares, axis=0)
            # the largest |conflict|: sqrt is monotonic, so sqrt(max) is max(sqrt), bit for bit
            self.conflict_max_norm[name] = max(self.conflict_max_norm[name], math.sqrt(float(
                np.max(squares[:, 0] + squares[:, 1] + squares[:, 2]))))
        for sink in self.sinks:
            sink.write(t_ns, fmss, conflict)
        t_s = (t_ns - self.t0_ns) / NS_PER_S
        for name in self.models:
            self._envelope(f"fmss/{name}", t_s, fmss[name])
            self._envelope(f"conflict/{name}", t_s, conflict[name])
        pick = (np.arange(self.grid_samples, self.grid_samples + len(t_ns)) % self.series_step) == 0
        self.series["t_s"].append((t_ns[pick] - self.t0_ns) / NS_PER_S)
        for name in self.models:
            self.series[series_key(name)].append(fmss[name][pick])
            self.series[f"conflict/{name}"].append(conflict[name][pick])
        self.grid_samples += len(t_ns)
        self._bound_series()

    def _score_seats(self, inputs, dt, t_s):
        from kinetosis_ros.models.cabin import CabinStream

        if self.cabin is None:
            cabin = self.options.cabin
            reference = cabin.imu_position_m if self.source.kind == "imu" else (0.0, 0.0, 0.0)
            # every model the single point runs, the seats as one batch each (IN1 too)
            self.cabin = CabinStream(cabin, reference, dt, _make_models(tuple(self.models)))
        for name, res in self.cabin.update(inputs).items():   # a column per seat
            self._envelope(f"seats_{name}", t_s, res.score.T)

    def _count_guard(self, name, guard, t_ns):
        counts = self.guard[name]
        counts["restarts"] += len(guard.restarts)
        counts["held_samples"] += guard.held
        if counts["first_t_s"] is None:
            at = guard.restarts[0] if guard.restarts else len(t_ns) - guard.held
            counts["first_t_s"] = (int(t_ns[min(at, len(t_ns) - 1)]) - self.t0_ns) / NS_PER_S

    def _envelope(self, key, t_s, values):
        if key not in self.envelopes:
            self.envelopes[key] = EnvelopeBuilder(self.options.display_bins)
        self.envelopes[key].push(t_s, values)

    def _envelope_results(self):
        """Series key -> Envelope; the seats' envelope (one column per seat, built as one)
        becomes one series per seat, ``seats_<model>/<seat>``."""
        results = {}
        for key, builder in self.envelopes.items():
            envelope = builder.result()
            if not key.startswith("seats_"):
                results[key] = envelope
                continue
            for i, seat in enumerate(self.options.cabin.seats):
                results[f"{key}/{seat.name}"] = Envelope(envelope.t_s[i:i + 1],
                                                         envelope.values[i:i + 1], envelope.samples)
        return results

    def _bound_series(self):
        """Keep the plot/JSON series at most ``MAX_SERIES_POINTS`` long: memory stays flat
        however long the bag.  When it overflows, the decimation step doubles and every other
        kept point goes (kept grid indices are multiples of the step, so the survivors are
        exactly the multiples of the new step)."""
        if sum(len(p) for p in self.series["t_s"]) <= MAX_SERIES_POINTS:
            return
        for key, parts in self.series.items():
            self.series[key] = [np.concatenate(parts)[::2].copy()]
        self.series_step *= 2

    # ---- results --------------------------------------------------------------------------
    def _summary(self):
        msdv = self.msdv.result()
        quality = {}
        for stream in self.streams:
            quality[stream.spec.topic] = stream.quality.report()
        primary = quality[self.streams[0].spec.topic]
        q = dict(primary)
        q["truncated"] = bool(self.bag.truncated)
        q["notes"] = list(dict.fromkeys([*self.notes, *self.bag.reading_notes]))
        q["model_guard"] = self.guard
        if len(self.streams) > 1:
            q["streams"] = quality
        n = max(self.grid_samples, 1)
        summary = {
            "bag": str(self.bag.path),
            "topic": self.source.label,
            "source": self.source.kind,
            "samples": primary["samples"],
            "grid_samples": self.grid_samples,
            "duration_s": (self.grid_samples - 1) * self.dt_ns / NS_PER_S,
            "dt_s": self.dt_ns / NS_PER_S,
            "models": list(self.models),
            **self._scores_summary(),
            "conflict_final": {k: v.tolist() for k, v in self.conflict_final.items()},
            "conflict_rms": {k: np.sqrt(v / n).tolist() for k, v in self.conflict_sq.items()},
            "conflict_max_norm": dict(self.conflict_max_norm),
            "msdv_z": msdv.msdv_z,
            "vi_pct": msdv.vi_pct,
            "quality": q,
            **(self.cabin.summary() if self.cabin is not None else {}),
        }
        reasons = self._partial_reasons(summary)
        summary["partial"] = bool(reasons)
        summary["partial_reasons"] = reasons
        return summary

    def _partial_reasons(self, summary):
        """Why this result is not a complete, trustworthy score (empty: it is)."""
        reasons = list(self.bag.partial_reasons)
        for name, g in self.guard.items():
            if g["restarts"] or g["held_samples"]:
                reasons.append(
                    f"{name} model output went non-finite (first at t = {g['first_t_s']:.3f} s): "
                    f"restarted {g['restarts']} time(s) from a fresh state"
                    + (f", {g['held_samples']} output sample(s) held" if g["held_samples"] else "")
                    + "; the FMSS after a restart has lost its history")
        bad = [key for key in ("fmss_final", "fmss_max", "conflict_final", "conflict_rms")
               if not np.all(np.isfinite(np.asarray(list(summary[key].values()), float)))]
        bad += [key for key in ("msdv_z", "vi_pct") if not np.isfinite(summary[key])]
        if bad:
            reasons.append(f"non-finite result(s): {', '.join(bad)}")
        return reasons

    def _scores_summary(self):
        """FMSS of the paper's models under ``fmss_*``, IN1's MSI (%) under ``msi_*_pct``."""
        from kinetosis_ros.models.pipeline import score_keys

        out = {"fmss_final": {}, "fmss_max": {}}
        for name, model in self.models.items():
            final, peak = score_keys(model)
            out.setdefault(final, {})[name] = float(self.fmss_final[name])
            out.setdefault(peak, {})[name] = float(self.fmss_max[name])
        return out

    def _series_arrays(self):
        out = {}
        for key, parts in self.series.items():
            out[key] = np.concatenate(parts) if parts else np.zeros(0)
        return out


def _concat_decoded(batches):
    if len(batches) == 1:
        return batches[0]
    has_q = batches[0].has_orientation is not None
    return src.Decoded(
        np.concatenate([b.t_ns for b in batches]), np.concatenate([b.log_ns for b in batches]),
        np.concatenate([b.values for b in batches]), np.concatenate([b.finite for b in batches]),
        np.concatenate([b.has_orientation for b in batches]) if has_q else None,
        np.concatenate([b.status for b in batches]))


def score_bag(path, options: ScoreOptions = ScoreOptions(), sinks=(), progress=None) -> ScoreResult:
    """Score one bag; see :class:`ScoreOptions` and :meth:`BagScorer.run` for ``progress``.
    Raises InputError on bad input."""
    with open_bag(path) as bag:
        scorer = BagScorer(bag, options, sinks)
        for sink in scorer.sinks:
            sink.open(list(scorer.models))
        return scorer.run(progress)


def summary_row(path, options: ScoreOptions = ScoreOptions()):
    """Score one bag for a fleet table: the summary, or ``{"bag", "error"}`` (picklable).

    A fleet scores every readable bag: whatever goes wrong with one bag -- bad input, an
    unreadable file, even a bug -- becomes its row's ``error``, never the fleet's end.
    """
    from kinetosis_ros.processes import roomy_malloc

    try:
        with roomy_malloc():
            return score_bag(path, options).summary
    except InputError as exc:
        return {"bag": str(path), "error": str(exc)}
    except OSError as exc:
        return {"bag": str(path), "error": f"cannot read: {exc}"}
    except Exception as exc:  # noqa: BLE001 - one bag's bug must not abort the fleet
        return {"bag": str(path), "error": f"internal error ({type(exc).__name__}: {exc})"}


FLEET_DISPLAY_BINS = 500
"""Envelope bins per series of each flight on a fleet page (one page holds every flight)."""


def display_row(path, options: ScoreOptions = ScoreOptions()):
    """:func:`summary_row` plus ``"display"``: the series envelopes for a fleet HTML page."""
    from dataclasses import replace

    from kinetosis_ros.processes import roomy_malloc

    try:
        with roomy_malloc():
            result = score_bag(path, replace(options, display_bins=FLEET_DISPLAY_BINS))
    except InputError as exc:
        return {"bag": str(path), "error": str(exc)}
    return {**result.summary, "display": result.envelope}

