"""Nonlinear 6-DOF SVC model: integration, independent paths, streaming, bad input (SPEC §2)."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinetosis_ros.errors import InputError
from kinetosis_ros.models.frames import HeadInputs, head_inputs_from_body_states
from kinetosis_ros.models.parameters import SVCParams
from kinetosis_ros.models.svc_linear import LinearSVC
from kinetosis_ros.models.svc_nonlinear import NonlinearSVC, equilibrium_state, rhs_numpy
from kinetosis_ros.models.sweeps import pitch_rate_sine_inputs
from motion import sine_motion

COMPONENTS = {0: [(0.6, 0.08)], 1: [(0.5, 0.12)], 2: [(0.6, 0.18)], 6: [(0.12, 0.16)],
              7: [(0.10, 0.21)], 8: [(0.3, 0.05)]}


def motion_inputs(rate_hz, duration_s=240.0, components=COMPONENTS, seed=5):
    dt = 1.0 / rate_hz
    t = np.arange(0.0, duration_s + 0.5 * dt, dt)
    x, xdot = sine_motion(t, components, seed=seed)
    return head_inputs_from_body_states(x, xdot), dt


def test_result_does_not_depend_on_sample_rate_100_vs_400_hz():
    # Issue 2: fixed-step integration, the result must not depend on the step beyond a tolerance.
    slow, dt_slow = motion_inputs(100.0)
    fast, dt_fast = motion_inputs(400.0)
    r_slow = NonlinearSVC().simulate(slow, dt_slow)
    r_fast = NonlinearSVC().simulate(fast, dt_fast)
    assert r_slow.fmss[-1] > 0.05
    assert r_fast.fmss[-1] == pytest.approx(r_slow.fmss[-1], rel=1e-4)
    np.testing.assert_allclose(r_fast.conflict_head[::4], r_slow.conflict_head, atol=2e-4)


def test_compiled_kernel_equals_numpy_equations():
    inputs, dt = motion_inputs(50.0, duration_s=60.0)
    fast = NonlinearSVC(use_numba=True).simulate(inputs, dt)
    reference = NonlinearSVC(use_numba=False).simulate(inputs, dt)
    np.testing.assert_allclose(fast.conflict_head, reference.conflict_head, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(fast.state.x, reference.state.x, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("continuing", [False, True], ids=["first chunk", "continuing"])
def test_stacked_inputs_compiled_fill_equals_numpy(monkeypatch, continuing):
    """The model's input layout [a, omega, gravity] (with the last sample first when a stream
    continues) filled by the compiled kernel equals numpy's strided copy, broadcast views too."""
    from kinetosis_ros.models import svc_nonlinear

    if not svc_nonlinear.numba_wanted():
        pytest.skip("numba is not installed: only the numpy path runs")
    rng = np.random.default_rng(3)
    a = rng.normal(size=(5, 40, 3))
    shared = [np.broadcast_to(rng.normal(size=(40, 3)), (5, 40, 3)) for _ in range(3)]
    inputs = HeadInputs(a, *shared, a)
    before = rng.normal(size=(5, 9)) if continuing else None
    compiled = svc_nonlinear._stack_inputs(inputs, before)
    monkeypatch.setattr(svc_nonlinear, "numba_wanted", lambda: False)
    numpy_path = svc_nonlinear._stack_inputs(inputs, before)
    np.testing.assert_array_equal(compiled, numpy_path)
    assert compiled.shape == (5, 40 + continuing, 9)
    np.testing.assert_array_equal(compiled[:, int(continuing):, 3:6], shared[0])


def test_rk4_agrees_with_adaptive_reference_solver():
    # Independent integrator: scipy's DOP853 at tight tolerance on the same equations.
    from scipy.integrate import solve_ivp

    inputs, dt = motion_inputs(100.0, duration_s=30.0)
    params = SVCParams()
    u = np.concatenate([inputs.a_head, inputs.omega_head, inputs.gravity_head], axis=-1)
    t = np.arange(u.shape[0]) * dt

    def rhs(time, x):
        ui = np.array([np.interp(time, t, u[:, j]) for j in range(9)])[None]
        return rhs_numpy(x[None], ui[:, 0:3], ui[:, 3:6], ui[:, 6:9], params)[0]

    x0 = equilibrium_state(u[0, 0:3], u[0, 3:6], u[0, 6:9], params)
    ref = solve_ivp(rhs, (0, t[-1]), x0, method="DOP853", rtol=1e-10, atol=1e-12, t_eval=t[::100],
                    max_step=dt)
    ours = NonlinearSVC(params).simulate(inputs, dt)
    conflict_ref = ref.y[0:3].T - ref.y[3:6].T
    np.testing.assert_allclose(ours.conflict_head[::100], conflict_ref, atol=1e-6)


