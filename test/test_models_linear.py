"""Linearisation and the conflict transfer matrix (SPEC §3, paper Eq. 8/9, 14-16, Table 1)."""
import control
import numpy as np
import pytest

from kinetosis_ros.models import calibration, svc_linear
from kinetosis_ros.models.parameters import SVCParams

PAPER_TABLE1_NEW_DRB = {"roll": 1.0, "pitch": 1.58}  # rad/s, paper Table 1
W = np.logspace(-3, 2, 300)


@pytest.mark.parametrize("params", [SVCParams(), SVCParams.published()], ids=["calibrated", "published"])
def test_numerical_jacobian_equals_analytic_eq14_eq15(params):
    A_num, B_num = svc_linear.jacobian_matrices(params)
    A, B = svc_linear.analytic_matrices(params)
    np.testing.assert_allclose(A_num, A, atol=1e-8)
    np.testing.assert_allclose(B_num, B, atol=1e-8)


def test_every_entry_of_G_MS_equals_spec_closed_form():
    G_ss = svc_linear.conflict_transfer_matrix()
    G_cf = svc_linear.conflict_transfer_closed_form()
    # rtol: the state-space side is a complex solve per frequency; its last digits depend on the
    # BLAS/LAPACK build (6.6e-9 relative on an AMD EPYC, within 1e-9 on an Intel Xeon)
    np.testing.assert_allclose(G_ss(1j * W), G_cf(1j * W), rtol=2e-8, atol=1e-12)


def test_angular_rate_and_yaw_columns_of_G_MS_are_zero():
    resp = svc_linear.conflict_transfer_matrix()(1j * W)
    for col in ("psi", "p", "q", "r"):
        j = svc_linear.INPUT_NAMES.index(col)
        assert np.abs(resp[:, j]).max() < 1e-12, col


def test_attitude_couples_only_pitch_to_x_and_roll_to_y():
    resp = svc_linear.conflict_transfer_matrix()(1j * W)
    phi, theta = svc_linear.INPUT_NAMES.index("phi"), svc_linear.INPUT_NAMES.index("theta")
    assert np.abs(resp[0, phi]).max() < 1e-12 and np.abs(resp[2, phi]).max() < 1e-12
    assert np.abs(resp[1, theta]).max() < 1e-12 and np.abs(resp[2, theta]).max() < 1e-12


def _numerical_peak_rad_s(tf_siso):
    w = np.logspace(-1, 1, 20001)
    mag = np.abs(tf_siso(1j * w))
    return w[np.argmax(mag)]


def test_new_drbs_are_peaks_of_conflict_transfer_functions_table1():
    G = svc_linear.conflict_transfer_closed_form()
    pitch = _numerical_peak_rad_s(G[0, svc_linear.INPUT_NAMES.index("theta")])
    roll = _numerical_peak_rad_s(G[1, svc_linear.INPUT_NAMES.index("phi")])
    assert pitch == pytest.approx(PAPER_TABLE1_NEW_DRB["pitch"], rel=0.01)
    assert roll == pytest.approx(PAPER_TABLE1_NEW_DRB["roll"], rel=0.01)
    drbs = svc_linear.new_drbs_rad_s()
    assert drbs["pitch"] == pytest.approx(pitch, rel=1e-3) and drbs["roll"] == pytest.approx(roll, rel=1e-3)


def test_peak_is_sqrt_kvc_over_tau_analytically_for_any_tau():
    # |s/D| with D = s^2 + c s + k peaks at sqrt(k) whatever the damping c (SPEC §3).
    for tau in (1.0, 2.0, 7.5):
        p = SVCParams(tau_x_s=tau)
        G = svc_linear.conflict_transfer_closed_form(p)
        assert _numerical_peak_rad_s(G[0, 4]) == pytest.approx(np.sqrt(p.K_vc / tau), rel=1e-3)


def test_reduced_form_eq8_eq9_equals_full_model_per_axis():
    G = svc_linear.conflict_transfer_closed_form()
    for axis, angle_col in (("x", 4), ("y", 3), ("z", None)):
        A, B, C = svc_linear.reduced_matrices(axis=axis)
        red = control.ss(A, B, C, np.zeros((1, 2)))
        i = "xyz".index(axis)
        np.testing.assert_allclose(red(1j * W)[0, 0], G[i, i](1j * W), rtol=1e-9, atol=1e-12)
        if angle_col is not None:
            np.testing.assert_allclose(red(1j * W)[0, 1], G[i, angle_col](1j * W), rtol=1e-9, atol=1e-12)


def test_linear_conflict_to_acceleration_is_small_against_attitude():
    # Paper: "the influence of the translational acceleration ... is small compared to the angles".
    G = svc_linear.conflict_transfer_closed_form()
    assert np.abs(G[0, 0](1j * W)).max() < 0.1 * np.abs(G[0, 4](1j * W)).max()


def test_calibration_reproduces_defaults_and_inverts():
    p = SVCParams()
    assert p.tau_x_s == pytest.approx(5.0 / 1.58**2)
    assert p.tau_y_s == pytest.approx(5.0)
    assert calibration.rate_resonance_hz(p.K_ac, p.tau_x_s) == pytest.approx(0.18, abs=1e-9)
    assert p.K_ac == pytest.approx(1.06, abs=0.005)  # SPEC §4 table
    with pytest.raises(ValueError):
        calibration.K_ac_from_rate_resonance(0.5, p.tau_x_s)
