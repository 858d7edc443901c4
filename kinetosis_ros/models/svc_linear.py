"""Linearised SVC model: A_MS, B_MS (Eq. 14/15), the reduced form (Eq. 8/9), the 3x9 transfer
matrix G_MS (Eq. 16) and the linear FMSS (SPEC §3).

Linearisation point: ``x = 0, u = 0`` (paper), where every cross product of Eq. 13 vanishes:
the canal rows (3-5) and the angular-rate inputs decouple, and per head axis ``i``

    dv_i / a_i = +-(1 - K_a)/tau_i * s / D_i(s),   dv_x/theta = dv_y/phi = -g/tau * s / D(s),
    D_i(s) = s^2 + (1/tau_i + K_ac) s + K_vc/tau_i,

with ``a`` the body-FRD perturbation specific force and Euler angles as inputs (gravity enters
through ``g_f = [g]x dphi``).  ``|s/D_i|`` peaks at ``sqrt(K_vc/tau_i)``: the paper's new DRBs.

Note (why linear and nonlinear differ under rotation): at the gravity-adapted state ``v ~ g``
the term ``-omega_s x v`` is first order in the rate, so the nonlinear model also "sees"
rotation through the canals; the paper's linearisation at ``x = 0`` drops it (Fig. 3).

Input vector order (Eq. 15): ``u_MS = [a_x a_y a_z (FRD, m/s^2), phi theta psi (rad),
p q r (FRD, rad/s)]``; state order (Eq. 14): ``v, v_hat, xi1, xi2, z, da_I, dv_I`` (each x y z,
head frame).
"""
from dataclasses import dataclass

import numpy as np

from kinetosis_ros.errors import InputError
from kinetosis_ros.models import filters as filter_designs
from kinetosis_ros.models.frames import E_FROM_FRD, HeadInputs
from kinetosis_ros.models.jit import njit, numba_installed, numba_wanted
from kinetosis_ros.models.parameters import SVCParams
from kinetosis_ros.models.severity import LagState, severity_score
from kinetosis_ros.models.svc_nonlinear import N_STATES, STATE_SLICES, SVCResult, check_dt, rhs_numpy

INPUT_NAMES = ("a_x", "a_y", "a_z", "phi", "theta", "psi", "p", "q", "r")
OUTPUT_NAMES = ("dv_x", "dv_y", "dv_z")
STATE_NAMES = tuple(f"{name}_{axis}" for name in STATE_SLICES for axis in "xyz")


def gravity_head_jacobian_wrt_euler(g):
    """d g_E / d(phi, theta, psi) at level attitude: ``[g]x`` in head axes (3x3)."""
    return np.array([[0.0, -g, 0.0], [-g, 0.0, 0.0], [0.0, 0.0, 0.0]])


def head_input_map(g):
    """Matrix (9x9) from u_MS (body a, Euler angles, body rates) to the nonlinear model's head
    inputs (a_E, omega_E, g_E perturbation)."""
    T = np.zeros((9, 9))
    T[0:3, 0:3] = E_FROM_FRD
    T[3:6, 6:9] = E_FROM_FRD
    T[6:9, 3:6] = gravity_head_jacobian_wrt_euler(g)
    return T


def jacobian_matrices(params=None, eps=1e-6):
    """A_MS (21x21), B_MS (21x9) by central differences of the nonlinear model at x=0, u=0."""
    params = params or SVCParams()

    def f(x, u_head):
        return rhs_numpy(x[None], u_head[None, 0:3], u_head[None, 3:6], u_head[None, 6:9],
                         params)[0]

    A, B_head = central_jacobians(f, np.zeros(N_STATES), np.zeros(9), eps)
    return A, B_head @ head_input_map(params.g_mps2)


