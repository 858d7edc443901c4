"""The cabin: seat kinematics against independent paths, the gyro differentiator, cabin files."""
import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from kinetosis_ros.contract import STANDARD_GRAVITY_MPS2
from kinetosis_ros.errors import InputError
from kinetosis_ros.io.cabin import load_cabin
from kinetosis_ros.models import frames
from kinetosis_ros.models.cabin import Cabin, CabinStream, GyroDerivative, Seat, seat_inputs
from kinetosis_ros.models.jit import numba_wanted
from kinetosis_ros.models.svc_in1 import IN1SVC
from kinetosis_ros.models.svc_linear import LinearSVC
from kinetosis_ros.models.svc_nonlinear import NonlinearSVC
from motion import sine_motion

MODELS = (NonlinearSVC, LinearSVC, IN1SVC)
"""The models the seats run through (``result.score``: FMSS, or IN1's MSI %)."""


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


# ---- a point at the reference ------------------------------------------------------------------

@pytest.mark.parametrize("model_class", MODELS)
def test_seat_at_reference_is_the_single_point_result_exactly(model_class):
    t = np.arange(0, 60, 0.01)
    x, xdot = sine_motion(t, {0: [(0.5, 0.2)], 2: [(0.3, 0.3)], 6: [(0.1, 0.15)],
                              7: [(0.08, 0.25)], 8: [(0.2, 0.1)]})
    ref = frames.head_inputs_from_body_states(x, xdot)
    omega_dot = frames.head_from_body(xdot[:, 3:6])
    seats = seat_inputs(ref, omega_dot, [[0.0, 0.0, 0.0], [1.0, 0.5, 0.2]])
    single = model_class().simulate(ref, 0.01)
    batch = model_class().simulate(seats, 0.01)
    assert np.array_equal(batch.score[0], single.score)
    assert np.array_equal(batch.conflict_head[0], single.conflict_head)
    assert not np.allclose(batch.score[1], single.score, rtol=1e-3)  # the other seat differs


# ---- pure roll about the CG, seat 1 m to the side: its own trajectory ----------------------------

def _roll_oscillation(t, amplitude=0.15, f_hz=0.2):
    w = 2 * np.pi * f_hz
    return amplitude * np.sin(w * t), amplitude * w * np.cos(w * t), -amplitude * w * w * np.sin(w * t)


def _imu_at_point_of_rolling_body(t, d_left_m):
    """What an IMU 1 m to the left (base_link y = d) reads while the body rolls about the CG:
    the point's world position through the rotation, differentiated twice by the chain rule,
    minus gravity, rotated into the body (no cross products)."""
    phi, dphi, ddphi = _roll_oscillation(t)
    # world (level ENU-like axes at the CG, x forward, y left, z up): y_w = d cos phi, z_w = d sin phi
    a_world = np.stack([np.zeros_like(t), -d_left_m * (ddphi * np.sin(phi) + dphi**2 * np.cos(phi)),
                        d_left_m * (ddphi * np.cos(phi) - dphi**2 * np.sin(phi))], -1)
    s_world = a_world + np.array([0.0, 0.0, STANDARD_GRAVITY_MPS2])  # specific force = a - g, g = (0, 0, -g)
    c, s = np.cos(phi), np.sin(phi)
    # body FLU <- world: transpose of the rotation about x by phi (FLU roll right-wing-down is -phi
    # in FRD; here phi is about +x of FLU)
    s_body = np.stack([s_world[:, 0], c * s_world[:, 1] + s * s_world[:, 2],
                       -s * s_world[:, 1] + c * s_world[:, 2]], -1)
    omega = np.stack([dphi, np.zeros_like(t), np.zeros_like(t)], -1)
    q = np.stack([np.sin(phi / 2), np.zeros_like(t), np.zeros_like(t), np.cos(phi / 2)], -1)
    return s_body, omega, q