def test_linear_and_nonlinear_agree_for_pure_translation():
    # Paper: "for translational movements, without rotations, the calculations of both models are
    # identical".
    translation = {0: [(1.0, 0.2)], 1: [(0.8, 0.15)], 2: [(1.2, 0.25)]}
    inputs, dt = motion_inputs(100.0, duration_s=600.0, components=translation)
    assert np.abs(inputs.omega_head).max() == 0.0
    nl = NonlinearSVC().simulate(inputs, dt)
    lin = LinearSVC().simulate(inputs, dt)
    assert nl.fmss[-1] > 0.5
    np.testing.assert_allclose(lin.conflict_head, nl.conflict_head, atol=1e-5)
    assert lin.fmss[-1] == pytest.approx(nl.fmss[-1], rel=1e-4)


@pytest.mark.parametrize("amplitude_rad_s", [0.02, 0.2])
def test_linear_model_sees_more_conflict_than_nonlinear_under_pure_rotation(amplitude_rad_s):
    # Rotation with the specific force following the body (a = 0, as in Fig. 3): at the
    # gravity-adapted state the canal term -omega_s x v is first order in the rate, so even small
    # rotations give the nonlinear model less conflict than the linearisation at x = 0
    # (paper Fig. 3: the linear model predicts higher FMSS, at every amplitude tried).
    inputs = pitch_rate_sine_inputs([0.18], amplitude_rad_s, 300.0, 0.01)
    nl = NonlinearSVC().simulate(inputs, 0.01).conflict_head[0, :, 0]
    lin = LinearSVC().simulate(inputs, 0.01).conflict_head[0, :, 0]
    assert np.abs(lin[-6000:]).max() > 1.2 * np.abs(nl[-6000:]).max()


def test_streamed_chunks_equal_one_run():
    inputs, dt = motion_inputs(100.0, duration_s=60.0)
    for model in (NonlinearSVC(), LinearSVC()):
        whole = model.simulate(inputs, dt)
        state, parts = None, []
        for chunk in np.array_split(np.arange(inputs.n_samples), 7):
            res = model.simulate(inputs.take(slice(chunk[0], chunk[-1] + 1)), dt, state)
            state = res.state
            parts.append(res.fmss)
        np.testing.assert_allclose(np.concatenate(parts), whole.fmss, rtol=1e-9, atol=1e-12)


def test_batch_axes_run_together_and_match_single_runs():
    a, dt = motion_inputs(50.0, duration_s=60.0, seed=1)
    b, _ = motion_inputs(50.0, duration_s=60.0, seed=2)
    stacked = HeadInputs(*(np.stack([getattr(a, f), getattr(b, f)]) for f in
                           ("a_head", "omega_head", "gravity_head", "euler_body", "a_body")))
    batch = NonlinearSVC().simulate(stacked, dt)
    np.testing.assert_allclose(batch.fmss[0], NonlinearSVC().simulate(a, dt).fmss, rtol=1e-12)
    np.testing.assert_allclose(batch.fmss[1], NonlinearSVC().simulate(b, dt).fmss, rtol=1e-12)


def test_upright_at_rest_produces_no_conflict_and_no_sickness():
    inputs, dt = motion_inputs(20.0, duration_s=100.0, components={})
    for model in (NonlinearSVC(), LinearSVC()):
        res = model.simulate(inputs, dt)
        assert np.abs(res.conflict_head).max() < 1e-12 and res.fmss.max() < 1e-12


def test_fmss_stays_within_its_scale_under_violent_motion():
    violent = {2: [(20.0, 0.2)], 6: [(1.5, 0.2)], 7: [(1.2, 0.17)]}
    inputs, dt = motion_inputs(50.0, duration_s=3600.0, components=violent)
    for model in (NonlinearSVC(), LinearSVC()):
        fmss = model.simulate(inputs, dt).fmss
        assert fmss.min() >= 0.0 and fmss.max() <= 20.0
        assert fmss[-1] > 10.0  # a saturated Hill term drives FMSS toward 20 (0.5 P after 1200 s)


