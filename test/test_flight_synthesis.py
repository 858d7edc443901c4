"""Kinetosis-optimal ACAH synthesis (issue 11): the pieces against independent paths, the
optimiser against a dense grid, and the command's contract.

* exact-delay margins (acah.loop_margins) = python-control's FRD margins;
* loop shaping with the actuator and delay in the loop puts the crossover and PM where asked
  (checked with python-control on the Pade model);
* the hover-equilibrium linearisation of the kinetosis model = the nonlinear model for small
  inputs; its observable part has the same transfer function;
* E[Hill] of a Gaussian conflict = Monte Carlo; the Lyapunov rms = the study's sampled rms;
* on a one-channel problem the optimiser is within 1 % of a dense grid search;
* ``kinetosis synthesize``: the JSON of the issue, a parameter file, exit 2 on bad options and
  on infeasible problems with the binding constraint named.
"""
import json
import math
import subprocess
import sys

import control
import numpy as np
import pytest

from kinetosis_ros.errors import InputError
from kinetosis_ros.flight import acah, synthesis
from kinetosis_ros.flight.acah import UnmodelledDynamics
from kinetosis_ros.contract import AXES
from kinetosis_ros.contract import PRESET_NAMES as PRESETS
from kinetosis_ros.flight.design import design_preset

ROBUST = UnmodelledDynamics(actuator_bandwidth_rad_s=40.0, actuator_damping=0.7, delay_s=0.1)
PITCH_POLES = (-0.1, -5.0)


@pytest.fixture(scope="module")
def presets():
    return {name: design_preset(name) for name in PRESETS}


# --- margins and loop shaping -----------------------------------------------------------------
@pytest.mark.parametrize("extra", [ROBUST, UnmodelledDynamics(delay_s=0.3),
                                   UnmodelledDynamics(actuator_bandwidth_rad_s=25.0)])
def test_exact_delay_margins_equal_python_control_frd(presets, extra):
    grid = acah._OMEGA_GRID
    for name in PRESETS:
        for axis in AXES:
            g, poles = presets[name].gains[axis], presets[name].channel_poles(axis)
            ours = acah.loop_margins(g, poles, extra)
            L = acah.controller_response(g, grid) * acah.plant_response(poles, grid) \
                * extra.response(grid)
            gm, pm, _, wpc, wgc, _ = control.stability_margins(control.frd(L, grid))
            assert ours["pm_deg"] == pytest.approx(pm, abs=1e-3), (name, axis)
            assert ours["crossover_rad_s"] == pytest.approx(wgc, rel=1e-4)
            if np.isfinite(gm):
                assert ours["gm_db"] == pytest.approx(20 * np.log10(gm), abs=1e-3)
            else:
                assert ours["gm_db"] is None


@pytest.mark.parametrize("wc, pm, ratio", [(1.0, 50.0, None), (2.5, 45.0, 2.0), (3.0, 50.0, 3.0)])
def test_loop_shaping_with_the_delay_places_crossover_and_pm(wc, pm, ratio):
    """Independent path: python-control margins of the rational loop with the Pade delay."""
    if ratio is None:
        g = acah.pi_at_crossover(PITCH_POLES, wc, pm, ROBUST)
    else:
        g = acah.pid_at_crossover(PITCH_POLES, wc, pm, ratio, extra=ROBUST)
    assert g is not None
    L = acah.loop_tf(g, PITCH_POLES) * ROBUST.transfer_function()
    _, pm_ref, _, _, wgc_ref, _ = control.stability_margins(L)
    assert wgc_ref == pytest.approx(wc, rel=1e-3)
    assert pm_ref == pytest.approx(pm, abs=0.1)          # the Pade [6/6] phase error at w_c
    ours = acah.loop_margins(g, PITCH_POLES, ROBUST)
    assert ours["crossover_rad_s"] == pytest.approx(wc, rel=1e-9)
    assert ours["pm_deg"] == pytest.approx(pm, abs=1e-6)


