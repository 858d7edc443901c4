"""Frequency sweeps of the kinetosis models with sinusoidal motion (paper Fig. 3, issue 10).

Fig. 3: a pitch-rate sine ``q = A sin(2 pi f t)`` (A = 0.2 rad/s), pitch angle its integral from
0, no translation, held for 20 min; the FMSS at the end against f, for the linear and the
nonlinear model (and IN1's MSI).  Vertical sweep: an upright vertical oscillation held for 2 h,
the paper's nonlinear model and IN1.  Frequencies run in batches, the exposure in chunks.
"""
from dataclasses import dataclass, replace

import numpy as np

from kinetosis_ros.errors import InputError
from kinetosis_ros.models.frames import (
    HeadInputs, body_from_head, gravity_head_from_euler, omega_head_from_body_rates)
from kinetosis_ros.models.parameters import SVCParams
from kinetosis_ros.models.svc_linear import LinearSVC
from kinetosis_ros.models.svc_nonlinear import NonlinearSVC

KINETOSIS_BAND_HZ = (0.1, 0.5)
"""Frequencies that provoke kinetosis (paper abstract: below 0.5 Hz); Fig. 3 peaks lie here."""


def pitch_rate_sine_inputs(freq_hz, amplitude_rad_s, duration_s, dt_s, g=9.81):
    """HeadInputs (F, T, 3) for pitch-rate sines at the frequencies ``freq_hz`` (F,).

    ``q = A sin(2 pi f t)``, ``theta = A/(2 pi f) (1 - cos(2 pi f t))`` (integral from 0), no
    translation: rotation about the head.  As in the paper's Fig. 3 the translational input is
    ``a = 0`` (the paper's model sees ``f = a + g_E = g_E``); IN1 reads the accelerometer of the
    same motion instead (:func:`accelerometer_of_rotation`).
    """
    t = np.arange(int(round(duration_s / dt_s)) + 1) * dt_s
    return pitch_rate_sine_at(freq_hz, amplitude_rad_s, t, g)


def pitch_rate_sine_at(freq_hz, amplitude_rad_s, t_s, g=9.81):
    """:func:`pitch_rate_sine_inputs` at the sample times ``t_s`` (T,)."""
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))[:, None]
    omega = 2 * np.pi * f
    q = amplitude_rad_s * np.sin(omega * t_s)
    theta = amplitude_rad_s / omega * (1.0 - np.cos(omega * t_s))
    zeros = np.zeros(q.shape + (3,))
    rates = zeros.copy()
    rates[..., 1] = q
    euler = zeros.copy()
    euler[..., 1] = theta
    return HeadInputs(
        a_head=zeros,
        omega_head=omega_head_from_body_rates(rates),
        gravity_head=gravity_head_from_euler(np.zeros_like(theta), theta, g),
        euler_body=euler,
        a_body=zeros.copy(),
    )


def accelerometer_of_rotation(inputs, g=9.81):
    """The same motion as the accelerometer sees a rotation about the head: the specific force
    is ``-g_E``, so the perturbation specific force (SPEC §1) is ``-g_E - (0, 0, g)``."""
    a_head = -np.asarray(inputs.gravity_head) - np.array([0.0, 0.0, g])
    return replace(inputs, a_head=a_head, a_body=body_from_head(a_head))


def vertical_sine_at(freq_hz, amplitude_mps2, t_s, g=9.81):
    """HeadInputs (F, T, 3) of an upright vertical oscillation: the accelerometer reads
    ``(0, 0, g + A sin(2 pi f t))``, no rotation (both models read it the same way)."""
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))[:, None]
    az = amplitude_mps2 * np.sin(2 * np.pi * f * t_s)
    zeros = np.zeros(az.shape + (3,))
    a_head = zeros.copy()
    a_head[..., 2] = az
    gravity = zeros.copy()
    gravity[..., 2] = -g
    return HeadInputs(a_head=a_head, omega_head=zeros, gravity_head=gravity,
                      euler_body=zeros.copy(), a_body=body_from_head(a_head))


