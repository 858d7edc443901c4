"""IN1 6-DOF SVC model: the public reference's numbers, analytic results, independent paths.

Reference figures (issue 10): the authors' MATLAB reference (wachan459/6DoF-SVC_model-IN1_
Vestibular, run in GNU Octave; forward Euler at 0.01 s from the adapted state) gives
  A: f_z = 9.81 + 9.81 sqrt(2) 0.234 sin(2 pi 0.2 t), 2 h -> MSI 70.99 %
  B: f_z = 9.81 + 1.0 sin(2 pi 0.1 t), 1 h              -> MSI 3.285 %
The full runs take about a second each with the compiled kernel, so they run in CI.
"""
import numpy as np
import pytest

from kinetosis_ros.errors import InputError
from kinetosis_ros.models.frames import head_inputs_from_body_states, head_inputs_from_imu
from kinetosis_ros.models.parameters import IN1Params
from kinetosis_ros.models.svc_in1 import IN1SVC, STATE_SLICES, equilibrium_state, rhs_numpy
from kinetosis_ros.models.jit import numba_installed
from motion import sine_motion

DT = 0.01
REFERENCE_MSI_PCT = {"A": 70.99, "B": 3.285}
CASES = {  # name: (duration s, f_z amplitude m/s^2, frequency Hz)
    "A": (7200.0, 9.81 * np.sqrt(2) * 0.234, 0.2),
    "B": (3600.0, 1.0, 0.1),
}
needs_numba = pytest.mark.skipif(not numba_installed(), reason="numba is not installed")


def vertical_case(name, duration_s=None):
    T, amplitude, freq = CASES[name]
    t = np.arange(0.0, (duration_s or T) + 0.5 * DT, DT)
    f = np.zeros((t.size, 3))
    f[:, 2] = 9.81 + amplitude * np.sin(2 * np.pi * freq * t)
    return t, f, np.zeros_like(f)


def six_dof_inputs(rate_hz=50.0, duration_s=60.0, seed=3):
    """Specific force and rates of a rigid-body motion with every axis excited."""
    components = {0: [(0.6, 0.08)], 1: [(0.5, 0.12)], 2: [(0.6, 0.18)], 3: [(0.05, 0.2)],
                  4: [(0.06, 0.15)], 5: [(0.04, 0.1)], 6: [(0.12, 0.16)], 7: [(0.10, 0.21)],
                  8: [(0.3, 0.05)]}
    dt = 1.0 / rate_hz
    t = np.arange(0.0, duration_s + 0.5 * dt, dt)
    x, xdot = sine_motion(t, components, seed=seed)
    inputs = head_inputs_from_body_states(x, xdot)
    return inputs, dt


def analytic_vertical_msi(amplitude, freq, duration_s, params=IN1Params()):
    """MSI after a vertical specific-force sine, from the linear steady state of IN1.

    Without rotation IN1 is linear; the vertical conflict is
    ``dv/df = (1 - K_a) s / ((1 + K_ac) tau s^2 + s + K_vc)`` (from the equations in
    svc_in1), so ``dv = C sin(.)`` with ``C = amplitude |G(j w)|``; the Hill drive of a sine has
    the mean ``1 - b / sqrt(b^2 + C^2)`` and the lag ``1/(tau_I s + 1)^2`` turns a constant
    drive switched on at 0 into ``1 - (1 + t/tau_I) exp(-t/tau_I)`` of it (ripple and the start
    transient are below 0.1 %).
    """
    p = params
    s = 2j * np.pi * freq
    gain = abs((1 - p.K_a) * s / ((1 + p.K_ac) * p.tau_s * s * s + s + p.K_vc))
    C, b = amplitude * gain, p.severity.b_mps2
    r = duration_s / p.severity.tau_I_s
    return p.severity.P * (1 - b / np.hypot(b, C)) * (1 - (1 + r) * np.exp(-r))


@pytest.mark.parametrize("name", ["A", "B"])
def test_euler_reproduces_the_public_matlab_reference(name):
    # Same method as the reference (forward Euler, input held over the 0.01 s step): 0.1 %.
    t, f, w = vertical_case(name)
    msi = IN1SVC(integrator="euler").simulate_specific_force(f, w, DT).msi_pct[-1]
    assert msi == pytest.approx(REFERENCE_MSI_PCT[name], rel=1e-3)


