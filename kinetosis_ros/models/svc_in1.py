"""The published 6-DOF SVC model "IN1" (Inoue, Liu & Wada 2023; Wada & Bos 2025), MSI in %.

All vectors in the head frame E (= base_link FLU: x forward, y left, z up).  Inputs: the
angular velocity ``omega`` (rad/s) and the specific force ``f`` as an accelerometer reads it
(m/s^2, ``(0, 0, +9.81)`` at rest upright).  Per 3-vector state:

===========  =====================================================================
``v``        sensed vertical:  v' = (f - v)/tau - omega_s x v
``v_hat``    internal vertical: v_hat' = (f_hat - v_hat)/tau - omega_hat_s x v_hat
``xi1, xi2`` semicircular canals, omega_s = tau_d tau_a s^2/((tau_d s+1)(tau_a s+1)) omega
             (:mod:`~kinetosis_ros.models.canals`, shared with the paper's model)
``z``        internal canal model: omega_hat_s = omega_hat - z = (K_omega omega +
             K_omegac omega_s - x_hat)/(1 + K_omegac) with x_hat = -z, z' = (omega_hat - z)/tau_d
``x_vc``     integrated vertical conflict: x_vc' = v - v_hat
``g``        gravity estimate from the rates: g' = -omega x g, |g| held at 9.81 m/s^2
===========  =====================================================================

with ``a = f - g`` and the internal acceleration
``f_hat = (K_a a + K_vc x_vc + K_ac ((f - v) + v_hat)) / (1 + K_ac)``.  The conflict is
``dv = v - v_hat``; ``MSI = P h / (tau_I s + 1)^2``, ``h = (|dv|/b)^2 / (1 + (|dv|/b)^2)``
(:mod:`~kinetosis_ros.models.severity`, shared with the paper's model, ``P = 85 %``).

How IN1 differs from the paper's model (:mod:`~kinetosis_ros.models.svc_nonlinear`): the internal
vertical turns with the internal *canal* rate ``omega_hat_s`` (not ``omega_hat``), the sensed
acceleration ``(f - v)`` is fed back proportionally (not integrated), one ``tau`` for all axes,
``K_omega = 0.1`` (not 0.8), the otolith input is the specific force itself (not ``a + g`` of
the paper's Fig. 2), and the gravity direction is a model state tracked from the rates.

Initial state: adapted to the first sample (:func:`equilibrium_state`), the exact fixed point of
the equations for a constant input without rotation -- what the reference reaches by running
30 min of the first sample.  The reference adapts with ``omega = 0``; here the canals adapt to
the first rate, which is the same when the first sample does not rotate.

Integration: classical Runge-Kutta 4 between samples with the inputs linear between samples
(first-order hold) and ``ceil(dt / max_step_s)`` sub-steps (default); or, to reproduce the
reference bit for bit in method, ``integrator="euler"``: forward Euler with the input held at
the start of each step, as ``sixdofSVC_IN1_public.m``.  ``|g|`` is renormalised after every
step, as in the reference.  The per-step kernel is compiled with numba when installed
(``KINETOSIS_NO_NUMBA=1`` forces the numpy path, vectorised over the batch, tested equal).

References
----------
Inoue S., Liu H., Wada T. (2023). SAE Technical Paper 2023-01-0176.
Wada T., Bos J.E. (2025). Biological Cybernetics 119, 22.
MATLAB reference: GitHub wachan459/6DoF-SVC_model-IN1_Vestibular (MIT licence); this module
is written from the equations above, not translated from it.
"""
import math
from dataclasses import dataclass

import numpy as np

from kinetosis_ros.errors import InputError
from kinetosis_ros.models.canals import adapted_canal_states, canal_rate, internal_canal_rate
from kinetosis_ros.models.frames import HeadInputs, specific_force_head
from kinetosis_ros.models.parameters import IN1Params
from kinetosis_ros.models.severity import LagState, severity_score
from kinetosis_ros.models.jit import (njit as _njit, numba_installed, numba_wanted,
                                      prange as _prange, run_streams)
