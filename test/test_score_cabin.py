"""``kinetosis score --cabin``: every seat of a cabin from one IMU bag."""
import json
import math

import numpy as np
import pytest
import yaml

from kinetosis_ros.cli.main import main
from kinetosis_ros.io.cabin import load_cabin
from kinetosis_ros.io.scoring import ScoreOptions, score_bag
from kinetosis_ros.io.synthetic import SineMotion, write_imu_bag

RATE = 50.0
DURATION = 60.0
MOTION = SineMotion(pitch_amp_rad=0.1, pitch_freq_hz=0.2, heave_amp_mps2=0.8, heave_freq_hz=0.16)
IMU_AT = [1.5, 0.0, -0.3]   # base_link FLU, m: an IMU forward of and below the CG


def _cabin_file(tmp_path, imu, seats, name="cabin.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"imu_position_m": list(imu), "seats": [
        {"name": n, "position_m": list(p)} for n, p in seats]}))
    return path


def _offset_imu(t_ns, s, w, q):
    """The IMU at IMU_AT instead of the CG: add the lever-arm terms with the motion's exact
    angular acceleration (pitch only: omega_E = (0, -q, 0))."""
    t = (t_ns - t_ns[0]) * 1e-9
    x, xdot = MOTION.states(t)
    omega = np.stack([x[:, 3], -x[:, 4], -x[:, 5]], -1)
    omega_dot = np.stack([xdot[:, 3], -xdot[:, 4], -xdot[:, 5]], -1)
    r = np.array(IMU_AT)
    s = s + np.cross(omega_dot, r) + np.cross(omega, np.cross(omega, r))
    return t_ns, s, w, q, np.ones(t_ns.size, bool)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("cabin_bags")
    write_imu_bag(root / "cg", DURATION, RATE, MOTION)
    write_imu_bag(root / "offset", DURATION, RATE, MOTION, transform=_offset_imu)
    return root


def _json(capsys, *argv):
    code = main(["score", *map(str, argv), "--json"])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if out.strip() else None), err


def test_seat_at_the_imu_is_exactly_the_single_point_result(tmp_path, capsys, bags):
    cabin = _cabin_file(tmp_path, IMU_AT, [("front", [2.0, 0.5, 0.1]), ("at_imu", IMU_AT)])
    code, single, _ = _json(capsys, bags / "offset")
    code_c, doc, _ = _json(capsys, bags / "offset", "--cabin", cabin)
    assert code == code_c == 0
    seat = {s["name"]: s for s in doc["seats"]}["at_imu"]
    for model in ("nonlinear", "linear"):
        assert seat["fmss_final"][model] == single["fmss_final"][model]
        assert seat["fmss_max"][model] == single["fmss_max"][model]
    assert seat["msdv_z"] == single["msdv_z"]
    for model in ("nonlinear", "linear"):     # the RMS of |conflict|: summed in another order
        assert seat["conflict_rms_norm"][model] == pytest.approx(
            math.hypot(*single["conflict_rms"][model]), rel=1e-12)
    assert doc["fmss_final"] == single["fmss_final"]   # the single-point result is unchanged
    assert doc["worst_seat"] in ("front", "at_imu") and doc["cabin"]["reference_m"] == IMU_AT


def test_model_all_gives_every_seat_in1s_msi_and_the_seat_at_the_imu_is_exact(tmp_path, capsys,
                                                                               bags):
    cabin = _cabin_file(tmp_path, IMU_AT, [("front", [2.0, 0.5, 0.1]), ("at_imu", IMU_AT),
                                           ("rear", [-1.0, -0.6, 0.2])])
    code, single, _ = _json(capsys, bags / "offset", "--model", "all")
    code_c, doc, _ = _json(capsys, bags / "offset", "--cabin", cabin, "--model", "all")
    assert code == code_c == 0
    seats = {s["name"]: s for s in doc["seats"]}
    at_imu = seats["at_imu"]
    assert at_imu["msi_final_pct"] == single["msi_final_pct"]     # IN1, the same numbers exactly
    assert at_imu["msi_max_pct"] == single["msi_max_pct"]
    assert at_imu["fmss_final"] == single["fmss_final"]           # nonlinear and linear
    for seat in doc["seats"]:
        assert set(seat["fmss_final"]) == {"nonlinear", "linear"} and set(seat["msi_final_pct"]) == {"in1"}
        assert 0 < seat["msi_final_pct"]["in1"] <= seat["msi_max_pct"]["in1"] <= 85
    # the seats differ under pitch: the lever arm reaches IN1 too
    assert seats["front"]["msi_final_pct"]["in1"] != at_imu["msi_final_pct"]["in1"]
    # the paper's nonlinear FMSS ranks the seats, and the JSON says so
    assert doc["worst_seat_model"] == "nonlinear" and doc["worst_seat_by"] == "fmss_final.nonlinear"
    assert doc["worst_seat"] == max(doc["seats"], key=lambda s: s["fmss_final"]["nonlinear"])["name"]


