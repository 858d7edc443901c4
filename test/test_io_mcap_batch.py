"""The batch reading path of the bag tools (issue 17): a compiled MCAP record walk, messages as
batches over one buffer, Imu fields decoded from strided views.

Each piece is checked against an independent path: the ``mcap`` library's own reader for the
records and messages, the rosbags deserialiser for the Imu fields, the SQLite3 storage (read by
rosbags, one message at a time) for a whole scoring run, the Python twin for the kernel.
"""
from pathlib import Path

import numpy as np
import pytest

from kinetosis_ros.io import cdr
from kinetosis_ros.io import ros_messages as rm
from kinetosis_ros.io.bags import open_bag
from kinetosis_ros.io.mcap_batch import MessageBatch, rebatch, record_table
from kinetosis_ros.io.mcap_records import Scan
from kinetosis_ros.io.scoring import ScoreOptions, score_bag
from kinetosis_ros.io.synthetic import write_imu_bag


@pytest.fixture(scope="module")
def imu_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("batch") / "imu"
    write_imu_bag(path, 120.0, 100.0)  # 12001 messages, several MCAP chunks
    return path


def _mcap_file(bag):
    (f,) = sorted(Path(bag).glob("*.mcap"))
    return f


def _library_messages(path):
    """(topic, log_time, data) of every message, read by the ``mcap`` library."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(c.topic, m.log_time, bytes(m.data))
                for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


def _first_chunk(path):
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        for record in StreamReader(f, skip_magic=False, emit_chunks=True).records:
            if isinstance(record, Chunk):
                assert record.compression == ""
                return record.data
    raise AssertionError("no chunk")


def _tables_equal(a, b):
    for name in ("ops", "starts", "lengths", "channels", "log_times_ns"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert (a.stop, a.error) == (b.stop, b.error)


def test_record_walk_kernel_equals_its_python_twin_and_the_library(imu_bag):
    chunk = _first_chunk(_mcap_file(imu_bag))
    fast, slow = record_table(chunk, use_numba=True), record_table(chunk, use_numba=False)
    _tables_equal(fast, slow)
    assert fast.error is None and fast.stop == len(chunk)
    messages = fast.ops == 5
    # Independent: the library's messages of the first chunk, in order.
    library = _library_messages(_mcap_file(imu_bag))[:int(messages.sum())]
    np.testing.assert_array_equal(fast.log_times_ns[messages], [m[1] for m in library])
    data = [chunk[s + 22:s + n] for s, n in zip(fast.starts[messages], fast.lengths[messages])]
    assert data == [m[2] for m in library]


_RNG = np.random.default_rng(17)
DAMAGE = [(int(c), int(f)) for c, f in zip(_RNG.integers(0, 6000, 40), _RNG.integers(0, 12, 40))]
"""(cut the chunk after this many bytes, flip this byte of the region 300..307 to 0xFF: a
record length made huge; >= 8: no flip), drawn once with a fixed seed."""


@pytest.mark.parametrize("cut, flip", DAMAGE + [(0, 8), (8, 8), (9, 8), (30, 8)])
def test_record_walk_stops_at_damage_like_its_twin(imu_bag, cut, flip):
    chunk = bytearray(_first_chunk(_mcap_file(imu_bag))[:cut])
    if flip < 8 and len(chunk) > 400:
        chunk[300 + flip] = 0xFF
    fast, slow = record_table(bytes(chunk), use_numba=True), record_table(bytes(chunk),
                                                                          use_numba=False)
    _tables_equal(fast, slow)
    assert fast.stop <= len(chunk)
    assert (fast.error is None) == (fast.stop == len(chunk))
    ends = fast.starts + fast.lengths
    assert np.all(ends <= fast.stop)


def test_scan_batches_hold_exactly_the_library_messages(imu_bag):
    scan = Scan(_mcap_file(imu_bag))
    batches = list(scan.batches())
    assert len(batches) > 2 and not scan.report.damaged
    ours = [(b.topics[i].topic, t, r) for b in batches
            for i, t, r in zip(b.topic_index.tolist(), b.log_ns.tolist(), b.raws())]
    assert ours == _library_messages(_mcap_file(imu_bag))
    assert [(c.topic, t, d) for c, t, d in Scan(_mcap_file(imu_bag)).messages()] == ours


def test_scan_of_a_file_cut_inside_a_chunk_keeps_the_whole_messages_before(imu_bag, tmp_path):
    source = _mcap_file(imu_bag)
    full = _library_messages(source)
    data = source.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) // 2])
    scan = Scan(cut)
    got = [(c.topic, t, d) for c, t, d in scan.messages()]
    assert scan.report.damaged and 0 < len(got) < len(full)
    assert got == full[:len(got)]  # a prefix, nothing invented


def test_unchunked_mcap_reads_like_a_chunked_one(imu_bag, tmp_path):
    from mcap.reader import make_reader
    from mcap.writer import Writer

    source = _mcap_file(imu_bag)
    flat = tmp_path / "flat.mcap"
    with open(source, "rb") as fin, open(flat, "wb") as fout:
        reader = make_reader(fin)
        writer = Writer(fout, use_chunking=False)
        writer.start()
        ids = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.id not in ids:
                sid = writer.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = writer.register_channel(channel.topic,
                                                          channel.message_encoding, sid)
            writer.add_message(ids[channel.id], message.log_time, message.data,
                               message.publish_time)
        writer.finish()
    scan = Scan(flat)
    got = [(c.topic, t, d) for c, t, d in scan.messages()]
    assert got == _library_messages(source) and not scan.report.damaged


def _imu_rows(n, frame_ids, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, s = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    stamps = 1_700_000_000 * rm.NS_PER_S + np.arange(n) * 10_000_000
    has_q = rng.random(n) > 0.2
    raws = []
    for i in range(n):
        raws += cdr.imu_cdr_from_arrays(stamps[i:i + 1], frame_ids[i % len(frame_ids)], q[i:i + 1],
                                       w[i:i + 1], s[i:i + 1], has_q[i:i + 1])
    return raws


@pytest.mark.parametrize("frame_ids", [["base_link"], ["imu", "base_link", "a_longer_frame_id"]])
def test_batch_imu_decode_equals_the_generic_deserialiser_sample_by_sample(frame_ids):
    raws = _imu_rows(257, frame_ids)
    items = [("/imu", 1000 + i, r) for i, r in enumerate(raws)]
    batch = MessageBatch.from_messages(items, ["/imu"])
    fast = cdr.imu_cdr_batch_to_arrays(batch)
    store = rm.default_typestore()
    slow = rm.imu_messages_to_arrays(store.deserialize_cdr(r, rm.IMU) for r in raws)
    for name in ("stamp_ns", "orientation_xyzw", "angular_velocity_flu", "specific_force_flu",
                 "has_orientation"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)
    # Every other message: starts no longer evenly spaced (the gathered, not strided, rows).
    sub = cdr.imu_cdr_batch_to_arrays(batch.select(np.arange(0, 257, 3)))
    np.testing.assert_array_equal(sub.specific_force_flu, slow.specific_force_flu[::3])


def test_batch_imu_decode_refuses_what_it_cannot_read():
    raws = _imu_rows(10, ["base_link"])
    big_endian = [b"\x00\x00" + r[2:] for r in raws]
    short = raws[:5] + [raws[5][:-8]] + raws[6:]
    for bad in (big_endian, short):
        batch = MessageBatch.from_messages([("/imu", i, r) for i, r in enumerate(bad)], ["/imu"])
        assert cdr.imu_cdr_batch_to_arrays(batch) is None  # the caller deserialises instead


def test_rebatch_gives_the_groups_of_the_message_by_message_chunks(imu_bag):
    with open_bag(imu_bag) as bag:
        old = [[(t, r) for _, t, r in chunk] for chunk in bag.chunks(["/imu"], 777)]
        new = [[(t, r) for t, r in zip(b.log_ns.tolist(), b.raws())]
               for b in bag.batches(["/imu"], 777)]
    assert new == old
    parts = [MessageBatch.from_messages([("/x", i, bytes([i]))], ["/x"]) for i in range(10)]
    assert [len(b) for b in rebatch(parts, 4)] == [4, 4, 2]
    assert b"".join(b.raws()[0] for b in rebatch(parts, 1)) == bytes(range(10))


@pytest.mark.parametrize("chunk_size", [5000, 333])
def test_score_of_mcap_batches_equals_score_of_sqlite_read_message_by_message(tmp_path,
                                                                              chunk_size):
    """The same samples in an MCAP bag (batch path) and a SQLite3 bag (rosbags, one message at
    a time, generic decode): the whole summary is equal, not just close."""
    from kinetosis_ros.io.synthetic import SineMotion

    motion = SineMotion(pitch_amp_rad=0.08, pitch_freq_hz=0.3, heave_amp_mps2=1.0)
    mcap_bag, sqlite_bag = tmp_path / "m", tmp_path / "s"
    write_imu_bag(mcap_bag, 90.0, 100.0, motion=motion)
    write_imu_bag(sqlite_bag, 90.0, 100.0, motion=motion, storage="sqlite3")
    options = ScoreOptions(chunk_size=chunk_size)
    fast, slow = score_bag(mcap_bag, options).summary, score_bag(sqlite_bag, options).summary
    for key in ("samples", "grid_samples", "fmss_final", "fmss_max", "conflict_final",
                "conflict_rms", "conflict_max_norm", "msdv_z", "vi_pct"):
        assert fast[key] == slow[key], key


def test_frame_ids_of_a_batch_equal_the_deserialised_headers():
    raws = _imu_rows(50, ["imu", "base_link", "imx", "a_longer_frame_id"])
    batch = MessageBatch.from_messages([("/imu", i, r) for i, r in enumerate(raws)], ["/imu"])
    frames, which = cdr.cdr_batch_frame_ids(batch)
    store = rm.default_typestore()
    assert [frames[k] for k in which] == [store.deserialize_cdr(r, rm.IMU).header.frame_id
                                          for r in raws]
    assert len(frames) == 4


def _rosbags_topics(path):
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(path)]) as reader:
        out = {}
        for c in reader.connections:
            msgtype, count = out.get(c.topic, (c.msgtype, 0))
            out[c.topic] = (msgtype, count + c.msgcount)
        return out


@pytest.mark.parametrize("which", ["imu", "demo"])
def test_open_bag_reads_topics_and_counts_from_the_summary_as_rosbags_does(imu_bag, which):
    """The fast open (no rosbags) gives rosbags' topics, types and counts, for a bag
    directory and a bare .mcap file."""
    from kinetosis_ros.io.mcap_records import read_summary

    bag = imu_bag if which == "imu" else Path(__file__).parents[1] / "bags" / \
        "graph_new_seed1_lockstep_60s"
    for path in (bag, _mcap_file(bag)):
        expected = _rosbags_topics(path)
        with open_bag(path) as reader:
            assert {t: (i.msgtype, i.count) for t, i in reader.topics.items()} == expected
            assert reader._backend.summary_counts == {t: c for t, (_, c) in expected.items()}
    summary = read_summary(_mcap_file(bag))
    assert sum(summary.channel_counts.values()) == sum(c for _, c in expected.values())


def test_summary_of_a_cut_or_damaged_file_is_none_and_the_bag_opens_as_before(imu_bag,
                                                                              tmp_path):
    from kinetosis_ros.io.mcap_records import read_summary

    data = _mcap_file(imu_bag).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:-40])
    assert read_summary(cut) is None
    for at in (-1, -28 + 3):   # the closing magic; the footer's summary offset
        flipped = bytearray(data)
        flipped[at] ^= 0x10
        bad = tmp_path / "flipped.mcap"
        bad.write_bytes(bytes(flipped))
        assert read_summary(bad) is None, at
    with open_bag(cut) as reader:   # the robust path: streamed, labelled
        assert any("streaming" in n for n in reader.notes)


def test_fleet_hands_out_the_largest_bags_first_and_answers_in_input_order(tmp_path):
    from kinetosis_ros.cli.score import _in_input_order, largest_first

    sizes = {"a": 10, "b": 300, "c": 20, "d": 300}
    paths = []
    for name, size in sizes.items():
        (tmp_path / name).write_bytes(b"x" * size)
        paths.append(str(tmp_path / name))
    order = largest_first(paths + [str(tmp_path / "missing")])
    assert order == [1, 3, 2, 0, 4]
    assert _in_input_order(order, [paths[i] if i < 4 else "m" for i in order]) == paths + ["m"]