def test_infeasible_loop_shaping_points_are_refused():
    # a PI cannot add phase: PM 80 at 3 rad/s behind a 0.1 s delay needs lead
    assert acah.pi_at_crossover(PITCH_POLES, 3.0, 80.0, ROBUST) is None
    problem = synthesis.SynthesisProblem(unmodelled=ROBUST, controller="PI", free_axes=("pitch",))
    par = synthesis.Parameterisation(problem, {"pitch": PITCH_POLES})
    gains, shortfall = par.gains(par.unit({"pitch": (10.0, 80.0, None)}))
    assert gains is None and shortfall > 0


# --- surrogate pieces ---------------------------------------------------------------------------
def test_head_input_map_is_the_first_order_state_path():
    from kinetosis_ros.models.frames import head_inputs_from_body_states, head_inputs_linear_map

    rng = np.random.default_rng(3)
    x, xdot = rng.normal(size=9), rng.normal(size=9)
    eps = 1e-6
    full = head_inputs_from_body_states((eps * x)[None], (eps * xdot)[None])
    head = np.concatenate([full.a_head[0], full.omega_head[0],
                           full.gravity_head[0] - np.array([0.0, 0.0, -9.81])]) / eps
    np.testing.assert_allclose(head, head_inputs_linear_map() @ np.concatenate([x, xdot]),
                               rtol=1e-4, atol=1e-4)   # second-order terms / eps


def _small_tilting_motion(amp=0.01, w=1.3, duration_s=60.0, dt=0.01):
    """A small roll-and-pitch oscillation from rest: (t, phi, theta, omega_head, gravity_head)."""
    t = np.arange(0, duration_s, dt)
    phi, theta = amp * (1 - np.cos(w * t)), amp * (1 - np.cos(0.7 * w * t))
    p, q = amp * w * np.sin(w * t), amp * 0.7 * w * np.sin(0.7 * w * t)
    omega_head = np.stack([p, -q, 0 * t], axis=-1)
    g = 9.81
    gravity = np.stack([-g * np.sin(theta), -g * np.sin(phi) * np.cos(theta),
                        -g * np.cos(phi) * np.cos(theta)], axis=-1)
    return t, phi, theta, omega_head, gravity


def test_hover_linearisation_equals_the_nonlinear_model_for_small_inputs():
    """A 0.01 rad roll-and-pitch oscillation from rest, with its rates: the linear conflict
    equals the nonlinear model's in x and y to 0.1 % (the z conflict is second order in the
    angles and stays below 3 %); the observable part has the same transfer function."""
    import scipy.signal

    from kinetosis_ros.models.frames import HeadInputs
    from kinetosis_ros.models.svc_linear import (hover_equilibrium_matrices,
                                                 observable_conflict_model, output_matrix)
    from kinetosis_ros.models.svc_nonlinear import NonlinearSVC

    dt, g = 0.01, 9.81
    t, phi, theta, omega_head, gravity = _small_tilting_motion(dt=dt)
    zeros = np.zeros_like(gravity)
    inputs = HeadInputs(a_head=zeros, omega_head=omega_head, gravity_head=gravity,
                        euler_body=np.stack([phi, theta, 0 * t], -1), a_body=zeros)
    nonlinear = NonlinearSVC().simulate(inputs, dt).conflict_head
    A, B = hover_equilibrium_matrices()
    u = np.concatenate([zeros, omega_head, gravity - np.array([0, 0, -g])], axis=-1)
    sys = scipy.signal.StateSpace(A, B, output_matrix(), np.zeros((3, 9)))
    _, linear, _ = scipy.signal.lsim(sys, u, t)
    scale = np.abs(nonlinear).max()
    assert np.abs(linear - nonlinear)[:, :2].max() < 1e-3 * scale
    assert np.abs(nonlinear[:, 2]).max() < 0.03 * scale
    A_o, B_o, C_o = observable_conflict_model(A, B)
    assert A_o.shape[0] < A.shape[0] and np.all(np.linalg.eigvals(A_o).real < 0)
    s = 1j * np.array([0.05, 0.5, 2.0])
    for sk in s:
        full = output_matrix() @ np.linalg.solve(sk * np.eye(21) - A, B)
        red = C_o @ np.linalg.solve(sk * np.eye(A_o.shape[0]) - A_o, B_o)
        np.testing.assert_allclose(red, full, atol=1e-7)