def analytic_matrices(params=None):
    """A_MS (21x21), B_MS (21x9) written out (Eq. 14/15, rebuilt from the block diagram)."""
    p = params or SVCParams()
    I3 = np.eye(3)
    inv_tau = np.diag(1.0 / p.tau_s)
    td, ta = p.tau_d_s, p.tau_a_s
    c1, c0 = (td + ta) / (td * ta), 1.0 / (td * ta)
    k = p.K_omegac / (1.0 + p.K_omegac)
    blocks = {name: i for i, name in enumerate(STATE_SLICES)}  # v, v_hat, xi1, xi2, z, da_I, dv_I
    A = np.zeros((7, 7, 3, 3))

    def put(row, col, block):
        A[blocks[row], blocks[col]] = block

    put("v", "v", -inv_tau)
    put("v_hat", "v_hat", -inv_tau)
    put("v_hat", "da_I", p.K_ac * inv_tau)
    put("v_hat", "dv_I", p.K_vc * inv_tau)
    put("xi1", "xi2", I3)
    put("xi2", "xi1", -c0 * I3)
    put("xi2", "xi2", -c1 * I3)
    # z' = (omega_hat - z)/tau_d with omega_hat = (K_w w + K_wc (omega_s + z)) / (1 + K_wc)
    put("z", "xi1", -k * c0 / td * I3)
    put("z", "xi2", -k * c1 / td * I3)
    put("z", "z", (k - 1.0) / td * I3)
    put("da_I", "v", -I3)
    put("da_I", "v_hat", I3)
    put("da_I", "da_I", -p.K_ac * I3)
    put("da_I", "dv_I", -p.K_vc * I3)
    put("dv_I", "v", I3)
    put("dv_I", "v_hat", -I3)
    A_MS = A.transpose(0, 2, 1, 3).reshape(N_STATES, N_STATES)

    # Head-frame input matrix for (a_E, omega_E, g_E), then mapped to u_MS.
    Bh = np.zeros((7, 3, 3, 3))  # state block, component, input block (a, w, g), component
    Bh[blocks["v"], :, 0] = inv_tau
    Bh[blocks["v"], :, 2] = inv_tau
    Bh[blocks["v_hat"], :, 0] = p.K_a * inv_tau
    Bh[blocks["xi2"], :, 1] = I3
    Bh[blocks["z"], :, 1] = (p.K_omega + p.K_omegac) / (1.0 + p.K_omegac) / td * I3
    Bh[blocks["da_I"], :, 0] = (1.0 - p.K_a) * I3
    Bh[blocks["da_I"], :, 2] = I3
    B_head = Bh.reshape(N_STATES, 9)
    return A_MS, B_head @ head_input_map(p.g_mps2)


def hover_equilibrium_matrices(params=None, eps=1e-4):
    """A (21x21), B (21x9) of the nonlinear model linearised about the upright, gravity-adapted
    rest state (``v = v_hat = (0, 0, -g)``, :func:`~kinetosis_ros.models.svc_nonlinear.
    equilibrium_state`), B for the head inputs ``(a_E, omega_E, g_E - (0, 0, -g))``.

    Unlike the paper's point ``x = 0`` (:func:`jacobian_matrices`), this keeps the first-order
    canal term ``-omega_s x v``: rotation enters the conflict, as it does in the nonlinear model
    (module docstring).  Central differences of the right-hand side, which is at most quadratic
    in the states and inputs, so they are exact up to rounding.
    """
    from kinetosis_ros.models.svc_nonlinear import equilibrium_state

    p = params or SVCParams()
    u0 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -p.g_mps2])
    x0 = equilibrium_state(u0[0:3], u0[3:6], u0[6:9], p)

    def f(x, u):
        return rhs_numpy(x[None], u[None, 0:3], u[None, 3:6], u[None, 6:9], p)[0]

    return central_jacobians(f, x0, u0, eps)


def central_jacobians(f, x0, u0, eps):
    """``(df/dx, df/du)`` at ``(x0, u0)`` by central differences of ``f(x, u)`` (exact up to
    rounding for the SVC models, whose right-hand sides are at most quadratic)."""
    A = np.column_stack([(f(x0 + eps * e, u0) - f(x0 - eps * e, u0)) / (2 * eps)
                         for e in np.eye(x0.size)])
    B = np.column_stack([(f(x0, u0 + eps * e) - f(x0, u0 - eps * e)) / (2 * eps)
                         for e in np.eye(u0.size)])
    return A, B


def in1_rest_matrices(params=None, eps=1e-4):
    """A (21x21), B (21x6) of IN1 (:mod:`~kinetosis_ros.models.svc_in1`) linearised about
    upright rest, exactly as :func:`hover_equilibrium_matrices` linearises the paper's model:
    central differences of IN1's right-hand side at its adapted fixed point
    (:func:`~kinetosis_ros.models.svc_in1.equilibrium_state` for ``f = (0, 0, g)``,
    ``omega = 0``), inputs ``(f_E - (0, 0, g), omega_E)`` (perturbation specific force and
    rate in the head frame E)."""
    from kinetosis_ros.models.parameters import IN1Params
    from kinetosis_ros.models.svc_in1 import equilibrium_state, rhs_numpy as in1_rhs

    p = params or IN1Params()
    u0 = np.array([0.0, 0.0, p.g_mps2, 0.0, 0.0, 0.0])
    x0 = equilibrium_state(u0[0:3], u0[3:6], p)

    def f(x, u):
        return in1_rhs(x[None], u[None, 0:3], u[None, 3:6], p)[0]

    return central_jacobians(f, x0, u0, eps)


