"""The AFCS commands as a user runs them: design / study / drb-sweep / report (JSON on stdout)."""
import json
import subprocess
import sys

import pytest


def run(*args, check=True, timeout=600):
    proc = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", *args],
                          capture_output=True, text=True, timeout=timeout)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


@pytest.mark.parametrize("preset,roll,pitch", [("ads33", 0.9, 0.5), ("new", 1.0, 1.58),
                                               ("aggressive", 3.28, 4.42)])
def test_design_json_meets_the_contract(preset, roll, pitch):
    # issue 3: per axis drb_rad_s, drp_db, pm_deg, gm_db, kp, ki, kd; DRB within 2 % at PM 60 +- 3
    doc = json.loads(run("design", "--preset", preset, "--json").stdout)
    for axis in ("roll", "pitch", "heave", "yaw"):
        assert {"drb_rad_s", "drp_db", "pm_deg", "gm_db", "kp", "ki", "kd"} <= set(doc[axis])
        assert abs(doc[axis]["pm_deg"] - 60) <= 3
    assert doc["roll"]["drb_rad_s"] == pytest.approx(roll, rel=0.02)
    assert doc["pitch"]["drb_rad_s"] == pytest.approx(pitch, rel=0.02)
    assert (doc["pitch"]["kd"] > 0) == (preset == "aggressive")
    assert doc["decoupling"]["relative_degrees"] == [1, 2, 2, 2]
    assert all(z["re"] < 0 for z in doc["decoupling"]["zero_dynamics_rad_s"])
    assert doc["all_ads33_pass"] is True


def test_design_overrides_and_table(tmp_path):
    png = tmp_path / "s.png"
    doc = json.loads(run("design", "--preset", "ads33", "--pitch-drb", "2.0", "--json",
                         "--plot", str(png)).stdout)
    assert doc["pitch"]["drb_rad_s"] == pytest.approx(2.0, rel=1e-6)
    assert png.stat().st_size > 10000
    text = run("design", "--preset", "new").stdout
    assert "pitch" in text and "zero dynamics" in text


def test_design_robustness_check_with_actuator_and_delay():
    doc = json.loads(run("design", "--preset", "aggressive", "--delay", "0.1",
                         "--actuator-bandwidth", "40", "--json").stdout)
    assert doc["unmodelled_dynamics"] == {"actuator_bandwidth_rad_s": 40.0, "actuator_damping": 0.7,
                                          "delay_s": 0.1, "pade_order": 6}
    for axis in ("heave", "roll", "pitch", "yaw"):
        left = doc[axis]["with_unmodelled"]
        assert left["pm_deg"] < doc[axis]["pm_deg"] and left["gm_db"] is not None
        assert doc[axis]["delay_margin_s"] > 0
    # the aggressive pitch loop (crossover 7 rad/s, delay margin 0.15 s) keeps almost nothing
    assert doc["pitch"]["with_unmodelled"]["pm_deg"] < 10
    assert doc["all_ads33_pass"] and not doc["all_ads33_pass_with_unmodelled"]
    # the whole MIMO loop (decoupling feedback through the delay too) is already unstable
    assert doc["full_loop_with_unmodelled"]["stable"] is False
    text = run("design", "--preset", "new", "--delay", "0.05").stdout
    assert "same gains with no actuator, delay 0.05 s" in text and "DM s" in text
    assert "whole MIMO loop" in text and ": stable" in text


def test_study_with_actuator_and_delay():
    doc = json.loads(run("study", "--json", "--seeds", "1", "--duration", "30", "--delay", "0.05",
                         "--actuator-bandwidth", "40").stdout)
    assert doc["unmodelled_dynamics"]["delay_s"] == 0.05
    proc = run("study", "--seeds", "1", "--duration", "30", "--delay", "0.1",
               "--actuator-bandwidth", "40", check=False)
    assert proc.returncode == 2 and "aggressive: the closed loop is unstable" in proc.stderr


def test_study_json_has_presets_and_reductions_on_a_short_run(tmp_path):
    png = tmp_path / "fig9.png"
    proc = run("study", "--json", "--seeds", "2", "--duration", "60", "--plot", str(png))
    doc = json.loads(proc.stdout)  # stdout is only JSON; the progress bar is on stderr
    for name in ("ads33", "new", "aggressive"):
        entry = doc["presets"][name]
        assert {"fmss_final_mean", "fmss_final_std", "drb_roll", "drb_pitch"} <= set(entry)
        assert len(entry["fmss_final_per_seed"]) == 2
    assert set(doc["reduction_pct"]) == {"new", "aggressive"}
    assert doc["presets"]["new"]["drb_pitch"] == pytest.approx(1.58)
    assert doc["seeds"] == [0, 1] and doc["duration_s"] == pytest.approx(60.0)
    assert png.stat().st_size > 10000


def test_drb_sweep_json(tmp_path):
    doc = json.loads(run("drb-sweep", "--axis", "roll", "--json", "--seeds", "1", "--duration", "40",
                         "--drbs", "0.9,1.5,3.28", "--plot", str(tmp_path / "f12.png"),
                         "--plot-slope", str(tmp_path / "f13.png")).stdout)
    assert doc["axis"] == "roll" and doc["drb_rad_s"] == [0.9, 1.5, 3.28]
    assert len(doc["curves"]) == 3  # the presets' pitch designs
    for c in doc["curves"]:
        assert len(c["fmss_final_mean"]) == len(c["dfmss_dlog10drb"]) == 3
        assert "turning_drb_rad_s" in c["turning_point"]
    assert (tmp_path / "f13.png").stat().st_size > 10000


@pytest.mark.parametrize("args,message", [
    (("study", "--seeds", "0"), "--seeds"),
    (("study", "--duration", "-5"), "--duration"),
    (("drb-sweep", "--drbs", "1,x"), "--drbs"),
    (("drb-sweep", "--drbs", "2,1,3", "--duration", "10"), "increasing"),
    (("design", "--roll-drb", "-1"), "--roll-drb"),
    (("design", "--delay", "-0.1"), "delay must be"),
    (("design", "--actuator-bandwidth", "0"), "actuator bandwidth"),
])
def test_bad_arguments_exit_2_with_the_reason(args, message):
    proc = run(*args, check=False)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert proc.stdout == ""


@pytest.mark.serial   # shares the session's quick report with the browser test (serial)
def test_report_writes_every_figure_and_the_table(quick_report):
    out = quick_report
    names = {p.name for p in out.iterdir()}
    for fig in ("fig03_pitch_rate_sweep.png", "fig04_10_conflict_bode.png", "fig06_fmss_vs_pitch_drb.png",
                "fig07_dfmss_pitch.png", "fig08_sensitivity_pitch.png", "fig09_fmss_time.png",
                "fig11_sensitivity_roll.png", "fig12_fmss_vs_roll_drb.png", "fig13_dfmss_roll.png",
                "turbulence_sensitivity.png", "report.md", "report.json", "report.html"):
        assert fig in names
    md = (out / "report.md").read_text()
    assert "| ads33 | 9.4 |" in md and "-28 %" in md and "-75 %" in md
    doc = json.loads((out / "report.json").read_text())
    assert doc["settings"]["duration"] == 30.0
    # the synthesised designs next to the presets (issue 11), in both settings
    assert "Kinetosis-optimal synthesis" in md and "| synthesised |" in md
    for case in doc["synthesis"].values():
        assert case["fmss_final_mean"] > 0 and set(case["presets"]) == {"ads33", "new", "aggressive"}
        assert all(c["ok"] for c in case["constraints"])