def test_bad_inputs_raise_clear_errors():
    inputs, dt = motion_inputs(20.0, duration_s=5.0)
    model = NonlinearSVC()
    a = inputs.a_head.copy()
    a[7, 2] = np.nan
    bad = HeadInputs(a, inputs.omega_head, inputs.gravity_head, inputs.euler_body, inputs.a_body)
    with pytest.raises(InputError, match="a_head has 1 non-finite sample"):
        model.simulate(bad, dt)
    with pytest.raises(InputError, match="sample interval"):
        model.simulate(inputs, 0.0)
    with pytest.raises(InputError, match="shape"):
        HeadInputs(inputs.a_head[:, :2], inputs.omega_head, inputs.gravity_head, inputs.euler_body, inputs.a_body)
    with pytest.raises(InputError, match="HeadInputs"):
        model.simulate(np.zeros((10, 3)), dt)
    res = model.simulate(inputs, dt)
    with pytest.raises(InputError, match="batch shape"):
        model.simulate(HeadInputs(*(np.stack([getattr(inputs, f)] * 2) for f in
                                    ("a_head", "omega_head", "gravity_head", "euler_body", "a_body"))),
                       dt, res.state)


def test_linear_compiled_pass_equals_scipy_filters_for_batches_and_streams():
    a, dt = motion_inputs(50.0, duration_s=120.0, seed=1)
    b, _ = motion_inputs(50.0, duration_s=120.0, seed=2)
    stacked = HeadInputs(*(np.stack([getattr(a, f), getattr(b, f)]) for f in
                           ("a_head", "omega_head", "gravity_head", "euler_body", "a_body")))
    fast, reference = LinearSVC(use_numba=True), LinearSVC(use_numba=False)
    r_fast, r_ref = fast.simulate(stacked, dt), reference.simulate(stacked, dt)
    np.testing.assert_allclose(r_fast.conflict_head, r_ref.conflict_head, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(r_fast.fmss, r_ref.fmss, rtol=1e-9, atol=1e-14)
    # A stream started on one path continues on the other: the states are the same objects.
    half = a.n_samples // 2
    first = fast.simulate(a.take(slice(0, half)), dt)
    rest = reference.simulate(a.take(slice(half, None)), dt, first.state)
    np.testing.assert_allclose(np.concatenate([first.fmss, rest.fmss]),
                               reference.simulate(a, dt).fmss, rtol=1e-9, atol=1e-14)


@settings(max_examples=60, deadline=None)
@given(stream=st.integers(0, 1), sample=st.integers(0, 99), field=st.sampled_from(
    ["a_body", "euler_body"]), axis=st.integers(0, 2),
    value=st.sampled_from([np.nan, np.inf, -np.inf, 1e200]))
def test_linear_paths_refuse_the_same_bad_sample_anywhere(stream, sample, field, axis, value):
    """One non-finite value (or one so large that the conflict overflows) anywhere in either
    stream of a batch: both paths raise InputError, naming the field when it is not finite;
    never a NaN FMSS."""
    a, dt = motion_inputs(20.0, duration_s=4.95, seed=3)
    fields = {f: np.stack([getattr(a, f)] * 2) for f in
              ("a_head", "omega_head", "gravity_head", "euler_body", "a_body")}
    fields[field][stream, sample, axis] = value
    bad = HeadInputs(**fields)
    match = f"{field} has 1 non-finite" if not np.isfinite(value) else "overflow"
    for model in (LinearSVC(use_numba=True), LinearSVC(use_numba=False)):
        if field == "euler_body" and axis == 2 and np.isfinite(value):   # yaw: not read
            assert np.all(np.isfinite(model.simulate(bad, dt).fmss))
            continue
        with pytest.raises(InputError, match=match):
            model.simulate(bad, dt)
    fields[field][stream, sample, axis] = getattr(a, field)[sample, axis]   # clean again
    assert np.all(np.isfinite(LinearSVC(use_numba=True).simulate(HeadInputs(**fields), dt).fmss))