@dataclass(frozen=True)
class IN1ConflictModel:
    """IN1 at rest for covariance analyses: the conflict ``dv = v - v_hat`` of the observable
    part of its linearisation with the gravity estimate taken out as an input.

    IN1's gravity estimate integrates the rates (``g' = -omega x g``: to first order
    ``dg' = K_g omega``); as a state it is a neutral mode.  In a stable closed loop it equals
    a static map of the loop states (the attitude, to first order), which is how a covariance
    analysis closes it (:meth:`kinetosis_ros.flight.synthesis.Surrogate.evaluate`).

    ``A`` (n x n), ``B`` (n x 9) for the inputs ``[f_E - (0, 0, g), omega_E, dg]`` (the same
    layout as the paper model's ``[a_E, omega_E, g_E - (0, 0, -g)]``), ``C`` (3 x n), ``K_g``
    (3 x 3).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    K_g: np.ndarray


def in1_conflict_model(params=None):
    """:class:`IN1ConflictModel` from :func:`in1_rest_matrices`."""
    from kinetosis_ros.models.svc_in1 import STATE_SLICES as IN1_SLICES

    A, B = in1_rest_matrices(params)
    g = IN1_SLICES["g"]
    rest = np.r_[0:g.start, g.stop:A.shape[0]]
    if np.abs(A[g]).max() > 1e-9 or np.abs(B[g, 0:3]).max() > 1e-9:
        raise AssertionError("IN1's gravity estimate is not a pure integrator of the rates")
    A_r = A[np.ix_(rest, rest)]
    B_r = np.hstack([B[rest], A[rest][:, g]])           # [df, omega] and dg as inputs
    C = np.zeros((3, rest.size))
    C[:, IN1_SLICES["v"]] = np.eye(3)
    C[:, IN1_SLICES["v_hat"]] = -np.eye(3)
    A_o, B_o, C_o = observable_conflict_model(A_r, B_r, C=C)
    return IN1ConflictModel(A=A_o, B=B_o, C=C_o, K_g=B[g, 3:6].copy())


def observable_conflict_model(A, B, tol=1e-9, C=None):
    """The part of ``(A, B, C = conflict)`` the conflict sees: ``(A_o, B_o, C_o)`` on an
    orthonormal basis of the observable subspace.  At the hover equilibrium the integrated
    deviations have neutral modes that the rates drive but the conflict never sees; dropping
    them leaves a stable model whose stationary covariance exists.  ``C`` defaults to the
    paper model's conflict rows (:func:`output_matrix`)."""
    C = output_matrix() if C is None else C
    basis = np.zeros((0, A.shape[0]))
    rows = C
    while rows.shape[0]:              # block Krylov on A^T, orthonormalised (Arnoldi)
        rows = rows - (rows @ basis.T) @ basis
        u, sv, vt = np.linalg.svd(rows, full_matrices=False)
        new = vt[sv > tol * max(1.0, np.abs(A).max())]
        basis = np.vstack([basis, new])
        rows = new @ A
    return basis @ A @ basis.T, basis @ B, C @ basis.T


def output_matrix():
    """C (3x21): conflict dv = v - v_hat."""
    C = np.zeros((3, N_STATES))
    C[:, STATE_SLICES["v"]] = np.eye(3)
    C[:, STATE_SLICES["v_hat"]] = -np.eye(3)
    return C