@pytest.mark.parametrize("name", ["A", "B"])
def test_rk4_default_is_within_2_percent_of_the_reference(name):
    t, f, w = vertical_case(name)
    msi = IN1SVC().simulate_specific_force(f, w, DT).msi_pct[-1]
    assert msi == pytest.approx(REFERENCE_MSI_PCT[name], rel=0.02)


@pytest.mark.parametrize("name", ["A", "B"])
def test_rk4_matches_the_analytic_steady_state_msi(name):
    # The converged solution of the ODE: RK4 agrees with the analytic value to 0.2 %, while the
    # reference's Euler step overshoots it by ~1 % on A (the 2 % tolerance of the issue).
    T, amplitude, freq = CASES[name]
    t, f, w = vertical_case(name)
    msi = IN1SVC().simulate_specific_force(f, w, DT).msi_pct[-1]
    assert msi == pytest.approx(analytic_vertical_msi(amplitude, freq, T), rel=2e-3)


def test_rk4_is_converged_at_the_default_step():
    t, f, w = vertical_case("A", duration_s=600.0)
    coarse = IN1SVC().simulate_specific_force(f, w, DT)
    fine = IN1SVC(max_step_s=DT / 4).simulate_specific_force(f, w, DT)
    np.testing.assert_allclose(coarse.conflict_head, fine.conflict_head, atol=1e-6)
    assert coarse.msi_pct[-1] == pytest.approx(fine.msi_pct[-1], rel=1e-5)


def test_steady_conflict_amplitude_is_the_analytic_gain():
    p = IN1Params()
    t, f, w = vertical_case("B", duration_s=300.0)
    conflict = IN1SVC().simulate_specific_force(f, w, DT).conflict_head
    s = 2j * np.pi * 0.1
    expected = abs((1 - p.K_a) * s / ((1 + p.K_ac) * p.tau_s * s * s + s + p.K_vc))
    assert np.abs(conflict[-2000:, 2]).max() == pytest.approx(expected, rel=1e-3)
    assert np.abs(conflict[:, :2]).max() < 1e-12


@pytest.mark.parametrize("tilt_rad", [0.0, 0.3, 1.2, np.pi - 0.2])
def test_static_tilt_is_an_exact_equilibrium(tilt_rad):
    # Any constant specific-force direction: zero conflict, zero MSI for ever.
    n = 60_000
    f = np.tile([9.81 * np.sin(tilt_rad), -3.0 * np.sin(tilt_rad), 9.81 * np.cos(tilt_rad)], (n, 1))
    res = IN1SVC().simulate_specific_force(f, np.zeros_like(f), DT)
    assert np.abs(res.conflict_head).max() < 1e-10
    assert res.msi_pct.max() < 1e-12


def test_equilibrium_is_a_fixed_point_also_with_rotation_about_the_vertical():
    rng = np.random.default_rng(0)
    f = rng.normal(size=(5, 3)) * 6.0
    omega = 0.3 * f / np.linalg.norm(f, axis=-1, keepdims=True)   # omega parallel to f
    x0 = equilibrium_state(f, omega, IN1Params())
    np.testing.assert_allclose(rhs_numpy(x0, f, omega, IN1Params()), 0.0, atol=1e-12)
    g = x0[:, STATE_SLICES["g"]]
    np.testing.assert_allclose(np.linalg.norm(g, axis=-1), 9.81)


def test_steady_yaw_rotation_upright_gives_no_conflict():
    n = 30_000
    f = np.tile([0.0, 0.0, 9.81], (n, 1))
    w = np.tile([0.0, 0.0, 0.5], (n, 1))
    res = IN1SVC().simulate_specific_force(f, w, DT)
    assert np.abs(res.conflict_head).max() < 1e-10