@pytest.mark.parametrize("model_class", MODELS)
def test_roll_about_cg_seat_one_metre_to_the_side_equals_its_own_trajectory(model_class):
    dt = 0.01
    t = np.arange(0, 120, dt)
    s_cg, omega, q = _imu_at_point_of_rolling_body(t, 0.0)
    s_seat, _, _ = _imu_at_point_of_rolling_body(t, 1.0)
    own = model_class().simulate(frames.head_inputs_from_imu(s_seat, omega, q), dt)
    ref = frames.head_inputs_from_imu(s_cg, omega, q)
    _, _, ddphi = _roll_oscillation(t)
    omega_dot = np.stack([ddphi, 0 * t, 0 * t], -1)
    seat = model_class().simulate(seat_inputs(ref, omega_dot, [[0.0, 1.0, 0.0]]), dt)
    assert _rel(seat.conflict_head[0], own.conflict_head) < 1e-6
    assert _rel(seat.score[0], own.score) < 1e-6
    # the lever arm matters: the seat is not the CG
    cg = model_class().simulate(ref, dt)
    assert _rel(cg.score, own.score) > 1e-3


# ---- mirror-image seats -------------------------------------------------------------------------

@pytest.mark.parametrize("model_class", MODELS)
def test_mirror_image_seats_agree_under_symmetric_motion(model_class):
    # Surge, heave and pitch only: motion symmetric about the x-z plane.
    t = np.arange(0, 90, 0.02)
    x, xdot = sine_motion(t, {0: [(0.4, 0.12)], 2: [(0.5, 0.2), (0.2, 0.45)],
                              7: [(0.1, 0.18), (0.03, 0.5)]}, seed=3)
    ref = frames.head_inputs_from_body_states(x, xdot)
    omega_dot = frames.head_from_body(xdot[:, 3:6])
    res = model_class().simulate(seat_inputs(ref, omega_dot, [[1.0, 0.6, 0.15], [1.0, -0.6, 0.15]]),
                                 0.02)
    np.testing.assert_allclose(res.score[0], res.score[1], rtol=1e-12, atol=1e-15)
    mirrored = res.conflict_head[1] * np.array([1.0, -1.0, 1.0])
    np.testing.assert_allclose(res.conflict_head[0], mirrored, rtol=1e-9, atol=1e-14)
    assert res.score[0, -1] > 0


# ---- an IMU off the CG, corrected to the CG -------------------------------------------------------

def _stencil_derivative(f, h, order):
    """Derivative of samples f (N, ...) spaced h by 8th-order central differences (interior)."""
    c1 = np.array([1 / 280, -4 / 105, 1 / 5, -4 / 5, 0, 4 / 5, -1 / 5, 4 / 105, -1 / 280])
    c2 = np.array([-1 / 560, 8 / 315, -1 / 5, 8 / 5, -205 / 72, 8 / 5, -1 / 5, 8 / 315, -1 / 560])
    c = c1 / h if order == 1 else c2 / h**2
    n = f.shape[0]
    return sum(c[k] * f[k:n - 8 + k] for k in range(9))


def _imu_of_rigid_motion(t_fine, h, r_frd_m):
    """Ideal IMU readings (FLU) at body point r (FRD) of a tumbling, translating body, by
    numerical differentiation of the point's NED trajectory and of the attitude; trimmed by 4
    samples each side."""
    phi = 0.12 * np.sin(2 * np.pi * 0.15 * t_fine + 0.3) + 0.04 * np.sin(2 * np.pi * 0.4 * t_fine)
    theta = 0.09 * np.sin(2 * np.pi * 0.22 * t_fine + 1.0)
    psi = 0.3 * np.sin(2 * np.pi * 0.08 * t_fine + 2.0)
    p_cg = np.stack([0.8 * np.sin(2 * np.pi * 0.1 * t_fine), 0.5 * np.sin(2 * np.pi * 0.17 * t_fine),
                     0.6 * np.sin(2 * np.pi * 0.25 * t_fine + 0.7)], -1)
    R = frames.rotation_ned_frd_from_euler(phi, theta, psi)
    p = p_cg + R @ np.asarray(r_frd_m, dtype=float)
    a_ned = _stencil_derivative(p, h, 2)
    R_dot = _stencil_derivative(R, h, 1)
    Rm = R[4:-4]
    s_frd = np.einsum("tji,tj->ti", Rm, a_ned - np.array([0.0, 0.0, STANDARD_GRAVITY_MPS2]))
    W = np.einsum("tji,tjk->tik", Rm, R_dot)  # R^T R' = [omega x]
    omega_frd = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], -1)
    q = frames.quaternion_enu_flu_from_euler(phi[4:-4], theta[4:-4], psi[4:-4])
    return frames.head_from_body(s_frd), frames.head_from_body(omega_frd), q