def reduced_matrices(params=None, axis="x"):
    """Eq. 8/9 for one head axis: states (v_s, v_hat_s, da_I, dv_I), inputs (a_i, angle).

    The angle is theta for x, phi for y (none for z: zero column).
    """
    p = params or SVCParams()
    i = "xyz".index(axis)
    tau = p.tau_s[i]
    A = np.array(
        [[-1 / tau, 0, 0, 0],
         [0, -1 / tau, p.K_ac / tau, p.K_vc / tau],
         [-1, 1, -p.K_ac, -p.K_vc],
         [1, -1, 0, 0]], dtype=float)
    sign_a = E_FROM_FRD[i, i]
    dg = gravity_head_jacobian_wrt_euler(p.g_mps2)[i]
    g_angle = dg[1] if axis == "x" else dg[0] if axis == "y" else 0.0
    B = np.array(
        [[sign_a / tau, g_angle / tau],
         [sign_a * p.K_a / tau, 0.0],
         [sign_a * (1 - p.K_a), g_angle],
         [0.0, 0.0]])
    C = np.array([[1.0, -1.0, 0.0, 0.0]])
    return A, B, C


def conflict_state_space(params=None, analytic=True):
    """python-control StateSpace from u_MS (9) to dv (3), Eq. 14/15."""
    import control  # imported here: it pulls in matplotlib, which streaming users never need

    A, B = analytic_matrices(params) if analytic else jacobian_matrices(params)
    return control.ss(A, B, output_matrix(), np.zeros((3, 9)),
                      inputs=list(INPUT_NAMES), outputs=list(OUTPUT_NAMES), states=list(STATE_NAMES))


def conflict_transfer_closed_form(params=None):
    """G_MS (3x9) of Eq. 16 as a python-control TransferFunction, from SPEC §3's closed form."""
    import control  # imported here: it pulls in matplotlib, which streaming users never need

    p = params or SVCParams()
    s = control.tf("s")
    g = p.g_mps2
    zero = control.tf([0.0], [1.0])
    rows = []
    for i, tau in enumerate(p.tau_s):
        D = s**2 + (1.0 / tau + p.K_ac) * s + p.K_vc / tau
        base = s / D
        row = [zero] * 9
        row[i] = E_FROM_FRD[i, i] * (1.0 - p.K_a) / tau * base
        if i == 0:
            row[4] = -g / tau * base   # theta
        if i == 1:
            row[3] = -g / tau * base   # phi (the paper prints it in the theta column: typo)
        rows.append(row)
    num = [[list(np.ravel(rows[i][j].num[0][0])) for j in range(9)] for i in range(3)]
    den = [[list(np.ravel(rows[i][j].den[0][0])) for j in range(9)] for i in range(3)]
    return control.tf(num, den, inputs=list(INPUT_NAMES), outputs=list(OUTPUT_NAMES))


def conflict_transfer_matrix(params=None):
    """G_MS (3x9) from the full state space (minimal realisation per entry)."""
    import control  # imported here: it pulls in matplotlib, which streaming users never need

    return control.ss2tf(conflict_state_space(params))


def peak_frequency_rad_s(params=None, axis="x"):
    """Analytic peak of |s / D_i(j omega)|: sqrt(K_vc / tau_i), rad/s (SPEC §3)."""
    p = params or SVCParams()
    return float(np.sqrt(p.K_vc / p.tau_s["xyz".index(axis)]))


def new_drbs_rad_s(params=None):
    """The kinetosis DRBs of Table 1: peaks of dv_y G_phi (roll) and dv_x G_theta (pitch)."""
    return {"roll": peak_frequency_rad_s(params, "y"), "pitch": peak_frequency_rad_s(params, "x")}


# --------------------------------------------------------------------------------------------
# Linear FMSS: the linear conflict through the same Hill + lag.
# --------------------------------------------------------------------------------------------

