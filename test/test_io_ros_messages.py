"""Message <-> array conversions: the same builders and readers on rclpy and rosbags types.

Expected values are the arrays put into the builders (round trip), the CDR bytes are decoded by
rosbags' own deserialiser as the independent path, and frame rotations are checked against the
analytic FRD/NED -> FLU/ENU maps.
"""
import numpy as np
import pytest

from kinetosis_ros import contract, errors
from kinetosis_ros.io import cdr
from kinetosis_ros.io import ros_messages as rm
from kinetosis_ros.io.cdr import (cdr_frame_id_other_than, cdr_header_frame_id, cdr_header_stamp_ns,
                                  imu_cdr_from_arrays)
from kinetosis_ros.models import frames

TS = rm.default_typestore()


def _resolvers():
    out = [("rosbags", rm.typestore_types(TS))]
    try:
        import sensor_msgs.msg  # noqa: F401

        out.append(("rclpy", rm.rclpy_types()))
    except ImportError:  # pragma: no cover - ROS wheels are part of the test environment
        pass
    return out


RESOLVERS = _resolvers()


@pytest.mark.parametrize("name,types", RESOLVERS, ids=[r[0] for r in RESOLVERS])
def test_imu_round_trip_keeps_every_field(name, types):
    q = frames.quaternion_normalize([0.1, -0.2, 0.3, 0.9])
    msg = rm.build_imu(types, 12_345_678_901, "base_link", q, [0.1, -0.2, 0.3], [0.5, 0.0, 9.81])
    stamp, q2, w, s, ok = rm.imu_to_arrays(msg)
    assert stamp == 12_345_678_901
    np.testing.assert_allclose(q2, q, atol=1e-15)
    np.testing.assert_allclose(w, [0.1, -0.2, 0.3])
    np.testing.assert_allclose(s, [0.5, 0.0, 9.81])
    assert ok and rm.message_type_name(msg) == contract.IMU


@pytest.mark.parametrize("name,types", RESOLVERS, ids=[r[0] for r in RESOLVERS])
def test_imu_without_orientation_uses_rep145_marker(name, types):
    msg = rm.build_imu(types, 0, "imu", None, [0, 0, 0], [0, 0, 9.81])
    assert msg.orientation_covariance[0] == -1.0
    assert rm.imu_to_arrays(msg)[4] is False


@pytest.mark.parametrize("name,types", RESOLVERS, ids=[r[0] for r in RESOLVERS])
def test_odometry_accel_vector_joint_diag_round_trip(name, types):
    odom = rm.build_odometry(types, 5, [1, 2, 3], [0, 0, 0, 1], [4, 5, 6], [0.1, 0.2, 0.3])
    stamp, p, q, v, w = rm.odometry_to_arrays(odom)
    assert stamp == 5 and odom.child_frame_id == "base_link" and odom.header.frame_id == "odom"
    np.testing.assert_allclose(np.concatenate([p, q, v, w]), [1, 2, 3, 0, 0, 0, 1, 4, 5, 6, .1, .2, .3])

    acc = rm.build_accel_stamped(types, 7, "base_link", [1, -2, 3])
    assert rm.accel_to_arrays(acc)[0] == 7
    np.testing.assert_allclose(rm.accel_to_arrays(acc)[1], [1, -2, 3])

    vec = rm.build_vector3_stamped(types, 2 * contract.NS_PER_S + 3, "base_link", [0.5, 0.25, -1])
    stamp, xyz, frame = rm.vector3_stamped_to_array(vec)
    assert stamp == 2 * contract.NS_PER_S + 3 and frame == "base_link"
    np.testing.assert_allclose(xyz, [0.5, 0.25, -1])

    js = rm.build_joint_state(types, 9, ["collective", "lateral"], [12.5, -3.0])
    assert rm.joint_state_to_dict(js) == (9, {"collective": 12.5, "lateral": -3.0})

    status = rm.build_diagnostic_status(types, "kinetosis/input", rm.DIAG_WARN, "gap",
                                        {"rate_hz": 99.5, "gaps": 2})
    arr = rm.build_diagnostic_array(types, 11, [status])
    assert rm.diagnostic_array_to_dicts(arr) == [{
        "name": "kinetosis/input", "level": 1, "message": "gap", "hardware_id": "",
        "values": {"rate_hz": "99.5", "gaps": "2"}}]
    assert rm.build_float64(types, 3.5).data == 3.5
    assert rm.stamp_to_ns(rm.build_clock(types, 42).clock) == 42