def test_imu_recorded_off_the_cg_corrected_to_the_cg_matches_the_cg():
    h, step = 0.002, 5                      # fine grid for the derivatives, 100 Hz data
    dt = h * step
    t_fine = np.arange(-4 * h, 100 + 5 * h, h)
    imu_flu = np.array([1.2, -0.4, 0.3])     # base_link FLU, m
    s_cg, w_cg, q = (v[::step] for v in _imu_of_rigid_motion(t_fine, h, [0.0, 0.0, 0.0]))
    s_off, w_off, _ = (v[::step] for v in _imu_of_rigid_motion(t_fine, h, frames.body_from_head(imu_flu)))
    np.testing.assert_allclose(w_off, w_cg, atol=1e-9)   # one angular velocity for the body
    assert np.max(np.abs(s_off - s_cg)) > 0.05           # the offset IMU reads differently
    cg_only = NonlinearSVC().simulate(frames.head_inputs_from_imu(s_cg, w_cg, q), dt)
    cabin = Cabin(imu_position_m=tuple(imu_flu), seats=(Seat("cg", (0.0, 0.0, 0.0)),))
    # exact angular acceleration: the correction is the kinematics alone
    stream = CabinStream(cabin, cabin.imu_position_m, dt, {"nonlinear": NonlinearSVC()})
    w_dot = np.gradient(w_off, dt, axis=0, edge_order=2)
    corrected = stream.update(frames.head_inputs_from_imu(s_off, w_off, q), omega_dot_head=w_dot)
    assert _rel(corrected["nonlinear"].fmss[0], cg_only.fmss) < 1e-4   # np.gradient's own error
    # the streamed gyro differentiator, in chunks: within 1 % of the CG's FMSS
    stream = CabinStream(cabin, cabin.imu_position_m, dt, {"nonlinear": NonlinearSVC()})
    for k in range(0, len(s_off), 1234):
        part = slice(k, k + 1234)
        out = stream.update(frames.head_inputs_from_imu(s_off[part], w_off[part], q[part]))
    filtered_error = abs(out["nonlinear"].fmss[0, -1] / cg_only.fmss[-1] - 1)
    off = NonlinearSVC().simulate(frames.head_inputs_from_imu(s_off, w_off, q), dt).fmss[-1]
    uncorrected_error = abs(off / cg_only.fmss[-1] - 1)
    assert filtered_error < 0.01 and filtered_error < 0.1 * uncorrected_error


# ---- the gyro differentiator --------------------------------------------------------------------

def test_gyro_derivative_bandwidth_covers_the_model_band():
    d = GyroDerivative(0.01)
    err = np.abs(d.response(np.array([0.1, 0.2, 0.5, 1.0])) - 1)
    assert np.all(err[:3] < 0.01) and err[3] < 0.04
    f = np.linspace(0.05, 49.9, 2000)
    gain = np.abs(d.response(f))
    f_3db = f[np.argmax(gain < 1 / math.sqrt(2))]
    assert 10.0 < f_3db < 16.0 and gain.max() < 1.6


def test_gyro_derivative_is_exact_for_quadratics_and_independent_of_chunks():
    dt = 0.01
    t = np.arange(0, 3, dt)
    omega = np.stack([0.3 * t**2 - t, 0.2 * t, 0.05 * t**2], -1)
    exact = np.stack([0.6 * t - 1, 0.2 + 0 * t, 0.1 * t], -1)
    whole = GyroDerivative(dt)(omega)
    np.testing.assert_allclose(whole[20:], exact[20:], atol=1e-10)
    d = GyroDerivative(dt)
    parts = np.concatenate([d(omega[a:a + 7]) for a in range(0, len(t), 7)])
    np.testing.assert_array_equal(parts, whole)


@pytest.mark.parametrize("model_class", MODELS)
def test_gyro_derivative_changes_seat_fmss_by_less_than_one_percent_on_clean_data(model_class):
    t = np.arange(0, 300, 0.01)
    x, xdot = sine_motion(t, {6: [(0.08, 0.1), (0.05, 0.3), (0.02, 0.8)],
                              7: [(0.06, 0.15), (0.03, 0.45)], 8: [(0.1, 0.07)],
                              2: [(0.3, 0.2)]}, seed=5)
    ref = frames.head_inputs_from_body_states(x, xdot)
    exact = frames.head_from_body(xdot[:, 3:6])
    filtered = GyroDerivative(0.01)(ref.omega_head)
    r = [[2.1, -0.45, 0.15], [-0.45, 0.6, 0.15]]
    a = model_class().simulate(seat_inputs(ref, exact, r), 0.01).score[:, -1]
    b = model_class().simulate(seat_inputs(ref, filtered, r), 0.01).score[:, -1]
    assert np.all(np.abs(b / a - 1) < 0.01)