from kinetosis_ros.models.svc_nonlinear import check_dt

N_STATES = 21
STATE_SLICES = {
    "v": slice(0, 3),
    "v_hat": slice(3, 6),
    "xi1": slice(6, 9),
    "xi2": slice(9, 12),
    "z": slice(12, 15),
    "x_vc": slice(15, 18),
    "g": slice(18, 21),
}
"""Layout of the 21 states (each a 3-vector in E); the canal states as in the paper's model."""

N_INPUTS = 6
"""Kernel input layout per sample: ``[f_head (3), omega_head (3)]``."""

INTEGRATORS = {"rk4": 0, "euler": 1}
"""Integration methods: RK4 with first-order hold (default), forward Euler with zero-order hold
(the MATLAB reference's method)."""

DEFAULT_MAX_STEP_S = {"rk4": 0.05, "euler": 0.01}
"""Largest sub-step, s: RK4 as for the paper's model; Euler at the reference's 0.01 s."""


# --------------------------------------------------------------------------------------------
# Pure numpy right-hand side: batch (B, 21) states, (B, 3) inputs.  Reads like the equations.
# --------------------------------------------------------------------------------------------

def rhs_numpy(x, f, omega, params):
    """State derivative ``dx/dt`` (B, 21) of IN1 for specific force ``f`` and rate ``omega``."""
    p = params
    S = STATE_SLICES
    v, v_hat, xi1, xi2, z = x[:, S["v"]], x[:, S["v_hat"]], x[:, S["xi1"]], x[:, S["xi2"]], x[:, S["z"]]
    x_vc, g = x[:, S["x_vc"]], x[:, S["g"]]

    omega_s = canal_rate(omega, xi1, xi2, p.tau_d_s, p.tau_a_s)
    omega_hat = internal_canal_rate(omega, omega_s, z, p.K_omega, p.K_omegac)
    omega_hat_s = omega_hat - z
    a = f - g
    f_hat = (p.K_a * a + p.K_vc * x_vc + p.K_ac * ((f - v) + v_hat)) / (1.0 + p.K_ac)

    dx = np.empty_like(x)
    dx[:, S["v"]] = (f - v) / p.tau_s - np.cross(omega_s, v)
    dx[:, S["v_hat"]] = (f_hat - v_hat) / p.tau_s - np.cross(omega_hat_s, v_hat)
    dx[:, S["xi1"]] = xi2
    dx[:, S["xi2"]] = omega_s
    dx[:, S["z"]] = (omega_hat - z) / p.tau_d_s
    dx[:, S["x_vc"]] = v - v_hat
    dx[:, S["g"]] = -np.cross(omega, g)
    return dx


def equilibrium_state(f, omega, params):
    """States (..., 21) adapted to a constant specific force ``f`` and rate ``omega`` (..., 3).

    ``v = v_hat = f``, ``g = |g| f/|f|``, ``x_vc = (f - K_a a)/K_vc`` so that ``f_hat = f``, canals
    adapted to ``omega``.  A fixed point of :func:`rhs_numpy` whenever ``omega x f = 0``.
    """
    f, omega = np.asarray(f, dtype=float), np.asarray(omega, dtype=float)
    norm = np.linalg.norm(f, axis=-1, keepdims=True)
    if np.any(~(norm > 1e-6)):
        raise InputError("IN1 starts adapted to the first specific-force sample, which has zero "
                         "magnitude (free fall?) or is not finite: no vertical to adapt to")
    g = params.g_mps2 * f / norm
    x = np.zeros(np.broadcast_shapes(f.shape, omega.shape)[:-1] + (N_STATES,))
    S = STATE_SLICES
    x[..., S["v"]] = f
    x[..., S["v_hat"]] = f
    xi1, xi2, z = adapted_canal_states(omega, params.tau_d_s, params.tau_a_s, params.K_omega)
    x[..., S["xi1"]], x[..., S["xi2"]], x[..., S["z"]] = xi1, xi2, z
    x[..., S["x_vc"]] = (f - params.K_a * (f - g)) / params.K_vc
    x[..., S["g"]] = g
    return x


