"""One input sample through the kinetosis models in a few microseconds (live estimation).

:meth:`NonlinearSVC.simulate` and :meth:`LinearSVC.simulate` stream chunks of any length, but a
chunk of one sample pays numpy's per-call overhead many times over.  :class:`OneSampleStep` runs
exactly the same arithmetic for one IMU sample as one compiled call -- the frames of
:func:`~kinetosis_ros.models.frames.head_inputs_from_imu` for one quaternion
(:func:`~kinetosis_ros.models.frames.head_inputs_from_imu_scalar`, compiled), the
nonlinear model's RK4 kernel (:func:`~kinetosis_ros.models.svc_nonlinear.compiled_kernel`'s
per-stream body), the models' own discrete filters
(:func:`~kinetosis_ros.models.svc_linear.axis_filters`,
:func:`~kinetosis_ros.models.severity.lag_filter`) stepped in direct form II transposed, Hill
and the lag -- on the models' own state objects, updated in place, so a caller can switch
between this path and ``simulate`` at any sample.  Tests check both paths agree sample by
sample.  The Python-side cost is one numba dispatch (~1 us) instead of ~25 small numpy calls.
"""
import math

import numpy as np

from kinetosis_ros.models import severity, svc_linear, svc_nonlinear
from kinetosis_ros.models.frames import head_inputs_from_imu_scalar
from kinetosis_ros.models.jit import njit, numba_installed
from kinetosis_ros.models.svc_nonlinear import _integrate_one_kernel

OUT_COLUMNS = ("conflict_x", "conflict_y", "conflict_z", "fmss", "drive", "norm")
"""Columns of the per-model output row of the compiled step (conflict in m/s^2, head frame E;
FMSS 0..20; the Hill drive ``P h``; ``|conflict|`` in m/s^2)."""


@njit(cache=True)
def df2t_step(b, a, x, z):
    """One sample of ``scipy.signal.lfilter`` (direct form II transposed, order 2; a[0] = 1).

    ``z`` (2,) is the filter state, updated in place; returns the output sample.
    """
    y = b[0] * x + z[0]
    z[0] = b[1] * x + z[1] - a[1] * y
    z[1] = b[2] * x - a[2] * y
    return y


@njit(cache=True)
def _lagged_hill(norm, hill_b, hill_n, P, lag_b, lag_a, lag_zi, row):
    """Severity stage for one sample: Hill drive ``P h`` and the lag (FMSS) into ``row[3:6]``."""
    ratio = (norm / hill_b) ** hill_n
    drive = P * ratio / (1.0 + ratio)
    row[3] = df2t_step(lag_b, lag_a, drive, lag_zi)
    row[4] = drive
    row[5] = norm


@njit(cache=True)
def _one_sample_kernel(s0, s1, s2, w0, w1, w2, qx, qy, qz, qw, cfg, p, n_sub,
                       x_nl, last_u, lag_nl, zi_lin, lag_lin, filt_b, filt_a, run_nl, run_lin,
                       out):
    """Both models for one IMU sample; states in place; ``out`` (2, 6) rows nonlinear, linear
    in :data:`OUT_COLUMNS` order.  ``cfg`` = [g, dt, K_a, b, n, P, lag b (3), lag a (3)]."""
    g, dt, Ka, hill_b, hill_n, P = cfg[0], cfg[1], cfg[2], cfg[3], cfg[4], cfg[5]
    lag_b, lag_a = cfg[6:9], cfg[9:12]
    u = np.empty((2, 9))
    a_body, euler = head_inputs_from_imu_scalar(s0, s1, s2, w0, w1, w2, qx, qy, qz, qw, g, u[1])
    if run_nl:
        u[0] = last_u
        conflict = np.empty((2, 3))
        _integrate_one_kernel(u, dt, n_sub, x_nl, p, conflict)
        last_u[:] = u[1]
        row = out[0]
        row[0], row[1], row[2] = conflict[1, 0], conflict[1, 1], conflict[1, 2]
        norm = math.sqrt(row[0] * row[0] + row[1] * row[1] + row[2] * row[2])
        _lagged_hill(norm, hill_b, hill_n, P, lag_b, lag_a, lag_nl, row)
    if run_lin:
        # svc_linear.linear_drive_head for one sample
        d = ((1.0 - Ka) * a_body[0] - g * euler[1], -(1.0 - Ka) * a_body[1] - g * euler[0],
             -(1.0 - Ka) * a_body[2])
        row = out[1]
        for i in range(3):
            row[i] = df2t_step(filt_b[i], filt_a[i], d[i], zi_lin[i])
        norm = math.sqrt(row[0] * row[0] + row[1] * row[1] + row[2] * row[2])
        _lagged_hill(norm, hill_b, hill_n, P, lag_b, lag_a, lag_lin, row)


