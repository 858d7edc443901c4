"""Frames and the two input paths (SPEC §1)."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from kinetosis_ros.errors import InputError
from kinetosis_ros.models import frames
from kinetosis_ros.models.jit import numba_wanted
from kinetosis_ros.models.frames import body_state_from_odometry_scalar, imu_from_body_states
from kinetosis_ros.models.pipeline import fmss_from_body_states, fmss_from_imu
from motion import sine_motion


def test_gravity_in_head_matches_small_angle_form_of_spec():
    # SPEC §1: g_E ~ (-g theta, -g phi, -g) for small angles.
    phi, theta = 0.01, -0.02
    g_E = frames.gravity_head_from_euler(phi, theta)
    np.testing.assert_allclose(g_E, [-9.81 * theta, -9.81 * phi, -9.81], atol=3e-3)  # 2nd-order terms


def test_head_frame_flips_y_and_z_of_body_frame():
    np.testing.assert_array_equal(frames.omega_head_from_body_rates([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])


@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=1, max_dims=3).map(
    lambda shape: shape[:-1] + (3,)), elements=st.floats(allow_nan=True, allow_infinity=True)))
def test_the_flip_is_exactly_a_product_with_one_minus_one_minus_one(vector_frd):
    # the same numbers, signed zeros and infinities included; NaN stays NaN (its sign bit means
    # nothing, and x86 keeps it through a product where the negation flips it)
    got = frames.head_from_body(vector_frd)
    want = vector_frd * np.array([1.0, -1.0, -1.0])
    assert got.shape == want.shape
    np.testing.assert_array_equal(got, want)
    numbers = ~np.isnan(want)
    np.testing.assert_array_equal(np.signbit(got[numbers]), np.signbit(want[numbers]))
    assert not np.shares_memory(got, vector_frd)


def test_quaternion_euler_round_trip_over_all_attitudes():
    rng = np.random.default_rng(1)
    euler = np.column_stack([rng.uniform(-3, 3, 500), rng.uniform(-1.5, 1.5, 500), rng.uniform(-3, 3, 500)])
    q = frames.quaternion_enu_flu_from_euler(*euler.T)
    np.testing.assert_allclose(frames.euler_from_quaternion_enu_flu(q), euler, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)


def test_level_north_facing_body_is_ros_yaw_of_plus_90_degrees():
    # Heading north (psi = 0 in NED) is +90 deg about ENU z for a FLU base_link (REP-103).
    q = frames.quaternion_enu_flu_from_euler(0.0, 0.0, 0.0)
    np.testing.assert_allclose(q, [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)], atol=1e-12)


def test_half_turn_quaternions_are_exact():
    for R in (np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])):
        np.testing.assert_allclose(frames.rotation_matrix_from_quaternion(frames.quaternion_from_rotation_matrix(R)), R, atol=1e-12)


def test_ideal_imu_at_rest_reads_plus_g_up_rep145():
    x = np.zeros((1, 9))
    s, w, q = frames.imu_from_body_states(x, np.zeros((1, 9)))
    np.testing.assert_allclose(s, [[0, 0, 9.81]])
    inputs = frames.head_inputs_from_imu(s[None], w[None], q[None])
    np.testing.assert_allclose(inputs.a_head, 0.0, atol=1e-12)
    np.testing.assert_allclose(inputs.gravity_head, [[[0, 0, -9.81]]], atol=1e-12)


def test_state_path_perturbation_force_is_spec_form_at_hover():
    # SPEC §1: ds_f = (udot + g theta, vdot - g phi, wdot) for small angles at hover.
    x = np.zeros((1, 9))
    x[0, 6], x[0, 7] = 0.001, 0.002
    xdot = np.zeros((1, 9))
    xdot[0, :3] = [0.3, -0.2, 0.1]
    ds = frames.perturbation_specific_force_body(x, xdot)
    np.testing.assert_allclose(ds[0], [0.3 + 9.81 * 0.002, -0.2 - 9.81 * 0.001, 0.1], atol=1e-4)


@pytest.fixture(scope="module")
def flight_like_motion():
    dt = 0.01
    t = np.arange(0.0, 300.0, dt)
    comps = {0: [(0.5, 0.05)], 1: [(0.4, 0.07)], 2: [(0.3, 0.2)], 6: [(0.15, 0.15), (0.02, 0.4)],
             7: [(0.12, 0.22), (0.03, 0.09)], 8: [(0.2, 0.03)]}
    x, xdot = sine_motion(t, comps, seed=3)
    return dt, x, xdot


@pytest.mark.parametrize("model", ["nonlinear", "linear"])
def test_state_path_and_imu_path_give_same_fmss(flight_like_motion, model):
    # SPEC §1 / issue 2: both paths must agree within 1 % on the same motion.
    dt, x, xdot = flight_like_motion
    from_states = fmss_from_body_states(x, xdot, dt, model=model)
    s, w, q = frames.imu_from_body_states(x, xdot)
    from_imu = fmss_from_imu(s, w, q, dt, model=model)
    # After 300 s the 720 s lag has passed ~7 % of the drive: FMSS > 0.02 means a real conflict.
    assert from_states.fmss[-1] > 0.02, "motion must be provocative enough to test anything"
    assert from_imu.fmss[-1] == pytest.approx(from_states.fmss[-1], rel=0.01)
    np.testing.assert_allclose(from_imu.conflict_head, from_states.conflict_head, atol=1e-6)


def test_gravity_from_rates_eq3_matches_gravity_from_attitude(flight_like_motion):
    dt, x, xdot = flight_like_motion
    omega = frames.omega_head_from_body_rates(x[:3001, 3:6])
    g_att = frames.gravity_head_from_euler(x[:3001, 6], x[:3001, 7])
    g_rates = frames.gravity_head_from_rates(omega, dt, g_att[0])
    np.testing.assert_allclose(g_rates, g_att, atol=2e-3)


def test_bad_imu_inputs_are_named():
    s = np.zeros((10, 3)); w = np.zeros((10, 3)); q = np.tile([0, 0, 0, 1.0], (10, 1))
    s[4, 1] = np.nan
    with pytest.raises(InputError, match="specific force has 1 non-finite"):
        frames.head_inputs_from_imu(s, w, q)
    with pytest.raises(InputError, match="not unit quaternions"):
        frames.head_inputs_from_imu(np.zeros((10, 3)), w, np.zeros((10, 4)))
    with pytest.raises(InputError, match="shape"):
        frames.head_inputs_from_imu(np.zeros((10, 2)), w, q)
    with pytest.raises(InputError, match="disagree in shape"):
        frames.head_inputs_from_imu(np.zeros((9, 3)), w, q)


def test_bad_state_inputs_are_named():
    with pytest.raises(InputError, match=r"\(\.\.\., T, 9\)"):
        frames.head_inputs_from_body_states(np.zeros((5, 8)), np.zeros((5, 8)))
    x = np.zeros((5, 9)); x[2, 7] = np.inf
    with pytest.raises(InputError, match="non-finite"):
        frames.head_inputs_from_body_states(x, np.zeros((5, 9)))


def test_odometry_round_trip_gives_frd_states():
    """FRD states -> (FLU twist, ENU quaternion) -> body_state_from_odometry_scalar: identity."""
    from kinetosis_ros.models.frames import head_from_body, quaternion_enu_flu_from_euler

    x = np.array([1.0, -0.5, 0.2, 0.1, -0.05, 0.02, 0.3, -0.2, 1.0])
    q = quaternion_enu_flu_from_euler(x[6], x[7], x[8])
    np.testing.assert_allclose(body_state_from_odometry_scalar(
        head_from_body(x[:3]), head_from_body(x[3:6]), q), x, atol=1e-12)


def test_scalar_frame_conversions_equal_frames_module():
    """The nodes' one-sample conversions equal models.frames' vectorised ones (1e-12)."""
    from kinetosis_ros.models.frames import (euler_from_quaternion_enu_flu,
                                             quaternion_enu_flu_from_euler,
                                             rotation_matrix_from_quaternion)
    from kinetosis_ros.models.frames import (euler_from_quaternion_enu_flu_scalar,
                                             imu_from_body_state_scalar,
                                             quaternion_enu_flu_from_euler_scalar,
                                             rotation_enu_flu_scalar)

    rng = np.random.default_rng(8)
    for _ in range(200):
        x = rng.normal(size=9) * [3, 3, 1, 0.5, 0.5, 0.5, 0.8, 0.6, 3]
        xdot = rng.normal(size=9)
        q_ref = quaternion_enu_flu_from_euler(x[6], x[7], x[8])
        q = quaternion_enu_flu_from_euler_scalar(x[6], x[7], x[8])
        np.testing.assert_allclose(q, q_ref, atol=1e-12)
        np.testing.assert_allclose(rotation_enu_flu_scalar(q), rotation_matrix_from_quaternion(q_ref),
                                   atol=1e-12)
        np.testing.assert_allclose(euler_from_quaternion_enu_flu_scalar(q),
                                   euler_from_quaternion_enu_flu(q_ref), atol=1e-9)
        for got, ref in zip(imu_from_body_state_scalar(x, xdot), imu_from_body_states(x, xdot)):
            np.testing.assert_allclose(got, ref, atol=1e-12)


def test_online_step_head_inputs_equal_frames_module():
    """The hot path's per-sample frames equal models.frames.head_inputs_from_imu (1e-12)."""
    from kinetosis_ros.models.frames import head_inputs_from_imu
    from kinetosis_ros.models.online import OneSampleStep
    from kinetosis_ros.models.parameters import SVCParams

    rng = np.random.default_rng(4)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    s = rng.normal(size=(50, 3)) * 3 + [0, 0, 9.81]
    w = rng.normal(size=(50, 3))
    ref = head_inputs_from_imu(s[None], w[None], q[None]).take(slice(None))   # the numpy path
    ref = type(ref)(*(getattr(ref, f)[0] for f in ("a_head", "omega_head", "gravity_head",
                                                    "euler_body", "a_body")))
    step = OneSampleStep(SVCParams(), 0.01, ("nonlinear", "linear"))
    for k in range(50):
        u9, a_body, euler = step.head_inputs(s[k], w[k], q[k])
        np.testing.assert_allclose(u9[0:3], ref.a_head[k], atol=1e-12)
        np.testing.assert_allclose(u9[3:6], ref.omega_head[k], atol=1e-12)
        np.testing.assert_allclose(u9[6:9], ref.gravity_head[k], atol=1e-12)
        np.testing.assert_allclose(a_body, ref.a_body[k], atol=1e-12)
        np.testing.assert_allclose(euler, ref.euler_body[k], atol=1e-9)