def _integrate_numpy(u, dt, n_sub, x, params, method):
    """Integrate over samples u (B, T, 6) = [f, omega]; returns conflict (B, T, 3), x (B, 21)."""
    conflict = np.empty(u.shape[:2] + (3,))
    x = np.array(x, dtype=float)
    with np.errstate(all="ignore"):   # a diverging run is reported by the caller, not warned
        return _integrate_numpy_steps(u, dt, n_sub, x, params, method, conflict)


def _integrate_numpy_steps(u, dt, n_sub, x, params, method, conflict):
    T = u.shape[1]
    h = dt / n_sub
    S = STATE_SLICES

    def rhs(state, inputs):
        return rhs_numpy(state, inputs[:, 0:3], inputs[:, 3:6], params)

    for k in range(T):
        if k > 0:
            u0, u1 = u[:, k - 1], u[:, k]
            for j in range(n_sub):
                if method == INTEGRATORS["euler"]:
                    x = x + h * rhs(x, u0)
                else:
                    ua = u0 + (u1 - u0) * (j / n_sub)
                    um = u0 + (u1 - u0) * ((j + 0.5) / n_sub)
                    ub = u0 + (u1 - u0) * ((j + 1.0) / n_sub)
                    k1 = rhs(x, ua)
                    k2 = rhs(x + 0.5 * h * k1, um)
                    k3 = rhs(x + 0.5 * h * k2, um)
                    k4 = rhs(x + h * k3, ub)
                    x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
                x = _renormalise_gravity(x, params.g_mps2)
        conflict[:, k] = x[:, S["v"]] - x[:, S["v_hat"]]
    return conflict, x


def _renormalise_gravity(x, g_mps2):
    S = STATE_SLICES["g"]
    x[:, S] *= g_mps2 / np.linalg.norm(x[:, S], axis=-1, keepdims=True)
    return x


# --------------------------------------------------------------------------------------------
# Compiled kernel: the same equations, scalar form, one stream at a time.
# --------------------------------------------------------------------------------------------

@_njit(cache=True)
def _kernel_constants(p):
    """Per-call constants of :func:`_rhs_kernel` from :meth:`IN1Params.as_kernel_array`:
    every division done once."""
    K_a, K_w, K_wc, K_vc, K_ac, td, ta, tau = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
    q = np.empty(10)
    q[0] = K_a / (1.0 + K_ac)
    q[1] = K_vc / (1.0 + K_ac)
    q[2] = K_ac / (1.0 + K_ac)
    q[3] = 1.0 / tau
    q[4] = (td + ta) / (td * ta)          # canal c1
    q[5] = 1.0 / (td * ta)                # canal c0
    q[6] = K_w / (1.0 + K_wc)
    q[7] = K_wc / (1.0 + K_wc)
    q[8] = 1.0 / td
    q[9] = p[8]                           # |g|
    return q


