"""Cases 1-3: the kinetosis models on one 1-hour, 100 Hz IMU stream.

1. ``nonlinear_vs_solve_ivp``: :class:`NonlinearSVC` (numba RK4 kernel, first-order hold)
   against ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-6) on the same equations
   (:func:`svc_nonlinear.rhs_numpy` with linearly interpolated inputs), both followed by the
   same severity stage.  Equal accuracy: FMSS and conflict of the two agree.
2. ``linear_vs_nonlinear``: :class:`LinearSVC` against our nonlinear path on the same inputs;
   the linear conflict is checked against an independent path, ``scipy.signal.lsim`` of the
   21-state linearisation ``A_MS, B_MS`` (Eq. 14/15).
3. ``in1_vs_solve_ivp``: :class:`IN1SVC` (issue 10) against ``solve_ivp`` RK45 on
   :func:`svc_in1.rhs_numpy`, as case 1.

"ours" times ``model.simulate(HeadInputs, dt)`` (the model, severity included); the IMU -> head
inputs conversion is the same for every model and is reported separately.
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time

import numpy as np

from bench.common import Check, case_result, imu_arrays, log, python_env, time_min

RATE_HZ = 100.0
DT_S = 1.0 / RATE_HZ
DURATION_S = 3600.0

FMSS_TOL = 1e-3
"""Largest FMSS difference (0-20 scale) that counts as equal accuracy (issue 6)."""
CONFLICT_TOL_MPS2 = 1e-3
"""Largest conflict difference, m/s^2: 0.2 % of the Hill half-saturation b = 0.5 m/s^2."""

_DATA = {}


def stream_inputs():
    """HeadInputs of the 1-hour benchmark stream (built once per process)."""
    if "inputs" not in _DATA:
        from kinetosis_ros.models.frames import head_inputs_from_imu

        _, s, w, q = imu_arrays(DURATION_S, RATE_HZ)
        t0 = time.perf_counter()
        _DATA["inputs"] = head_inputs_from_imu(s, w, q)
        _DATA["inputs_from_imu_s"] = time.perf_counter() - t0
    return _DATA["inputs"]


# ---------------------------------------------------------------------------------------------
# Baseline: solve_ivp on rhs_numpy
# ---------------------------------------------------------------------------------------------
def solve_ivp_states(u, dt_s, rhs_of_sample, x0, rtol=1e-6):
    """States (T, n) at the samples from ``solve_ivp`` RK45 on ``rhs_of_sample(x, u_t)``, the
    inputs u (T, m) linear between samples (the same first-order hold as the RK4 kernels).
    Returns ``(states, n_rhs_evaluations)``."""
    from scipy.integrate import solve_ivp

    T = u.shape[0]
    t_eval = np.arange(T) * dt_s
    n_eval = [0]

    def rhs(t, x):
        n_eval[0] += 1
        pos = t / dt_s
        k = min(int(pos), T - 2)
        return rhs_of_sample(x, u[k] + (u[k + 1] - u[k]) * (pos - k))

    sol = solve_ivp(rhs, (0.0, t_eval[-1]), np.asarray(x0, float).ravel(), method="RK45",
                    rtol=rtol, t_eval=t_eval)
    if sol.status != 0:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    return sol.y.T, n_eval[0]


def solve_ivp_conflict(inputs, dt_s, params, x0, rtol=1e-6):
    """Conflict (T, 3) at the samples from ``solve_ivp`` RK45 on :func:`rhs_numpy`.
    Returns ``(conflict, n_rhs_evaluations)``."""
    from kinetosis_ros.models.svc_nonlinear import _stack_inputs, rhs_numpy

    def rhs(x, ui):
        return rhs_numpy(x[None], ui[None, 0:3], ui[None, 3:6], ui[None, 6:9], params)[0]

    y, n_eval = solve_ivp_states(_stack_inputs(inputs), dt_s, rhs, x0, rtol)
    return y[:, 0:3] - y[:, 3:6], n_eval


def cold_compile_s():
    """First-call time of the nonlinear kernel in a fresh process with an empty numba cache."""
    code = (
        "import time, numpy as np\n"
        "from kinetosis_ros.models.frames import head_inputs_from_imu\n"
        "from kinetosis_ros.models.svc_nonlinear import NonlinearSVC\n"
        "s = np.tile([0.0, 0.0, 9.81], (10, 1)); w = np.zeros((10, 3))\n"
        "q = np.tile([0.0, 0.0, 0.0, 1.0], (10, 1))\n"
        "inp = head_inputs_from_imu(s, w, q); m = NonlinearSVC(use_numba=True)\n"
        "t0 = time.perf_counter(); m.simulate(inp, 0.01); t1 = time.perf_counter()\n"
        "m.simulate(inp, 0.01); t2 = time.perf_counter()\n"
        "import json; print(json.dumps({'first_call_s': t1 - t0, 'second_call_s': t2 - t1}))\n"
    )
    with tempfile.TemporaryDirectory(prefix="kinetosis_bench_numba_") as cache:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             env=python_env(NUMBA_CACHE_DIR=cache), timeout=300)
    if out.returncode != 0:
        raise RuntimeError(f"compile probe failed: {out.stderr[-500:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])["first_call_s"]


# ---------------------------------------------------------------------------------------------
# Case 1
# ---------------------------------------------------------------------------------------------
def time_model_on_stream(model, inputs, label):
    """Warm the kernel up (numba compile or cache load), then time ``model.simulate`` on the
    whole stream (minimum of repeats); returns ``(warm_up_s, (best_s, all_s, result))``."""
    if not model.use_numba:
        log("warning: numba is off (KINETOSIS_NO_NUMBA or not installed): the numpy path is timed")
    t0 = time.perf_counter()
    model.simulate(inputs.take(slice(0, 100)), DT_S)
    warm_up_s = time.perf_counter() - t0
    log(f"{label}: warm-up (numba compile or cache load) {warm_up_s:.2f} s; timing 1 h stream")
    return warm_up_s, time_min(lambda: model.simulate(inputs, DT_S), repeats=5, min_total_s=1.0)


def solve_ivp_checks(ratio, realtime, score, conflict_diff, fallback_diff):
    """The targets of a model-vs-solve_ivp case; ``score`` = (name, max diff, tolerance)."""
    name, score_diff, tol = score
    return [
        Check("speed-up vs solve_ivp", ratio, ">= 100", ratio >= 100.0),
        Check("real-time factor", realtime, ">= 10000", realtime >= 10_000.0),
        Check(f"max |{name} ours - solve_ivp|", score_diff, f"< {tol:g}", score_diff < tol),
        Check("max |conflict ours - solve_ivp| m/s^2", conflict_diff, f"< {CONFLICT_TOL_MPS2:g}",
              conflict_diff < CONFLICT_TOL_MPS2),
        Check("max |conflict numba - numpy fallback| m/s^2", fallback_diff, "< 1e-9",
              fallback_diff < 1e-9),
    ]


def case_nonlinear(quick=False):
    from kinetosis_ros.models.severity import severity_score
    from kinetosis_ros.models.svc_nonlinear import NonlinearSVC

    inputs = stream_inputs()
    T = inputs.n_samples
    model = NonlinearSVC()
    warm_up_s, (ours_s, ours_all, ours) = time_model_on_stream(model, inputs, "nonlinear")

    # Baseline: solve_ivp on the same equations, from the same initial state.
    slice_s = 300.0 if quick else DURATION_S
    n = int(round(slice_s * RATE_HZ)) + 1
    part = inputs.take(slice(0, n))
    x0 = model.initial_state(part).x
    log(f"nonlinear: solve_ivp RK45 baseline on {slice_s:.0f} s of data")
    t0 = time.perf_counter()
    conflict_ref, n_eval = solve_ivp_conflict(part, DT_S, model.params, x0)
    fmss_ref, _ = severity_score(conflict_ref, DT_S, model.params.severity)
    baseline_slice_s = time.perf_counter() - t0
    baseline_s = baseline_slice_s * (T - 1) / (n - 1)   # per-sample scaling to the full hour

    fmss_diff = float(np.max(np.abs(ours.fmss[:n] - fmss_ref)))
    conflict_diff = float(np.max(np.abs(ours.conflict_head[:n] - conflict_ref)))

    # The pure numpy fallback must agree with the kernel (a short stretch: it loops in Python).
    n_np = int(round((20.0 if quick else 60.0) * RATE_HZ)) + 1
    fallback = NonlinearSVC(use_numba=False).simulate(inputs.take(slice(0, n_np)), DT_S)
    fallback_diff = float(np.max(np.abs(fallback.conflict_head - ours.conflict_head[:n_np])))

    ratio = baseline_s / ours_s
    realtime = DURATION_S / ours_s
    checks = solve_ivp_checks(ratio, realtime, ("FMSS", fmss_diff, FMSS_TOL), conflict_diff,
                              fallback_diff)
    try:
        compile_s = cold_compile_s()
    except Exception as exc:  # reported, not a target
        log(f"nonlinear: cold compile probe failed: {exc}")
        compile_s = None
    extra = {
        "samples": T, "duration_s": DURATION_S, "rate_hz": RATE_HZ,
        "realtime_factor": realtime,
        "ours_all_s": ours_all,
        "numba": model.use_numba,
        "warm_up_s": warm_up_s,
        "numba_compile_cold_s": compile_s,
        "inputs_from_imu_s": _DATA.get("inputs_from_imu_s"),
        "baseline_rhs_evaluations": n_eval,
        "baseline_rtol": 1e-6,
        "fmss_final_ours": float(ours.fmss[-1]),
        "fmss_final_compared": float(fmss_ref[-1]),
        "fmss_max_abs_diff": fmss_diff,
        "conflict_max_abs_diff_mps2": conflict_diff,
        "numpy_fallback_samples": n_np,
        "numpy_fallback_max_conflict_diff_mps2": fallback_diff,
    }
    if n < T:
        extra["baseline_extrapolated_from_s"] = slice_s
        extra["baseline_measured_s"] = baseline_slice_s
    return case_result("nonlinear_vs_solve_ivp", ours_s, baseline_s, ratio,
                       ">= 100x solve_ivp (FMSS diff < 1e-3), >= 10000x real time", checks,
                       ratio_definition="baseline_s / ours_s", **extra)


# ---------------------------------------------------------------------------------------------
# Case 2
# ---------------------------------------------------------------------------------------------
def lsim_conflict(inputs, dt_s, params):
    """Linear conflict (T, 3) from ``scipy.signal.lsim`` of the full linearisation (21 states).

    Starts adapted to the first sample (as :class:`LinearSVC` does).  Every conflict output
    has zero DC gain (the integrated conflict ``dv_I`` forces it to zero), so that is the response
    to ``u - u[0]`` from rest (A_MS itself is singular: no unique steady state to start from).
    """
    from scipy import signal

    from kinetosis_ros.models.frames import body_from_head
    from kinetosis_ros.models.svc_linear import analytic_matrices, output_matrix

    A, B = analytic_matrices(params)
    C = output_matrix()
    u = np.concatenate([inputs.a_body, inputs.euler_body,
                        body_from_head(inputs.omega_head)], axis=-1)
    t = np.arange(u.shape[0]) * dt_s
    _, y, _ = signal.lsim((A, B, C, np.zeros((3, 9))), u - u[0], t, interp=True)
    return y


def case_linear(quick=False):
    from kinetosis_ros.models.severity import severity_score
    from kinetosis_ros.models.svc_linear import LinearSVC
    from kinetosis_ros.models.svc_nonlinear import NonlinearSVC

    inputs = stream_inputs()
    linear, nonlinear = LinearSVC(), NonlinearSVC()
    linear.simulate(inputs.take(slice(0, 100)), DT_S)
    nonlinear.simulate(inputs.take(slice(0, 100)), DT_S)
    # Interleave the two so that both see the same machine load; keep the minimum of each.
    lin_times, nl_times = [], []
    for _ in range(5):
        lin_s, _, res_lin = time_min(lambda: linear.simulate(inputs, DT_S), repeats=3)
        nl_s, _, _ = time_min(lambda: nonlinear.simulate(inputs, DT_S), repeats=1)
        lin_times.append(lin_s)
        nl_times.append(nl_s)
    ours_s, baseline_s = min(lin_times), min(nl_times)

    # Reference: lsim of the 21-state linearisation on (a shorter stretch of) the same data.
    n = inputs.n_samples if not quick else int(round(600.0 * RATE_HZ)) + 1
    log(f"linear: lsim reference over {(n - 1) * DT_S:.0f} s")
    conflict_ref = lsim_conflict(inputs.take(slice(0, n)), DT_S, linear.params)
    fmss_ref, _ = severity_score(conflict_ref, DT_S, linear.params.severity)
    conflict_diff = float(np.max(np.abs(res_lin.conflict_head[:n] - conflict_ref)))
    fmss_diff = float(np.max(np.abs(res_lin.fmss[:n] - fmss_ref)))
    ratio = baseline_s / ours_s
    checks = [
        Check("speed-up vs our nonlinear path", ratio, ">= 10", ratio >= 10.0),
        Check("max |conflict linear - lsim(A_MS, B_MS)| m/s^2", conflict_diff, "< 1e-6",
              conflict_diff < 1e-6),
        Check("max |FMSS linear - lsim(A_MS, B_MS)|", fmss_diff, f"< {FMSS_TOL:g}",
              fmss_diff < FMSS_TOL),
    ]
    return case_result(
        "linear_vs_nonlinear", ours_s, baseline_s, ratio, ">= 10x our nonlinear path", checks,
        ratio_definition="baseline_s / ours_s", samples=inputs.n_samples,
        linear_all_s=lin_times, nonlinear_all_s=nl_times, realtime_factor=DURATION_S / ours_s,
        reference="scipy.signal.lsim of svc_linear.analytic_matrices (21 states)",
        reference_samples=n, conflict_max_abs_diff_mps2=conflict_diff, fmss_max_abs_diff=fmss_diff,
        fmss_final_linear=float(res_lin.fmss[-1]))


# ---------------------------------------------------------------------------------------------
# Case: IN1 (issue 10)
# ---------------------------------------------------------------------------------------------
MSI_TOL_PCT = 5e-3
"""Largest MSI difference, percentage points, that counts as equal accuracy: the FMSS
tolerance scaled from the 0-20 scale to IN1's P = 85 %."""


