"""The sampled loop that plant_sim and acah_controller step (ROS-free parts of the nodes).

Expected values come from independent paths: scipy's ZOH discretisation, the analytic
trapezoidal PI, and the flight core's exact closed-loop study (Van Loan discretisation).
"""
import numpy as np
import pytest
import scipy.signal
from scipy.spatial.transform import Rotation

from kinetosis_ros.contract import PRESET_NAMES
from kinetosis_ros.errors import InputError
from kinetosis_ros.flight.acah import Gains
from kinetosis_ros.flight.design import design_preset
from kinetosis_ros.flight.plant import westland_lynx_hover
from kinetosis_ros.flight.sampled import (DiscreteACAH, DiscretePlant, HoverSensors,
                                          InputTimeout, LockstepWatch, SampledRun,
                                          StudyTurbulence, simulate_loop)
from kinetosis_ros.models.frames import imu_from_body_states
from kinetosis_ros.models.pipeline import fmss_from_imu

DT = 0.01


@pytest.fixture(scope="module")
def designs():
    return {p: design_preset(p) for p in PRESET_NAMES}


def test_discrete_plant_is_scipy_zoh():
    plant = westland_lynx_hover()
    ad, bd, *_ = scipy.signal.cont2discrete((plant.A, plant.B, np.eye(9), np.zeros((9, 4))),
                                            DT, method="zoh")
    d = DiscretePlant(plant, DT)
    np.testing.assert_allclose(d.Ad, ad, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(d.Bd, bd, rtol=1e-10, atol=1e-13)


def test_discrete_pi_is_trapezoidal_integral(designs):
    """Constant error e: v_k = kp e + ki e (k + 1/2) dt (Tustin integrator, analytic)."""
    gains = {a: Gains(kp=2.0, ki=0.5) for a in ("heave", "roll", "pitch", "yaw")}
    law = DiscreteACAH(designs["new"], DT, gains)
    e = np.array([0.1, 0.2, -0.3, 0.05])
    x = np.zeros(9)
    for k in range(50):
        u = law.step(x, e)  # x = 0: y = 0, e = r
    v_expected = 2.0 * e + 0.5 * e * (49 + 0.5) * DT
    np.testing.assert_allclose(u, law.M_d @ v_expected, rtol=1e-12)


def test_study_turbulence_starts_from_trim_and_has_ceti_rms():
    """d_0 = 0 (the study starts from trim); rms after the transient ~ the CETI stationary rms."""
    from kinetosis_ros.flight.turbulence import ceti_table

    plant = westland_lynx_hover()
    turb = StudyTurbulence(plant, "medium", 0.05, seed=3)
    d = []
    for _ in range(24000):
        d.append(turb.peek(0))
        turb.advance()
    d = np.array(d)
    assert np.all(d[0] == 0)
    expected = np.sqrt(np.diag(ceti_table(plant, "medium").covariance_pct2()))
    np.testing.assert_allclose(d[4000:].std(axis=0), expected, rtol=0.35)


@pytest.mark.parametrize("preset", ["new", "aggressive"])
def test_sampled_loop_fmss_within_1pct_of_core_study(designs, preset):
    """60 s, seed 1: plant_sim/acah_controller's loop vs kinetosis_ros.flight.study."""
    from kinetosis_ros.flight import study
    from kinetosis_ros.flight.turbulence import ceti_table

    duration, seed = 60.0, 1
    ceti = ceti_table(designs[preset].plant, "medium")
    core = study.simulate_fmss([designs[p] for p in PRESET_NAMES], ceti, duration_s=duration,
                               seeds=(seed,), dt_s=DT, linear=True)
    i = PRESET_NAMES.index(preset)
    states, derivs = simulate_loop(designs[preset], int(round(duration / DT)) + 1, DT, "medium",
                                   seed)
    s, w, q = imu_from_body_states(states, derivs)
    nonlinear = fmss_from_imu(s, w, q, DT).fmss[-1]
    linear = fmss_from_imu(s, w, q, DT, model="linear").fmss[-1]
    assert nonlinear == pytest.approx(float(core.fmss_final[i][0]), rel=0.01)
    assert linear == pytest.approx(float(core.fmss_linear_final[i][0]), rel=0.01)
    assert np.degrees(np.abs(states[:, 6:8]).max()) < 45.0


def test_attitude_command_is_held_without_steady_state_error(designs):
    """ACAH with PI: a 3 deg pitch command (no turbulence) is reached; the others stay at 0."""
    from kinetosis_ros.flight.sampled import HoverSimulation

    design = designs["new"]
    sim = HoverSimulation(design.plant, DT, "none")
    law = DiscreteACAH(design, DT)
    r = np.array([0.0, 0.0, np.radians(3.0), 0.0])  # (w, phi, theta, psi)
    for _ in range(int(40 / DT)):
        u = law.step(sim.x, r)
        sim.advance(u)
    np.testing.assert_allclose(sim.x[[2, 6, 7, 8]], r, atol=np.radians(0.02))


def test_hover_sensors_equal_the_array_paths_of_the_same_loop(designs):
    """plant_sim's per-sample streams (HoverSensors) against the array versions of the same
    closed loop (simulate_loop + models.frames): IMU, acceleration, odometry twist, and the
    position integrated in ENU against a cumulative sum of the rotated body velocity."""
    design, n, dt = designs["new"], 400, 0.01
    states, derivs = simulate_loop(design, n, dt, "medium", seed=3)
    sensors = HoverSensors.lynx(dt, "medium", seed=3)
    law = DiscreteACAH(design, dt)
    imu, accel, twist, position = [], [], [], []
    for _ in range(n):
        u = law.step(sensors.sim.x, np.zeros(4))
        p, q, linear, angular = sensors.odometry()
        position.append(np.array(p))
        twist.append(np.r_[linear, angular])
        (s_flu, w_flu, q_imu), (a_lin, a_ang) = sensors.motion(u)
        imu.append(np.r_[s_flu, w_flu, q_imu])
        accel.append(np.r_[a_lin, a_ang])
        assert sensors.advance(u)
    s_ref, w_ref, q_ref = imu_from_body_states(states, derivs)
    np.testing.assert_allclose(np.array(imu), np.c_[s_ref, w_ref, q_ref], rtol=1e-12, atol=1e-12)
    flu = np.array([1.0, -1.0, -1.0])
    a_frd = derivs[:, 0:3] + np.cross(states[:, 3:6], states[:, 0:3])
    np.testing.assert_allclose(np.array(accel), np.c_[a_frd * flu, derivs[:, 3:6] * flu],
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.array(twist), np.c_[states[:, 0:3] * flu, states[:, 3:6] * flu],
                               rtol=0, atol=0)
    R = Rotation.from_quat(q_ref).as_matrix()                  # FLU -> ENU, per sample
    v_enu = np.einsum("kij,kj->ki", R, states[:, 0:3] * flu)
    expected = np.vstack([np.zeros(3), np.cumsum(v_enu * dt, axis=0)[:-1]])
    np.testing.assert_allclose(np.array(position), expected, rtol=1e-9, atol=1e-12)
    assert np.abs(np.array(position)).max() > 1e-3           # the turbulence did move it


def test_hover_sensors_refuse_a_bad_initial_state_and_level():
    with pytest.raises(InputError, match="initial_state needs 9 finite"):
        HoverSensors.lynx(0.01, x0=[0.0] * 8)
    with pytest.raises(InputError, match="turbulence 'storm'"):
        HoverSensors.lynx(0.01, "storm")


def test_lockstep_watch_resends_every_period_then_gives_up():
    watch = LockstepWatch(resend_after_s=5.0, timeout_s=12.0)
    assert watch.poll(100.0) == (False, False, 0.0)           # no request out
    watch.start(0.0)
    assert watch.poll(4.9)[:2] == (False, False)
    assert watch.poll(5.1)[:2] == (True, False)
    assert watch.poll(6.0)[:2] == (False, False)              # once per period
    assert watch.poll(10.2)[:2] == (True, False)
    assert watch.poll(12.5)[:2] == (False, True)
    watch.answered()
    assert watch.poll(50.0) == (False, False, 0.0)
    watch.start(60.0)                                         # next sample: a fresh period
    assert watch.poll(64.0)[:2] == (False, False)


def test_sampled_run_stamps_end_and_exit_codes():
    run = SampledRun(rate_hz=100.0, duration_s=0.05)
    assert (run.dt_ns, run.n_samples) == (10_000_000, 6)     # t = 0 .. duration: both ends
    run.t0_ns = 7
    assert run.stamp_ns(3) == 7 + 30_000_000
    assert [run.advance() for _ in range(6)] == [False] * 5 + [True]
    assert run.done and run.exit_code == 0
    run.fail("diverged")
    assert (run.failed, run.exit_code) == ("diverged", 1)
    cut = SampledRun(100.0, 1.0)
    assert cut.interrupt(15) and cut.exit_code == 128 + 15   # SIGTERM before the end
    open_ended = SampledRun(100.0, 0.0)                      # until stopped: no end, no cut
    assert open_ended.n_samples == 0 and not open_ended.advance()
    assert not open_ended.interrupt(2) and open_ended.exit_code == 0


def test_input_timeout_is_stale_only_after_a_first_message():
    watch = InputTimeout(0.5)
    assert not watch.stale(100.0) and not watch.active(100.0) and watch.age(100.0) is None
    watch.heard(10.0)
    assert watch.active(10.5) and not watch.stale(10.5) and watch.age(10.25) == 0.25
    assert watch.stale(10.6) and not watch.active(10.6)
    watch.heard(11.0)                                         # back
    assert watch.active(11.1)