def axis_filters(params, dt):
    """Discrete (b, a) per head axis of ``s / (tau_i D_i(s))``, first-order hold (designed
    once, then read from the design cache: :func:`kinetosis_ros.models.filters.design`)."""
    flat = filter_designs.design("svc_linear_axes", _axis_design, params, float(dt))
    return tuple((flat[2 * i], flat[2 * i + 1]) for i in range(len(flat) // 2))


def _axis_design(params, dt):
    from scipy import signal

    parts = []
    for tau in params.tau_s:
        num = [1.0 / tau, 0.0]
        den = [1.0, 1.0 / tau + params.K_ac, params.K_vc / tau]
        b, a, _ = signal.cont2discrete((num, den), dt, method="foh")
        parts += [np.ravel(b), np.ravel(a)]
    return parts


def _axis_filters_zi(params, dt):
    """``scipy.signal.lfilter_zi`` of each axis filter (the steady state for a unit step)."""
    return filter_designs.design("svc_linear_axes_zi", _axis_zi_design, params, float(dt))


def _axis_zi_design(params, dt):
    from scipy import signal

    return [signal.lfilter_zi(b, a) for b, a in axis_filters(params, dt)]


def linear_drive_head(a_body, euler_body, params):
    """Per-axis filter inputs (..., T, 3) so that dv_i = s/(tau_i D_i) * drive_i (Eq. 16)."""
    a = np.asarray(a_body, dtype=float)
    e = np.asarray(euler_body, dtype=float)
    g, Ka = params.g_mps2, params.K_a
    return np.stack(
        [(1 - Ka) * a[..., 0] - g * e[..., 1],
         -(1 - Ka) * a[..., 1] - g * e[..., 0],
         -(1 - Ka) * a[..., 2]],
        axis=-1,
    )


def _linear_fmss_py(a, e, g, Ka, B, A, zi, b_hill, n_hill, P, bl, al, lag, conflict, fmss):
    """One pass per stream: drive (Eq. 16), the three conflict biquads (direct form II
    transposed, as scipy.signal.lfilter), Hill and the severity lag; zi (N, 3, 2) and lag (N, 2)
    are updated in place.  a, e (N, T, 3) body specific force and Euler angles.  False when an
    input was not finite or an output overflowed (the outputs and states are then not to be
    used): ``x - x`` is 0 for every finite x and NaN otherwise, so one sum per stream, checked
    at its end, tells it without a branch per sample (six per sample cost ~10 % of the pass)."""
    c = 1.0 - Ka
    ib2 = 1.0 / (b_hill * b_hill)
    square = n_hill == 2.0
    for j in range(a.shape[0]):
        z00, z01 = zi[j, 0, 0], zi[j, 0, 1]
        z10, z11 = zi[j, 1, 0], zi[j, 1, 1]
        z20, z21 = zi[j, 2, 0], zi[j, 2, 1]
        l0, l1 = lag[j, 0], lag[j, 1]
        not_finite = 0.0   # NaN once anything was not finite
        for k in range(a.shape[1]):
            d0 = c * a[j, k, 0] - g * e[j, k, 1]
            d1 = -c * a[j, k, 1] - g * e[j, k, 0]
            d2 = -c * a[j, k, 2]
            y0 = B[0, 0] * d0 + z00
            z00 = B[0, 1] * d0 - A[0, 1] * y0 + z01
            z01 = B[0, 2] * d0 - A[0, 2] * y0
            y1 = B[1, 0] * d1 + z10
            z10 = B[1, 1] * d1 - A[1, 1] * y1 + z11
            z11 = B[1, 2] * d1 - A[1, 2] * y1
            y2 = B[2, 0] * d2 + z20
            z20 = B[2, 1] * d2 - A[2, 1] * y2 + z21
            z21 = B[2, 2] * d2 - A[2, 2] * y2
            conflict[j, k, 0] = y0
            conflict[j, k, 1] = y1
            conflict[j, k, 2] = y2
            s = (y0 * y0 + y1 * y1 + y2 * y2) * ib2        # (|dv| / b)^2
            r = s if square else s ** (0.5 * n_hill)
            h = P * r / (1.0 + r)
            y = bl[0] * h + l0
            l0 = bl[1] * h - al[1] * y + l1
            l1 = bl[2] * h - al[2] * y
            fmss[j, k] = y
            # the drive holds every input the model reads; yaw (unread) is checked too
            not_finite += (d0 - d0) + (d1 - d1) + (d2 - d2) + (e[j, k, 2] - e[j, k, 2]) + (s - s)
        zi[j, 0, 0], zi[j, 0, 1] = z00, z01
        zi[j, 1, 0], zi[j, 1, 1] = z10, z11
        zi[j, 2, 0], zi[j, 2, 1] = z20, z21
        lag[j, 0], lag[j, 1] = l0, l1
        if not_finite != 0.0:
            return False
    return True


_linear_fmss_kernel = njit(cache=True, signature=(
    "b1(f8[:, :, ::1], f8[:, :, ::1], f8, f8, f8[:, ::1], f8[:, ::1], f8[:, :, ::1], f8, f8, f8,"
    " f8[::1], f8[::1], f8[:, ::1], f8[:, :, ::1], f8[:, ::1])"))(_linear_fmss_py) \
    if numba_installed() else None


OVERFLOW = "the linear model's outputs overflow: inputs too large"
"""The error for finite inputs too large for the model (|conflict| ~1e154 m/s^2 and more)."""


@dataclass
class LinearSVCState:
    """Filter states (..., 3, 2) of the three conflict filters and the severity lag state."""

    zi: np.ndarray
    lag: LagState


class LinearSVC:
    """Linearised SVC model (Eq. 16) with the same severity stage as the nonlinear model.

    Same interface as :class:`~kinetosis_ros.models.svc_nonlinear.NonlinearSVC`; it uses the
    body-frame specific force and Euler angles of the inputs (rates have no influence).
    A stream starts adapted to its first sample (no start-up transient from a trim attitude).
    With numba the drive, filters, Hill and lag run as one compiled pass per stream
    (``use_numba``); otherwise as ``scipy.signal.lfilter`` calls.  Both paths agree (tested).
    """

    name = "linear"
    score_name = "fmss"
    score_label = "FMSS (0-20)"

    def __init__(self, params=None, use_numba=None):
        self.params = params or SVCParams()
        self.use_numba = numba_wanted() if use_numba is None else bool(use_numba)

    def simulate(self, inputs, dt, state=None):
        if not isinstance(inputs, HeadInputs):
            raise InputError(f"inputs must be HeadInputs, got {type(inputs).__name__}")
        dt = check_dt(dt)
        if self.use_numba:
            return self._simulate_fused(_linear_fmss_kernel, inputs, dt, state)
        inputs.check_finite()
        drive = linear_drive_head(inputs.a_body, inputs.euler_body, self.params)
        filters = axis_filters(self.params, dt)
        if state is None:
            zi = np.stack(
                [zi_i * drive[..., 0, i, None]
                 for i, zi_i in enumerate(_axis_filters_zi(self.params, dt))],
                axis=-2,
            )
            lag = None
        else:
            zi, lag = state.zi, state.lag
        conflict = np.empty_like(drive)
        zf = np.empty_like(zi)
        from scipy import signal   # the numpy path: scipy's own filter

        for i, (b, a) in enumerate(filters):
            conflict[..., i], zf[..., i, :] = signal.lfilter(b, a, drive[..., i], axis=-1, zi=zi[..., i, :])
        fmss, lag = severity_score(conflict, dt, self.params.severity, lag)
        if not np.isfinite(fmss).all():   # finite inputs, yet |conflict| overflowed its square
            raise InputError(OVERFLOW)
        return SVCResult(conflict_head=conflict, fmss=fmss, state=LinearSVCState(zf, lag))

    def _simulate_fused(self, kernel, inputs, dt, state):
        """The same model in one compiled pass (drive, filters, Hill, lag): ~6x faster."""
        from kinetosis_ros.models.severity import lag_filter

        a = np.ascontiguousarray(inputs.a_body, dtype=float)
        e = np.ascontiguousarray(inputs.euler_body, dtype=float)
        p, sev = self.params, self.params.severity
        filters = axis_filters(p, dt)
        B = np.array([f[0] for f in filters])
        A = np.array([f[1] for f in filters])
        batch, T = a.shape[:-2], a.shape[-2]
        a2, e2 = a.reshape(-1, T, 3), e.reshape(-1, T, 3)
        if state is None:
            d0 = linear_drive_head(a2[:, 0], e2[:, 0], p)   # adapted to the first sample
            zi = np.stack([zi_i[None] * d0[:, i, None]
                           for i, zi_i in enumerate(_axis_filters_zi(p, dt))], axis=1)
            lag = np.zeros((a2.shape[0], 2))                 # severity starts at rest
        else:
            zi = np.array(state.zi, dtype=float).reshape(-1, 3, 2)
            lag = np.array(state.lag.zi, dtype=float).reshape(-1, 2)
        bl, al = lag_filter(float(sev.tau_I_s), float(dt))
        conflict = np.empty_like(a2)
        fmss = np.empty(a2.shape[:2])
        if not kernel(a2, e2, p.g_mps2, p.K_a, B, A, zi, sev.b_mps2, sev.n, sev.P, bl, al, lag,
                      conflict, fmss):   # the kernel checks every input is finite
            inputs.check_finite()   # names the bad field and sample
            raise InputError(OVERFLOW)
        return SVCResult(conflict_head=conflict.reshape(a.shape), fmss=fmss.reshape(batch + (T,)),
                         state=LinearSVCState(zi.reshape(batch + (3, 2)),
                                              LagState(lag.reshape(batch + (2,)))))
