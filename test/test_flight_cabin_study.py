"""The turbulence study seat by seat (``simulate_fmss(cabin=...)``, ``kinetosis study --cabin``)."""
import json
import subprocess
import sys

import numpy as np

from kinetosis_ros.cli.cabin import study_seats_document
from kinetosis_ros.contract import PRESET_NAMES
from kinetosis_ros.flight import study
from kinetosis_ros.io.cabin import load_cabin
from kinetosis_ros.models.cabin import Cabin, Seat
from test_flight_study import ceti, designs  # noqa: F401 (the study's fixtures)


def test_seat_at_the_cg_is_the_study_result_exactly_and_others_differ(designs, ceti):
    cabin = Cabin((0.0, 0.0, 0.0), (Seat("cg", (0.0, 0.0, 0.0)), Seat("aft", (-3.0, 1.0, 0.2))))
    run = study.simulate_fmss(designs[:2], ceti, duration_s=120.0, seeds=(0, 1), cabin=cabin,
                              linear=True, chunk_s=50.0)
    assert run.seat_names == ("cg", "aft") and run.seat_fmss_final.shape == (2, 2, 2)
    assert np.array_equal(run.seat_fmss_final[..., 0], run.fmss_final)
    assert np.array_equal(run.seat_fmss_linear_final[..., 0], run.fmss_linear_final)
    assert np.all(np.abs(run.seat_fmss_final[..., 1] / run.fmss_final - 1) > 1e-3)
    # the seats do not change the CG result (same streams)
    plain = study.simulate_fmss(designs[:2], ceti, duration_s=120.0, seeds=(0, 1), chunk_s=50.0)
    assert np.array_equal(plain.fmss_final, run.fmss_final)


def test_in1_seats_at_the_cg_are_the_study_msi_exactly(designs, ceti):
    cabin = Cabin((0.0, 0.0, 0.0), (Seat("cg", (0.0, 0.0, 0.0)), Seat("aft", (-3.0, 1.0, 0.2))))
    run = study.simulate_fmss(designs[:2], ceti, duration_s=60.0, dt_s=0.05, seeds=(2,),
                              cabin=cabin, in1=True)
    assert run.seat_msi_in1_final.shape == (2, 1, 2)
    assert np.array_equal(run.seat_msi_in1_final[..., 0], run.msi_in1_final)
    assert np.all(np.abs(run.seat_msi_in1_final[..., 1] / run.msi_in1_final - 1) > 1e-3)
    assert np.array_equal(run.seat_fmss_final[..., 0], run.fmss_final)
    doc = study_seats_document(cabin, run)
    assert doc["seats"][1]["msi_in1_final_mean_pct"][designs[0].name] == run.seat_msi_in1_final[0, 0, 1]


def test_gyro_differentiator_changes_seat_fmss_by_less_than_one_percent(designs, ceti):
    # the 20-minute exposure at the study's 20 Hz: the differentiator's coarsest window (3 samples)
    run = study.simulate_fmss(designs, ceti, duration_s=1200.0, seeds=(1,),
                              cabin=load_cabin("config/cabin.yaml"), gyro_derivative=True)
    diff = np.abs(run.seat_fmss_gyro_final / run.seat_fmss_final - 1)
    assert np.all(diff < 0.01) and np.any(diff > 0)


def test_study_cabin_cli_reports_seats_ranking_and_drb_leverage():
    proc = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", "study", "--json",
                           "--seeds", "2", "--duration", "120", "--cabin", "config/cabin.yaml"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)["cabin"]
    names = [s["name"] for s in doc["seats"]]
    assert names == list(load_cabin("config/cabin.yaml").names)
    for s in doc["seats"]:
        assert set(s["fmss_final_mean"]) == set(PRESET_NAMES)
        ranked = sorted(PRESET_NAMES, key=lambda p: -s["fmss_final_mean"][p])
        assert s["ranking_ok"] == (ranked == doc["ranking"])
    assert doc["ranking_holds_in_every_seat"] == all(s["ranking_ok"] for s in doc["seats"])
    for preset, seat in doc["worst_seat"].items():
        assert seat == max(doc["seats"], key=lambda s: s["fmss_final_mean"][preset])["name"]
    lever = doc["drb_leverage"]
    assert [p["name"] for p in lever["points"]] == ["cg", *names]
    for p in lever["points"]:
        r = p["reduction_pct"]
        assert p["matters_most"] == ("roll" if r["roll"] > r["pitch"] else "pitch")


def test_study_cabin_bad_file_exits_2(tmp_path):
    bad = tmp_path / "c.yaml"
    bad.write_text("imu_position_m: [0, 0, 0]\nseats: [{name: a, position_m: [0, 0, 0]}, "
                   "{name: a, position_m: [1, 0, 0]}]\n")
    proc = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", "study", "--cabin",
                           str(bad), "--duration", "10", "--seeds", "1"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "seats[1].name" in proc.stderr and "duplicate" in proc.stderr


def test_cabin_figure_and_report_section(tmp_path, designs, ceti):
    import matplotlib.image

    from kinetosis_ros.cli.cabin import plot_cabin, study_seats_document
    from kinetosis_ros.cli.report import _cabin_markdown

    cabin = load_cabin("config/cabin.yaml")
    run = study.simulate_fmss(designs, ceti, duration_s=60.0, seeds=(0,), cabin=cabin)
    doc = study_seats_document(cabin, run)
    png = tmp_path / "cabin.png"
    plot_cabin(png, cabin, doc)
    image = matplotlib.image.imread(png)
    assert image.shape[1] > 2 * image.shape[0] and image[..., :3].std() > 0.05  # three panels
    md = "\n".join(_cabin_markdown(doc))
    for seat in cabin.names:
        assert f"| {seat} |" in md
    assert "Worst seat: ads33" in md


def test_report_refuses_a_bad_cabin_file_before_running(tmp_path):
    bad = tmp_path / "c.yaml"
    bad.write_text("imu_position_m: [0, 0, 0]\nseats: [{name: a, position: [0, 0, 0]}]\n")
    proc = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", "report",
                           str(tmp_path / "out"), "--quick", "--cabin", str(bad)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "'position'" in proc.stderr
