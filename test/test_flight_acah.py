"""ACAH gains solved for the presets' DRBs at PM 60 deg, checked with python-control."""
import control
import numpy as np
import pytest

from kinetosis_ros.contract import AXES, PRESET_NAMES
from kinetosis_ros.errors import InputError
from kinetosis_ros.flight import acah
from kinetosis_ros.flight.design import PAPER_DRB_RAD_S, design_acah, design_preset

PAPER_TARGETS = {"ads33": (0.9, 0.5), "new": (1.0, 1.58), "aggressive": (3.28, 4.42)}
"""Paper Table 1 and 'Controller Adaption' (roll, pitch), rad/s."""


@pytest.fixture(scope="module")
def designs():
    return {name: design_preset(name) for name in PRESET_NAMES}


def drb_from_python_control(design, axis):
    """Independent path: |S| from control.feedback on a dense grid, first -3 dB crossing."""
    L = acah.loop_tf(design.gains[axis], design.channel_poles(axis))
    S = control.feedback(1, L)
    w = np.logspace(-2, 2, 40001)
    mag_db = 20 * np.log10(np.abs(S(1j * w)))
    k = np.nonzero(mag_db >= -3.0)[0][0]
    return np.interp(-3.0, mag_db[k - 1:k + 1], w[k - 1:k + 1])


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_preset_meets_paper_drbs_within_2_percent_at_pm_60(designs, name):
    design = designs[name]
    roll, pitch = PAPER_TARGETS[name]
    for axis, target in (("roll", roll), ("pitch", pitch)):
        assert drb_from_python_control(design, axis) == pytest.approx(target, rel=0.02)
        L = acah.loop_tf(design.gains[axis], design.channel_poles(axis))
        gm, pm, *_ = control.stability_margins(L)
        assert pm == pytest.approx(60.0, abs=3.0)
        assert np.all(control.poles(control.feedback(L, 1)).real < 0)


def test_presets_solve_to_the_targets_far_tighter_than_required(designs):
    for name, design in designs.items():
        m = design.metrics()
        for axis in AXES:
            assert m[axis]["drb_rad_s"] == pytest.approx(design.targets_rad_s[axis], rel=1e-6)
            assert m[axis]["pm_deg"] == pytest.approx(60.0, abs=1e-3)


def test_new_targets_come_from_the_linearised_kinetosis_model(designs):
    assert designs["new"].target_source == "models.svc_linear peaks"
    assert designs["new"].targets_rad_s["roll"] == pytest.approx(1.0, rel=1e-9)
    assert designs["new"].targets_rad_s["pitch"] == pytest.approx(1.58, rel=1e-9)


def test_controller_kinds_follow_the_paper(designs):
    assert designs["ads33"].gains["pitch"].kd == 0 and designs["new"].gains["roll"].kd == 0
    for axis in ("roll", "pitch"):
        g = designs["aggressive"].gains[axis]
        assert g.kind == "PID" and g.kd > 0 and g.tf_s == acah.TF_PID_S


def test_pi_cannot_reach_the_aggressive_pitch_drb_at_pm_60():
    # on the 1/((s+0.1)(s+5)) channel a PI keeps PM 60 deg only up to ~3 rad/s: the paper's
    # reason for the D part of the aggressive design
    with pytest.raises(InputError, match="no design reaches"):
        acah.design_pi((-0.1, -5.0), PAPER_DRB_RAD_S["aggressive"]["pitch"])


def test_pi_gains_on_an_integrator_channel_match_the_closed_form():
    # G = 1/s, K = kp (1 + z/s): PM 60 at w_c needs z = w_c tan(30 deg); |L(jw_c)| = 1
    g = acah.pi_at_crossover((0.0,), 2.0, 60.0)
    z = 2.0 * np.tan(np.radians(30.0))
    assert g.ki / g.kp == pytest.approx(z, rel=1e-12)
    assert g.kp == pytest.approx(2.0 / np.hypot(1.0, z / 2.0), rel=1e-12)


def test_all_presets_pass_the_ads33_hover_limits(designs):
    for name, design in designs.items():
        m = design.metrics()
        for axis in AXES:
            assert m[axis]["ads33"]["all"], (name, axis, m[axis])
            assert m[axis]["drp_db"] <= acah.ADS33_LIMITS["drp_max_db"]
            assert m[axis]["gm_db"] is None  # quasi-static rotor, no delay: no phase crossover