@_njit(cache=True, inline="always")
def _rhs_kernel(x, u, q, dx):
    """:func:`rhs_numpy` for one state x (21,), inputs u (6,) = [f, omega] -> dx (21,)."""
    ka, kvc, kac, inv_tau = q[0], q[1], q[2], q[3]
    c1, c0, kw, kwc, inv_td = q[4], q[5], q[6], q[7], q[8]
    w0, w1, w2 = u[3], u[4], u[5]
    ws0 = w0 - c1 * x[9] - c0 * x[6]
    ws1 = w1 - c1 * x[10] - c0 * x[7]
    ws2 = w2 - c1 * x[11] - c0 * x[8]
    wh0 = kw * w0 + kwc * (ws0 + x[12])
    wh1 = kw * w1 + kwc * (ws1 + x[13])
    wh2 = kw * w2 + kwc * (ws2 + x[14])
    whs0, whs1, whs2 = wh0 - x[12], wh1 - x[13], wh2 - x[14]
    for i in range(3):
        e_v = u[i] - x[i]                                     # f - v
        f_hat = ka * (u[i] - x[18 + i]) + kvc * x[15 + i] + kac * (e_v + x[3 + i])
        dx[i] = e_v * inv_tau
        dx[3 + i] = (f_hat - x[3 + i]) * inv_tau
        dx[6 + i] = x[9 + i]
        dx[15 + i] = x[i] - x[3 + i]
    v0, v1, v2 = x[0], x[1], x[2]
    h0, h1, h2 = x[3], x[4], x[5]
    g0, g1, g2 = x[18], x[19], x[20]
    dx[0] -= ws1 * v2 - ws2 * v1
    dx[1] -= ws2 * v0 - ws0 * v2
    dx[2] -= ws0 * v1 - ws1 * v0
    dx[3] -= whs1 * h2 - whs2 * h1
    dx[4] -= whs2 * h0 - whs0 * h2
    dx[5] -= whs0 * h1 - whs1 * h0
    dx[9], dx[10], dx[11] = ws0, ws1, ws2
    dx[12] = (wh0 - x[12]) * inv_td
    dx[13] = (wh1 - x[13]) * inv_td
    dx[14] = (wh2 - x[14]) * inv_td
    dx[18] = -(w1 * g2 - w2 * g1)
    dx[19] = -(w2 * g0 - w0 * g2)
    dx[20] = -(w0 * g1 - w1 * g0)


@_njit(cache=True, inline="always")
def _renormalise_gravity_kernel(x, g_mps2):
    norm = math.sqrt(x[18] * x[18] + x[19] * x[19] + x[20] * x[20])
    if not norm > 0.0:    # diverged (inf/NaN): leave it for the caller's finiteness check
        return
    scale = g_mps2 / norm
    x[18] *= scale
    x[19] *= scale
    x[20] *= scale


@_njit(cache=True)
def _integrate_one_kernel(u, dt, n_sub, x, p, method, conflict):
    """Integrate one stream over the samples u (T, 6); x (21,) in place; conflict (T, 3)."""
    q = _kernel_constants(p)
    T = u.shape[0]
    n = x.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    tmp = np.empty(n)
    ua = np.empty(6)
    um = np.empty(6)
    ub = np.empty(6)
    h = dt / n_sub
    inv_n = 1.0 / n_sub
    for k in range(T):
        if k > 0:
            for j in range(n_sub):
                if method == 1:   # forward Euler, input held at the step start (the reference)
                    for m in range(6):
                        ua[m] = u[k - 1, m]
                    _rhs_kernel(x, ua, q, k1)
                    for m in range(n):
                        x[m] += h * k1[m]
                else:             # RK4, input linear between samples
                    for m in range(6):
                        du = u[k, m] - u[k - 1, m]
                        ua[m] = u[k - 1, m] + du * (j * inv_n)
                        um[m] = u[k - 1, m] + du * ((j + 0.5) * inv_n)
                        ub[m] = u[k - 1, m] + du * ((j + 1.0) * inv_n)
                    _rhs_kernel(x, ua, q, k1)
                    for m in range(n):
                        tmp[m] = x[m] + 0.5 * h * k1[m]
                    _rhs_kernel(tmp, um, q, k2)
                    for m in range(n):
                        tmp[m] = x[m] + 0.5 * h * k2[m]
                    _rhs_kernel(tmp, um, q, k3)
                    for m in range(n):
                        tmp[m] = x[m] + h * k3[m]
                    _rhs_kernel(tmp, ub, q, k4)
                    for m in range(n):
                        x[m] += (h / 6.0) * (k1[m] + 2.0 * k2[m] + 2.0 * k3[m] + k4[m])
                _renormalise_gravity_kernel(x, q[9])
        for i in range(3):
            conflict[k, i] = x[i] - x[3 + i]


