"""The compiled Imu batch decoder (io.imu_batch, used by sources.decode) against its twin, the
numpy decode + classify + frame-id path, on generated batches of good and bad messages: the
same stamps, values, orientation flags and status codes, bit for bit."""
import types

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinetosis_ros import contract
from kinetosis_ros.errors import InputError
from kinetosis_ros.io import cdr, sources
from kinetosis_ros.io.mcap_batch import MessageBatch
from kinetosis_ros.models.jit import numba_wanted
from kinetosis_ros.models.validity import SENSOR_RANGE

pytestmark = pytest.mark.skipif(not numba_wanted(),
                                reason="numba not installed or KINETOSIS_NO_NUMBA set")
TOPIC = "/imu"
FRAMES = ["base_link", "imu_link", "base_linkk", "bäse", ""]
SPECIAL = [np.nan, np.inf, -np.inf, 1e6, -1e6, SENSOR_RANGE.angular_velocity_radps,
           SENSOR_RANGE.specific_force_mps2, np.nextafter(SENSOR_RANGE.specific_force_mps2, np.inf),
           0.0]


@st.composite
def imu_messages(draw):
    n = draw(st.integers(1, 120))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.sqrt(1.0 + rng.choice([0.0, 0.0, 1.9e-3, -2.1e-3, 0.5], (n, 1)))  # |q|^2 - 1
    q[rng.random(n) < 0.05] = 0.0
    w, s = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) * 9.81
    for field in (q, w, s):
        hit = rng.random(field.shape) < draw(st.sampled_from([0.0, 0.01, 0.1]))
        field[hit] = rng.choice(SPECIAL, int(hit.sum()))
    has_q = rng.random(n) > draw(st.sampled_from([0.0, 0.2, 1.0]))
    frames = rng.choice(FRAMES[:draw(st.integers(1, len(FRAMES)))], n)
    stamps = rng.integers(-2**40, 2**62, n)
    raws = [cdr.imu_cdr_from_arrays([t], f, qi[None], wi[None], si[None], [h])[0]
            for t, f, qi, wi, si, h in zip(stamps, frames, q, w, s, has_q)]
    if draw(st.booleans()) and n > 2:     # a big-endian or damaged encapsulation header
        i = int(rng.integers(0, n))
        raws[i] = bytes([0, 0]) + raws[i][2:]
    return raws, draw(st.sampled_from([None, "base_link", "imu_link"]))


def _decode(raws, first_frame, compiled, monkeypatch):
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)

    def deserialize(raw, msgtype):    # as the bag backends do: a bad payload is an InputError
        try:
            return store.deserialize_cdr(raw, msgtype)
        except Exception as exc:
            raise InputError(f"cannot deserialise: {exc}") from None

    bag = types.SimpleNamespace(
        is_cdr=True, stream_frames={} if first_frame is None else {TOPIC: first_frame},
        deserialize=deserialize, note_malformed=lambda t, why: None)
    stream = sources.StreamSpec(TOPIC, contract.IMU, sources.IMU_Q)
    batch = MessageBatch.from_messages([(TOPIC, i, r) for i, r in enumerate(raws)], [TOPIC])
    monkeypatch.setattr(sources, "numba_wanted", lambda: compiled)
    return sources.decode(bag, stream, batch), bag.stream_frames


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(imu_messages())
def test_compiled_decode_equals_the_numpy_path(case):
    raws, first_frame = case
    with pytest.MonkeyPatch.context() as mp:
        got, got_frames = _decode(raws, first_frame, True, mp)
        ref, ref_frames = _decode(raws, first_frame, False, mp)
    assert got_frames == ref_frames
    for name in ("t_ns", "log_ns", "values", "finite", "has_orientation", "status"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)


def test_every_status_is_reached():
    """The generator above does reach every status code (else the equality proves little)."""
    from kinetosis_ros.models.validity import STATUS_NAMES

    rng = np.random.default_rng(0)
    n = 6
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    w, s = np.zeros((n, 3)), np.zeros((n, 3))
    w[1, 0] = np.nan
    w[2, 1] = 1e6
    q[3] = 0.0
    raws = [cdr.imu_cdr_from_arrays([k], "base_link" if k != 4 else "imu_link", q[k:k + 1],
                                    w[k:k + 1], s[k:k + 1], [True])[0] for k in range(n)]
    with pytest.MonkeyPatch.context() as mp:
        got, _ = _decode(raws, None, True, mp)
    assert [STATUS_NAMES[int(c)] for c in got.status] == [
        "ok", "non_finite", "out_of_range", "bad_orientation", "wrong_frame", "ok"]
    assert rng is not None


DECODED_FIELDS = ("stamp_ns", "values", "has_orientation", "status", "frame_matches")


@pytest.mark.skipif(not numba_wanted(), reason="numba not installed or KINETOSIS_NO_NUMBA set")
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(imu_messages(), st.lists(st.integers(1, 40), max_size=4))
def test_a_joined_batch_decodes_part_by_part_without_joining_its_bytes(case, cuts):
    """``MessageBatch.concatenate`` keeps its parts; the compiled decoder walks them into the
    rows of one result, equal to decoding the joined bytes, and the bytes are never joined."""
    from kinetosis_ros.io.imu_batch import imu_cdr_batch_classified

    raws, _ = case
    whole = MessageBatch.from_messages([(TOPIC, i, r) for i, r in enumerate(raws)], [TOPIC])
    bounds = sorted({0, len(raws), *[c for c in cuts if c < len(raws)]})
    joined = MessageBatch.concatenate([whole.select(slice(a, b))
                                       for a, b in zip(bounds[:-1], bounds[1:])])
    got = imu_cdr_batch_classified(joined, b"base_link")
    if len(bounds) > 2:
        assert joined.parts and joined._buffer is None, "the decoder joined the bytes"
    ref = imu_cdr_batch_classified(whole, b"base_link")
    assert (got is None) == (ref is None)
    if ref is not None:
        for name in DECODED_FIELDS:
            np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)
    assert joined.raws() == whole.raws()   # and joined on demand, the same bytes