@njit(cache=True)
def _one_sample_checked(s0, s1, s2, w0, w1, w2, qx, qy, qz, qw, cfg, p, n_sub, x_nl, last_u,
                        lag_nl, zi_lin, lag_lin, filt_b, filt_a, run_nl, run_lin, out):
    """:func:`_one_sample_kernel`, then whether every output of the models run is finite (the
    output guard's test, here rather than in Python: it runs per sample on the live path)."""
    _one_sample_kernel(s0, s1, s2, w0, w1, w2, qx, qy, qz, qw, cfg, p, n_sub, x_nl, last_u,
                       lag_nl, zi_lin, lag_lin, filt_b, filt_a, run_nl, run_lin, out)
    for m in range(2):
        if (m == 0 and run_nl) or (m == 1 and run_lin):
            for c in range(6):
                if not math.isfinite(out[m, c]):
                    return False
    return True


@njit(cache=True)
def _batch_kernel(samples, cfg, p, n_sub, x_nl, last_u, lag_nl, zi_lin, lag_lin, filt_b, filt_a,
                  run_nl, run_lin, out):
    """:func:`_one_sample_checked` over the rows of ``samples`` (N, 10) = [s (3), w (3), q xyzw
    (4)] in order, the states carried from row to row in place; ``out`` (N, 2, 6).

    The same per-sample arithmetic in the same order as N calls of the one-sample kernel (so the
    outputs are identical, not merely close), in one dispatch.  Stops at the first row whose
    output is not finite and returns its index (N when every row is finite): the caller
    restarts the models there, as the one-sample path does."""
    for k in range(samples.shape[0]):
        r = samples[k]
        if not _one_sample_checked(r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9],
                                   cfg, p, n_sub, x_nl, last_u, lag_nl, zi_lin, lag_lin, filt_b,
                                   filt_a, run_nl, run_lin, out[k]):
            return k
    return samples.shape[0]