def test_gravity_estimate_follows_a_pure_rotation_so_inertial_acceleration_stays_zero():
    # Pitch about the head with no translation: the accelerometer reads the rotating gravity;
    # IN1's g state rotates with the rates and stays equal to it (a = f - g = 0).
    t = np.arange(0.0, 120.0 + DT / 2, DT)
    q = 0.2 * np.sin(2 * np.pi * 0.2 * t)
    theta = 0.2 / (2 * np.pi * 0.2) * (1 - np.cos(2 * np.pi * 0.2 * t))
    f = 9.81 * np.column_stack([-np.sin(theta), np.zeros_like(t), np.cos(theta)])
    w = np.column_stack([np.zeros_like(t), q, np.zeros_like(t)])   # +y (left) rate pitches nose down
    res = IN1SVC(max_step_s=DT / 4).simulate_specific_force(f, w, DT)
    g_end = res.state.x[STATE_SLICES["g"]]
    np.testing.assert_allclose(g_end, f[-1], atol=2e-5)
    assert np.abs(res.conflict_head).max() > 0.05   # the tilt does provoke a conflict


def test_imu_path_and_state_path_give_the_same_msi():
    from kinetosis_ros.models.frames import imu_from_body_states

    components = {0: [(0.6, 0.08)], 3: [(0.05, 0.2)], 6: [(0.12, 0.16)], 7: [(0.10, 0.21)]}
    t = np.arange(0.0, 120.0 + 0.01, 0.02)
    x, xdot = sine_motion(t, components, seed=1)
    state_path = IN1SVC().simulate(head_inputs_from_body_states(x, xdot), 0.02)
    imu_path = IN1SVC().simulate(head_inputs_from_imu(*imu_from_body_states(x, xdot)), 0.02)
    np.testing.assert_allclose(imu_path.conflict_head, state_path.conflict_head, atol=1e-9)
    assert state_path.msi_pct[-1] > 0.01