def _padding_free(cdr, msgtype):
    """CDR bytes with alignment padding zeroed: rclpy leaves padding bytes uninitialised."""
    return bytes(TS.serialize_cdr(TS.deserialize_cdr(bytes(cdr), msgtype), msgtype))


def test_rclpy_messages_serialise_like_rosbags_ones():
    """The rclpy-built Imu carries the same CDR message as the rosbags-built one."""
    pytest.importorskip("rclpy")
    from rclpy.serialization import serialize_message

    args = (1_000_000_007, "base_link", [0, 0, 0.2, 0.98], [0.1, 0.2, 0.3], [0.0, 0.1, 9.8])
    a = rm.build_imu(rm.rclpy_types(), *args)
    b = rm.build_imu(rm.typestore_types(TS), *args)
    rclpy_bytes = bytes(serialize_message(a))
    rosbags_bytes = bytes(TS.serialize_cdr(b, contract.IMU))
    assert len(rclpy_bytes) == len(rosbags_bytes)
    assert _padding_free(rclpy_bytes, contract.IMU) == rosbags_bytes


def test_imu_cdr_fast_path_equals_rosbags_deserialiser():
    """Vectorised CDR decoding == rosbags' message-by-message deserialiser (independent path)."""
    rng = np.random.default_rng(1)
    types = rm.typestore_types(TS)
    n = 50
    q = frames.quaternion_normalize(rng.normal(size=(n, 4)))
    w, s = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    stamps = 10**9 * 1_700_000_000 + np.arange(n) * 10_000_000
    raws = []
    for i in range(n):
        msg = rm.build_imu(types, int(stamps[i]), "imu_link", q[i], w[i], s[i])
        if i == 3:
            msg.orientation_covariance[0] = -1.0
        raws.append(TS.serialize_cdr(msg, contract.IMU))
    fast = cdr.imu_cdr_to_arrays(raws)
    slow = rm.imu_messages_to_arrays(TS.deserialize_cdr(r, contract.IMU) for r in raws)
    for field in ("stamp_ns", "orientation_xyzw", "angular_velocity_flu", "specific_force_flu",
                  "has_orientation"):
        np.testing.assert_array_equal(getattr(fast, field), getattr(slow, field))
    assert not fast.has_orientation[3] and fast.has_orientation.sum() == n - 1
    # Different frame_id lengths in one batch -> not uniform -> caller must fall back.
    other = TS.serialize_cdr(rm.build_imu(types, 0, "x", q[0], w[0], s[0]), contract.IMU)
    assert cdr.imu_cdr_to_arrays(raws[:2] + [other]) is None