# ---- cabin files --------------------------------------------------------------------------------

def test_default_lynx_cabin_loads():
    cabin = load_cabin("config/cabin.yaml")
    assert cabin.names[:2] == ("pilot", "copilot") and len(cabin.seats) >= 6
    assert np.all(np.abs(cabin.positions_m) < 3.0)


def _write(tmp_path, data):
    path = tmp_path / "cabin.yaml"
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return path


GOOD = {"imu_position_m": [0.0, 0.0, 0.0],
        "seats": [{"name": "pilot", "position_m": [2.0, -0.4, 0.1]},
                  {"name": "rear", "position_m": [-0.5, 0.6, 0.1]}]}


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d["seats"][1].pop("position_m"), "seats[1].position_m"),
    (lambda d: d["seats"][0].__setitem__("position_m", [1.0, float("nan"), 0.0]), "seats[0].position_m"),
    (lambda d: d["seats"][0].__setitem__("position_m", [1.0, 0.0]), "seats[0].position_m"),
    (lambda d: d["seats"][1].__setitem__("name", "pilot"), "seats[1].name"),
    (lambda d: d.__setitem__("seat", []), "'seat'"),
    (lambda d: d["seats"][0].__setitem__("positon_m", [0, 0, 0]), "'positon_m'"),
    (lambda d: d.pop("imu_position_m"), "imu_position_m"),
    (lambda d: d.__setitem__("imu_position_m", [0, 0, float("inf")]), "imu_position_m"),
    (lambda d: d["seats"][0].__setitem__("name", "co-pilot"), "seats[0].name"),
    (lambda d: d["seats"][0].__setitem__("position_m", [2000.0, 0, 0]), "seats[0].position_m"),
    (lambda d: d.__setitem__("seats", []), "seats"),
    (lambda d: d.__setitem__("frame_id", "odom"), "frame_id"),
])
def test_bad_cabin_files_are_rejected_naming_the_key(tmp_path, mutate, key):
    data = yaml.safe_load(yaml.safe_dump(GOOD))
    mutate(data)
    with pytest.raises(InputError) as info:
        load_cabin(_write(tmp_path, data))
    assert key in str(info.value) and "cabin.yaml" in str(info.value)


def test_unreadable_and_non_yaml_cabin_files_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        load_cabin(tmp_path / "missing.yaml")
    with pytest.raises(InputError, match="not valid YAML"):
        load_cabin(_write(tmp_path, "seats: [unclosed"))
    with pytest.raises(InputError, match="mapping"):
        load_cabin(_write(tmp_path, "- 1\n- 2\n"))


@settings(max_examples=150, deadline=None)
@given(st.recursive(st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers()
                    | st.text(max_size=8),
                    lambda children: st.lists(children, max_size=4)
                    | st.dictionaries(st.sampled_from(["imu_position_m", "seats", "name",
                                                       "position_m", "frame_id", "x"]), children,
                                      max_size=4), max_leaves=12))
def test_any_parsed_yaml_is_a_cabin_or_an_input_error(data):
    try:
        cabin = Cabin.from_mapping(data)
    except InputError:
        return
    assert all(np.isfinite(cabin.positions_m).all() for _ in [0]) and cabin.seats


def test_lever_arm_matrix_form_equals_the_cross_products():
    from kinetosis_ros.models.cabin import lever_arm_specific_force

    rng = np.random.default_rng(7)
    w, w_dot, r = rng.normal(size=(2, 50, 3)), rng.normal(size=(2, 50, 3)), rng.normal(size=(4, 3))
    expected = (np.cross(w_dot[:, None], r[None, :, None]) +
                np.cross(w[:, None], np.cross(w[:, None], r[None, :, None])))
    np.testing.assert_allclose(lever_arm_specific_force(w, w_dot, r), expected, rtol=0, atol=1e-13)