@needs_numba
@pytest.mark.parametrize("integrator", ["rk4", "euler"])
def test_compiled_kernel_equals_numpy_equations(integrator):
    inputs, dt = six_dof_inputs(duration_s=60.0)
    fast = IN1SVC(integrator=integrator, use_numba=True).simulate(inputs, dt)
    reference = IN1SVC(integrator=integrator, use_numba=False).simulate(inputs, dt)
    assert np.abs(reference.conflict_head).max() > 0.1
    np.testing.assert_allclose(fast.conflict_head, reference.conflict_head, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(fast.state.x, reference.state.x, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(fast.msi_pct, reference.msi_pct, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("use_numba", [True, False] if numba_installed() else [False])
def test_chunked_stream_equals_one_run(use_numba):
    inputs, dt = six_dof_inputs(duration_s=40.0)
    model = IN1SVC(use_numba=use_numba)
    whole = model.simulate(inputs, dt)
    state, conflict, msi = None, [], []
    bounds = [0, 1, 2, 77, 500, 1201, inputs.n_samples]
    for a, b in zip(bounds[:-1], bounds[1:]):
        part = model.simulate(inputs.take(slice(a, b)), dt, state)
        state = part.state
        conflict.append(part.conflict_head)
        msi.append(part.msi_pct)
    np.testing.assert_allclose(np.concatenate(conflict), whole.conflict_head, rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.concatenate(msi), whole.msi_pct, rtol=1e-12, atol=1e-15)


def test_batch_equals_streams_one_by_one():
    # Large enough (B x T > 20000) for the parallel kernel.
    runs = [six_dof_inputs(duration_s=120.0, seed=s) for s in (1, 2, 3)]
    dt = runs[0][1]
    f = np.stack([r[0].a_head for r in runs]) + np.array([0.0, 0.0, 9.81])
    w = np.stack([r[0].omega_head for r in runs])
    batch = IN1SVC().simulate_specific_force(f, w, dt)
    for i in range(3):
        one = IN1SVC().simulate_specific_force(f[i], w[i], dt)
        np.testing.assert_allclose(batch.conflict_head[i], one.conflict_head, rtol=0, atol=1e-13)
        np.testing.assert_allclose(batch.msi_pct[i], one.msi_pct, rtol=1e-12, atol=1e-15)


def test_rk4_agrees_with_an_adaptive_solver_on_the_same_equations():
    from scipy.integrate import solve_ivp

    inputs, dt = six_dof_inputs(rate_hz=100.0, duration_s=30.0)
    f = inputs.a_head + np.array([0.0, 0.0, 9.81])
    w = inputs.omega_head
    u = np.concatenate([f, w], axis=-1)
    t = np.arange(u.shape[0]) * dt
    params = IN1Params()

    def rhs(time, x):
        ui = np.array([np.interp(time, t, u[:, j]) for j in range(6)])[None]
        return rhs_numpy(x[None], ui[:, 0:3], ui[:, 3:6], params)[0]

    x0 = equilibrium_state(f[0], w[0], params)
    ref = solve_ivp(rhs, (0, t[-1]), x0, method="DOP853", rtol=1e-10, atol=1e-12, t_eval=t[::100],
                    max_step=dt)
    ours = IN1SVC(params).simulate_specific_force(f, w, dt)
    conflict_ref = ref.y[0:3].T - ref.y[3:6].T
    assert np.abs(conflict_ref).max() > 0.1
    np.testing.assert_allclose(ours.conflict_head[::100], conflict_ref, atol=1e-6)


def test_head_inputs_read_as_accelerometer_specific_force():
    inputs, dt = six_dof_inputs(duration_s=20.0)
    via_inputs = IN1SVC().simulate(inputs, dt)
    direct = IN1SVC().simulate_specific_force(inputs.a_head + np.array([0.0, 0.0, 9.81]),
                                              inputs.omega_head, dt)
    np.testing.assert_array_equal(via_inputs.msi_pct, direct.msi_pct)


def test_bad_input_raises_input_error_naming_the_problem():
    f = np.tile([0.0, 0.0, 9.81], (10, 1))
    w = np.zeros_like(f)
    model = IN1SVC()
    bad = f.copy()
    bad[4, 1] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        model.simulate_specific_force(bad, w, DT)
    with pytest.raises(InputError, match="zero magnitude"):
        model.simulate_specific_force(np.zeros_like(f), w, DT)
    with pytest.raises(InputError, match="one shape"):
        model.simulate_specific_force(f, w[:5], DT)
    with pytest.raises(InputError, match="positive"):
        model.simulate_specific_force(f, w, 0.0)
    with pytest.raises(InputError, match="integrator"):
        IN1SVC(integrator="rk45")


def test_parameters_are_the_published_in1_set():
    p = IN1Params()
    published = dict(K_a=0.1, K_omega=0.1, K_omegac=10.0, K_vc=5.0, K_ac=0.5, tau_d_s=7.0,
                     tau_a_s=190.0, tau_s=2.0)
    assert {k: getattr(p, k) for k in published} == published
    assert (p.severity.P, p.severity.tau_I_s, p.severity.b_mps2, p.severity.n) == (85.0, 720.0, 0.5, 2.0)


def test_vertical_sweep_peak_is_the_analytic_gain_peak():
    # IN1's MSI after a vertical sine grows with the conflict gain |G(j w)| (analytic, see
    # analytic_vertical_msi), so the refined sweep peak is the gain's peak; the paper's model
    # peaks where its own |s / D_z(s)| does (SPEC §3).
    from kinetosis_ros.models.parameters import SVCParams
    from kinetosis_ros.models.sweeps import vertical_sweep

    p = IN1Params()
    w = np.linspace(0.5, 3.0, 200001)
    s = 1j * w
    gain = np.abs(s / ((1 + p.K_ac) * p.tau_s * s * s + s + p.K_vc))
    q = SVCParams()
    gain_paper = np.abs(s / (s * s + (1 / q.tau_z_s + q.K_ac) * s + q.K_vc / q.tau_z_s))
    res = vertical_sweep(np.geomspace(0.05, 1.0, 12), duration_s=900.0, dt_s=0.04)
    assert res.peak_hz["in1"] == pytest.approx(w[np.argmax(gain)] / (2 * np.pi), abs=0.004)
    assert res.peak_hz["nonlinear"] == pytest.approx(w[np.argmax(gain_paper)] / (2 * np.pi), abs=0.004)
    assert 0.16 <= res.peak_hz["in1"] <= 0.22
