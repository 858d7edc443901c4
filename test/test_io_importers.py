"""PX4 ULog and ArduPilot DataFlash importers on logs written here, byte by byte, from the
published formats (ULog: docs.px4.io "ULog File Format"; DataFlash: FMT-described records
``0xA3 0x95 id payload``), so the readers (pyulog, pymavlink) are exercised on real binary files.

Expected values: hand-derived FRD/NED -> FLU/ENU maps for a known attitude and rates, the
physical consistency of accelerometer and attitude (gravity seen both ways), and the FMSS of
the same motion written directly as a ROS IMU bag.
"""
import json
import struct

import numpy as np
import pytest

from kinetosis_ros import contract
from kinetosis_ros.cli.main import main
from kinetosis_ros.io import ros_messages as rm
from kinetosis_ros.io.synthetic import SineMotion, write_imu_bag
from kinetosis_ros.models import frames

pytest.importorskip("pyulog")
pytest.importorskip("pymavlink")

G = contract.STANDARD_GRAVITY_MPS2


# ---------------------------------------------------------------------------------------------
# log writers (test helpers)
# ---------------------------------------------------------------------------------------------
def _ulog_msg(kind, payload):
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def write_ulog(path, topics):
    """topics: {name: (format "uint64_t timestamp;float[3] xyz;", struct fmt, rows)} where rows
    are tuples starting with the timestamp (us)."""
    out = bytearray(b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0))
    out += _ulog_msg("B", bytes(40))  # flag bits: no compat/incompat flags, no appended data
    for name, (fields, _, _) in topics.items():
        out += _ulog_msg("F", f"{name}:{fields}".encode())
    for msg_id, name in enumerate(topics):
        out += _ulog_msg("A", struct.pack("<BH", 0, msg_id) + name.encode())
    records = []
    for msg_id, (name, (_, fmt, rows)) in enumerate(topics.items()):
        for row in rows:
            records.append((row[0], msg_id, struct.pack("<H", msg_id) + struct.pack("<" + fmt, *row)))
    for _, _, payload in sorted(records, key=lambda r: (r[0], r[1])):
        out += _ulog_msg("D", payload)
    path.write_bytes(bytes(out))


def _df_fmt(type_id, name, fmt, columns, length):
    return b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", type_id, length, name.encode(),
                                         fmt.encode(), columns.encode())