class OneSampleStep:
    """Per-sample fast path of the nonlinear and linear SVC models for IMU input.

    Parameters
    ----------
    params : SVCParams
    dt_s : float
        Sample interval, s (the filters are designed for it).
    model_names : sequence of str
        Any of ``"nonlinear"``, ``"linear"``.
    nonlinear : NonlinearSVC, optional
        The streaming model whose sub-step and kernel choice to follow; without numba the
        fast path is not available (:meth:`usable` says so) and callers use ``simulate``.
    """

    def __init__(self, params, dt_s, model_names, nonlinear=None):
        self.params = params
        self.dt_s = float(dt_s)
        self.models = tuple(model_names)
        self.run_nl, self.run_lin = "nonlinear" in self.models, "linear" in self.models
        sev = params.severity
        b, a = severity.lag_filter(float(sev.tau_I_s), self.dt_s)
        self.cfg = np.concatenate([[params.g_mps2, self.dt_s, params.K_a, sev.b_mps2, sev.n,
                                    sev.P], b / a[0], a / a[0]]).astype(np.float64)
        filters = svc_linear.axis_filters(params, self.dt_s)
        self.filt_b = np.array([np.asarray(b) / a[0] for b, a in filters], dtype=np.float64)
        self.filt_a = np.array([np.asarray(a) / a[0] for b, a in filters], dtype=np.float64)
        self.compiled = numba_installed() and (
            nonlinear is None or nonlinear.use_numba or not self.run_nl)
        max_step = nonlinear.max_step_s if nonlinear is not None else \
            svc_nonlinear.DEFAULT_MAX_STEP_S
        self.n_sub = max(1, math.ceil(self.dt_s / max_step - 1e-9))
        self.p = params.as_kernel_array()
        self.out = np.zeros((2, len(OUT_COLUMNS)))
        self.finite = True          # whether the last step's outputs were all finite
        self._bound = None          # (states..., arrays passed to the kernel)
        # Stand-ins for the state of a model that is not run (the kernel's signature is fixed).
        self._spare = {"x": np.zeros(svc_nonlinear.N_STATES), "u": np.zeros(9),
                       "zi": np.zeros((3, 2)), "lag": np.zeros(2), "lag2": np.zeros(2)}

    def usable(self, states):
        """True when every model has a started state (from a first ``simulate``) and the step
        is compiled."""
        if not self.compiled:
            return False
        for m in self.models:   # a plain loop: this runs per sample on the live path
            if states[m] is None:
                return False
        return True

    def head_inputs(self, s, w, q):
        """One IMU sample -> (u9 = [a_head, omega_head, gravity_head], a_body (3,), euler (3,))."""
        u9 = np.empty(9)
        a_body, euler = head_inputs_from_imu_scalar(*map(float, (*s, *w, *q)), self.params.g_mps2,
                                                    u9)
        return u9, a_body, euler

    def _arrays(self, nl, li):
        """The state arrays the kernel updates in place, checked once per pair of state objects
        (a copy would silently lose the update)."""
        bound = self._bound
        if bound is not None and bound[0] is nl and bound[1] is li:
            return bound[2]
        spare = self._spare
        arrays = (_flat(nl.x, "nonlinear x") if nl else spare["x"],
                  _flat(nl.last_input, "nonlinear last_input") if nl else spare["u"],
                  _flat(nl.lag.zi, "nonlinear lag") if nl else spare["lag"],
                  _flat(li.zi, "linear zi").reshape(3, 2) if li else spare["zi"],
                  _flat(li.lag.zi, "linear lag") if li else spare["lag2"])
        self._bound = (nl, li, arrays)     # holding the states keeps their ids unique
        return arrays

    def step(self, s, w, q, states):
        """Run one sample; ``states`` (model name -> SVCState / LinearSVCState) update in place.

        ``s``, ``w``, ``q`` are sequences of floats (FLU specific force m/s^2, FLU rates rad/s,
        quaternion xyzw FLU->ENU).

        Returns
        -------
        dict
            model name -> (conflict (3,) tuple, fmss, Hill drive P h, |conflict|); afterwards
            :attr:`finite` says whether all of it is finite (the output guard's test).
        """
        nl = states["nonlinear"] if self.run_nl else None
        li = states["linear"] if self.run_lin else None
        x, u, lag_nl, zi, lag_lin = self._arrays(nl, li)
        self.finite = _one_sample_checked(
            s[0], s[1], s[2], w[0], w[1], w[2], q[0], q[1], q[2], q[3], self.cfg, self.p,
            self.n_sub, x, u, lag_nl, zi, lag_lin, self.filt_b, self.filt_a, self.run_nl,
            self.run_lin, self.out)
        return self._rows(self.out.tolist())

    def run(self, samples, states, out):
        """Run the rows of ``samples`` (N, 10) float64, [s, w, q] as in :meth:`step`, through
        the models in one compiled call; ``out`` (N, 2, 6) receives the rows of :meth:`step`'s
        kernel (nonlinear, linear; :data:`OUT_COLUMNS`).  ``states`` update in place.

        Returns the number of rows run with a finite output: N, or the index of the first
        non-finite one (the states then hold that sample's non-finite result: start over)."""
        nl = states["nonlinear"] if self.run_nl else None
        li = states["linear"] if self.run_lin else None
        x, u, lag_nl, zi, lag_lin = self._arrays(nl, li)
        return int(_batch_kernel(samples, self.cfg, self.p, self.n_sub, x, u, lag_nl, zi,
                                 lag_lin, self.filt_b, self.filt_a, self.run_nl, self.run_lin,
                                 out))

    def _rows(self, rows):
        """The kernel's output rows -> :meth:`step`'s dict."""
        out = {}
        if self.run_nl:
            c0, c1, c2, fmss, drive, norm = rows[0]
            out["nonlinear"] = ((c0, c1, c2), fmss, drive, norm)
        if self.run_lin:
            c0, c1, c2, fmss, drive, norm = rows[1]
            out["linear"] = ((c0, c1, c2), fmss, drive, norm)
        return out


def _flat(array, what):
    """A flat view of a C-contiguous float64 state array (never a copy)."""
    if not (isinstance(array, np.ndarray) and array.dtype == np.float64
            and array.flags.c_contiguous):
        raise ValueError(f"{what}: the one-sample step needs a C-contiguous float64 array")
    view = array.reshape(-1)
    assert np.shares_memory(view, array)
    return view
