"""From conflict to sickness score: Hill function and second-order lag (paper Fig. 1/2).

``h = (|dv|/b)^n / (1 + (|dv|/b)^n)`` normalises the conflict to 0..1, and
``score = P h / (tau_I s + 1)^2`` lets the sickness build up and decay over minutes.  P = 20
gives the Fast Motion Sickness Scale (FMSS, 0-20) of the 6-DOF model, P = 80 the MSI % of the
1-D Bos & Bles model; both models use this module.

The lag is discretised exactly for inputs that are linear between samples (first-order hold),
so the result does not depend on the sample rate beyond the input's own interpolation error.
"""
import math
from dataclasses import dataclass

import numpy as np

from kinetosis_ros.models import filters
from kinetosis_ros.models.frames import norm3
from kinetosis_ros.models.jit import njit, numba_wanted
from kinetosis_ros.models.parameters import SeverityParams


def hill(conflict_norm, b, n):
    """Hill normalisation of a conflict norm (m/s^2) to 0..1."""
    ratio = (np.asarray(conflict_norm, dtype=float) / b) ** n
    return ratio / (1.0 + ratio)


def lag_filter(tau_I_s, dt_s):
    """Discrete (b, a) of ``1/(tau_I s + 1)^2`` with first-order hold on the input (designed
    once, then read from the design cache: :func:`kinetosis_ros.models.filters.design`)."""
    return filters.design("severity_lag", _lag_design, float(tau_I_s), float(dt_s))


def _lag_design(tau_I_s, dt_s):
    from scipy import signal

    num, den = [1.0], np.polymul([tau_I_s, 1.0], [tau_I_s, 1.0])
    b, a, _ = signal.cont2discrete((num, den), dt_s, method="foh")
    return np.ravel(b), np.ravel(a)


@dataclass
class LagState:
    """Direct-form-II-transposed state of the lag filter, shape (..., 2)."""

    zi: np.ndarray


def severity_score(conflict_head, dt_s, params=None, state=None):
    """Sickness score (P * lagged Hill) for conflict vectors (..., T, 3), m/s^2.

    Returns ``(score (..., T), LagState)``; see :func:`severity_from_norm`.
    """
    params = params or SeverityParams()
    conflict = np.asarray(conflict_head, dtype=float)
    b, a = lag_filter(float(params.tau_I_s), float(dt_s))
    if not numba_wanted() or conflict.ndim < 2 or len(b) != 3 or len(a) != 3 or a[0] == 0:
        return severity_from_norm(norm3(conflict), dt_s, params, state)
    lead, T = conflict.shape[:-2], conflict.shape[-2]
    zi = np.zeros(lead + (2,)) if state is None else state.zi
    zi = np.array(np.broadcast_to(zi, lead + (2,)), dtype=float).reshape(-1, 2)
    score = np.empty((zi.shape[0], T))
    _severity_kernel(conflict.reshape((-1, T, 3)), float(params.b_mps2), float(params.n),
                     float(params.P), b / a[0], a / a[0], zi, score)
    return score.reshape(lead + (T,)), LagState(zi.reshape(lead + (2,)))


@njit(cache=True, signature="void(f8[:, :, :], f8, f8, f8, f8[::1], f8[::1], f8[:, ::1], "
                            "f8[:, ::1])", readonly=(0,))
def _severity_kernel(conflict, b_hill, n_hill, P, b, a, zi, score):
    """:func:`severity_from_norm` of :func:`~kinetosis_ros.models.frames.norm3` in one pass
    over (N, T, 3) conflicts, in the numpy path's order of operations (the norm as norm3,
    ``P * (ratio / (1 + ratio))`` as :func:`hill`, the lag as ``filters._lfilter_kernel`` at
    order 2 with ``a[0] = 1``): the same bits without five temporary arrays.  ``zi`` (N, 2)
    is updated in place."""
    for j in range(conflict.shape[0]):
        z0, z1 = zi[j, 0], zi[j, 1]
        for k in range(conflict.shape[1]):
            x, y, z = conflict[j, k, 0], conflict[j, k, 1], conflict[j, k, 2]
            q = math.sqrt(x * x + y * y + z * z) / b_hill
            ratio = q * q if n_hill == 2.0 else q ** n_hill   # numpy squares for ** 2.0
            drive = P * (ratio / (1.0 + ratio))
            out = z0 + b[0] * drive
            z0 = z1 + drive * b[1] - out * a[1]
            z1 = drive * b[2] - out * a[2]
            score[j, k] = out
        zi[j, 0], zi[j, 1] = z0, z1


def severity_from_norm(conflict_norm, dt_s, params=None, state=None):
    """Sickness score (P * lagged Hill) for a conflict-norm time series.

    Parameters
    ----------
    conflict_norm : array (..., T)
        |dv| (m/s^2) at uniformly spaced samples.
    dt_s : float
        Sample interval, s.
    params : SeverityParams, optional
    state : LagState, optional
        From a previous call, to continue a stream; None starts at rest (score 0).

    Returns
    -------
    score : ndarray (..., T)
    state : LagState
    """
    params = params or SeverityParams()
    drive = params.P * hill(conflict_norm, params.b_mps2, params.n)
    b, a = lag_filter(float(params.tau_I_s), float(dt_s))
    if state is None:
        # At rest before the first sample: zero state (the hold ramps from 0 to the first drive).
        zi = np.zeros(drive.shape[:-1] + (len(a) - 1,))
    else:
        zi = state.zi
    score, zf = filters.lfilter(b, a, drive, zi)
    return score, LagState(zf)
