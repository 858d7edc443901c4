"""The cabin: kinetosis seat by seat (rigid-body kinematics of points of the airframe).

A passenger's head at ``r`` (base_link FLU, metres) feels the specific force of the reference
point ``r_ref`` plus the rotation of the airframe about it:

    f_seat = f_ref + omega_dot x r_rel + omega x (omega x r_rel),   r_rel = r - r_ref

(tangential and centripetal terms; gravity is the same at every point, so the formula holds for
the specific force as for the acceleration).  Angular velocity and attitude are the same at
every point of a rigid body, so every seat shares ``omega_head``, ``gravity_head`` and
``euler_body`` of the reference; only the translational input changes.  All vectors are in the
head frame ``E`` (= base_link FLU, :mod:`kinetosis_ros.models.frames`).

The reference is the centre of gravity for plant states (their ``u v w`` are CG velocities and
``omega_dot`` comes exactly from the state derivatives ``p' q' r'``), and the IMU's position for
IMU data, where ``omega_dot`` has to be estimated from the gyro: :class:`GyroDerivative`.

Seats run as one batch axis, placed just before the time axis: inputs (..., T, 3) become seat
inputs (..., P, T, 3), which the batched models (:mod:`svc_nonlinear`, :mod:`svc_linear`,
:mod:`svc_in1`) run in one call.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from kinetosis_ros.contract import MODEL_NAMES
from kinetosis_ros.errors import InputError
from kinetosis_ros.models import filters
from kinetosis_ros.models.frames import HeadInputs, body_from_head, omega_head_from_body_rates
from kinetosis_ros.models.jit import njit, numba_wanted
from kinetosis_ros.models.streaming import ChunkedSamples

SEAT_NAME_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
"""Seat names become ROS topic name tokens (``/kinetosis/seats/<name>/...``)."""
MAX_OFFSET_M = 30.0
"""Largest distance of a seat or IMU from base_link accepted, m: positions in millimetres or
inches are the likely mistake beyond it (the Lynx is 15 m long with its rotors turning)."""
CABIN_KEYS = ("imu_position_m", "seats", "frame_id")
SEAT_KEYS = ("name", "position_m")
FRAME_ID = "base_link"


# --------------------------------------------------------------------------------------------
# Configuration: seats and the IMU position
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Seat:
    """One seat: a name (a ROS name token) and the occupant's head position, m, base_link FLU."""

    name: str
    position_m: tuple


