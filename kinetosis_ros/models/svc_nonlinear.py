"""Nonlinear 6-DOF subjective-vertical-conflict (SVC) model (SPEC §2; paper Fig. 2, Eq. 3-6, 13).

All vectors in the head frame E (x forward, y left, z up).  Inputs: perturbation specific force
``a``, angular velocity ``omega`` and the gravity seen in the head ``g`` (from the attitude; or
from Eq. 3 via :func:`kinetosis_ros.models.frames.gravity_head_from_rates`).  Per 3-vector state:

===========  ======================================================================
``v``        sensed vertical:  v' = (f - v)/tau - omega_s x v,   f = a + g   (Eq. 4)
``v_hat``    internal vertical: v_hat' = (f_hat - v_hat)/tau - omega_hat x v_hat
``xi1, xi2`` semicircular canals, omega_s = tau_d tau_a s^2 / ((tau_d s+1)(tau_a s+1)) omega
             in controllable form: xi1' = xi2, xi2' = omega_s             (Eq. 5)
``z``        internal canal model: omega_hat_s = tau_d s/(tau_d s+1) omega_hat = omega_hat - z,
             z' = (omega_hat - z)/tau_d,
             omega_hat = K_omega omega + K_omegac (omega_s - omega_hat_s)  (Eq. 6)
``da_I``     integrated acceleration deviation: da_I' = (f - v) - (f_hat - v_hat)
``dv_I``     integrated vertical conflict: dv_I' = v - v_hat
===========  ======================================================================

with ``f_hat = K_a a + K_ac da_I + K_vc dv_I`` and ``tau = diag(tau_x, tau_y, tau_z)``.  The
conflict is ``dv = v - v_hat``; the FMSS follows from it through
:mod:`kinetosis_ros.models.severity`.

Differences to Wada's public MATLAB reference (wachan459/6DoF-SVC_model-IN1_Vestibular, MIT):
it feeds the acceleration deviation back proportionally and uses one tau for all axes; this
module follows the paper (both deviations integrated, Eq. 8) and SPEC §4 (axis-specific tau).

Integration: classical Runge-Kutta 4 between samples, inputs linear between samples
(first-order hold), with ``ceil(dt / max_step_s)`` sub-steps.  The per-step kernel is compiled
with numba when it is installed (``KINETOSIS_NO_NUMBA=1`` forces the pure-numpy path, which is
vectorised over the batch and tested against the kernel).
"""
import math
from dataclasses import dataclass

import numpy as np

from kinetosis_ros.errors import InputError
from kinetosis_ros.models.canals import adapted_canal_states, canal_rate, internal_canal_rate
from kinetosis_ros.models.frames import HeadInputs
from kinetosis_ros.models.jit import njit, numba_installed, numba_wanted, prange, run_streams
from kinetosis_ros.models.parameters import SVCParams
from kinetosis_ros.models.severity import LagState, severity_score

N_STATES = 21
STATE_SLICES = {
    "v": slice(0, 3),
    "v_hat": slice(3, 6),
    "xi1": slice(6, 9),
    "xi2": slice(9, 12),
    "z": slice(12, 15),
    "da_I": slice(15, 18),
    "dv_I": slice(18, 21),
}
"""Layout of the 21 model states (each a 3-vector in E): the paper's Eq. 13/14 order."""

DEFAULT_MAX_STEP_S = 0.05
"""Largest RK4 sub-step, s.  The fastest model mode is ~1.6 rad/s, so 0.05 s keeps the
integration error far below the input interpolation error at any sample rate."""


# --------------------------------------------------------------------------------------------
# Pure numpy right-hand side: batch (B, 21) states, (B, 3) inputs.  Reads like the equations.
# --------------------------------------------------------------------------------------------

def rhs_numpy(x, a, omega, g, params):
    """State derivative ``dx/dt`` (B, 21) of the nonlinear SVC model (SPEC §2)."""
    p = params
    tau = p.tau_s
    S = STATE_SLICES
    v, v_hat, xi1, xi2, z = x[:, S["v"]], x[:, S["v_hat"]], x[:, S["xi1"]], x[:, S["xi2"]], x[:, S["z"]]
    da_I, dv_I = x[:, S["da_I"]], x[:, S["dv_I"]]
    td, ta = p.tau_d_s, p.tau_a_s

    f = a + g
    omega_s = canal_rate(omega, xi1, xi2, td, ta)
    omega_hat = internal_canal_rate(omega, omega_s, z, p.K_omega, p.K_omegac)
    f_hat = p.K_a * a + p.K_ac * da_I + p.K_vc * dv_I

    dx = np.empty_like(x)
    dx[:, S["v"]] = (f - v) / tau - np.cross(omega_s, v)
    dx[:, S["v_hat"]] = (f_hat - v_hat) / tau - np.cross(omega_hat, v_hat)
    dx[:, S["xi1"]] = xi2
    dx[:, S["xi2"]] = omega_s
    dx[:, S["z"]] = (omega_hat - z) / td
    dx[:, S["da_I"]] = (f - v) - (f_hat - v_hat)
    dx[:, S["dv_I"]] = v - v_hat
    return dx