@dataclass(frozen=True)
class Motion:
    """A family of motions swept over frequency: ``at(freq_hz (F,), t_s (T,))`` -> HeadInputs
    (F, T, 3) as the paper's models read them, and ``for_in1`` the inputs IN1 reads."""

    at: object
    for_in1: object = None

    def inputs(self, model, freq_hz, t_s):
        inputs = self.at(freq_hz, t_s)
        if model.name == "in1" and self.for_in1 is not None:
            inputs = self.for_in1(inputs)
        return inputs


def pitch_motion(amplitude_rad_s):
    return Motion(lambda f, t: pitch_rate_sine_at(f, amplitude_rad_s, t), accelerometer_of_rotation)


def vertical_motion(amplitude_mps2):
    return Motion(lambda f, t: vertical_sine_at(f, amplitude_mps2, t))


@dataclass
class SweepResult:
    freq_hz: np.ndarray
    fmss_linear: np.ndarray
    fmss_nonlinear: np.ndarray
    peak_hz_linear: float
    peak_hz_nonlinear: float
    msi_in1_pct: np.ndarray = None
    """IN1's MSI (%) at the frequencies, when IN1 was run."""
    peak_hz_in1: float = None


FREQUENCIES_PER_BATCH = 16
"""Frequencies simulated together: enough to keep both cores busy."""
CHUNK_S = 600.0
"""Exposure streamed in chunks of this length (model state carried over): memory stays at
~100 MB however long the exposure."""


def final_scores(models, motion, freq_hz, duration_s, dt_s):
    """Score after ``duration_s`` of ``motion`` at each frequency, per model (dict name -> (F,)):
    FMSS for the paper's models, MSI % for IN1."""
    freq_hz = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    out = {m.name: np.empty(freq_hz.shape) for m in models}
    n = int(round(duration_s / dt_s)) + 1
    chunk = max(2, int(round(CHUNK_S / dt_s)))
    for start in range(0, freq_hz.size, FREQUENCIES_PER_BATCH):
        batch = slice(start, start + FREQUENCIES_PER_BATCH)
        for m in models:
            state = None
            for k in range(0, n, chunk):
                t = np.arange(k, min(n, k + chunk)) * dt_s
                res = m.simulate(motion.inputs(m, freq_hz[batch], t), dt_s, state)
                state = res.state
            out[m.name][batch] = res.score[..., -1]
    return out


def final_fmss(models, freq_hz, amplitude_rad_s, duration_s, dt_s):
    """Final score of each model after a pitch-rate sine (dict name -> (F,) array)."""
    return final_scores(models, pitch_motion(amplitude_rad_s), freq_hz, duration_s, dt_s)


def _refine_peak(model, motion, grid_hz, values, duration, dt, band, tol_hz):
    """Maximise the final score in ``band`` to ``tol_hz``: bracket on the grid, then a fine
    batch over the bracket and a parabola through the best three points."""
    inside = (grid_hz >= band[0]) & (grid_hz <= band[1])
    idx = np.flatnonzero(inside)
    best = idx[np.argmax(values[idx])]
    lo = grid_hz[max(best - 1, idx[0])]
    hi = grid_hz[min(best + 1, idx[-1])]
    if hi <= lo:
        return float(grid_hz[best])
    fine = np.linspace(lo, hi, 41)
    score = final_scores([model], motion, fine, duration, dt)[model.name]
    k = int(np.argmax(score))
    if 0 < k < len(fine) - 1:
        y0, y1, y2 = score[k - 1], score[k], score[k + 1]
        denom = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / denom if denom < 0 else 0.0
        return float(fine[k] + shift * (fine[1] - fine[0]))
    return float(fine[k])