@dataclass(frozen=True)
class Cabin:
    """Seats and the IMU position (base_link FLU, m; base_link's origin is the CG)."""

    imu_position_m: tuple
    seats: tuple

    @property
    def names(self):
        return tuple(s.name for s in self.seats)

    @property
    def positions_m(self):
        """Seat positions (P, 3), m, base_link."""
        return np.array([s.position_m for s in self.seats], dtype=float).reshape(-1, 3)

    def offsets_from(self, reference_m):
        """``r_rel = r - r_ref`` (P, 3) of every seat from a reference point, m."""
        return self.positions_m - np.asarray(reference_m, dtype=float)

    def to_dict(self):
        return {"frame_id": FRAME_ID, "imu_position_m": list(self.imu_position_m),
                "seats": [{"name": s.name, "position_m": list(s.position_m)} for s in self.seats]}

    @classmethod
    def from_mapping(cls, data, source="cabin"):
        """Validate a parsed cabin file; InputError names the offending key.

        Keys: ``imu_position_m: [x, y, z]``, ``seats: [{name, position_m: [x, y, z]}, ...]``,
        optional ``frame_id: base_link``.  Rejected: unknown keys, missing or non-finite
        positions, positions further than :data:`MAX_OFFSET_M` from base_link, seat names that are
        not ROS name tokens, duplicate names, no seats.
        """
        if not isinstance(data, dict):
            raise InputError(f"{source}: a mapping with imu_position_m and seats is expected, "
                             f"got {type(data).__name__}")
        _reject_unknown(data, CABIN_KEYS, source)
        frame = data.get("frame_id", FRAME_ID)
        if frame != FRAME_ID:
            raise InputError(f"{source}: frame_id: positions must be in {FRAME_ID}, got {frame!r}")
        if "imu_position_m" not in data:
            raise InputError(f"{source}: imu_position_m: missing (the IMU's position in "
                             f"{FRAME_ID}, m)")
        imu = _position(data["imu_position_m"], f"{source}: imu_position_m")
        seats_data = data.get("seats")
        if seats_data is None:
            raise InputError(f"{source}: seats: missing (a list of {{name, position_m}})")
        if not isinstance(seats_data, list) or not seats_data:
            raise InputError(f"{source}: seats: a non-empty list of {{name, position_m}} is "
                             "expected")
        seats, seen = [], {}
        for i, entry in enumerate(seats_data):
            where = f"{source}: seats[{i}]"
            if not isinstance(entry, dict):
                raise InputError(f"{where}: a mapping with name and position_m is expected")
            _reject_unknown(entry, SEAT_KEYS, where)
            name = entry.get("name")
            if not isinstance(name, str) or not SEAT_NAME_PATTERN.match(name):
                raise InputError(f"{where}.name: {name!r} is not a seat name (a letter, then "
                                 "letters, digits or _: it becomes a ROS topic name)")
            if name in seen:
                raise InputError(f"{where}.name: duplicate seat name {name!r} (also seats"
                                 f"[{seen[name]}])")
            seen[name] = i
            if "position_m" not in entry:
                raise InputError(f"{where}.position_m: missing (seat {name!r})")
            seats.append(Seat(name, _position(entry["position_m"], f"{where}.position_m")))
        return cls(imu_position_m=imu, seats=tuple(seats))


def _reject_unknown(mapping, allowed, where):
    unknown = [k for k in mapping if k not in allowed]
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(allowed)})")