@_njit(cache=True, signature="void(f8[:, :, ::1], f8, i8, f8[:, ::1], f8[::1], i8, f8[:, :, ::1])")
def _serial_kernel(u, dt, n_sub, x, p, method, conflict):
    for b in range(u.shape[0]):
        _integrate_one_kernel(u[b], dt, n_sub, x[b], p, method, conflict[b])


@_njit(cache=True, parallel=True)
def _parallel_kernel(u, dt, n_sub, x, p, method, conflict):
    for b in _prange(u.shape[0]):
        _integrate_one_kernel(u[b], dt, n_sub, x[b], p, method, conflict[b])


PARALLEL_MIN_WORK = 20000
"""Batch size x samples above which the streams run on all cores (as the paper's model)."""


def _integrate_numba(u, dt, n_sub, x, params, method):
    if not numba_installed():
        raise ImportError("numba is not installed")
    conflict = np.empty(u.shape[:2] + (3,))
    x = np.ascontiguousarray(x, dtype=np.float64).copy()
    u = np.ascontiguousarray(u, dtype=np.float64)
    p, dt, n_sub, method = params.as_kernel_array(), float(dt), int(n_sub), int(method)
    run_streams(_serial_kernel, _parallel_kernel,
                lambda kernel, lo, hi: kernel(u[lo:hi], dt, n_sub, x[lo:hi], p, method,
                                              conflict[lo:hi]),
                u.shape[0], u.shape[0] > 1 and u.shape[0] * u.shape[1] > PARALLEL_MIN_WORK)
    return conflict, x


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------

@dataclass
class IN1State:
    """Everything needed to continue a stream: model states (..., 21), the last input sample
    (..., 6) = [f, omega] for the hold, and the MSI lag state; batch axes in front."""

    x: np.ndarray
    last_input: np.ndarray
    lag: LagState


@dataclass
class IN1Result:
    """Model outputs at the input samples: ``conflict_head`` (..., T, 3) m/s^2 in E,
    ``msi_pct`` (..., T) motion sickness incidence in %, and ``state`` for the next chunk."""

    conflict_head: np.ndarray
    msi_pct: np.ndarray
    state: IN1State

    @property
    def score(self):
        """The model's sickness score: MSI, %."""
        return self.msi_pct