def test_frd_ned_to_flu_enu_known_rotations():
    """Known attitudes, expected values worked out by hand from REP-103:

    * identity q_ned_frd (level, nose north) -> the FLU nose points north = ENU +y, up stays up;
    * yaw 90 deg in NED (nose east) -> nose along ENU +x: q_enu_flu is the identity;
    * roll +30 deg (right wing down) -> the left wing (FLU +y) rises: ENU z = +sin(30 deg).
    """
    q_enu_flu = frames.quaternion_enu_flu_from_ned_frd([0, 0, 0, 1])
    nose = frames.quaternion_rotate(q_enu_flu, [1, 0, 0])
    np.testing.assert_allclose(nose, [0, 1, 0], atol=1e-12)
    up = frames.quaternion_rotate(q_enu_flu, [0, 0, 1])
    np.testing.assert_allclose(up, [0, 0, 1], atol=1e-12)

    q_east = frames.quaternion_from_euler_zyx(0.0, 0.0, np.pi / 2)
    q_enu = frames.quaternion_enu_flu_from_ned_frd(q_east)
    assert abs(abs(q_enu[3]) - 1.0) < 1e-12  # identity up to sign

    q_roll = frames.quaternion_from_euler_zyx(np.radians(30), 0.0, np.pi / 2)
    left_wing_enu = frames.quaternion_rotate(frames.quaternion_enu_flu_from_ned_frd(q_roll),
                                             [0, 1, 0])
    np.testing.assert_allclose(left_wing_enu[2], np.sin(np.radians(30)), atol=1e-12)

    # General check: the map equals ENU_FROM_NED R_ned_frd FLU_FROM_FRD^T for random attitudes.
    rng = np.random.default_rng(0)
    q = frames.quaternion_normalize(rng.normal(size=(20, 4)))
    v = rng.normal(size=(20, 3))
    lhs = frames.quaternion_rotate(frames.quaternion_enu_flu_from_ned_frd(q), v)
    rhs = frames.vector_enu_from_ned(frames.quaternion_rotate(q, frames.vector_flu_from_frd(v)))
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)
    # Accelerometer at rest, level: FRD reads -g on z, FLU +g (REP-145).
    g = contract.STANDARD_GRAVITY_MPS2
    np.testing.assert_allclose(frames.vector_flu_from_frd([0, 0, -g]), [0, 0, g])


def test_euler_quaternion_round_trip_and_continuity():
    r, p, y = np.radians([10.0, -20.0, 135.0])
    q = frames.quaternion_from_euler_zyx(r, p, y)
    np.testing.assert_allclose(frames.euler_zyx_from_quaternion(q), (r, p, y), atol=1e-12)
    qs = np.array([q, -q, q, -q])
    cont = frames.quaternion_make_continuous(qs)
    np.testing.assert_allclose(cont, np.array([q, q, q, q]))
    np.testing.assert_allclose(frames.quaternion_make_continuous(qs[:1], reference=-q), [-q])


# --- one-message CDR codec of the live estimator (raw subscription and raw publishers) -------
@pytest.mark.parametrize("frame_id", ["", "b", "imu", "base_link", "imu_link_front_12"])
@pytest.mark.parametrize("little_endian", [True, False])
def test_imu_from_cdr_equals_the_deserialised_message(frame_id, little_endian):
    """Every frame_id length (the doubles' alignment moves) and both byte orders, against
    rosbags' serialiser; with and without orientation (REP-145 marker)."""
    types = rm.typestore_types(TS)
    rng = np.random.default_rng(len(frame_id))
    for has_orientation in (True, False):
        q = frames.quaternion_normalize(rng.normal(size=4))
        w, s = rng.normal(size=3), rng.normal(size=3) + [0, 0, 9.81]
        msg = rm.build_imu(types, 1_700_000_123_456_789_012 % (2**31 * contract.NS_PER_S), frame_id,
                           q if has_orientation else None, w, s)
        raw = bytes(TS.serialize_cdr(msg, contract.IMU, little_endian=little_endian))
        stamp, q2, w2, s2, ok = cdr.imu_from_cdr(raw)
        ref = rm.imu_to_arrays(msg)
        assert stamp == ref[0] and ok is has_orientation
        assert (q2, w2, s2) == (tuple(ref[1]), tuple(ref[2]), tuple(ref[3]))   # bit-exact