@pytest.mark.skipif(not numba_wanted(), reason="numba is not installed: only the numpy path runs")
@settings(max_examples=40, deadline=None)
@given(st.integers(1, 40), st.integers(1, 13), st.integers(0, 2**32 - 1))
def test_compiled_seat_specific_force_equals_the_numpy_path(T, P, seed):
    """The compiled seat kinematics (cross products per point) against the matrix form; a seat
    at the reference gets the reference's specific force bit for bit."""
    from kinetosis_ros.models.cabin import _seat_specific_force, lever_arm_specific_force

    rng = np.random.default_rng(seed)
    a, w, w_dot = (rng.normal(size=(T, 3)) * s for s in (3.0, 0.5, 2.0))
    r = rng.normal(size=(P, 3)) * 2.0
    r[0] = 0.0
    compiled = _seat_specific_force(a, w, w_dot, r)
    numpy_path = a[None] + lever_arm_specific_force(w, w_dot, r)
    np.testing.assert_allclose(compiled, numpy_path, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(compiled[0], a)


def test_live_cabin_in_any_chunks_equals_the_whole_stream():
    from kinetosis_ros.models.cabin import LiveCabin

    dt = 0.01
    t = np.arange(0, 40, dt)
    x, xdot = sine_motion(t, {6: [(0.1, 0.2)], 7: [(0.05, 0.3)], 2: [(0.4, 0.15)]}, seed=2)
    s, w, q = frames.imu_from_body_states(x, xdot)
    cabin = load_cabin("config/cabin.yaml")
    whole = CabinStream(cabin, cabin.imu_position_m, dt,
                        {"nonlinear": NonlinearSVC(), "linear": LinearSVC()})
    expected = whole.update(frames.head_inputs_from_imu(s, w, q))
    live = LiveCabin(cabin, dt, ("nonlinear", "linear"))
    rng = np.random.default_rng(0)
    k = 0
    while k < len(t):
        n = int(rng.integers(1, 40))
        for i in range(k, min(k + n, len(t))):
            live.add(int(i * dt * 1e9), s[i], w[i], q[i])
        out = live.flush()
        k += n
    assert live.flush() is None and out["stamp_ns"] == int((len(t) - 1) * dt * 1e9)
    for m in ("nonlinear", "linear"):
        np.testing.assert_allclose(out["fmss"][m], expected[m].fmss[:, -1], rtol=1e-9)
        np.testing.assert_allclose(out["norm"][m],
                                   np.linalg.norm(expected[m].conflict_head[:, -1], axis=-1),
                                   rtol=1e-9)
    name, fmss = live.worst()
    assert fmss == out["fmss"]["nonlinear"].max() and name in cabin.names
    live.restart()
    assert live.pending == 0


def test_live_cabin_runs_in1_with_its_own_parameters():
    """Live seats with IN1 beside the paper's model: IN1 gets IN1Params and its own P = 85 %,
    so its seats equal an offline IN1 run of the seat batch (not IN1 with the paper's set)."""
    from kinetosis_ros.models.cabin import LiveCabin
    from kinetosis_ros.models.parameters import IN1Params
    from kinetosis_ros.models.pipeline import make_model
    from kinetosis_ros.models.severity import hill

    dt = 0.01
    t = np.arange(0, 30, dt)
    x, xdot = sine_motion(t, {6: [(0.1, 0.2)], 2: [(0.4, 0.15)]}, seed=3)
    s, w, q = frames.imu_from_body_states(x, xdot)
    cabin = load_cabin("config/cabin.yaml")
    whole = CabinStream(cabin, cabin.imu_position_m, dt,
                        {"nonlinear": NonlinearSVC(), "in1": make_model("in1")})
    expected = whole.update(frames.head_inputs_from_imu(s, w, q))
    live = LiveCabin(cabin, dt, ("nonlinear", "in1"))
    for i in range(len(t)):
        live.add(int(i * dt * 1e9), s[i], w[i], q[i])
    out = live.flush()
    np.testing.assert_allclose(out["fmss"]["in1"], expected["in1"].score[:, -1], rtol=1e-9)
    sev = IN1Params().severity
    np.testing.assert_allclose(out["drive"]["in1"],
                               sev.P * hill(out["norm"]["in1"], sev.b_mps2, sev.n), rtol=1e-12)
    assert sev.P == 85.0
    np.testing.assert_allclose(out["fmss"]["nonlinear"], expected["nonlinear"].score[:, -1],
                               rtol=1e-9)