def write_dataflash(path, imu_rows, att_rows):
    """imu_rows: (TimeUS, I, GyrX..Z, AccX..Z); att_rows: (TimeUS, DesRoll, Roll, DesPitch,
    Pitch, DesYaw, Yaw) in degrees."""
    out = bytearray()
    out += _df_fmt(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns", 89)
    out += _df_fmt(10, "IMU", "QBffffff", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ", 3 + 33)
    out += _df_fmt(11, "ATT", "Qffffff", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw", 3 + 32)
    records = [(r[0], 0, b"\xa3\x95\x0a" + struct.pack("<QBffffff", *r)) for r in imu_rows]
    records += [(r[0], 1, b"\xa3\x95\x0b" + struct.pack("<Qffffff", *r)) for r in att_rows]
    for _, _, rec in sorted(records, key=lambda r: (r[0], r[1])):
        out += rec
    path.write_bytes(bytes(out))


def frd_log_of(motion, t_s):
    """FRD gyro, FRD specific force, (roll, pitch, yaw) of an ideal IMU on ``motion``."""
    from kinetosis_ros.models.frames import specific_force_body

    x, xdot = motion.states(t_s)
    return x[:, 3:6], specific_force_body(x, xdot), x[:, 6:9]


def ulog_topics(t_us, gyro, accel, euler, combined=False):
    q = frames.quaternion_from_euler_zyx(*euler.T)  # x y z w
    q_wxyz = np.column_stack([q[:, 3], q[:, :3]])
    att = ("uint64_t timestamp;float[4] q;", "Q4f", [(int(t), *v) for t, v in zip(t_us, q_wxyz)])
    if combined:
        rows = [(int(t), *g, *a) for t, g, a in zip(t_us, gyro, accel)]
        return {"vehicle_attitude": att, "sensor_combined": (
            "uint64_t timestamp;float[3] gyro_rad;float[3] accelerometer_m_s2;", "Q6f", rows)}
    return {
        "vehicle_attitude": att,
        "vehicle_angular_velocity": ("uint64_t timestamp;float[3] xyz;", "Q3f",
                                     [(int(t), *g) for t, g in zip(t_us, gyro)]),
        # The accelerometer runs at its own instants (half a sample later): interpolated.
        "vehicle_acceleration": ("uint64_t timestamp;float[3] xyz;", "Q3f",
                                 [(int(t) + 5000, *a) for t, a in zip(t_us, accel)]),
    }


def read_imu_bag(path):
    from kinetosis_ros.io.bags import open_bag

    with open_bag(path) as bag:
        assert list(bag.topics) == ["/imu"]
        return rm.imu_messages_to_arrays(bag.deserialize(r, contract.IMU)
                                         for _, _, r in bag.raw_messages(["/imu"]))


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# ---------------------------------------------------------------------------------------------
# known rotations
# ---------------------------------------------------------------------------------------------
ROLL, PITCH, YAW = np.radians([20.0, 10.0, 30.0])
RATES_FRD = np.array([0.1, 0.2, 0.3])


def static_log(n=50):
    """A vehicle at rest at roll 20, pitch 10, yaw 30 deg, gyro reading RATES_FRD (bias)."""
    t_us = 1_000_000 + np.arange(n) * 10_000
    q = frames.quaternion_from_euler_zyx(ROLL, PITCH, YAW)
    accel_frd = -frames.quaternion_rotate(frames.quaternion_conjugate(q), [0.0, 0.0, G])
    euler = np.tile([ROLL, PITCH, YAW], (n, 1))
    return t_us, np.tile(RATES_FRD, (n, 1)), np.tile(accel_frd, (n, 1)), euler


def check_static_bag(imu):
    """The imported sample obeys REP-103/145 for the known attitude."""
    np.testing.assert_allclose(imu.angular_velocity_flu[0], [0.1, -0.2, -0.3], atol=1e-6)
    q = imu.orientation_xyzw[0]
    # Nose: NED direction R_ned_frd e_x, expressed in ENU (y, x, -z).
    nose_ned = frames.quaternion_rotate(frames.quaternion_from_euler_zyx(ROLL, PITCH, YAW), [1, 0, 0])
    np.testing.assert_allclose(frames.quaternion_rotate(q, [1, 0, 0]),
                               [nose_ned[1], nose_ned[0], -nose_ned[2]], atol=1e-6)
    # Accelerometer and attitude agree on gravity: s_flu = R_enu_flu^T (0, 0, +g).
    s_expected = frames.quaternion_rotate(frames.quaternion_conjugate(q), [0.0, 0.0, G])
    np.testing.assert_allclose(imu.specific_force_flu[0], s_expected, atol=1e-5)
    # Nose up 10 deg: ENU z of the nose = sin(pitch); left wing (FLU +y) rises with roll right.
    assert frames.quaternion_rotate(q, [1, 0, 0])[2] == pytest.approx(np.sin(PITCH), abs=1e-6)
    assert frames.quaternion_rotate(q, [0, 1, 0])[2] > 0


@pytest.mark.parametrize("combined", [False, True], ids=["vehicle_topics", "sensor_combined"])
def test_ulog_import_known_rotation(tmp_path, capsys, combined):
    write_ulog(tmp_path / "static.ulg", ulog_topics(*static_log(), combined=combined))
    code, out, err = run_cli(capsys, "import", "ulog", tmp_path / "static.ulg", tmp_path / "bag",
                             "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["rate_hz"] == pytest.approx(100.0)
    imu = read_imu_bag(tmp_path / "bag")
    # vehicle_acceleration runs 5 ms late: the last gyro sample has no later attitude/accel...
    assert len(imu) >= 49 and imu.stamp_ns[0] == 1_000_000 * 1000
    check_static_bag(imu)


def test_dataflash_import_known_rotation(tmp_path, capsys):
    t_us, gyro, accel, euler = static_log()
    deg = np.degrees(euler)
    imu_rows = [(int(t), 0, *g, *a) for t, g, a in zip(t_us, gyro, accel)]
    imu_rows += [(int(t), 1, 9, 9, 9, 9, 9, 9) for t in t_us]  # a second IMU instance: ignored
    att_rows = [(int(t), 0, d[0], 0, d[1], 0, d[2]) for t, d in zip(t_us, deg)]
    write_dataflash(tmp_path / "static.bin", imu_rows, att_rows)
    code, out, err = run_cli(capsys, "import", "dataflash", tmp_path / "static.bin",
                             tmp_path / "bag", "--json")
    assert code == 0, err
    imu = read_imu_bag(tmp_path / "bag")
    assert len(imu) == 50
    check_static_bag(imu)


# ---------------------------------------------------------------------------------------------
# imported flight scores like the same motion recorded in ROS
# ---------------------------------------------------------------------------------------------
MOTION = SineMotion(pitch_amp_rad=0.08, pitch_freq_hz=0.2, heave_amp_mps2=1.0, heave_freq_hz=0.16)


def test_imported_logs_score_like_the_ros_bag_of_the_same_motion(tmp_path, capsys):
    from kinetosis_ros.io.scoring import score_bag

    rate, duration = 50.0, 40.0
    t_s = np.arange(int(duration * rate) + 1) / rate
    t_us = 2_000_000 + np.rint(t_s * 1e6).astype(np.int64)
    gyro, accel, euler = frd_log_of(MOTION, t_s)
    write_imu_bag(tmp_path / "ros", 0, stamps_ns=t_us * 1000, motion=MOTION)
    expected = score_bag(tmp_path / "ros").summary

    write_ulog(tmp_path / "f.ulg", ulog_topics(t_us, gyro, accel, euler, combined=True))
    assert run_cli(capsys, "import", "ulog", tmp_path / "f.ulg", tmp_path / "u")[0] == 0
    deg = np.degrees(euler)
    write_dataflash(tmp_path / "f.bin", [(int(t), 0, *g, *a) for t, g, a in zip(t_us, gyro, accel)],
                    [(int(t), 0, d[0], 0, d[1], 0, d[2]) for t, d in zip(t_us, deg)])
    assert run_cli(capsys, "import", "dataflash", tmp_path / "f.bin", tmp_path / "d")[0] == 0
    for bag in ("u", "d"):
        got = score_bag(tmp_path / bag).summary
        for model in ("nonlinear", "linear"):
            # float32 log fields: agreement to float32 precision, far inside 1 %
            assert got["fmss_final"][model] == pytest.approx(expected["fmss_final"][model],
                                                             rel=1e-3), (bag, model)


def test_importer_bad_input(tmp_path, capsys):
    code, _, err = run_cli(capsys, "import", "ulog", tmp_path / "none.ulg", tmp_path / "o")
    assert code == 2 and "no such ULog file" in err
    (tmp_path / "junk.ulg").write_bytes(b"not a ulog at all" * 10)
    code, _, err = run_cli(capsys, "import", "ulog", tmp_path / "junk.ulg", tmp_path / "o")
    assert code == 2 and "not a readable ULog" in err and not (tmp_path / "o").exists()
    t_us, gyro, accel, euler = static_log()
    topics = ulog_topics(t_us, gyro, accel, euler)
    del topics["vehicle_attitude"]
    write_ulog(tmp_path / "noatt.ulg", topics)
    code, _, err = run_cli(capsys, "import", "ulog", tmp_path / "noatt.ulg", tmp_path / "o")
    assert code == 2 and "no vehicle_attitude" in err and not (tmp_path / "o").exists()
    write_dataflash(tmp_path / "noatt.bin", [(int(t), 0, 0, 0, 0, 0, 0, -G) for t in t_us], [])
    code, _, err = run_cli(capsys, "import", "dataflash", tmp_path / "noatt.bin", tmp_path / "o")
    assert code == 2 and "no ATT messages" in err and not (tmp_path / "o").exists()
    (tmp_path / "exists").mkdir()
    write_ulog(tmp_path / "ok.ulg", ulog_topics(t_us, gyro, accel, euler))
    code, _, err = run_cli(capsys, "import", "ulog", tmp_path / "ok.ulg", tmp_path / "exists")
    assert code == 2 and "exists already" in err