def equilibrium_state(a, omega, g, params):
    """States (..., 21) adapted to constant inputs (..., 3): v = v_hat = f, no deviation left.

    Exact equilibrium without rotation; with a constant rate the canals are adapted too.
    """
    a, omega, g = (np.asarray(u, dtype=float) for u in (a, omega, g))
    f = a + g
    x = np.zeros(np.broadcast_shapes(a.shape, omega.shape, g.shape)[:-1] + (N_STATES,))
    S = STATE_SLICES
    x[..., S["v"]] = f
    x[..., S["v_hat"]] = f
    xi1, xi2, z = adapted_canal_states(omega, params.tau_d_s, params.tau_a_s, params.K_omega)
    x[..., S["xi1"]], x[..., S["xi2"]], x[..., S["z"]] = xi1, xi2, z
    x[..., S["dv_I"]] = (f - params.K_a * a) / params.K_vc
    return x


def _integrate_numpy(u, dt, n_sub, x, params):
    """RK4 over samples u (B, T, 9) = [a, omega, g] with FOH; returns conflict (B, T, 3), x."""
    B, T, _ = u.shape
    conflict = np.empty((B, T, 3))
    h = dt / n_sub
    S = STATE_SLICES

    def f(state, inputs):
        return rhs_numpy(state, inputs[:, 0:3], inputs[:, 3:6], inputs[:, 6:9], params)

    for k in range(T):
        if k > 0:
            u0, u1 = u[:, k - 1], u[:, k]
            for j in range(n_sub):
                ua = u0 + (u1 - u0) * (j / n_sub)
                um = u0 + (u1 - u0) * ((j + 0.5) / n_sub)
                ub = u0 + (u1 - u0) * ((j + 1.0) / n_sub)
                k1 = f(x, ua)
                k2 = f(x + 0.5 * h * k1, um)
                k3 = f(x + 0.5 * h * k2, um)
                k4 = f(x + h * k3, ub)
                x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        conflict[:, k] = x[:, S["v"]] - x[:, S["v_hat"]]
    return conflict, x


# --------------------------------------------------------------------------------------------
# Compiled kernel: the same equations, scalar form, one batch member at a time.
# --------------------------------------------------------------------------------------------

# Module-level functions so that numba's on-disk cache (cache=True) finds them again in the
# next process: compiled once per machine, loaded from the cache afterwards.


@njit(cache=True)
def _kernel_constants(p):
    """Per-call constants of :func:`_rhs_kernel` from the parameter array p: every division of
    the right-hand side done once (a division costs ~4-10 multiplications on the hot path)."""
    K_a, K_w, K_ac, K_vc, K_wc = p[0], p[1], p[2], p[3], p[4]
    td, ta = p[8], p[9]
    q = np.empty(11)
    q[0], q[1], q[2] = K_a, K_ac, K_vc
    q[3], q[4], q[5] = 1.0 / p[5], 1.0 / p[6], 1.0 / p[7]   # 1 / tau_x,y,z
    q[6] = (td + ta) / (td * ta)                              # canal c1
    q[7] = 1.0 / (td * ta)                                    # canal c0
    q[8] = K_w / (1.0 + K_wc)
    q[9] = K_wc / (1.0 + K_wc)
    q[10] = 1.0 / td
    return q


@njit(cache=True, inline="always")
def _rhs_kernel(x, u, q, dx):
    """:func:`rhs_numpy` for one state x (21,), inputs u (9,) = [a, omega, g], constants q
    (:func:`_kernel_constants`); -> dx."""
    K_a, K_ac, K_vc = q[0], q[1], q[2]
    c1, c0, kw, kwc, inv_td = q[6], q[7], q[8], q[9], q[10]
    ws0 = u[3] - c1 * x[9] - c0 * x[6]
    ws1 = u[4] - c1 * x[10] - c0 * x[7]
    ws2 = u[5] - c1 * x[11] - c0 * x[8]
    wh0 = kw * u[3] + kwc * (ws0 + x[12])
    wh1 = kw * u[4] + kwc * (ws1 + x[13])
    wh2 = kw * u[5] + kwc * (ws2 + x[14])
    v0, v1, v2 = x[0], x[1], x[2]
    h0, h1, h2 = x[3], x[4], x[5]
    for i in range(3):
        e_v = u[i] + u[6 + i] - x[i]                                    # f - v
        e_h = K_a * u[i] + K_ac * x[15 + i] + K_vc * x[18 + i] - x[3 + i]  # f_hat - v_hat
        dx[i] = e_v * q[3 + i]
        dx[3 + i] = e_h * q[3 + i]
        dx[15 + i] = e_v - e_h
        dx[18 + i] = x[i] - x[3 + i]
        dx[6 + i] = x[9 + i]
    # - omega_s x v  and  - omega_hat x v_hat
    dx[0] -= ws1 * v2 - ws2 * v1
    dx[1] -= ws2 * v0 - ws0 * v2
    dx[2] -= ws0 * v1 - ws1 * v0
    dx[3] -= wh1 * h2 - wh2 * h1
    dx[4] -= wh2 * h0 - wh0 * h2
    dx[5] -= wh0 * h1 - wh1 * h0
    dx[9], dx[10], dx[11] = ws0, ws1, ws2
    dx[12] = (wh0 - x[12]) * inv_td
    dx[13] = (wh1 - x[13]) * inv_td
    dx[14] = (wh2 - x[14]) * inv_td