def test_imu_from_cdr_rejects_truncated_and_declines_other_encodings():
    from kinetosis_ros.errors import InputError

    msg = rm.build_imu(rm.typestore_types(TS), 5, "base_link", [0, 0, 0, 1], [0, 0, 0], [0, 0, 9.81])
    raw = bytes(TS.serialize_cdr(msg, contract.IMU))
    for cut in (0, 3, 15, 40, len(raw) - 1):
        with pytest.raises(InputError, match="malformed sensor_msgs/Imu"):
            cdr.imu_from_cdr(raw[:cut])
    assert cdr.imu_from_cdr(b"\x00\x07" + raw[2:]) is None   # e.g. XCDR2: generic path
    huge_frame_id = raw[:12] + (10**6).to_bytes(4, "little") + raw[16:]
    with pytest.raises(InputError, match="malformed"):
        cdr.imu_from_cdr(huge_frame_id)


@pytest.mark.parametrize("frame_id", ["", "base_link", "a_longer_frame_id_12345"])
def test_vector3_stamped_cdr_is_byte_identical_to_the_serialiser(frame_id):
    types = rm.typestore_types(TS)
    enc = cdr.Vector3StampedCdr(frame_id)
    for stamp, xyz in ((0, (0.0, 0.0, 0.0)), (2 * contract.NS_PER_S + 3, (0.5, -1e-300, 19.99)),
                       (2**31 * contract.NS_PER_S - 1, (np.pi, -np.e, 1e300))):
        ref = bytes(TS.serialize_cdr(rm.build_vector3_stamped(types, stamp, frame_id, xyz),
                                     contract.VECTOR3_STAMPED))
        ours = enc.encode(stamp, *xyz)
        assert ours == ref
        back = TS.deserialize_cdr(ours, contract.VECTOR3_STAMPED)
        assert rm.vector3_stamped_to_array(back)[0] == stamp
        assert back.header.frame_id == frame_id


@pytest.mark.parametrize("frame_id", ["", "base_link", "a_longer_frame_id_12345"])
def test_vector3_stamped_cdr_decode_reads_the_serialiser_in_both_byte_orders(frame_id):
    """decode (the bench listener's raw path) against rosbags' serialiser, little and big
    endian; truncated bytes are an InputError."""
    types = rm.typestore_types(TS)
    stamp, xyz = 2 * contract.NS_PER_S + 3, (0.5, -1e-300, 19.99)
    msg = rm.build_vector3_stamped(types, stamp, frame_id, xyz)
    for little in (True, False):
        raw = bytes(TS.serialize_cdr(msg, contract.VECTOR3_STAMPED, little_endian=little))
        assert cdr.Vector3StampedCdr.decode(raw) == (stamp, *xyz)
    with pytest.raises(errors.InputError, match="malformed geometry_msgs/Vector3Stamped"):
        cdr.Vector3StampedCdr.decode(raw[:-1])


def test_cdr_header_stamp_reads_both_byte_orders():
    little = bytes([0, 1, 0, 0]) + (7).to_bytes(4, "little") + (9).to_bytes(4, "little")
    big = bytes([0, 0, 0, 0]) + (7).to_bytes(4, "big") + (9).to_bytes(4, "big")
    assert cdr_header_stamp_ns(little) == cdr_header_stamp_ns(big) == 7_000_000_009


@pytest.mark.parametrize("frame", ["base_link", "imu_link", "", "base_lin", "base_link2"])
def test_frame_check_by_bytes_agrees_with_decoding_the_frame_id(frame):
    """The live estimator's one-comparison frame check says what decoding would: None for the
    expected frame, the frame id otherwise; big-endian messages are decoded."""
    raw = imu_cdr_from_arrays([7], frame, [[0.0, 0.0, 0.0, 1.0]], [[0.0] * 3], [[0.0] * 3])[0]
    other = cdr_frame_id_other_than("base_link")
    assert cdr_header_frame_id(raw) == frame
    assert other(raw) == (None if frame == "base_link" else frame)
    big = bytearray(raw)
    big[1] = 0x00                                    # CDR_BE: the length reads big-endian
    n = len(frame) + 1
    big[12:16] = n.to_bytes(4, "big")
    assert other(bytes(big)) == (None if frame == "base_link" else frame)
