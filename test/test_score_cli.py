"""``kinetosis score`` on generated bags: agreement with the core models, storage formats,
chunking, resampling, outputs, topic detection and every bad-input path.

Expected values come from independent paths: the lead's state-path pipeline
(``fmss_from_body_states``) on the analytic motion that generated the IMU samples, the same bag
in another storage format, or the scorer with another chunk size.
"""
import json
import os
from pathlib import Path

import numpy as np
import pytest

from kinetosis_ros import contract
from kinetosis_ros.cli.main import main
from kinetosis_ros.io import ros_messages as rm
from kinetosis_ros.io.synthetic import SineMotion, write_imu_bag

RATE = 50.0
DURATION = 60.0
MOTION = SineMotion(pitch_amp_rad=0.08, pitch_freq_hz=0.2, heave_amp_mps2=1.0, heave_freq_hz=0.16)


def score_json(capsys, *argv):
    code = main(["score", *map(str, argv), "--json"])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if code in (0, 1) and out.strip() else None), err


def run_cli(capsys, *argv):
    code = main(list(map(str, argv)))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def clean_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("bags") / "clean"
    write_imu_bag(path, DURATION, RATE, MOTION)
    return path


@pytest.fixture(scope="module")
def clean_score(clean_bag):
    from kinetosis_ros.io.scoring import score_bag

    return score_bag(clean_bag).summary


# ---------------------------------------------------------------------------------------------
# agreement
# ---------------------------------------------------------------------------------------------
def test_score_equals_core_state_path_within_1_percent(clean_score):
    """Bag -> IMU path -> models == lead's state-path pipeline on the generating motion."""
    from kinetosis_ros.models.pipeline import fmss_from_body_states

    t = np.arange(int(DURATION * RATE) + 1) / RATE
    x, xdot = MOTION.states(t)
    for model in ("nonlinear", "linear"):
        expected = fmss_from_body_states(x, xdot, 1.0 / RATE, model=model).fmss[-1]
        assert clean_score["fmss_final"][model] == pytest.approx(expected, rel=0.01), model
    assert clean_score["samples"] == int(DURATION * RATE) + 1
    assert clean_score["duration_s"] == pytest.approx(DURATION)
    assert clean_score["quality"]["rate_hz"] == pytest.approx(RATE)
    assert clean_score["fmss_final"]["nonlinear"] > 1e-3  # not trivially zero (tau_I = 720 s lag)


def test_msdv_equals_core_iso2631_on_vertical_acceleration(clean_score):
    """MSDV_z of the bag == lead's msdv_z on a_z = s_z - g of the generating motion."""
    from kinetosis_ros.models.iso2631 import msdv_z

    t = np.arange(int(DURATION * RATE) + 1) / RATE
    s, _, _ = MOTION.imu(t)
    expected = msdv_z(s[:, 2] - contract.STANDARD_GRAVITY_MPS2, 1.0 / RATE)
    assert clean_score["msdv_z"] == pytest.approx(expected.msdv_z, rel=1e-9)
    assert clean_score["vi_pct"] == pytest.approx(expected.msdv_z / 3.0, rel=1e-9)


def test_chunk_size_changes_nothing(clean_bag, clean_score):
    """State passing between chunks: 137-message chunks give the one-chunk numbers."""
    from kinetosis_ros.io.scoring import ScoreOptions, score_bag

    small = score_bag(clean_bag, ScoreOptions(chunk_size=137)).summary
    for model in ("nonlinear", "linear"):
        assert small["fmss_final"][model] == pytest.approx(clean_score["fmss_final"][model], rel=1e-9)
        assert small["fmss_max"][model] == pytest.approx(clean_score["fmss_max"][model], rel=1e-9)
    assert small["msdv_z"] == pytest.approx(clean_score["msdv_z"], rel=1e-9)


@pytest.mark.parametrize("kind", ["sqlite3", "bare_mcap", "ros1"])
def test_storage_formats_give_the_same_score(tmp_path, clean_bag, clean_score, kind):
    """rosbag2 SQLite3, a bare .mcap file and a ROS 1 bag of the same samples score the same."""
    from kinetosis_ros.io.scoring import score_bag

    if kind == "sqlite3":
        path = tmp_path / "sql"
        write_imu_bag(path, DURATION, RATE, MOTION, storage="sqlite3")
    elif kind == "bare_mcap":
        path = tmp_path / "single.mcap"
        os.link(next(Path(clean_bag).glob("*.mcap")), path)
    else:
        path = tmp_path / "flight.bag"
        write_imu_bag(path, DURATION, RATE, MOTION, ros1=True)
    got = score_bag(path).summary
    for model in ("nonlinear", "linear"):
        assert got["fmss_final"][model] == pytest.approx(clean_score["fmss_final"][model], rel=1e-9)