def test_in1_rest_linearisation_equals_nonlinear_in1_for_small_inputs():
    """IN1 linearised about upright rest (as the paper model about hover): for a 0.01 rad
    roll-and-pitch oscillation (specific force = minus gravity, with its rates) the linear
    conflict equals nonlinear IN1's in x and y to 0.2 %; the surrogate's conflict model (gravity
    estimate as the integral of the rates, observable part) has the full model's transfer
    function."""
    import scipy.signal

    from kinetosis_ros.models.svc_in1 import IN1SVC
    from kinetosis_ros.models.svc_linear import in1_conflict_model, in1_rest_matrices

    t, _, _, omega_head, gravity = _small_tilting_motion()
    f_head = -gravity
    nonlinear = IN1SVC().simulate_specific_force(f_head, omega_head, 0.01).conflict_head
    A, B = in1_rest_matrices()
    C = np.zeros((3, 21))
    C[:, 0:3], C[:, 3:6] = np.eye(3), -np.eye(3)
    u = np.concatenate([f_head - np.array([0, 0, 9.81]), omega_head], axis=-1)
    _, linear, _ = scipy.signal.lsim(scipy.signal.StateSpace(A, B, C, np.zeros((3, 6))), u, t)
    scale = np.abs(nonlinear).max()
    assert scale > 1e-3
    assert np.abs(linear - nonlinear)[:, :2].max() < 2e-3 * scale
    m = in1_conflict_model()
    assert np.all(np.linalg.eigvals(m.A).real < 0)
    for sk in 1j * np.array([0.02, 0.3, 2.0]):
        full = C @ np.linalg.solve(sk * np.eye(21) - A, B)
        gravity_of_rate = np.vstack([np.hstack([np.eye(3), np.zeros((3, 3))]),
                                     np.hstack([np.zeros((3, 3)), np.eye(3)]),
                                     np.hstack([np.zeros((3, 3)), m.K_g / sk])])
        red = m.C @ np.linalg.solve(sk * np.eye(m.A.shape[0]) - m.A, m.B) @ gravity_of_rate
        np.testing.assert_allclose(red, full, atol=1e-7)


@pytest.mark.parametrize("extra", [None, ROBUST])
def test_in1_surrogate_ranks_designs_as_nonlinear_in1(presets, extra):
    """The IN1 surrogate against the nonlinear IN1 study (2 seeds, 20 min) of every stable
    preset and of a high-gain roll PID that lets the helicopter drift (large body velocities:
    the transport term omega x V dominates its conflict): the same ranking, and each within
    5 % (presets) / 20 % (the drifting design, whose velocity is far from Gaussian)."""
    from kinetosis_ros.flight.acah import Gains
    from kinetosis_ros.flight.design import ACAHDesign
    from kinetosis_ros.flight.study import simulate_fmss
    from kinetosis_ros.flight.turbulence import ceti_table

    base = presets["aggressive"]
    gains = dict(presets["new"].gains)
    gains["roll"] = Gains(44.2, 0.41, 5.51, acah.TF_PID_S)
    gains["pitch"] = Gains(20.4, 25.2, 4.13, acah.TF_PID_S)
    drifting = ACAHDesign(name="drifting", targets_rad_s=base.targets_rad_s, gains=gains,
                          decoupling=base.decoupling, plant=base.plant,
                          kinds={a: g.kind for a, g in gains.items()}, target_source="test")
    ceti = ceti_table(base.plant, "medium")
    surrogate = synthesis.Surrogate(ceti, extra, model="in1")
    designs = [d for d in (*presets.values(), drifting) if surrogate.evaluate(d)["stable"]]
    assert len(designs) >= 3
    predicted = np.array([surrogate.evaluate(d)["fmss"] for d in designs])
    run = simulate_fmss(designs, ceti, seeds=range(2), unmodelled=extra, in1=True)
    study = run.msi_in1_final.mean(axis=1)
    assert list(np.argsort(predicted)) == list(np.argsort(study))
    error = np.abs(predicted / study - 1.0)
    assert np.all(error[:-1] < 0.05), dict(zip(run.names, error))
    assert error[-1] < 0.20