@pytest.mark.skipif(not numba_wanted(), reason="numba not installed or KINETOSIS_NO_NUMBA set")
def test_compiled_series_head_inputs_equal_the_numpy_path():
    """A (T, 3) series goes through one compiled pass; the batched numpy path (a leading batch
    axis) is the twin: equal to 1e-12 (angles 1e-9: asin near +-90 deg pitch), including
    quaternions off unit norm within the 1e-3 tolerance, half turns and +-90 deg pitch."""
    from kinetosis_ros.models import frames

    rng = np.random.default_rng(11)
    n = 4000
    q = _random_unit_quaternions(rng, n) * rng.uniform(1 - 9e-4, 1 + 9e-4, (n, 1))
    q[:4] = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, np.sqrt(0.5), 0, np.sqrt(0.5)]]
    s = rng.normal(size=(n, 3)) * 5 + [0, 0, 9.81]
    w = rng.normal(size=(n, 3))
    got = frames.head_inputs_from_imu(s, w, q)
    ref = frames.head_inputs_from_imu(s[None], w[None], q[None])
    for name in ("a_head", "omega_head", "gravity_head", "a_body"):
        np.testing.assert_allclose(getattr(got, name), getattr(ref, name)[0], rtol=0, atol=1e-12,
                                   err_msg=name)
    wrapped = np.angle(np.exp(1j * (got.euler_body - ref.euler_body[0])))  # psi at +-pi
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)