def test_jittered_stamps_are_resampled_to_the_median_rate(tmp_path, clean_score):
    """+-20 % stamp jitter: grid at the median rate, FMSS within 1 % of the uniform bag."""
    from kinetosis_ros.io.scoring import score_bag

    rng = np.random.default_rng(3)
    n = int(DURATION * RATE) + 1
    base = 1_700_000_000 * contract.NS_PER_S
    jitter = rng.uniform(-0.2, 0.2, n) * 1e9 / RATE
    jitter[0] = jitter[-1] = 0.0
    stamps = base + np.rint(np.arange(n) * 1e9 / RATE + jitter).astype(np.int64)
    write_imu_bag(tmp_path / "jitter", 0, stamps_ns=stamps, motion=MOTION)
    got = score_bag(tmp_path / "jitter").summary
    assert got["quality"]["rate_hz"] == pytest.approx(RATE, rel=0.02)
    assert got["quality"]["gaps"] == 0
    for model in ("nonlinear", "linear"):
        assert got["fmss_final"][model] == pytest.approx(clean_score["fmss_final"][model], rel=0.01)


def test_gaps_are_counted_and_bridged(tmp_path, clean_score):
    """Two holes of 5 missing samples: 2 gaps, 10 dropped samples, FMSS within 1 %."""
    from kinetosis_ros.io.scoring import score_bag

    n = int(DURATION * RATE) + 1
    keep = np.ones(n, bool)
    keep[1000:1005] = keep[2000:2005] = False
    stamps = 1_700_000_000 * contract.NS_PER_S + np.rint(np.arange(n) * 1e9 / RATE).astype(np.int64)
    write_imu_bag(tmp_path / "gaps", 0, stamps_ns=stamps[keep], motion=MOTION)
    q = score_bag(tmp_path / "gaps").summary
    assert (q["quality"]["gaps"], q["quality"]["dropped_samples"]) == (2, 10)
    assert q["quality"]["longest_gap_s"] == pytest.approx(6 / RATE)
    assert q["grid_samples"] == n
    assert q["fmss_final"]["nonlinear"] == pytest.approx(clean_score["fmss_final"]["nonlinear"], rel=0.01)