def test_expected_hill_equals_monte_carlo():
    rng = np.random.default_rng(0)
    lam = np.array([0.02, 0.1, 0.4]) ** 2
    dv = rng.normal(size=(400_000, 3)) * np.sqrt(lam)
    s = np.sum(dv**2, axis=1) / 0.5**2
    mc = np.mean(s / (1 + s))
    assert synthesis.expected_hill(lam, 0.5) == pytest.approx(mc, rel=5e-3)
    # the general-exponent cubature agrees with the n = 2 identity
    assert synthesis.expected_hill(lam, 0.5, n=2.0000001) == pytest.approx(
        synthesis.expected_hill(lam, 0.5), rel=1e-3)


def test_lyapunov_rms_equals_the_study_rms(presets):
    """The surrogate's stationary control rms against the 20-minute study's sampled rms."""
    from kinetosis_ros.flight.study import simulate_fmss
    from kinetosis_ros.flight.turbulence import ceti_table

    ceti = ceti_table(presets["new"].plant, "medium")
    sur = synthesis.Surrogate(ceti, ROBUST).evaluate(presets["new"])
    run = simulate_fmss([presets["new"]], ceti, seeds=range(4), unmodelled=ROBUST)
    sampled = run.rms["deflection_pct"][0].mean(axis=0)
    np.testing.assert_allclose(sur["deflection_rms_pct"], sampled, rtol=0.05)
    assert sur["fmss"] == pytest.approx(float(run.fmss_final[0].mean()), rel=0.1)


# --- the optimiser against a dense grid ----------------------------------------------------------
def test_optimiser_is_within_1pct_of_a_dense_grid_on_one_channel():
    """Pitch PI only (roll, heave, yaw at `new`), actuator and delay in the loop: the DE +
    polish optimum of the surrogate FMSS within 1 % of the best feasible point of a 45 x 30
    grid over (crossover, PM), refined 3x around its best cell."""
    problem = synthesis.SynthesisProblem(unmodelled=ROBUST, controller="PI", free_axes=("pitch",),
                                         maxiter=30)
    evaluator, _, _ = synthesis.build_evaluator(problem)
    best, _ = synthesis.search(evaluator)
    assert best.feasible

    grid_eval, _, _ = synthesis.build_evaluator(problem)
    def feasible_fmss(a, b):
        c = grid_eval(np.array([a, b]))
        return c.fmss if c.feasible else math.inf

    u1, u2 = np.linspace(0, 1, 45), np.linspace(0, 1, 30)
    values = np.array([[feasible_fmss(a, b) for b in u2] for a in u1])
    i, j = np.unravel_index(np.argmin(values), values.shape)
    fine1 = np.linspace(u1[max(i - 1, 0)], u1[min(i + 1, 44)], 30)
    fine2 = np.linspace(u2[max(j - 1, 0)], u2[min(j + 1, 29)], 30)
    fine = min(feasible_fmss(a, b) for a in fine1 for b in fine2)
    grid_best = min(values.min(), fine)
    assert math.isfinite(grid_best)                      # the grid found feasible points
    assert best.fmss == pytest.approx(grid_best, rel=0.01)


# --- the command -------------------------------------------------------------------------------
def _run(tmp_path, *args):
    return subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", "synthesize", *args],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)


