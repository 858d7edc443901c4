"""ISO 2631-1:1997 motion sickness dose value and vomiting incidence (paper Eq. 1/2, SPEC §6).

Frequency weighting W_f (ISO 2631-1:1997, Annex A; filter realisation as in ISO 8041-1):
the product of

* band limiting: 2nd-order Butterworth high pass f1 = 0.08 Hz and low pass f2 = 0.63 Hz;
* acceleration-velocity transition: f3 = inf, f4 = 0.25 Hz, Q4 = 0.86;
* upward step: f5 = 0.0625 Hz, Q5 = 0.80, f6 = 0.10 Hz, Q6 = 0.80.

``MSDV_z = sqrt(integral a_zw^2 dt)`` (m/s^1.5) and ``VI = MSDV_z / 3`` (% of unadapted adults
who vomit).  The filter is discretised with the bilinear transform pre-warped at f4 and run as
second-order sections, which is accurate for sample rates from a few Hz up (the standard's
band is 0.1-0.5 Hz).
"""
from dataclasses import dataclass

import numpy as np

from kinetosis_ros.errors import InputError
from kinetosis_ros.models import filters


@dataclass(frozen=True)
class WfWeighting:
    """ISO 2631-1 W_f filter constants (Annex A, Table A.1 / SPEC §6), Hz."""

    f1_hz: float = 0.08
    f2_hz: float = 0.63
    f4_hz: float = 0.25
    Q4: float = 0.86
    f5_hz: float = 0.0625
    Q5: float = 0.80
    f6_hz: float = 0.10
    Q6: float = 0.80

    def zpk(self):
        """Continuous zeros, poles (rad/s) and gain of W_f."""
        w = {name: 2 * np.pi * getattr(self, name) for name in ("f1_hz", "f2_hz", "f4_hz", "f5_hz", "f6_hz")}
        q_butter = 1 / np.sqrt(2)
        poles = np.concatenate([
            _quadratic_roots(w["f1_hz"], q_butter),   # high pass (two zeros at s = 0)
            _quadratic_roots(w["f2_hz"], q_butter),   # low pass
            _quadratic_roots(w["f4_hz"], self.Q4),    # a-v transition
            _quadratic_roots(w["f6_hz"], self.Q6),    # upward step, denominator
        ])
        zeros = np.concatenate([[0.0, 0.0], _quadratic_roots(w["f5_hz"], self.Q5)])
        gain = w["f2_hz"] ** 2 * w["f4_hz"] ** 2
        return zeros, poles, gain

    def magnitude(self, freq_hz):
        """|W_f(j 2 pi f)| at the frequencies ``freq_hz``."""
        from scipy import signal

        zeros, poles, gain = self.zpk()
        _, h = signal.freqs_zpk(zeros, poles, gain, worN=2 * np.pi * np.atleast_1d(freq_hz))
        return np.abs(h)

    def sos(self, fs_hz):
        """Discrete second-order sections for sample rate ``fs_hz`` (designed once, then read
        from the design cache: :func:`kinetosis_ros.models.filters.design`)."""
        return filters.design("iso2631_wf_sos", WfWeighting._sos_design, self, float(fs_hz))[0]

    def _sos_design(self, fs_hz):
        from scipy import signal

        zeros, poles, gain = self.zpk()
        zd, pd, kd = signal.bilinear_zpk(zeros, poles, gain, fs_hz)
        return (signal.zpk2sos(zd, pd, kd),)


def _quadratic_roots(omega, Q):
    """Roots of s^2 + (omega/Q) s + omega^2."""
    return np.roots([1.0, omega / Q, omega**2])


ISO2631_WF_TABLE = {
    # ISO 2631-1:1997 tabulated W_f weighting factors (x1000 in the standard), one-third octaves.
    0.02: 0.0242, 0.025: 0.0377, 0.0315: 0.0597, 0.04: 0.0971, 0.05: 0.157, 0.063: 0.267,
    0.08: 0.461, 0.1: 0.695, 0.125: 0.895, 0.16: 1.006, 0.2: 0.992, 0.25: 0.854, 0.315: 0.619,
    0.4: 0.384, 0.5: 0.224, 0.63: 0.116, 0.8: 0.053, 1.0: 0.0235,
}


def weighted_acceleration(a_z, fs_hz, weighting=None, zi=None):
    """W_f-weighted vertical acceleration (m/s^2) along the last axis.

    Returns ``(a_zw, zf)``; pass ``zf`` back as ``zi`` to continue a stream.
    """
    weighting = weighting or WfWeighting()
    sos = weighting.sos(fs_hz)
    a = np.asarray(a_z, dtype=float)
    if zi is None:
        zi = np.zeros((sos.shape[0],) + a.shape[:-1] + (2,))
    return filters.sosfilt(sos, a, zi)


@dataclass
class MsdvResult:
    msdv_z: float
    """Motion sickness dose value, m/s^1.5 (W_f-weighted)."""
    vi_pct: float
    """Vomiting incidence, % (Eq. 2)."""
    duration_s: float


def msdv_z(a_z, dt_s, weighting=None):
    """MSDV_z (m/s^1.5) of a uniformly sampled vertical acceleration (m/s^2, gravity removed)."""
    a = np.asarray(a_z, dtype=float)
    if a.ndim != 1:
        raise InputError(f"vertical acceleration must be one-dimensional, got shape {a.shape}")
    if a.size < 2:
        raise InputError("at least two samples are needed for an MSDV")
    if not np.all(np.isfinite(a)):
        raise InputError(f"vertical acceleration has {int((~np.isfinite(a)).sum())} non-finite sample(s)")
    a_w, _ = weighted_acceleration(a, 1.0 / dt_s, weighting)
    dose = float(np.sqrt(np.sum(a_w**2) * dt_s))
    return MsdvResult(msdv_z=dose, vi_pct=vomiting_incidence_pct(dose), duration_s=(a.size - 1) * dt_s)


def vomiting_incidence_pct(msdv):
    """VI = MSDV_z / 3, % (ISO 2631-1 Annex D; paper Eq. 2)."""
    return msdv / 3.0


class MsdvAccumulator:
    """Streaming MSDV_z: feed chunks of uniformly sampled a_z (..., T), read the dose at any
    time; leading axes are a batch (e.g. the seats of a cabin), each with its own dose."""

    def __init__(self, dt_s, weighting=None):
        self.dt_s = float(dt_s)
        self.weighting = weighting or WfWeighting()
        self._sos = self.weighting.sos(1.0 / self.dt_s)
        self._zi = None
        self._sum_sq = 0.0
        self._n = 0

    def update(self, a_z_chunk):
        a = np.asarray(a_z_chunk, dtype=float)
        if not np.all(np.isfinite(a)):
            raise InputError("vertical acceleration chunk has non-finite samples")
        if self._zi is None:
            self._zi = np.zeros((self._sos.shape[0],) + a.shape[:-1] + (2,))
        a_w, self._zi = filters.sosfilt(self._sos, a, self._zi)
        self._sum_sq = self._sum_sq + np.sum(a_w**2, axis=-1)
        self._n += a.shape[-1]
        return self

    def result(self):
        """MsdvResult; ``msdv_z`` and ``vi_pct`` are floats, or arrays for a batch."""
        dose = np.sqrt(np.asarray(self._sum_sq, dtype=float) * self.dt_s)
        dose = float(dose) if dose.ndim == 0 else dose
        return MsdvResult(dose, vomiting_incidence_pct(dose), max(self._n - 1, 0) * self.dt_s)