@pytest.mark.parametrize("bad", ["nan_force", "inf_rate", "zero_quaternion", "long_quaternion"])
def test_compiled_series_head_inputs_name_bad_samples_as_the_numpy_path(bad):
    from kinetosis_ros.models import frames

    rng = np.random.default_rng(12)
    q, s, w = _random_unit_quaternions(rng, 100), rng.normal(size=(100, 3)), rng.normal(size=(100, 3))
    {"nan_force": lambda: s.__setitem__((37, 1), np.nan),
     "inf_rate": lambda: w.__setitem__((99, 2), np.inf),
     "zero_quaternion": lambda: q.__setitem__(50, 0.0),
     "long_quaternion": lambda: q.__setitem__(0, q[0] * 1.01)}[bad]()
    with pytest.raises(InputError) as series:
        frames.head_inputs_from_imu(s, w, q)
    with pytest.raises(InputError) as batched:
        frames.head_inputs_from_imu(s[None], w[None], q[None])
    assert str(series.value) == str(batched.value)


def _random_unit_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_scalar_quaternion_product_equals_array_product():
    """quaternion_multiply_scalar (the plant's hot path) = quaternion_multiply (1e-15)."""
    rng = np.random.default_rng(11)
    a, b = _random_unit_quaternions(rng, 200), _random_unit_quaternions(rng, 200)
    ref = frames.quaternion_multiply(a, b)
    for k in range(200):
        np.testing.assert_allclose(frames.quaternion_multiply_scalar(a[k], b[k]), ref[k],
                                   atol=1e-15)


