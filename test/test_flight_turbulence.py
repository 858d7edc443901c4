"""CETI stand-in: Dryden low-altitude numbers, control equivalence, exact seeded sampling."""
import numpy as np
import pytest

from kinetosis_ros.contract import CONTROL_NAMES
from kinetosis_ros.errors import InputError
from kinetosis_ros.flight.plant import STATE_NAMES, westland_lynx_hover
from kinetosis_ros.flight.turbulence import (
    GUST_NAMES, W20_KT, ceti_table, control_equivalence, dryden_break_frequencies,
    dryden_low_altitude)

KT = 0.514444
FT = 0.3048


@pytest.fixture(scope="module")
def plant():
    return westland_lynx_hover()


def test_dryden_low_altitude_numbers_at_100_ft_moderate():
    # MIL-F-8785C: sigma_w = 0.1 W20, sigma_u = sigma_w / (0.177 + 0.000823 h)^0.4,
    # L_u = h / (0.177 + 0.000823 h)^1.2, L_w = h (h, L in ft)
    g = dryden_low_altitude(30.0, 100.0)
    k = 0.177 + 0.0823
    assert g["sigma"][2] == pytest.approx(3.0 * KT, rel=1e-12)
    assert g["sigma"][0] == pytest.approx(3.0 * KT / k**0.4, rel=1e-12)
    assert g["L_u_m"] == pytest.approx(100.0 / k**1.2 * FT, rel=1e-12)
    assert g["L_w_m"] == pytest.approx(30.48, rel=1e-12)
    # p gradient in closed form: sigma_w^2 0.8 (pi L_w / 4b)^(1/3) pi^2 / (8 b L_w)
    b, Lw = 12.8, 30.48
    sigma_p = np.sqrt((3.0 * KT) ** 2 * 0.8 * (np.pi * Lw / (4 * b)) ** (1 / 3) * np.pi**2 / (8 * b * Lw))
    assert g["sigma"][3] == pytest.approx(sigma_p, rel=1e-12)


def test_gradient_variances_integrate_the_spectra_independently():
    # q from w: brute-force trapezoid of Omega^2 / (1 + (4b Omega/pi)^2) Phi_w on a log grid
    g = dryden_low_altitude(30.0)
    sw, Lw, b = g["sigma"][2], g["L_w_m"], g["span_m"]
    o = np.logspace(-6, 4, 200001)
    phi_w = sw**2 * Lw / np.pi * (1 + 3 * (Lw * o) ** 2) / (1 + (Lw * o) ** 2) ** 2
    var_q = np.trapezoid(o**2 / (1 + (4 * b * o / np.pi) ** 2) * phi_w, o)
    assert g["sigma"][4] == pytest.approx(np.sqrt(var_q), rel=1e-4)


def test_break_frequencies_are_v_over_l_and_rotor_scaled():
    V = 30.0 * KT
    a = dryden_break_frequencies(30.0)
    g = dryden_low_altitude(30.0)
    assert a[0] == pytest.approx(V / g["L_u_m"]) and a[2] == pytest.approx(V / g["L_w_m"])
    assert a[3] == pytest.approx(np.pi * V / (4 * 12.8)) and a[5] == pytest.approx(np.pi * V / (3 * 12.8))


def test_control_equivalence_reproduces_the_gust_moment(plant):
    # a 1 m/s lateral gust through L_v must equal the lateral cyclic from the mapping through L_lat
    M = control_equivalence(plant)
    p, v = STATE_NAMES.index("p"), STATE_NAMES.index("v")
    lat = CONTROL_NAMES.index("lateral")
    assert plant.B[p, lat] * M[lat, GUST_NAMES.index("v")] == pytest.approx(-plant.A[p, v], rel=1e-12)
    # the roll gradient acts through the rotor damping L_p
    assert plant.B[p, lat] * M[lat, GUST_NAMES.index("p")] == pytest.approx(-plant.A[p, p], rel=1e-12)


def test_levels_scale_the_intensity_linearly_with_w20(plant):
    light, medium, heavy = (ceti_table(plant, lvl) for lvl in ("light", "medium", "heavy"))
    np.testing.assert_allclose(heavy.rms_pct / light.rms_pct, W20_KT["heavy"] / W20_KT["light"])
    np.testing.assert_allclose(medium.gust_break_rad_s, heavy.gust_break_rad_s)
    np.testing.assert_allclose(ceti_table(plant, "medium", 2.0).rms_pct, 2 * medium.rms_pct)


def test_sampled_ceti_has_the_table_rms_and_autocorrelation(plant):
    ceti = ceti_table(plant)
    dt = 0.1
    d = ceti.sample(400000, dt, seed=7)
    np.testing.assert_allclose(d.std(axis=0), ceti.rms_pct, rtol=0.04)
    # analytic autocovariance at lag tau: sum_c M_jc^2 sigma_c^2 exp(-a_c tau)
    lag = 20
    R = (ceti.mapping**2 * ceti.gust_rms**2 * np.exp(-ceti.gust_break_rad_s * lag * dt)).sum(axis=1)
    measured = np.mean(d[:-lag] * d[lag:], axis=0)
    np.testing.assert_allclose(measured, R, rtol=0.15)


def test_sampling_is_seeded(plant):
    ceti = ceti_table(plant)
    a = ceti.sample(100, 0.05, seed=1)
    np.testing.assert_array_equal(a, ceti.sample(100, 0.05, seed=1))
    assert not np.allclose(a, ceti.sample(100, 0.05, seed=2))


def test_table_names_every_number_and_its_source(plant):
    t = ceti_table(plant).table()
    assert "Lusardi" in t["citation"] and "MIL-F-8785C" in t["citation"]
    assert [g["gust"] for g in t["gusts"]] == list(GUST_NAMES)
    assert [c["axis"] for c in t["controls"]] == list(CONTROL_NAMES)


def test_bad_level_or_scale_is_an_input_error(plant):
    with pytest.raises(InputError, match="light"):
        ceti_table(plant, "extreme")
    with pytest.raises(InputError, match="scale"):
        ceti_table(plant, "medium", -1.0)
    with pytest.raises(InputError, match="1000 ft"):
        dryden_low_altitude(30.0, 2000.0)