def pitch_sweep(freq_hz=None, amplitude_rad_s=0.2, duration_s=1200.0, dt_s=0.01, params=None,
                band_hz=KINETOSIS_BAND_HZ, tol_hz=0.005, models=("linear", "nonlinear"),
                progress=None):
    """Fig. 3: final FMSS against pitch-rate frequency, linear and nonlinear (and IN1's MSI).

    ``models`` may add ``"in1"`` (or drop the paper's models); the paper's models always run
    with ``params`` (SVCParams), IN1 with its published set.

    Returns
    -------
    SweepResult, with the peaks inside ``band_hz`` refined to better than ``tol_hz``; the
    fields of models not run are NaN (IN1's None).
    """
    params = params or SVCParams()
    if freq_hz is None:
        freq_hz = np.unique(np.concatenate([np.geomspace(0.01, 3.0, 40), np.linspace(0.1, 0.5, 41)]))
    freq_hz = np.asarray(freq_hz, dtype=float)
    run = _make_models(models, params)
    motion = pitch_motion(amplitude_rad_s)
    values = final_scores(list(run.values()), motion, freq_hz, duration_s, dt_s)
    peaks = _refine_peaks(run, motion, freq_hz, values, duration_s, dt_s, band_hz, tol_hz, progress)
    nan = np.full(freq_hz.shape, np.nan)
    return SweepResult(freq_hz, values.get("linear", nan), values.get("nonlinear", nan),
                       peaks.get("linear", np.nan), peaks.get("nonlinear", np.nan),
                       values.get("in1"), peaks.get("in1"))


VERTICAL_BAND_HZ = (0.05, 1.0)
"""Frequency range of the vertical-oscillation sweep (issue 10)."""


@dataclass
class VerticalSweepResult:
    """Final score after a vertical oscillation against frequency: ``scores`` model name ->
    (F,) (FMSS for the paper's models, MSI % for IN1), ``peak_hz`` model name -> Hz."""

    freq_hz: np.ndarray
    scores: dict
    peak_hz: dict
    amplitude_mps2: float
    duration_s: float
    dt_s: float


def vertical_sweep(freq_hz=None, amplitude_mps2=1.0, duration_s=7200.0, dt_s=0.02,
                   models=("nonlinear", "in1"), band_hz=VERTICAL_BAND_HZ, tol_hz=0.005,
                   progress=None):
    """Final score after ``duration_s`` of vertical oscillation at each frequency.

    The classic vertical-motion result (O'Hanlon & McCauley 1974; Bos & Bles 1998) puts the
    most provocative frequency near 0.16-0.2 Hz.
    """
    if freq_hz is None:
        freq_hz = np.geomspace(band_hz[0], band_hz[1], 25)
    freq_hz = np.asarray(freq_hz, dtype=float)
    run = _make_models(models, SVCParams())
    motion = vertical_motion(amplitude_mps2)
    values = final_scores(list(run.values()), motion, freq_hz, duration_s, dt_s)
    peaks = _refine_peaks(run, motion, freq_hz, values, duration_s, dt_s, band_hz, tol_hz, progress)
    return VerticalSweepResult(freq_hz, values, peaks, amplitude_mps2, duration_s, dt_s)


def _refine_peaks(run, motion, freq_hz, values, duration_s, dt_s, band_hz, tol_hz, progress=None):
    """Each model's refined peak; ``progress(1)`` after the grid and after each model (a sweep
    is 1 + len(run) steps)."""
    if progress is not None:
        progress(1)
    peaks = {}
    for name, m in run.items():
        peaks[name] = _refine_peak(m, motion, freq_hz, values[name], duration_s, dt_s, band_hz, tol_hz)
        if progress is not None:
            progress(1)
    return peaks


def _make_models(names, params):
    from kinetosis_ros.models.svc_in1 import IN1SVC

    makers = {"linear": lambda: LinearSVC(params), "nonlinear": lambda: NonlinearSVC(params),
              "in1": IN1SVC}
    bad = [n for n in names if n not in makers]
    if bad or not names:
        raise InputError(f"unknown model(s) {bad}; choose from {sorted(makers)}")
    return {n: makers[n]() for n in names}