def test_log_attitude_path_equals_matrix_path_of_the_models():
    """The flight-log path (Euler ZYX -> q_ned_frd -> q_enu_flu by quaternion products) and the
    models' matrix path (R_ned_frd -> R_enu_flu -> Shepperd) give the same rotation, and
    euler_zyx_from_quaternion inverts the log path like euler_from_rotation_ned_frd."""
    rng = np.random.default_rng(12)
    euler = np.column_stack([rng.uniform(-3, 3, 300), rng.uniform(-1.5, 1.5, 300),
                             rng.uniform(-3, 3, 300)])
    q_ned_frd = frames.quaternion_from_euler_zyx(*euler.T)
    q_log = frames.quaternion_enu_flu_from_ned_frd(q_ned_frd)
    q_model = frames.quaternion_enu_flu_from_euler(*euler.T)
    np.testing.assert_allclose(frames.rotation_matrix_from_quaternion(q_log),
                               frames.rotation_matrix_from_quaternion(q_model), atol=1e-12)
    np.testing.assert_allclose(np.column_stack(frames.euler_zyx_from_quaternion(q_ned_frd)),
                               frames.euler_from_rotation_ned_frd(
                                   frames.rotation_ned_frd_from_euler(*euler.T)), atol=1e-9)
    np.testing.assert_allclose(np.column_stack(frames.euler_zyx_from_quaternion(q_ned_frd)),
                               euler, atol=1e-9)


def test_quaternion_rotation_equals_rotation_matrix():
    rng = np.random.default_rng(13)
    q = _random_unit_quaternions(rng, 100)
    v = rng.normal(size=(100, 3))
    np.testing.assert_allclose(frames.quaternion_rotate(q, v),
                               np.einsum("nij,nj->ni", frames.rotation_matrix_from_quaternion(q), v),
                               atol=1e-12)


def test_scalar_specific_force_from_accel_equals_array_version():
    """The live estimator's one-sample conversion = the scorer's array conversion (1e-12),
    with the acceleration in FLU (the estimator's AccelStamped) and, for the array version,
    in ENU as well."""
    rng = np.random.default_rng(14)
    q = _random_unit_quaternions(rng, 100)
    a_flu = rng.normal(size=(100, 3)) * 3
    ref = frames.specific_force_flu_from_accel(a_flu, np.zeros(100, bool), q)
    for k in range(100):
        np.testing.assert_allclose(frames.specific_force_flu_from_accel_scalar(a_flu[k], q[k]),
                                   ref[k], atol=1e-12)
    a_enu = frames.quaternion_rotate(q, a_flu)
    np.testing.assert_allclose(frames.specific_force_flu_from_accel(a_enu, np.ones(100, bool), q),
                               ref, atol=1e-12)
    level = frames.specific_force_flu_from_accel_scalar([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(level, [0.0, 0.0, 9.81])   # REP-145: +g up at rest


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=1, max_dims=3, max_side=7).map(
    lambda shape: shape + (3,)), elements=st.floats(allow_nan=True, allow_infinity=True)))
def test_norm3_is_numpys_vector_norm_bit_for_bit(v):
    """``frames.norm3`` replaces ``np.linalg.norm(v, axis=-1)`` on the scoring path: the same
    bits for any values (NaN, inf, overflow, -0.0), contiguous or a strided view."""
    with np.errstate(all="ignore"):
        np.testing.assert_array_equal(frames.norm3(v), np.linalg.norm(v, axis=-1))
        np.testing.assert_array_equal(frames.norm3(v[..., ::-1, :]),
                                      np.linalg.norm(v[..., ::-1, :], axis=-1))


def test_check_finite_finds_a_bad_sample_behind_a_broadcast_view():
    """A broadcast field is checked once (its distinct elements), and a bad value in it is
    still reported with its first index."""
    good = np.zeros((4, 6, 3))
    shared = np.zeros((6, 3))
    shared[2, 1] = np.nan
    view = np.broadcast_to(shared, (4, 6, 3))
    inputs = frames.HeadInputs(good, view, good, good, good)
    with pytest.raises(InputError, match=r"omega_head has 4 non-finite sample\(s\); first at index \(0, 2\)"):
        inputs.check_finite()
    frames.HeadInputs(good, np.broadcast_to(np.zeros((6, 3)), (4, 6, 3)), good, good,
                      good).check_finite()