@njit(cache=True)
def _integrate_one_kernel(u, dt, n_sub, x, p, conflict):
    """RK4 with first-order hold over the samples u (T, 9); x (21,) in place; conflict (T, 3)."""
    q = _kernel_constants(p)
    T = u.shape[0]
    n = x.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    tmp = np.empty(n)
    ua = np.empty(9)
    um = np.empty(9)
    ub = np.empty(9)
    h = dt / n_sub
    inv_n = 1.0 / n_sub
    for k in range(T):
        if k > 0:
            for j in range(n_sub):
                for m in range(9):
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
        for i in range(3):
            conflict[k, i] = x[i] - x[3 + i]


@njit(cache=True, signature="void(f8[:, :, ::1], f8, i8, f8[:, ::1], f8[::1], f8[:, :, ::1])")
def _serial_kernel(u, dt, n_sub, x, p, conflict):
    for b in range(u.shape[0]):
        _integrate_one_kernel(u[b], dt, n_sub, x[b], p, conflict[b])


@njit(cache=True, parallel=True)
def _parallel_kernel(u, dt, n_sub, x, p, conflict):
    for b in prange(u.shape[0]):
        _integrate_one_kernel(u[b], dt, n_sub, x[b], p, conflict[b])


def _compile_kernels():
    """The compiled (serial, parallel) kernels; raises ImportError without numba."""
    if not numba_installed():
        raise ImportError("numba is not installed")
    return _serial_kernel, _parallel_kernel


def compiled_kernel():
    """The compiled serial kernel ``kernel(u (B,T,9), dt, n_sub, x (B,21), p, conflict (B,T,3))``.

    For callers that step one sample at a time (:mod:`kinetosis_ros.models.online`); the first
    call compiles it (or loads it from numba's on-disk cache).
    """
    return _compile_kernels()[0]


def _integrate_numba(u, dt, n_sub, x, params):
    serial, parallel = _compile_kernels()
    conflict = np.empty(u.shape[:2] + (3,))
    x = np.ascontiguousarray(x, dtype=np.float64).copy()
    u = np.ascontiguousarray(u, dtype=np.float64)
    p, dt, n_sub = params.as_kernel_array(), float(dt), int(n_sub)
    run_streams(serial, parallel,
                lambda kernel, lo, hi: kernel(u[lo:hi], dt, n_sub, x[lo:hi], p, conflict[lo:hi]),
                u.shape[0], u.shape[0] > 1 and u.shape[0] * u.shape[1] > 20000)
    return conflict, x


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------

@dataclass
class SVCState:
    """Everything needed to continue a stream: model states, the last input sample (for the
    first-order hold) and the severity lag state; batch axes in front."""

    x: np.ndarray
    last_input: np.ndarray
    lag: LagState


@dataclass
class SVCResult:
    """Model outputs at the input samples: ``conflict_head`` (..., T, 3) m/s^2 in E,
    ``fmss`` (..., T) 0..20, and ``state`` to pass to the next call of a stream."""

    conflict_head: np.ndarray
    fmss: np.ndarray
    state: SVCState

    @property
    def score(self):
        """The model's sickness score: FMSS, 0-20 (IN1's results give MSI % here)."""
        return self.fmss


def check_dt(dt):
    dt = float(dt)
    if not np.isfinite(dt) or dt <= 0:
        raise InputError(f"sample interval must be positive and finite, got {dt}")
    return dt


