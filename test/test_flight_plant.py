"""The Lynx hover plant: conversion of the published model to SI, units of its inputs, frames."""
import numpy as np
import pytest

from kinetosis_ros.contract import CONTROL_NAMES
from kinetosis_ros.errors import InputError
from kinetosis_ros.flight.plant import (CONTROL_RANGES_DEG, FT_TO_M, STATE_NAMES,
                                        heave_control_derivative_bemt, load_source_data,
                                        westland_lynx_hover)

# Eigenvalues of the WestlandLynx.m state matrix (Skogestad & Postlethwaite 2005), computed from
# the stored source matrix with numpy: the unstable pair is the hover phugoid-like mode.
SOURCE_EIGENVALUES = np.array([
    -11.49675461, -2.30361846, -0.71035803, -0.29233356,
    -0.15932311 - 0.59897794j, -0.15932311 + 0.59897794j,
    0.23419806 - 0.55126184j, 0.23419806 + 0.55126184j])


def idx(name):
    return STATE_NAMES.index(name)


@pytest.fixture(scope="module")
def plant():
    return westland_lynx_hover()


def test_source_eigenvalues_are_the_stored_matrix_eigenvalues():
    src = load_source_data()
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(src["A"])), SOURCE_EIGENVALUES,
                               atol=1e-7)


def test_si_model_keeps_the_open_loop_eigenvalues_plus_the_heading_integrator(plant):
    expected = np.sort_complex(np.append(SOURCE_EIGENVALUES, 0.0))
    np.testing.assert_allclose(plant.open_loop_eigenvalues(), expected, atol=1e-7)
    # the hover model is unstable (an oscillatory pair at +0.234 +- 0.551j rad/s)
    assert plant.open_loop_eigenvalues().real.max() == pytest.approx(0.23419806, abs=1e-7)


def test_gravity_terms_show_the_velocity_conversion(plant):
    # u_dot = -g cos(theta0) theta, v_dot = g cos(phi0) phi: ft/s^2 -> m/s^2 gives ~ -9.81 / 9.81
    assert plant.A[idx("u"), idx("theta")] == pytest.approx(-32.10360717773440 * FT_TO_M, rel=1e-12)
    assert plant.A[idx("u"), idx("theta")] == pytest.approx(-9.81, rel=0.01)
    assert plant.A[idx("v"), idx("phi")] == pytest.approx(9.81, rel=0.01)
    # a velocity -> rate derivative scales the other way: L_v per (m/s) = L_v per (ft/s) / 0.3048
    assert plant.A[idx("p"), idx("v")] == pytest.approx(-0.09491866827011 / FT_TO_M, rel=1e-12)
    # damping derivatives (1/s) are unchanged
    assert plant.A[idx("p"), idx("p")] == pytest.approx(-11.5704956054688, rel=1e-12)
    assert plant.A[idx("w"), idx("w")] == pytest.approx(-0.29051351547241, rel=1e-12)


def test_heading_row_is_the_source_psi_dot_output(plant):
    row = plant.A[idx("psi")]
    assert row[idx("r")] == 1.0
    assert row[idx("q")] == pytest.approx(-0.05348)
    assert np.count_nonzero(row) == 2
    assert not plant.B[idx("psi")].any()


def test_source_inputs_are_degrees_of_blade_angle(plant):
    # BEMT for the Lynx (Padfield data) gives Z_theta0 per rad; the source's heave control
    # derivative must be its per-degree value (within the 4 % of uniform-inflow theory).
    z_per_rad = heave_control_derivative_bemt()
    z_source = plant.B_per_deg[idx("w"), CONTROL_NAMES.index("collective")]
    assert z_source == pytest.approx(-4.82063293457031 * FT_TO_M, rel=1e-12)
    assert z_source == pytest.approx(z_per_rad * np.pi / 180, rel=0.05)
    assert abs(z_source / z_per_rad) < 0.03  # per radian it would be 57 times too weak


def test_controls_are_percent_of_the_documented_travel(plant):
    for j, name in enumerate(CONTROL_NAMES):
        np.testing.assert_allclose(plant.B[:, j] * 100.0 / CONTROL_RANGES_DEG[name],
                                   plant.B_per_deg[:, j], rtol=1e-12)
    # source order is main_coll, long_cyc, lat_cyc, tail_coll: lateral cyclic drives roll
    assert plant.B_per_deg[idx("p"), CONTROL_NAMES.index("lateral")] == pytest.approx(-2.75247764587402)
    assert plant.B_per_deg[idx("q"), CONTROL_NAMES.index("longitudinal")] == pytest.approx(0.47509527206421)
    assert plant.B_per_deg[idx("r"), CONTROL_NAMES.index("pedal")] == pytest.approx(-0.20674192905426)


def test_other_travels_rescale_b_only():
    wide = westland_lynx_hover({"collective": 40.0})
    base = westland_lynx_hover()
    np.testing.assert_allclose(wide.B[:, 0], 2 * base.B[:, 0])
    np.testing.assert_allclose(wide.A, base.A)
    with pytest.raises(InputError, match="positive"):
        westland_lynx_hover({"pedal": 0.0})


def test_derivatives_are_a_x_plus_b_u_over_batch_axes(plant):
    rng = np.random.default_rng(3)
    x = rng.normal(size=(2, 5, 9))
    u = rng.normal(size=(2, 5, 4))
    xdot = plant.derivatives(x, u)
    np.testing.assert_allclose(xdot[1, 3], plant.A @ x[1, 3] + plant.B @ u[1, 3], rtol=1e-12)
    with pytest.raises(InputError, match="states"):
        plant.derivatives(np.zeros((5, 8)), np.zeros((5, 4)))


def test_collective_up_gives_upward_specific_force_in_the_head_frame(plant):
    # SPEC §1: a_E = diag(1,-1,-1) * (udot + g theta, vdot - g phi, wdot); +1 % collective from trim
    from kinetosis_ros.models.frames import head_inputs_from_body_states

    x = np.zeros((1, 9))
    u = np.array([[1.0, 0.0, 0.0, 0.0]])
    inputs = head_inputs_from_body_states(x, plant.derivatives(x, u))
    expected_up = -plant.B[idx("w"), 0]  # w_dot < 0 is up in FRD
    assert expected_up == pytest.approx(1.469 * 0.2, rel=1e-3)
    np.testing.assert_allclose(inputs.a_head[0], [plant.B[0, 0], -plant.B[1, 0], expected_up],
                               rtol=1e-9, atol=1e-12)


def test_statespace_has_named_signals(plant):
    sys = plant.statespace()
    assert sys.ninputs == 4 and sys.noutputs == 9
    assert list(sys.input_labels) == list(CONTROL_NAMES)