def test_model_in1_alone_scores_the_seats_by_msi(tmp_path, capsys, bags):
    cabin = _cabin_file(tmp_path, IMU_AT, [("front", [2.0, 0.5, 0.1]), ("at_imu", IMU_AT)])
    _, single, _ = _json(capsys, bags / "offset", "--model", "in1")
    code, doc, _ = _json(capsys, bags / "offset", "--cabin", cabin, "--model", "in1")
    assert code == 0 and doc["models"] == ["in1"]
    assert {s["name"]: s for s in doc["seats"]}["at_imu"]["msi_final_pct"] == single["msi_final_pct"]
    assert all(s["fmss_final"] == {} for s in doc["seats"])
    assert doc["worst_seat_model"] == "in1" and doc["worst_seat_by"] == "msi_final_pct.in1"
    assert doc["worst_seat"] == max(doc["seats"], key=lambda s: s["msi_final_pct"]["in1"])["name"]
    code = main(["score", str(bags / "offset"), "--cabin", str(cabin), "--model", "in1"])
    out, _ = capsys.readouterr()
    assert code == 0 and "MSI % in1" in out and "worst: " in out and "(by in1)" in out


def test_imu_off_the_cg_scored_at_the_cg_matches_the_cg_bag(tmp_path, capsys, bags):
    cabin = _cabin_file(tmp_path, IMU_AT, [("cg", [0.0, 0.0, 0.0])])
    _, cg, _ = _json(capsys, bags / "cg")
    _, off, _ = _json(capsys, bags / "offset")
    _, moved, _ = _json(capsys, bags / "offset", "--cabin", cabin)
    seat = moved["seats"][0]
    for model in ("nonlinear", "linear"):
        truth = cg["fmss_final"][model]
        corrected = abs(seat["fmss_final"][model] / truth - 1)           # gyro-differentiated
        uncorrected = abs(off["fmss_final"][model] / truth - 1)
        assert corrected < 0.01 and corrected < 0.1 * uncorrected
    assert abs(seat["msdv_z"] / cg["msdv_z"] - 1) < 0.01


def test_default_cabin_per_seat_json_and_chunk_independence(capsys, bags):
    cabin = load_cabin("config/cabin.yaml")
    a = score_bag(bags / "cg", ScoreOptions(cabin=cabin)).summary
    b = score_bag(bags / "cg", ScoreOptions(cabin=cabin, chunk_size=777)).summary
    assert [s["name"] for s in a["seats"]] == list(cabin.names)
    for sa, sb in zip(a["seats"], b["seats"]):
        for model in ("nonlinear", "linear"):
            assert sa["fmss_final"][model] == pytest.approx(sb["fmss_final"][model], rel=1e-9)
        assert sa["msdv_z"] == pytest.approx(sb["msdv_z"], rel=1e-12)   # summation order only
        assert set(sa) >= {"name", "position_m", "fmss_final", "fmss_max", "msdv_z"}
        assert set(sa["fmss_final"]) == {"nonlinear", "linear"}
    # pitch and heave only: mirror seats agree, the worst is the one with the most nonlinear FMSS
    seats = {s["name"]: s for s in a["seats"]}
    assert seats["row1_left"]["fmss_final"]["nonlinear"] == pytest.approx(
        seats["row1_right"]["fmss_final"]["nonlinear"], rel=1e-9)
    worst = max(a["seats"], key=lambda s: s["fmss_final"]["nonlinear"])["name"]
    assert a["worst_seat"] == worst


def test_text_output_has_the_seat_table(capsys, bags):
    code = main(["score", str(bags / "cg"), "--cabin", "config/cabin.yaml"])
    out, _ = capsys.readouterr()
    assert code == 0 and "worst:" in out and "row3_right" in out and "pilot" in out


def test_bad_cabin_file_exits_2_naming_the_key(tmp_path, capsys, bags):
    path = tmp_path / "bad.yaml"
    path.write_text("imu_position_m: [0, 0, 0]\nseats:\n  - {name: a, position_m: [1, .nan, 0]}\n")
    code = main(["score", str(bags / "cg"), "--cabin", str(path), "--json"])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and "seats[0].position_m" in err


def test_shipped_example_cabin_loads_and_scores(tmp_path, capsys, bags):
    """examples/cabin_two_rows.yaml (the README's starting point for a cabin of one's own):
    it loads, and both seats score on a bag with a finite, positive FMSS."""
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "examples" / "cabin_two_rows.yaml"
    cabin = load_cabin(example)
    assert [s.name for s in cabin.seats] == ["pilot", "rear_left"]
    code, doc, _ = _json(capsys, bags / "cg", "--cabin", example)
    assert code == 0 and [s["name"] for s in doc["seats"]] == ["pilot", "rear_left"]
    assert all(np.isfinite(s["fmss_final"]["nonlinear"]) and s["fmss_final"]["nonlinear"] > 0
               for s in doc["seats"])
    assert doc["worst_seat"] in ("pilot", "rear_left")