class NonlinearSVC:
    """The nonlinear 6-DOF SVC model with FMSS output.

    Parameters
    ----------
    params : SVCParams, optional
        Defaults to the paper-calibrated set.
    max_step_s : float
        Largest integration sub-step, s.
    use_numba : bool, optional
        Force the compiled kernel on/off (default: on when numba is installed).

    Examples
    --------
    >>> from kinetosis_ros.models.frames import head_inputs_from_body_states
    >>> inputs = head_inputs_from_body_states(states, state_derivatives)   # doctest: +SKIP
    >>> result = NonlinearSVC().simulate(inputs, dt=0.01)                  # doctest: +SKIP
    >>> result.fmss[..., -1]                                               # doctest: +SKIP
    """

    name = "nonlinear"
    score_name = "fmss"
    score_label = "FMSS (0-20)"

    def __init__(self, params=None, max_step_s=DEFAULT_MAX_STEP_S, use_numba=None):
        self.params = params or SVCParams()
        self.max_step_s = float(max_step_s)
        self.use_numba = numba_wanted() if use_numba is None else bool(use_numba)

    def initial_state(self, first_inputs):
        """State adapted to the first sample of ``first_inputs`` (HeadInputs, (..., T>=1, 3))."""
        u0 = _stack_inputs(first_inputs.take(0))[..., 0, :]
        x0 = equilibrium_state(u0[..., 0:3], u0[..., 3:6], u0[..., 6:9], self.params)
        lag = LagState(np.zeros(u0.shape[:-1] + (2,)))
        return SVCState(x=x0, last_input=u0, lag=lag)

    def simulate(self, inputs, dt, state=None):
        """Run the model over ``inputs`` sampled every ``dt`` seconds.

        Parameters
        ----------
        inputs : HeadInputs
            Arrays (..., T, 3); the batch axes (...) run in one call.
        dt : float
            Sample interval, s (uniform; resample uneven data first).
        state : SVCState, optional
            Continue a stream; None starts adapted to the first sample, at FMSS 0.

        Returns
        -------
        SVCResult
        """
        if not isinstance(inputs, HeadInputs):
            raise InputError(f"inputs must be HeadInputs, got {type(inputs).__name__}")
        dt = check_dt(dt)
        inputs.check_finite()
        batch = inputs.batch_shape
        first_call = state is None
        if first_call:
            state = self.initial_state(inputs)
        elif state.x.shape[:-1] != batch:
            raise InputError(f"state batch shape {state.x.shape[:-1]} does not match inputs {batch}")
        # Continuing a stream: the last sample goes first so the hold bridges the chunks.
        u_run = _stack_inputs(inputs, None if first_call else state.last_input)
        n_sub = max(1, math.ceil(dt / self.max_step_s - 1e-9))
        flat_u = u_run.reshape((-1,) + u_run.shape[-2:])
        flat_x = state.x.reshape(-1, N_STATES)
        integrate = _integrate_numba if self.use_numba else _integrate_numpy
        conflict, x_end = integrate(flat_u, dt, n_sub, flat_x, self.params)
        if not first_call:
            conflict = conflict[:, 1:]
        conflict = conflict.reshape(batch + conflict.shape[-2:])
        fmss, lag = severity_score(conflict, dt, self.params.severity, state.lag)
        new_state = SVCState(x=x_end.reshape(batch + (N_STATES,)),
                             last_input=u_run[..., -1, :].copy(), lag=lag)
        return SVCResult(conflict_head=conflict, fmss=fmss, state=new_state)


def _stack_inputs(inputs, before=None):
    """(..., T, 9) array [a_head, omega_head, gravity_head]: the kernel's input layout; with
    ``before`` (..., 9), that sample first: (..., 1 + T, 9).  One C-ordered array filled in
    place (stacking, then prepending, copied a cabin's seat batch twice)."""
    fields = [np.asarray(v, dtype=float) for v in (inputs.a_head, inputs.omega_head,
                                                   inputs.gravity_head)]
    shape = fields[0].shape
    start = 0 if before is None else 1
    u = np.empty(shape[:-2] + (start + shape[-2], 9))
    if before is not None:
        u[..., 0, :] = before
    if numba_wanted():   # numpy copies 3-wide strided rows at ~4 ns a number
        rows = (-1,) + shape[-2:]
        _fill_inputs_kernel(*(np.reshape(v, rows) for v in fields), start,
                            u.reshape((-1,) + u.shape[-2:]))
        return u
    for k, value in enumerate(fields):
        u[..., start:, 3 * k:3 * k + 3] = value
    return u


@njit(cache=True, signature="void(f8[:, :, :], f8[:, :, :], f8[:, :, :], i8, f8[:, :, ::1])",
      readonly=(0, 1, 2))
def _fill_inputs_kernel(a, w, g, start, u):
    """``u[b, start + t] = [a, w, g][b, t]`` for :func:`_stack_inputs` (any strides: the seats'
    shared rates and gravity are broadcast views)."""
    for b in range(u.shape[0]):
        for t in range(a.shape[1]):
            for k in range(3):
                u[b, start + t, k] = a[b, t, k]
                u[b, start + t, 3 + k] = w[b, t, k]
                u[b, start + t, 6 + k] = g[b, t, k]