def _position(value, where):
    if (not isinstance(value, (list, tuple)) or len(value) != 3
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
        raise InputError(f"{where}: three numbers [x, y, z] in metres are expected, got {value!r}")
    out = tuple(float(v) for v in value)
    if not all(math.isfinite(v) for v in out):
        raise InputError(f"{where}: {list(out)} is not finite")
    if math.hypot(*out) > MAX_OFFSET_M:
        raise InputError(f"{where}: {list(out)} is {math.hypot(*out):.1f} m from {FRAME_ID}: "
                         f"positions are in metres (limit {MAX_OFFSET_M:g} m)")
    return out


# --------------------------------------------------------------------------------------------
# Kinematics
# --------------------------------------------------------------------------------------------

def lever_arm_specific_force(omega_head, omega_dot_head, r_rel_m):
    """``omega_dot x r_rel + omega x (omega x r_rel)``, m/s^2, for every point.

    Parameters
    ----------
    omega_head, omega_dot_head : array (..., T, 3)
        Angular velocity (rad/s) and acceleration (rad/s^2) in E.
    r_rel_m : array (P, 3)
        Point positions relative to the reference, m, base_link (= E).

    Returns
    -------
    ndarray (..., P, T, 3)

    Both terms are linear in ``r``: ``K r`` with ``K = [omega_dot]x + [omega]x [omega]x`` (3x3 per
    sample), so ``K`` is built once for all points (a cross product per point and sample costs
    ~10x more for a 12-seat cabin).
    """
    w = np.asarray(omega_head, dtype=float)
    K = _skew(np.asarray(omega_dot_head, dtype=float))
    W = _skew(w)
    K += W @ W
    r = np.asarray(r_rel_m, dtype=float).reshape(-1, 3)
    return np.moveaxis(np.tensordot(r, K, axes=([1], [K.ndim - 1])), 0, -3)  # (P,...,T,3) -> (...,P,T,3)


def _seat_specific_force(a_head, omega_head, omega_dot_head, r):
    """``a_head + lever_arm_specific_force(...)`` at every point, (..., P, T, 3): compiled for
    one stream (:func:`_seat_specific_force_kernel`, tested equal), numpy otherwise."""
    a = np.asarray(a_head, dtype=float)
    if numba_wanted() and a.ndim == 2:
        out = np.empty((r.shape[0],) + a.shape)
        _seat_specific_force_kernel(np.ascontiguousarray(a), np.ascontiguousarray(omega_head),
                                    np.ascontiguousarray(omega_dot_head),
                                    np.ascontiguousarray(r), out)
        return out
    return a[..., None, :, :] + lever_arm_specific_force(omega_head, omega_dot_head, r)


@njit(cache=True, signature="void(f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, :, ::1])")
def _seat_specific_force_kernel(a, w, w_dot, r, out):
    """``out[p, t] = a[t] + w_dot[t] x r[p] + w[t] x (w[t] x r[p])`` in one pass (numpy builds
    3x3 matrices per sample for the same sum).  A point at the reference gets ``a`` exactly."""
    for t in range(a.shape[0]):
        w0, w1, w2 = w[t, 0], w[t, 1], w[t, 2]
        d0, d1, d2 = w_dot[t, 0], w_dot[t, 1], w_dot[t, 2]
        for p in range(r.shape[0]):
            r0, r1, r2 = r[p, 0], r[p, 1], r[p, 2]
            c0 = w1 * r2 - w2 * r1   # w x r
            c1 = w2 * r0 - w0 * r2
            c2 = w0 * r1 - w1 * r0
            out[p, t, 0] = a[t, 0] + ((d1 * r2 - d2 * r1) + (w1 * c2 - w2 * c1))
            out[p, t, 1] = a[t, 1] + ((d2 * r0 - d0 * r2) + (w2 * c0 - w0 * c2))
            out[p, t, 2] = a[t, 2] + ((d0 * r1 - d1 * r0) + (w0 * c1 - w1 * c0))


def _skew(v):
    """Cross-product matrices [v]x (..., 3, 3) of vectors (..., 3): [v]x u = v x u."""
    x, y, z = np.moveaxis(v, -1, 0)
    o = np.zeros_like(x)
    return np.stack([np.stack([o, -z, y], -1), np.stack([z, o, -x], -1),
                     np.stack([-y, x, o], -1)], -2)


def seat_inputs(inputs: HeadInputs, omega_dot_head, r_rel_m) -> HeadInputs:
    """Model inputs at P points from the inputs at the reference: (..., T, 3) -> (..., P, T, 3).

    ``f_seat = f_ref + omega_dot x r_rel + omega x (omega x r_rel)``; rates, gravity and attitude
    are those of the reference.  A point at the reference (r_rel = 0) gets exactly its inputs.
    """
    omega_dot = np.asarray(omega_dot_head, dtype=float)
    if omega_dot.shape != inputs.omega_head.shape:
        raise InputError(f"omega_dot_head has shape {omega_dot.shape}, expected "
                         f"{inputs.omega_head.shape}")
    r = np.asarray(r_rel_m, dtype=float).reshape(-1, 3)
    P = r.shape[0]
    a_head = _seat_specific_force(inputs.a_head, inputs.omega_head, omega_dot, r)

    def shared(value):
        value = np.asarray(value, dtype=float)[..., None, :, :]
        return np.broadcast_to(value, value.shape[:-3] + (P,) + value.shape[-2:])

    return HeadInputs(a_head=a_head, omega_head=shared(inputs.omega_head),
                      gravity_head=shared(inputs.gravity_head),
                      euler_body=shared(inputs.euler_body), a_body=body_from_head(a_head))


def omega_dot_head_from_state_derivatives(state_derivatives):
    """Exact angular acceleration in E, rad/s^2, from ``p' q' r'`` of the state derivatives
    (..., 9) (body FRD): ``omega_dot_E = (p', -q', -r')``."""
    return omega_head_from_body_rates(np.asarray(state_derivatives, dtype=float)[..., 3:6])


# --------------------------------------------------------------------------------------------
# Angular acceleration from a gyro
# --------------------------------------------------------------------------------------------

DEFAULT_DERIVATIVE_WINDOW_S = 0.1
"""Window of the gyro differentiator, s (see :class:`GyroDerivative` for its bandwidth)."""
DEFAULT_DERIVATIVE_POLYORDER = 2


def _savgol_derivative_design(window, polyorder, dt_s):
    """The causal Savitzky-Golay slope at the newest sample (``scipy.signal.savgol_coeffs``,
    ``deriv=1, pos=window - 1, use="dot"``): for :func:`filters.design`."""
    from scipy.signal import savgol_coeffs

    return (savgol_coeffs(window, polyorder, deriv=1, delta=dt_s, pos=window - 1, use="dot"),)


class GyroDerivative:
    """Causal Savitzky-Golay differentiator of the gyro: ``omega_dot`` for streamed IMU data.

    At each sample, a polynomial of degree ``polyorder`` is fitted by least squares to the last
    ``window_s`` of angular velocity and its slope is taken at the newest sample (Savitzky and
    Golay 1964; ``scipy.signal.savgol_coeffs(..., deriv=1, pos=window - 1)``).  It is an FIR
    filter: exact for polynomials up to ``polyorder``, causal (so the live estimator and the
    chunked ``kinetosis score`` use the same filter and the result does not depend on the chunk
    size), and with no lag in its passband, unlike a low-pass derivative.

    Bandwidth (the defaults, 0.1 s, quadratic; :meth:`response` computes it for any rate): at
    100 Hz the complex error against the exact derivative ``j omega`` is 0.04 % at 0.1 Hz,
    0.9 % at 0.5 Hz and 3.7 % at 1 Hz, i.e. within 1 % over the kinetosis model's band
    (its conflict peaks at 0.16-0.25 Hz, nothing above 1 Hz matters); the gain falls 3 dB
    below ``|j omega|`` at 13 Hz, and is never more than 1.54x it, so vibration and noise are
    not amplified beyond a plain derivative.  Below ``polyorder + 1`` samples per window (under
    30 Hz) the window grows to three samples: the quadratic through the last three samples.

    The first sample's history is the first sample repeated (the stream starts at rest, as the
    models do).
    """

    def __init__(self, dt_s, window_s=DEFAULT_DERIVATIVE_WINDOW_S,
                 polyorder=DEFAULT_DERIVATIVE_POLYORDER):
        if not (np.isfinite(dt_s) and dt_s > 0):
            raise InputError(f"sample interval must be positive and finite, got {dt_s}")
        self.dt_s = float(dt_s)
        self.polyorder = int(polyorder)
        self.window = max(self.polyorder + 1, int(round(window_s / self.dt_s)) + 1)
        # coefficients dotted with the window, oldest sample first; kept by filters.design
        # (importing scipy.signal for them cost ~2 s of a cabin score)
        self.coefficients = filters.design("savgol_derivative", _savgol_derivative_design,
                                           self.window, self.polyorder, self.dt_s)[0]
        self._history = None

    def __call__(self, omega_head):
        """``omega_dot`` (..., T, 3) for the next chunk of angular velocity (..., T, 3)."""
        w = np.asarray(omega_head, dtype=float)
        if w.shape[-2] == 0:
            return np.zeros_like(w)
        if self._history is None:
            first = w[..., :1, :]
            self._history = np.repeat(first, self.window - 1, axis=-2)
        ext = np.concatenate([self._history, w], axis=-2)
        T = w.shape[-2]
        out = np.zeros_like(w)
        for k, c in enumerate(self.coefficients):
            out += c * ext[..., k:k + T, :]
        self._history = ext[..., ext.shape[-2] - (self.window - 1):, :]
        return out

    def response(self, freq_hz):
        """Complex gain of the filter over the exact derivative, ``H(e^{j w dt}) / (j w)``."""
        w = 2 * np.pi * np.atleast_1d(np.asarray(freq_hz, dtype=float))
        steps_back = np.arange(self.window)[::-1]  # coefficient k: sample window-1-k steps back
        h = np.exp(-1j * w[:, None] * steps_back * self.dt_s) @ self.coefficients
        return (h / (1j * w)).reshape(np.shape(freq_hz))


# --------------------------------------------------------------------------------------------
# Streaming: every seat of a cabin through the batched models
# --------------------------------------------------------------------------------------------

class CabinStream:
    """Every seat of a cabin, streamed chunk by chunk through the batched models.

    Feed the inputs at the reference point (HeadInputs (T, 3), uniform ``dt_s``); the seats run
    as one batch per model (shape (P, T)).  ``omega_dot`` comes from the gyro
    (:class:`GyroDerivative`) unless given (exact, from plant states).
    """

    def __init__(self, cabin: Cabin, reference_m, dt_s, models):
        from kinetosis_ros.models.iso2631 import MsdvAccumulator

        self.cabin = cabin
        self.reference_m = tuple(float(v) for v in reference_m)
        self.r_rel_m = cabin.offsets_from(self.reference_m)
        self.dt_s = float(dt_s)
        self.models = dict(models)
        self.state = {name: None for name in self.models}
        self.derivative = GyroDerivative(self.dt_s)
        self.msdv = MsdvAccumulator(self.dt_s)
        P = len(cabin.seats)
        # each model's own score (``result.score``): FMSS for the paper's models, MSI % for IN1
        self.score_final = {n: np.full(P, np.nan) for n in self.models}
        self.score_max = {n: np.full(P, -np.inf) for n in self.models}
        self.conflict_sq = {n: np.zeros(P) for n in self.models}
        self.samples = 0

    def update(self, inputs: HeadInputs, omega_dot_head=None):
        """Run one chunk; returns ``{model: SVCResult}`` with seat-batched (P, T) results."""
        if omega_dot_head is None:
            omega_dot_head = self.derivative(inputs.omega_head)
        seats = seat_inputs(inputs, omega_dot_head, self.r_rel_m)
        self.msdv.update(seats.a_head[..., 2])
        results = {}
        for name, model in self.models.items():
            res = model.simulate(seats, self.dt_s, state=self.state[name])
            self.state[name] = res.state
            self.score_final[name] = res.score[..., -1].copy()
            self.score_max[name] = np.maximum(self.score_max[name], np.max(res.score, axis=-1))
            # sum over time and axes of |conflict|^2, per seat: one pass, no (P, T, 3) square
            # (summing the squares over the time axis of (P, T, 3) took 14x as long)
            c = res.conflict_head
            self.conflict_sq[name] += np.einsum("...tk,...tk->...", c, c)
            results[name] = res
        self.samples += inputs.n_samples
        return results

    def worst_model(self):
        """The model that ranks the seats: the paper's nonlinear model when it runs, else the
        first of the paper's models that runs, else the first model (IN1 alone ranks by MSI)."""
        paper = [n for n, m in self.models.items() if m.score_name == "fmss"]
        return "nonlinear" if "nonlinear" in self.models else (paper or list(self.models))[0]

    def summary(self):
        """``{"seats": [...], "worst_seat": name, ...}`` (the JSON of ``kinetosis score --cabin``).

        Per seat, the scores are named as in the single-point result:
        ``fmss_final``/``fmss_max`` of the paper's models, ``msi_final_pct``/``msi_max_pct`` of
        IN1 (:func:`~kinetosis_ros.models.pipeline.score_keys`).  ``worst_seat_model`` ranks the seats; ``worst_seat_by`` is the seat key ranked.
        """
        from kinetosis_ros.models.iso2631 import vomiting_incidence_pct
        from kinetosis_ros.models.pipeline import score_keys

        msdv = np.atleast_1d(self.msdv.result().msdv_z)
        n = max(self.samples, 1)
        seats = []
        for i, seat in enumerate(self.cabin.seats):
            entry = {"name": seat.name, "position_m": list(seat.position_m),
                     "offset_m": self.r_rel_m[i].tolist(), "fmss_final": {}, "fmss_max": {}}
            for m, model in self.models.items():
                final, peak = score_keys(model)
                entry.setdefault(final, {})[m] = float(self.score_final[m][i])
                entry.setdefault(peak, {})[m] = float(self.score_max[m][i])
            entry["conflict_rms_norm"] = {m: float(np.sqrt(v[i] / n))
                                          for m, v in self.conflict_sq.items()}
            entry["msdv_z"] = float(msdv[i])
            entry["vi_pct"] = vomiting_incidence_pct(float(msdv[i]))
            seats.append(entry)
        key = self.worst_model()
        worst = int(np.argmax(self.score_final[key]))
        return {"seats": seats, "worst_seat": seats[worst]["name"], "worst_seat_model": key,
                "worst_seat_by": f"{score_keys(self.models[key])[0]}.{key}",
                "cabin": {**self.cabin.to_dict(), "reference_m": list(self.reference_m)}}


class LiveCabin(ChunkedSamples):
    """The seats of a live, one-sample-at-a-time IMU stream (the estimator's ``cabin_file``).

    Accepted samples (REP-145 specific force, gyro, orientation; base_link FLU / ENU) are
    buffered and run through a :class:`CabinStream` in chunks by :meth:`flush` (the caller
    decides how often: every seat costs a model stream, so per-message seat updates would
    multiply the hot path's cost by the number of seats).  Chunking changes nothing but the
    output rate (tested).  :meth:`restart` starts the seats over with the single point's models.
    """

    def __init__(self, cabin: Cabin, dt_s, model_names, params=None):
        from kinetosis_ros.models.parameters import SVCParams

        self.cabin = cabin
        self.dt_s = float(dt_s)
        self.model_names = tuple(model_names)
        self.params = params or SVCParams()
        self._samples = []
        self.last = None      # {"stamp_ns", "fmss"/"norm"/"drive": {model: (P,)}}
        self.restart()

    def restart(self):
        from kinetosis_ros.models.pipeline import make_model

        self._samples = []
        # The paper's models share the estimator's parameters; IN1 has its own (IN1Params):
        # handing it the paper's set would run it with the wrong gains.
        self.models = {m: make_model(m, self.params if m in MODEL_NAMES else None)
                       for m in self.model_names}
        self.stream = CabinStream(self.cabin, self.cabin.imu_position_m, self.dt_s, self.models)

    def flush(self):
        """Run the buffered samples; returns :attr:`last` (None if nothing was buffered)."""
        from kinetosis_ros.models.frames import head_inputs_from_imu
        from kinetosis_ros.models.severity import hill

        if not self._samples:
            return None
        stamps, s, w, q = self.take()
        stamp = int(stamps[-1])
        results = self.stream.update(head_inputs_from_imu(s, w, q, g=self.params.g_mps2))
        out = {"stamp_ns": stamp, "fmss": {}, "norm": {}, "drive": {}}
        for name, res in results.items():
            sev = self.models[name].params.severity  # P = 20 (FMSS) or 85 % (IN1's MSI)
            norm = np.linalg.norm(res.conflict_head[..., -1, :], axis=-1)
            out["fmss"][name] = res.score[..., -1].copy()
            out["norm"][name] = norm
            out["drive"][name] = sev.P * hill(norm, sev.b_mps2, sev.n)
        self.last = out
        return out

    def worst(self):
        """``(seat name, FMSS)`` of the worst seat by the ranking model, or None before data."""
        if self.last is None:
            return None
        key = self.stream.worst_model()
        i = int(np.argmax(self.last["fmss"][key]))
        return self.cabin.seats[i].name, float(self.last["fmss"][key][i])