def solve_ivp_in1_conflict(f_head, omega_head, dt_s, params, x0, rtol=1e-6):
    """IN1 conflict (T, 3) at the samples from ``solve_ivp`` RK45 on :func:`svc_in1.rhs_numpy`.
    Returns ``(conflict, n_rhs)``."""
    from kinetosis_ros.models.svc_in1 import STATE_SLICES, rhs_numpy

    def rhs(x, ui):
        return rhs_numpy(x[None], ui[None, 0:3], ui[None, 3:6], params)[0]

    y, n_eval = solve_ivp_states(np.concatenate([f_head, omega_head], axis=-1), dt_s, rhs, x0, rtol)
    return y[:, STATE_SLICES["v"]] - y[:, STATE_SLICES["v_hat"]], n_eval


def case_in1(quick=False):
    from kinetosis_ros.models.frames import specific_force_head
    from kinetosis_ros.models.severity import severity_score
    from kinetosis_ros.models.svc_in1 import IN1SVC

    inputs = stream_inputs()
    T = inputs.n_samples
    model = IN1SVC()
    warm_up_s, (ours_s, ours_all, ours) = time_model_on_stream(model, inputs, "in1")

    slice_s = 300.0 if quick else DURATION_S
    n = int(round(slice_s * RATE_HZ)) + 1
    f = specific_force_head(inputs.a_head[:n], model.params.g_mps2)
    w = inputs.omega_head[:n]
    x0 = model.initial_state(f, w).x
    log(f"in1: solve_ivp RK45 baseline on {slice_s:.0f} s of data")
    t0 = time.perf_counter()
    conflict_ref, n_eval = solve_ivp_in1_conflict(f, w, DT_S, model.params, x0)
    msi_ref, _ = severity_score(conflict_ref, DT_S, model.params.severity)
    baseline_slice_s = time.perf_counter() - t0
    baseline_s = baseline_slice_s * (T - 1) / (n - 1)

    msi_diff = float(np.max(np.abs(ours.msi_pct[:n] - msi_ref)))
    conflict_diff = float(np.max(np.abs(ours.conflict_head[:n] - conflict_ref)))
    n_np = int(round((20.0 if quick else 60.0) * RATE_HZ)) + 1
    fallback = IN1SVC(use_numba=False).simulate(inputs.take(slice(0, n_np)), DT_S)
    fallback_diff = float(np.max(np.abs(fallback.conflict_head - ours.conflict_head[:n_np])))

    ratio = baseline_s / ours_s
    realtime = DURATION_S / ours_s
    checks = solve_ivp_checks(ratio, realtime, ("MSI %", msi_diff, MSI_TOL_PCT), conflict_diff,
                              fallback_diff)
    extra = {
        "samples": T, "duration_s": DURATION_S, "rate_hz": RATE_HZ, "realtime_factor": realtime,
        "ours_all_s": ours_all, "numba": model.use_numba, "warm_up_s": warm_up_s,
        "baseline_rhs_evaluations": n_eval, "baseline_rtol": 1e-6,
        "msi_final_pct_ours": float(ours.msi_pct[-1]), "msi_final_pct_compared": float(msi_ref[-1]),
        "msi_max_abs_diff_pct": msi_diff, "conflict_max_abs_diff_mps2": conflict_diff,
        "numpy_fallback_samples": n_np, "numpy_fallback_max_conflict_diff_mps2": fallback_diff,
    }
    if n < T:
        extra["baseline_extrapolated_from_s"] = slice_s
        extra["baseline_measured_s"] = baseline_slice_s
    return case_result("in1_vs_solve_ivp", ours_s, baseline_s, ratio,
                       ">= 100x solve_ivp (MSI diff < 5e-3 %), >= 10000x real time", checks,
                       ratio_definition="baseline_s / ours_s", **extra)