def test_odometry_plus_accel_source_matches_imu(tmp_path, clean_score):
    """nav_msgs/Odometry + AccelStamped (kinematic acceleration, FLU) == the IMU of the same motion."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from kinetosis_ros.io.scoring import score_bag
    from kinetosis_ros.models.frames import head_from_body, quaternion_enu_flu_from_euler

    ts = rm.default_typestore()
    types = rm.typestore_types(ts)
    n = int(DURATION * RATE) + 1
    t = np.arange(n) / RATE
    x, xdot = MOTION.states(t)
    a_flu = head_from_body(xdot[:, 0:3] + np.cross(x[:, 3:6], x[:, 0:3]))
    q = quaternion_enu_flu_from_euler(x[:, 6], x[:, 7], x[:, 8])
    stamps = 1_700_000_000 * contract.NS_PER_S + np.rint(t * 1e9).astype(np.int64)
    with Writer(tmp_path / "odom", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c_odom = w.add_connection("/odom", contract.ODOMETRY, typestore=ts)
        c_acc = w.add_connection("/accel", contract.ACCEL_STAMPED, typestore=ts)
        for i in range(n):
            st = int(stamps[i])
            w.write(c_odom, st, ts.serialize_cdr(rm.build_odometry(
                types, st, [0, 0, 0], q[i], head_from_body(x[i, 0:3]), head_from_body(x[i, 3:6])),
                contract.ODOMETRY))
            w.write(c_acc, st, ts.serialize_cdr(rm.build_accel_stamped(
                types, st, "base_link", a_flu[i]), contract.ACCEL_STAMPED))
    got = score_bag(tmp_path / "odom").summary
    assert got["source"] == "odometry" and got["topic"] == "/odom + /accel"
    for model in ("nonlinear", "linear"):
        assert got["fmss_final"][model] == pytest.approx(clean_score["fmss_final"][model], rel=0.01)


# ---------------------------------------------------------------------------------------------
# outputs
# ---------------------------------------------------------------------------------------------
def test_out_csv_parquet_and_bag_hold_the_scored_series(tmp_path, capsys, clean_bag, clean_score):
    """--out: every grid sample, same final FMSS as the JSON, bag stamps = input stamps."""
    n = clean_score["grid_samples"]
    code, doc, _ = score_json(capsys, clean_bag, "--out", tmp_path / "r.csv", "--plot",
                              tmp_path / "r.png")
    assert code == 0 and (tmp_path / "r.png").stat().st_size > 10_000
    table = np.genfromtxt(tmp_path / "r.csv", delimiter=",", names=True)
    assert table.size == n
    first_stamp = int(open(tmp_path / "r.csv").readlines()[1].split(",")[0])
    assert first_stamp == 1_700_000_000 * contract.NS_PER_S  # exact epoch ns (no float rounding)
    assert table["fmss_nonlinear"][-1] == pytest.approx(doc["fmss_final"]["nonlinear"], rel=1e-6)

    pq = pytest.importorskip("pyarrow.parquet")
    assert score_json(capsys, clean_bag, "--out", tmp_path / "r.parquet")[0] == 0
    frame = pq.read_table(tmp_path / "r.parquet")
    assert frame.num_rows == n
    assert frame.column("fmss_linear")[-1].as_py() == pytest.approx(doc["fmss_final"]["linear"])

    assert score_json(capsys, clean_bag, "--out", tmp_path / "result_bag")[0] == 0
    from kinetosis_ros.io.bags import open_bag

    with open_bag(tmp_path / "result_bag") as bag:
        assert bag.topics["/kinetosis/fmss/nonlinear"].msgtype == contract.VECTOR3_STAMPED
        assert bag.topics["/kinetosis/conflict/linear"].count == n
        stamps, last = [], None
        for _, t_ns, raw in bag.raw_messages(["/kinetosis/fmss/nonlinear"]):
            msg = bag.deserialize(raw, contract.VECTOR3_STAMPED)
            stamps.append(rm.stamp_to_ns(msg.header.stamp))
            last = msg.vector.x
    with open_bag(clean_bag) as bag:
        in_stamps = [rm.stamp_to_ns(bag.deserialize(r, contract.IMU).header.stamp)
                     for _, _, r in bag.raw_messages(["/imu"])]
    assert stamps == in_stamps
    assert last == pytest.approx(doc["fmss_final"]["nonlinear"], rel=1e-12)


def test_text_output_names_models_and_quality(capsys, clean_bag):
    code, out, _ = run_cli(capsys, "score", clean_bag, "--model", "linear")
    assert code == 0 and "linear" in out and "MSDV_z" in out and "nonlinear" not in out


# ---------------------------------------------------------------------------------------------
# topic detection
# ---------------------------------------------------------------------------------------------
def _two_imu_topics(path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = rm.default_typestore()
    types = rm.typestore_types(ts)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {t: w.add_connection(t, contract.IMU, typestore=ts) for t in ("/imu_a", "/imu_b")}
        conns["/status"] = w.add_connection("/status", contract.VECTOR3_STAMPED, typestore=ts)
        s, omega, q = MOTION.imu(np.arange(200) / RATE)
        for i in range(200):
            st = 10**9 + int(i * 1e9 / RATE)
            for topic in ("/imu_a", "/imu_b"):
                w.write(conns[topic], st, ts.serialize_cdr(
                    rm.build_imu(types, st, "base_link", q[i], omega[i], s[i]), contract.IMU))
            w.write(conns["/status"], st, ts.serialize_cdr(
                rm.build_vector3_stamped(types, st, "base_link", [0, 0, 0]), contract.VECTOR3_STAMPED))


def test_topic_detection_lists_candidates_and_obeys_imu_topic(tmp_path, capsys):
    _two_imu_topics(tmp_path / "two")
    out = tmp_path / "never.csv"
    code, _, err = run_cli(capsys, "score", tmp_path / "two", "--out", out)
    assert code == 2 and "/imu_a" in err and "/imu_b" in err and "--imu-topic" in err
    assert not out.exists()
    code, doc, _ = score_json(capsys, tmp_path / "two", "--imu-topic", "/imu_b")
    assert code == 0 and doc["topic"] == "/imu_b" and doc["samples"] == 200
    # wrong message type on the named topic
    code, _, err = run_cli(capsys, "score", tmp_path / "two", "--imu-topic", "/status")
    assert code == 2 and "geometry_msgs/msg/Vector3Stamped" in err and "sensor_msgs/msg/Imu" in err
    code, _, err = run_cli(capsys, "score", tmp_path / "two", "--imu-topic", "/nope")
    assert code == 2 and "no topic /nope" in err


# ---------------------------------------------------------------------------------------------
# bad input: clear message, nonzero exit, nothing written
# ---------------------------------------------------------------------------------------------
def _stamps(n, rate=RATE):
    return 1_700_000_000 * contract.NS_PER_S + np.rint(np.arange(n) * 1e9 / rate).astype(np.int64)


def _nan_at(index):
    def transform(t, s, w, q):
        s = s.copy()
        s[index, 2] = np.nan
        return t, s, w, q, np.ones(t.size, bool)
    return transform


def _no_orientation(t, s, w, q):
    return t, s, w, q, np.zeros(t.size, bool)


BAD_CASES = {
    "nan": (dict(duration_s=10, transform=_nan_at([100, 101])), "NaN or Inf"),
    "non_monotonic": (dict(stamps_ns=np.concatenate([_stamps(300)[:200], _stamps(300)[150:250]])),
                      "non-monotonic"),
    "repeated": (dict(stamps_ns=np.insert(_stamps(300), 100, _stamps(300)[100])), "repeated stamp"),
    "time_jump": (dict(stamps_ns=np.concatenate([_stamps(300)[:150], _stamps(300)[150:] + 5 * 10**9])),
                  "time jump of 5.0"),
    "no_orientation": (dict(duration_s=10, transform=_no_orientation), "orientation_covariance[0] == -1"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_samples_are_rejected_with_a_reason_and_nothing_written(tmp_path, capsys, case):
    kwargs, message = BAD_CASES[case]
    kwargs = dict(kwargs)
    kwargs.setdefault("duration_s", 0)
    if "stamps_ns" in kwargs:  # the recorder's receive clock stays monotonic
        kwargs["log_ns"] = _stamps(len(kwargs["stamps_ns"]))
    write_imu_bag(tmp_path / "bad", rate_hz=RATE, motion=MOTION, **kwargs)
    out, plot = tmp_path / "r.csv", tmp_path / "r.png"
    code, stdout, err = run_cli(capsys, "score", tmp_path / "bad", "--json", "--out", out,
                                "--plot", plot)
    assert code == 2, err
    assert message in err and str(tmp_path / "bad") in err
    assert stdout == ""
    assert not out.exists() and not plot.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad"]  # no temp leftovers


def test_drop_invalid_and_max_gap_and_gyro_options_accept_the_faults(tmp_path, capsys, clean_score):
    """The documented escape hatches: NaN dropped and counted, a long jump bridged, and an IMU
    without orientation scored by integrating the gyro (within 1 % of the oriented bag)."""
    write_imu_bag(tmp_path / "nan", 10, RATE, MOTION, transform=_nan_at([100, 101]))
    code, doc, _ = score_json(capsys, tmp_path / "nan", "--drop-invalid")
    assert code == 0 and doc["quality"]["nonfinite_samples"] == 2
    assert doc["quality"]["dropped_samples"] == 2 and doc["quality"]["gaps"] == 1  # one hole

    stamps = _stamps(300)
    write_imu_bag(tmp_path / "jump", 0, stamps_ns=np.concatenate([stamps[:150], stamps[150:] + 5 * 10**9]),
                  motion=MOTION)
    code, doc, _ = score_json(capsys, tmp_path / "jump", "--max-gap", "10")
    assert code == 0 and doc["quality"]["longest_gap_s"] == pytest.approx(5.0 + 1 / RATE)

    write_imu_bag(tmp_path / "noq", DURATION, RATE, MOTION, transform=_no_orientation)
    code, doc, err = score_json(capsys, tmp_path / "noq", "--no-orientation", "gyro")
    assert code == 0 and "integrated from the angular velocity" in err
    for model in ("nonlinear", "linear"):
        assert doc["fmss_final"][model] == pytest.approx(clean_score["fmss_final"][model], rel=0.01)


def test_missing_and_corrupt_bags(tmp_path, capsys):
    code, _, err = run_cli(capsys, "score", tmp_path / "nowhere")
    assert code == 2 and "no such bag" in err
    (tmp_path / "junk.mcap").write_bytes(os.urandom(4096))
    code, _, err = run_cli(capsys, "score", tmp_path / "junk.mcap", "--out", tmp_path / "o.csv")
    assert code == 2 and "cannot read bag" in err and "junk.mcap" in err
    assert not (tmp_path / "o.csv").exists()
    (tmp_path / "empty_dir").mkdir()
    code, _, err = run_cli(capsys, "score", tmp_path / "empty_dir")
    assert code == 2 and "not a bag" in err


def test_truncated_mcap_scores_the_readable_part_and_says_so(tmp_path, capsys):
    """A bag cut at 60 %: the complete chunks are scored, JSON says truncated, exit 1."""
    write_imu_bag(tmp_path / "full", 120, 100.0, MOTION)
    mcap = next((tmp_path / "full").glob("*.mcap"))
    (tmp_path / "cut").mkdir()
    data = mcap.read_bytes()
    (tmp_path / "cut" / "cut.mcap").write_bytes(data[: int(len(data) * 0.6)])
    code, doc, err = score_json(capsys, tmp_path / "cut" / "cut.mcap", "--out", tmp_path / "o.csv")
    assert code == 1
    assert doc["quality"]["truncated"] is True
    assert 0.3 * 12001 < doc["samples"] < 0.65 * 12001
    assert "truncated" in err and str(doc["samples"]) in err
    assert (tmp_path / "o.csv").exists()  # what was readable is scored and written completely
    rows = np.genfromtxt(tmp_path / "o.csv", delimiter=",", names=True)
    assert rows.size == doc["grid_samples"]


def test_plot_series_stays_bounded_for_long_bags(monkeypatch, tmp_path):
    """Memory stays flat: the decimated series is capped, the kept points stay on the grid."""
    import kinetosis_ros.io.scoring as scoring

    monkeypatch.setattr(scoring, "MAX_SERIES_POINTS", 50)
    bag = tmp_path / "long"
    write_imu_bag(bag, 600.0, RATE, MOTION)
    result = scoring.score_bag(bag, scoring.ScoreOptions(series_rate_hz=10.0, chunk_size=700))
    t = result.series["t_s"]
    assert 25 <= t.size <= 50
    step = np.diff(t)
    assert np.allclose(step, step[0]) and step[0] > 0.1  # coarser than 10 Hz, still uniform
    assert result.series["fmss/nonlinear"].shape == t.shape


def test_in1_msi_in_json_csv_parquet_and_bag(tmp_path, capsys, clean_bag):
    """Issue 10: --model all adds IN1's MSI (%) beside the paper's FMSS, in every output; the
    value equals IN1 on the generating motion (state path), the paper's models are unchanged."""
    from kinetosis_ros.models.frames import head_inputs_from_body_states
    from kinetosis_ros.models.svc_in1 import IN1SVC

    code, doc, _ = score_json(capsys, clean_bag, "--model", "all", "--out", tmp_path / "r.csv",
                              "--plot", tmp_path / "r.png")
    assert code == 0 and doc["models"] == ["nonlinear", "linear", "in1"]
    t = np.arange(int(DURATION * RATE) + 1) / RATE
    x, xdot = MOTION.states(t)
    expected = IN1SVC().simulate(head_inputs_from_body_states(x, xdot), 1.0 / RATE).msi_pct[-1]
    assert doc["msi_final_pct"]["in1"] == pytest.approx(expected, rel=0.01)
    assert doc["msi_final_pct"]["in1"] > 0.01 and "in1" not in doc["fmss_final"]
    assert doc["msi_max_pct"]["in1"] >= doc["msi_final_pct"]["in1"]
    plain = score_json(capsys, clean_bag)[1]
    assert doc["fmss_final"] == plain["fmss_final"]
    table = np.genfromtxt(tmp_path / "r.csv", delimiter=",", names=True)
    assert table["msi_pct_in1"][-1] == pytest.approx(doc["msi_final_pct"]["in1"], rel=1e-6)
    assert "conflict_in1_z" in table.dtype.names and (tmp_path / "r.png").stat().st_size > 10_000

    pq = pytest.importorskip("pyarrow.parquet")
    assert score_json(capsys, clean_bag, "--model", "in1", "--out", tmp_path / "r.parquet")[0] == 0
    frame = pq.read_table(tmp_path / "r.parquet")
    assert frame.column("msi_pct_in1")[-1].as_py() == pytest.approx(doc["msi_final_pct"]["in1"])

    assert score_json(capsys, clean_bag, "--model", "in1", "--out", tmp_path / "result_bag")[0] == 0
    from kinetosis_ros.io.bags import open_bag

    with open_bag(tmp_path / "result_bag") as bag:
        assert bag.topics["/kinetosis/msi/in1"].msgtype == rm.VECTOR3_STAMPED
        last = None
        for _, _, raw in bag.raw_messages(["/kinetosis/msi/in1"]):
            last = bag.deserialize(raw, rm.VECTOR3_STAMPED).vector
    assert last.x == pytest.approx(doc["msi_final_pct"]["in1"], rel=1e-12)
    ratio = (last.y / 0.5) ** 2
    assert last.z == pytest.approx(85.0 * ratio / (1 + ratio), rel=1e-9)   # P h with P = 85 %
    code, out, _ = run_cli(capsys, "score", clean_bag, "--model", "in1")
    assert code == 0 and "MSI %" in out and "in1" in out