class IN1SVC:
    """The IN1 6-DOF SVC model with MSI (%) output.

    Parameters
    ----------
    params : IN1Params, optional
        Defaults to the published IN1 set (SAE 2023).
    integrator : {"rk4", "euler"}
        RK4 with first-order hold (default) or the reference's forward Euler.
    max_step_s : float, optional
        Largest sub-step, s (default :data:`DEFAULT_MAX_STEP_S` of the integrator).
    use_numba : bool, optional
        Force the compiled kernel on/off (default: on when numba is installed).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(0.0, 600.0, 0.01)
    >>> f = np.zeros((t.size, 3)); f[:, 2] = 9.81 + np.sin(2 * np.pi * 0.2 * t)
    >>> result = IN1SVC().simulate_specific_force(f, np.zeros_like(f), dt=0.01)
    >>> round(float(result.msi_pct[-1]), 2)  # doctest: +SKIP
    """

    name = "in1"
    score_name = "msi_pct"
    score_label = "MSI (%)"

    def __init__(self, params=None, integrator="rk4", max_step_s=None, use_numba=None):
        self.params = params or IN1Params()
        if integrator not in INTEGRATORS:
            raise InputError(f"unknown integrator {integrator!r}; choose from {sorted(INTEGRATORS)}")
        self.integrator = integrator
        self.max_step_s = float(DEFAULT_MAX_STEP_S[integrator] if max_step_s is None else max_step_s)
        self.use_numba = numba_wanted() if use_numba is None else bool(use_numba)

    def initial_state(self, f_head, omega_head):
        """State adapted to the first sample of ``f_head``, ``omega_head`` (..., T>=1, 3)."""
        u0 = _stack(f_head, omega_head)[..., 0, :]
        x0 = equilibrium_state(u0[..., 0:3], u0[..., 3:6], self.params)
        return IN1State(x=x0, last_input=u0, lag=LagState(np.zeros(u0.shape[:-1] + (2,))))

    def simulate(self, inputs, dt, state=None):
        """Run over :class:`HeadInputs` (the accelerometer reading is ``a_head + (0, 0, g)``,
        SPEC §1; IN1 tracks gravity itself and does not read ``gravity_head``)."""
        if not isinstance(inputs, HeadInputs):
            raise InputError(f"inputs must be HeadInputs, got {type(inputs).__name__}")
        inputs.check_finite()
        return self.simulate_specific_force(
            specific_force_head(inputs.a_head, self.params.g_mps2), inputs.omega_head, dt, state)

    def simulate_specific_force(self, f_head, omega_head, dt, state=None):
        """Run the model over samples taken every ``dt`` seconds.

        Parameters
        ----------
        f_head : array (..., T, 3)
            Specific force in E (accelerometer reading, +9.81 m/s^2 on z at rest), m/s^2.
        omega_head : array (..., T, 3)
            Angular velocity in E, rad/s.
        dt : float
            Sample interval, s (uniform).
        state : IN1State, optional
            Continue a stream; None starts adapted to the first sample, at MSI 0.

        Returns
        -------
        IN1Result
        """
        dt = check_dt(dt)
        u = _stack(f_head, omega_head)
        if not np.all(np.isfinite(u)):
            raise InputError(f"IN1 inputs: {int((~np.isfinite(u)).any(-1).sum())} non-finite sample(s)")
        batch = u.shape[:-2]
        first_call = state is None
        if first_call:
            state = self.initial_state(f_head, omega_head)
        elif state.x.shape[:-1] != batch:
            raise InputError(f"state batch shape {state.x.shape[:-1]} does not match inputs {batch}")
        # Continuing a stream: prepend the last sample so the hold bridges the chunks.
        u_run = u if first_call else np.concatenate([state.last_input[..., None, :], u], axis=-2)
        n_sub = max(1, math.ceil(dt / self.max_step_s - 1e-9))
        flat_u = u_run.reshape((-1,) + u_run.shape[-2:])
        flat_x = state.x.reshape(-1, N_STATES)
        integrate = _integrate_numba if self.use_numba else _integrate_numpy
        conflict, x_end = integrate(flat_u, dt, n_sub, flat_x, self.params,
                                    INTEGRATORS[self.integrator])
        if not first_call:
            conflict = conflict[:, 1:]
        if not np.all(np.isfinite(conflict)):
            raise InputError(
                f"IN1 diverged (non-finite conflict): inputs far outside any physical motion "
                f"(max |f| {np.abs(u[..., 0:3]).max():.3g} m/s^2, max |omega| "
                f"{np.abs(u[..., 3:6]).max():.3g} rad/s)")
        conflict = conflict.reshape(batch + conflict.shape[-2:])
        msi, lag = severity_score(conflict, dt, self.params.severity, state.lag)
        new_state = IN1State(x=x_end.reshape(batch + (N_STATES,)), last_input=u[..., -1, :], lag=lag)
        return IN1Result(conflict_head=conflict, msi_pct=msi, state=new_state)


def _stack(f_head, omega_head):
    """(..., T, 6) array [f_head, omega_head]: the kernel's input layout."""
    f, w = np.asarray(f_head, dtype=float), np.asarray(omega_head, dtype=float)
    if f.shape != w.shape or f.ndim < 2 or f.shape[-1] != 3:
        raise InputError(f"IN1 inputs must be two arrays (..., T, 3) of one shape, got "
                         f"{f.shape} and {w.shape}")
    return np.concatenate([f, w], axis=-1)