def test_synthesize_json_and_parameter_file(tmp_path):
    out = _run(tmp_path, "--delay", "0.1", "--actuator-bandwidth", "40", "--seeds", "2",
               "--duration", "300", "--maxiter", "12", "--json", "--out", "gains.yaml")
    assert out.returncode == 0, out.stderr[-3000:]
    d = json.loads(out.stdout)
    for axis in AXES:
        assert set(d["design"][axis]) >= {"kp", "ki", "kd", "drb_rad_s", "drp_db", "pm_deg",
                                          "gm_db", "delay_margin_s"}
    assert len(d["constraints"]) >= 4
    assert all(set(c) >= {"name", "value", "limit", "ok"} for c in d["constraints"])
    assert all(c["ok"] for c in d["constraints"]) and d["feasible"]
    assert {"fmss_final_mean", "fmss_final_std", "surrogate", "reduction_pct", "presets",
            "evaluations", "wall_s"} <= set(d)
    assert set(d["reduction_pct"]) == {"vs_ads33", "vs_new"}
    assert set(d["presets"]) == set(PRESETS)
    for p in d["presets"].values():
        assert set(p) >= {"feasible", "fmss_final_mean", "violated"}
    # with this actuator and delay the aggressive preset is unstable: infeasible, no FMSS
    assert not d["presets"]["aggressive"]["feasible"]
    assert "mimo_stable_max_real_pole_rad_s" in d["presets"]["aggressive"]["violated"]
    assert d["fmss_final_mean"] < d["presets"]["new"]["fmss_final_mean"]
    assert d["reduction_pct"]["vs_ads33"] > 0
    # the design table is what the margins say (independent: python-control on the Pade loop)
    pitch = d["design"]["pitch"]
    g = acah.Gains(pitch["kp"], pitch["ki"], pitch["kd"], pitch["tf_s"])
    _, pm, _, _, _, _ = control.stability_margins(acah.loop_tf(g, PITCH_POLES)
                                                  * ROBUST.transfer_function())
    assert pm == pytest.approx(pitch["pm_deg"], abs=0.2) and pitch["pm_deg"] >= 45.0
    import yaml

    params = yaml.safe_load((tmp_path / "gains.yaml").read_text())["acah_controller"]["ros__parameters"]
    assert params["preset"] == "aggressive"                       # PID with the presets' roll-off
    assert params["kp"] == pytest.approx([d["design"][a]["kp"] for a in AXES], rel=1e-12)
    assert params["kd"][2] == pytest.approx(pitch["kd"], rel=1e-12)


def test_synthesize_in1_meets_its_constraints_and_beats_the_presets_under_in1(tmp_path):
    """--model in1 on a short problem (2 seeds, 5 minutes) with the actuator and the delay:
    every constraint holds; under nonlinear IN1 the synthesised design is lower on every seed
    than every feasible preset and than every stable one (here none is feasible: ads33 misses
    the DRBs, new the pitch PM); the JSON shows the IN1 surrogate and the study."""
    out = _run(tmp_path, "--delay", "0.1", "--actuator-bandwidth", "40", "--model", "in1",
               "--seeds", "2", "--duration", "300", "--maxiter", "8", "--json")
    assert out.returncode == 0, out.stderr[-3000:]
    d = json.loads(out.stdout)
    assert d["feasible"] and all(c["ok"] for c in d["constraints"])
    obj = d["objective"]
    assert obj["model"] == "in1" and obj["score"] == "msi_pct" and len(obj["final_per_seed"]) == 2
    assert d["msi_in1_final_mean_pct"] == obj["final_mean"]
    assert "IN1" in d["surrogate"]["model"] and d["surrogate"]["msi_final_pct"] > 0
    # 5 minutes: the start-up transient that the stationary surrogate leaves out weighs more
    # (-16 % measured); the 20-minute agreement is tested above
    assert abs(d["surrogate"]["relative_error_vs_nonlinear"]) < 0.25
    stable = {n: p for n, p in d["presets"].items() if p["msi_in1_final_mean_pct"] is not None}
    assert set(stable) == {"ads33", "new"}
    for name, p in stable.items():
        assert p["synthesised_lower_on_every_seed"], name
        assert all(s < v for s, v in zip(obj["final_per_seed"], p["msi_in1_final_per_seed_pct"]))
    for p in d["presets"].values():
        if p["feasible"]:
            assert p["synthesised_lower_on_every_seed"]
    assert d["reduction_pct"]["vs_new"] > 0 and d["reduction_pct"]["vs_ads33"] > 0
    assert d["fmss_final_mean"] > 0          # the paper model's FMSS of the same design too