def test_a_roll_drb_below_ads33_fails_the_limit():
    design = design_acah({"roll": 0.6, "pitch": 0.5})
    m = design.metrics()
    assert m["roll"]["drb_rad_s"] == pytest.approx(0.6, rel=1e-6)
    assert m["roll"]["ads33"]["drb"] is False and m["roll"]["ads33"]["all"] is False
    assert m["pitch"]["ads33"]["all"] is True


def test_bad_targets_are_input_errors():
    with pytest.raises(InputError, match="positive"):
        acah.design_pi((-0.1, -5.0), float("nan"))
    with pytest.raises(InputError, match="PI or PID"):
        design_acah({"roll": 1.0}, {"roll": "PD"})


# --- robustness check: the same gains with an actuator and a delay ---------------------------
def test_a_pure_delay_takes_exactly_omega_c_tau_off_the_phase_margin(designs):
    """|e^(-j w tau)| = 1: the crossover stays, the PM drops by w_c tau (analytic); the delay
    margin is the delay at which the loop goes unstable (Pade model's poles)."""
    for name, axis in (("new", "pitch"), ("aggressive", "roll")):
        d = designs[name]
        gains, poles = d.gains[axis], d.channel_poles(axis)
        base = acah.evaluate_loop(gains, poles, axis)
        tau = 0.05
        left = acah.evaluate_with(gains, poles, acah.UnmodelledDynamics(delay_s=tau), axis)
        assert left["crossover_rad_s"] == pytest.approx(base["crossover_rad_s"], rel=1e-4)
        expected = base["pm_deg"] - np.degrees(base["crossover_rad_s"] * tau)
        assert left["pm_deg"] == pytest.approx(expected, abs=0.05)
        dm = base["delay_margin_s"]
        assert dm == pytest.approx(np.radians(base["pm_deg"]) / base["crossover_rad_s"])
        assert acah.evaluate_with(gains, poles, acah.UnmodelledDynamics(delay_s=0.97 * dm))["stable"]
        assert not acah.evaluate_with(gains, poles,
                                      acah.UnmodelledDynamics(delay_s=1.03 * dm))["stable"]


def test_without_unmodelled_dynamics_the_check_equals_the_design_evaluation(designs):
    for name in PRESET_NAMES:
        d = designs[name]
        for axis in AXES:
            a = acah.evaluate_loop(d.gains[axis], d.channel_poles(axis), axis)
            b = acah.evaluate_with(d.gains[axis], d.channel_poles(axis),
                                   acah.UnmodelledDynamics(), axis)
            for key in ("pm_deg", "crossover_rad_s", "drb_rad_s", "drp_db", "delay_margin_s"):
                assert b[key] == pytest.approx(a[key], rel=1e-4), (name, axis, key)
            assert b["stable"] and b["gm_db"] is None


def test_gain_margin_from_the_frequency_response_equals_the_pade_model(designs):
    """Independent path: python-control margins of the rational (Pade) loop."""
    extra = acah.UnmodelledDynamics(actuator_bandwidth_rad_s=30.0, actuator_damping=0.6,
                                    delay_s=0.08)
    for name, axis in (("ads33", "roll"), ("new", "pitch"), ("aggressive", "pitch")):
        d = designs[name]
        gains, poles = d.gains[axis], d.channel_poles(axis)
        ours = acah.evaluate_with(gains, poles, extra, axis)
        gm, pm, _, _, wgc, _ = control.stability_margins(acah.loop_tf(gains, poles)
                                                         * extra.transfer_function())
        assert ours["gm_db"] == pytest.approx(20 * np.log10(gm), abs=0.02)
        assert ours["pm_deg"] == pytest.approx(pm, abs=0.05)


def test_unmodelled_dynamics_reject_nonsense():
    for kwargs in ({"delay_s": -0.01}, {"delay_s": float("nan")},
                   {"actuator_bandwidth_rad_s": 0.0}, {"actuator_damping": 0.0}):
        with pytest.raises(InputError):
            acah.UnmodelledDynamics(**kwargs)


def test_pade_sections_equal_the_pade_polynomial_for_any_delay():
    for tau in (0.1, 0.01, 1e-4):
        num, den = control.pade(tau, acah.PADE_ORDER)
        w = np.array([0.03, 0.3, 3.0]) / tau
        ref = control.tf(num, den)(1j * w) if tau > 1e-3 else np.exp(-1j * w * tau)
        ours = np.array([complex(acah.UnmodelledDynamics(delay_s=tau).transfer_function()(1j * x))
                         for x in w])
        np.testing.assert_allclose(ours, ref, atol=1e-6)
        np.testing.assert_allclose(np.abs(ours), 1.0, rtol=1e-12)          # all-pass