def test_pareto_fronts_span_the_trade_off(tmp_path):
    """--pareto on a short problem: the activity front (epsilon constraint on the free axes'
    controls) reaches below `new`'s rms and up to the limit, every point meets its limit, a
    looser limit is never worse; the PM front likewise; the study confirms every point; the
    figure and the table are written."""
    out = _run(tmp_path, "--delay", "0.1", "--actuator-bandwidth", "40", "--seeds", "1",
               "--duration", "300", "--maxiter", "4", "--pareto", "front.png", "--json")
    assert out.returncode == 0, out.stderr[-3000:]
    front = json.loads(out.stdout)["pareto"]
    assert front["activity_controls"] == ["lateral", "longitudinal"]
    act = [r for r in front["activity"] if r["score_surrogate"] is not None]
    assert act and min(r["max_rms_ratio"] for r in act) < 0.9       # well below `new`'s rms
    assert max(r["rms_factor"] for r in act) == 2.0
    for r in act:
        assert r["max_rms_ratio"] <= r["rms_factor"] * (1 + 1e-9)
        assert r["score_study"] > 0
    scores = [r["score_surrogate"] for r in act]                     # rising limits
    assert all(b <= a * (1 + 1e-12) for a, b in zip(scores, scores[1:]))
    assert scores[0] > scores[-1]                                    # a trade-off, not flat
    for r in front["activity"]:
        if r["score_surrogate"] is None:
            assert r["binding"]
    pm = [r for r in front["phase_margin"] if r["score_surrogate"] is not None]
    assert len(pm) >= 3 and pm[-1]["pm_min_deg"] >= 65.0
    for r in pm:
        assert r["min_pm_deg"] >= r["pm_min_deg"] - 1e-6
    pm_scores = [r["score_surrogate"] for r in pm]
    assert all(b >= a * (1 - 1e-12) for a, b in zip(pm_scores, pm_scores[1:]))
    assert (tmp_path / "front.png").stat().st_size > 10_000
    table = (tmp_path / "front.csv").read_text().splitlines()
    assert table[0].startswith("front,limit,score_surrogate,score_study")
    assert len(table) == 1 + len(front["activity"]) + len(front["phase_margin"])


@pytest.mark.parametrize("args, message", [
    (["--delay", "-0.1"], "--delay must be a non-negative"),
    (["--pm-min", "95"], "--pm-min must be in"),
    (["--pm-min", "-1"], "--pm-min must be in"),
    (["--free", "roll,bogus"], "free axes"),
    (["--model", "bogus"], "invalid choice"),
    (["--seeds", "0"], "seeds must be at least 1"),
])
def test_bad_options_exit_2_with_a_message(tmp_path, args, message):
    out = _run(tmp_path, *args)
    assert out.returncode == 2, out.stderr
    assert message in out.stderr and "Traceback" not in out.stderr
    assert out.stdout == ""


def test_infeasible_problem_names_the_binding_constraint(tmp_path):
    # heave and yaw stay at `new` (PM ~55 deg with the delay): PM >= 70 cannot be met there
    out = _run(tmp_path, "--delay", "0.1", "--actuator-bandwidth", "40", "--pm-min", "70", "--json")
    assert out.returncode == 2
    assert "pm_heave_deg" in out.stderr and "--free" in out.stderr
    # no loop with the ADS-33 bandwidths rejects the turbulence with a tenth of `new`'s activity
    out = _run(tmp_path, "--delay", "0.1", "--actuator-bandwidth", "40", "--rms-factor", "0.1",
               "--maxiter", "3", "--json")
    assert out.returncode == 2, out.stderr[-2000:]
    doc = json.loads(out.stdout)
    assert doc["feasible"] is False and doc["binding_constraint"].startswith("rms_")
    assert doc["binding_constraint"] in out.stderr and "Traceback" not in out.stderr


def test_problem_rejects_nonsense():
    for kwargs in ({"pm_min_deg": 90.0}, {"gm_min_db": -1.0}, {"rms_factor": 0.0},
                   {"controller": "PD"}, {"free_axes": ()}, {"turbulence": "storm"}):
        with pytest.raises(InputError):
            synthesis.SynthesisProblem(**kwargs)
