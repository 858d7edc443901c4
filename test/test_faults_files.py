"""Faults suite, bad files: every damaged, empty, foreign or forbidden file gives a clear message,
the documented exit code (0 ok, 1 partial and labelled in every output, 2 bad input), no
traceback and nothing half-written; a fleet scores every readable bag and lists the others.

Independent path for "nothing lost": the ``mcap`` package's own stream reader counts the IMU
messages of the complete chunks before a cut; the scorer must have scored exactly those.
"""
import json
import os
import random
import re
import shutil
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from kinetosis_ros.cli.main import main
from kinetosis_ros import contract
from kinetosis_ros.io import cdr
from kinetosis_ros.io import ros_messages as rm
from kinetosis_ros.io.synthetic import SineMotion, write_imu_bag

pytestmark = pytest.mark.faults

MOTION = SineMotion(pitch_amp_rad=0.08, pitch_freq_hz=0.2, heave_amp_mps2=1.0, heave_freq_hz=0.16)
RATE = 50.0
N_SAMPLES = 1501           # 30 s at 50 Hz
T0_NS = 1_700_000_000 * contract.NS_PER_S


def recorder_bag(path, compression):
    """An IMU bag written by the recorder's own writer: small chunks, as after many flushes."""
    from kinetosis_ros.io.recording import BagWriter

    writer = BagWriter(path, chunk_bytes=16 * 1024, compression=compression)
    writer.add_topic("/imu", contract.IMU)
    stamps = T0_NS + np.rint(np.arange(N_SAMPLES) * 1e9 / RATE).astype(np.int64)
    s, w, q = MOTION.imu((stamps - T0_NS) * 1e-9)
    for t, raw in zip(stamps.tolist(), cdr.imu_cdr_from_arrays(stamps, "base_link", q, w, s,
                                                               np.ones(N_SAMPLES, bool))):
        writer.write("/imu", t, raw)
    writer.close()
    return next(Path(path).glob("*.mcap"))


@pytest.fixture(scope="module", params=["none", "zstd"])
def source_mcap(request, tmp_path_factory):
    root = tmp_path_factory.mktemp(f"src_{request.param}")
    return recorder_bag(root / "bag", request.param)


def reference_count(path):
    """IMU messages before the first damage, by the mcap package's reader (independent)."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    n = 0
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                n += isinstance(record, Message)
        except Exception:  # noqa: BLE001 - the reference stops wherever it cannot go on
            pass
    return n


def score(capsys, path, out_dir, *extra):
    """Run ``kinetosis score --json --out CSV``; any exception escaping main() fails the test."""
    out = out_dir / "result.csv"
    code = main(["score", str(path), "--json", "--out", str(out), *map(str, extra)])
    stdout, err = capsys.readouterr()
    assert "Traceback" not in err
    doc = json.loads(stdout) if code in (0, 1) else None
    return code, doc, err, out


def check_outcome(code, doc, err, out, out_dir):
    """The contract of every file fault; returns True when it held."""
    leftovers = [p.name for p in out_dir.iterdir() if p.name != "result.csv"]
    assert not leftovers, leftovers  # nothing half-written, no temp files
    assert code in (0, 1, 2), err
    if code == 2:
        assert "error:" in err and not out.exists()
        return True
    assert out.exists()
    rows = np.genfromtxt(out, delimiter=",", names=True)
    assert rows.size == doc["grid_samples"]
    assert np.all(np.isfinite(rows["fmss_nonlinear"])) and np.all(np.isfinite(rows["fmss_linear"]))
    assert doc["partial"] is (code == 1)
    assert np.all(rows["partial"] == (1 if code == 1 else 0))  # labelled in the CSV too
    if code == 1:
        assert doc["partial_reasons"] and "partial" in err
    return True


def test_truncated_at_every_percent(source_mcap, tmp_path, capsys, fault_tally):
    data = source_mcap.read_bytes()
    outcomes = {}
    for pct in range(0, 101):
        cut = tmp_path / f"cut{pct}" / "cut.mcap"
        cut.parent.mkdir()
        cut.write_bytes(data[: len(data) * pct // 100])
        out_dir = tmp_path / f"out{pct}"
        out_dir.mkdir()
        code, doc, err, out = score(capsys, cut, out_dir)
        ok = check_outcome(code, doc, err, out, out_dir)
        expected = reference_count(cut) if pct else 0
        scored = doc["samples"] if doc else 0
        lost = max(expected - scored, 0) if expected >= 2 else 0
        assert scored == (expected if expected >= 2 else 0), (pct, expected, scored, err)
        if code == 0:   # cut inside the summary (or none): complete, nothing lost
            assert scored == N_SAMPLES and pct >= 90, (pct, err)
        elif 2 <= expected < N_SAMPLES:
            assert code == 1 and doc["quality"]["truncated"], (pct, err)
        fault_tally.record(f"file truncated at every 1 % ({source_mcap.parent.parent.name[4:-1]})",
                           ok, lost)
        outcomes[code] = outcomes.get(code, 0) + 1
    assert outcomes.get(1, 0) > 50  # most cuts keep a scorable, labelled part
    assert outcomes.get(0, 0) >= 1  # the whole file


@pytest.mark.parametrize("seed", range(8))
def test_bit_flips(source_mcap, tmp_path, capsys, fault_tally, seed):
    data = bytearray(source_mcap.read_bytes())
    rng = random.Random(seed)
    for _ in range(3):
        i = rng.randrange(8, len(data))
        data[i] ^= 1 << rng.randrange(8)
    flipped = tmp_path / "flip.mcap"
    flipped.write_bytes(bytes(data))
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    code, doc, err, out = score(capsys, flipped, out_dir)
    fault_tally.record("file with 3 flipped bits", check_outcome(code, doc, err, out, out_dir))


def chunk_crcs(path):
    """``(uncompressed_crc, crc of the decompressed records)`` of every chunk, by the ``mcap``
    package (independent of the scan under test)."""
    import zstandard
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    out = []
    with open(path, "rb") as f:
        for record in StreamReader(f, skip_magic=False, emit_chunks=True).records:
            if isinstance(record, Chunk):
                data = record.data
                if record.compression == "zstd":
                    data = zstandard.ZstdDecompressor().decompress(
                        data, max_output_size=record.uncompressed_size)
                out.append((record.uncompressed_crc, zlib.crc32(data)))
    return out


@pytest.mark.parametrize("with_crc", [True, False])
def test_silent_bit_flip_in_a_value_is_caught_by_the_chunk_crc(tmp_path, capsys, fault_tally,
                                                                with_crc):
    """A flipped low mantissa bit of one gyro value keeps every record well formed and the value
    plausible: only the chunk's CRC-32, which the recorder's writer now writes, can tell.  The
    ``with_crc=False`` case zeroes the CRCs (as the writer did before) to show that the same
    flip then scores as if nothing happened: the test fails without the CRCs."""
    path = recorder_bag(tmp_path / "bag", "none")
    crcs = chunk_crcs(path)
    assert len(crcs) > 10 and all(written == actual != 0 for written, actual in crcs)
    data = bytearray(path.read_bytes())
    stamps = np.arange(N_SAMPLES) / RATE
    _, w, _ = MOTION.imu(stamps)
    k = N_SAMPLES // 2
    target = struct.pack("<d", float(w[k, 1]))
    hits = [m.start() for m in re.finditer(re.escape(target), data)]  # the motion is periodic
    i = min(hits, key=lambda h: abs(h - len(data) // 2))   # a pitch rate mid-file
    data[i] ^= 0x01   # the least significant mantissa bit: a change of ~1e-16 relative
    if not with_crc:
        for pos in chunk_positions(bytes(data)):
            data[pos + 33:pos + 37] = b"\0\0\0\0"
    flipped = tmp_path / "flip.mcap"
    flipped.write_bytes(bytes(data))
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    code, doc, err, out = score(capsys, flipped, out_dir)
    check_outcome(code, doc, err, out, out_dir)
    if with_crc:
        assert code == 1 and doc["partial"], err
        assert any("CRC-32 mismatch" in r for r in doc["partial_reasons"]), doc["partial_reasons"]
        assert 0.3 * N_SAMPLES < doc["samples"] < 0.7 * N_SAMPLES   # up to the damaged chunk
        fault_tally.record("bit flip inside a value (chunk CRC)", True)
    else:
        assert code == 0 and doc["samples"] == N_SAMPLES   # undetectable without the CRC


def chunk_positions(data):
    """Byte offsets of the Chunk records of an MCAP file (walking the records)."""
    pos, out = 8, []
    while pos + 9 <= len(data):
        op = data[pos]
        length = struct.unpack_from("<Q", data, pos + 1)[0]
        if op == 0x06:
            out.append(pos)
        if op in (0x0F, 0x02):   # data end, footer
            break
        pos += 9 + length
    return out


def test_empty_text_and_foreign_files(tmp_path, capsys, fault_tally):
    cases = {
        "empty.mcap": (b"", "empty file"),
        "text.mcap": (b"hello world, this is no bag\n", "not an MCAP file (it is a text file"),
        "db.mcap": (b"SQLite format 3\0" + b"\0" * 100, "SQLite database"),
        "fake.bag": (b"\x89MCAP0\r\n", "not a ROS 1 bag"),
        "binary.mcap": (bytes(range(256)), "not an MCAP file (it starts with the bytes 00 01"),
    }
    for name, (content, message) in cases.items():
        (tmp_path / name).write_bytes(content)
        out_dir = tmp_path / f"out_{name}"
        out_dir.mkdir()
        code, doc, err, out = score(capsys, tmp_path / name, out_dir)
        assert code == 2 and message in err and name in err, err
        assert "AnyReaderError" not in err and "(104, 101" not in err
        fault_tally.record("empty / text / foreign file", check_outcome(code, doc, err, out,
                                                                         out_dir))


def test_unknown_types_and_zero_message_topic(tmp_path, capsys, fault_tally):
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = rm.default_typestore()
    with Writer(tmp_path / "other", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/status", "std_msgs/msg/String", typestore=ts)
        w.write(conn, 1, ts.serialize_cdr(ts.types["std_msgs/msg/String"](data="x"),
                                          "std_msgs/msg/String"))
    with Writer(tmp_path / "empty_topic", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        w.add_connection("/imu", contract.IMU, typestore=ts)
    for name, message in (("other", "no sensor_msgs/Imu or nav_msgs/Odometry topic"),
                          ("empty_topic", "0 sample(s)")):
        out_dir = tmp_path / f"out_{name}"
        out_dir.mkdir()
        code, doc, err, out = score(capsys, tmp_path / name, out_dir)
        assert code == 2 and message in err, err
        fault_tally.record("unknown types / 0-message topic",
                           check_outcome(code, doc, err, out, out_dir))


def _as_nobody():
    """argv prefix that drops root (permissions do not stop root), or None."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        return None
    return [setpriv, "--reuid=65534", "--regid=65534", "--clear-groups"]


@pytest.fixture
def shared_tmp():
    """A temporary directory another user can enter (pytest's tmp_path is private to root)."""
    import tempfile

    path = Path(tempfile.mkdtemp(prefix="kinetosis-faults-"))
    os.chmod(path, 0o755)
    yield path
    shutil.rmtree(path, ignore_errors=True)


def test_permission_denied_input_and_read_only_output(shared_tmp, fault_tally):
    prefix = _as_nobody()
    if prefix is None:
        pytest.skip("running as root without setpriv: permissions cannot be denied")
    tmp_path = shared_tmp
    bag = tmp_path / "bag"
    write_imu_bag(bag, 5, RATE, MOTION)
    locked = tmp_path / "locked"
    shutil.copytree(bag, locked)
    os.chmod(locked, 0o700)  # owned by root: nobody may not enter
    read_only = tmp_path / "read_only"
    read_only.mkdir()
    os.chmod(read_only, 0o555)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), HOME=str(tmp_path),
               PYTHONDONTWRITEBYTECODE="1")
    (tmp_path / "numba").mkdir()
    os.chmod(tmp_path / "numba", 0o777)
    cases = [([str(locked)], "permission denied"),
             ([str(bag), "--out", str(read_only / "r.csv")], "not writable (permission denied)"),
             ([str(bag), "--plot", str(read_only / "r.png")], "not writable (permission denied)")]
    for argv, message in cases:
        run = subprocess.run([*prefix, sys.executable, "-m", "kinetosis_ros.cli.main", "score",
                              *argv], capture_output=True, text=True, env=env, timeout=300)
        assert run.returncode == 2, run.stderr
        assert message in run.stderr and "Traceback" not in run.stderr, run.stderr
        assert list(read_only.iterdir()) == []
        fault_tally.record("permission denied (input / output dir)", True)
    # A fleet lists the directory it may not enter instead of skipping it silently.
    run = subprocess.run([*prefix, sys.executable, "-m", "kinetosis_ros.cli.main", "score",
                          str(tmp_path), "--recursive", "--jobs", "1", "--json"],
                         capture_output=True, text=True, env=env, timeout=300)
    doc = json.loads(run.stdout)
    rows = {Path(r["bag"]).name: r for r in doc["bags"]}
    assert run.returncode == 1 and "Traceback" not in run.stderr, run.stderr
    assert "error" not in rows["bag"] and "Permission denied" in rows["locked"]["error"]
    fault_tally.record("permission denied (fleet subdirectory)", True)


def test_repaired_truncated_bag_stays_partial_in_every_output(tmp_path, capsys, fault_tally):
    """Defect 8: after --repair the bag still scores partial; CSV, Parquet and result bag say so."""
    src = recorder_bag(tmp_path / "src", "none")
    bag = tmp_path / "bag"
    bag.mkdir()
    data = src.read_bytes()
    (bag / "bag.mcap").write_bytes(data[: int(len(data) * 0.63)])
    expected = reference_count(bag / "bag.mcap")
    run = subprocess.run([sys.executable, "-m", "kinetosis_ros.nodes.recorder", "--repair",
                          str(bag)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 1, run.stderr  # repaired, but data was lost: partial
    result = json.loads(run.stdout)
    assert result["truncated"] and result["messages"] == expected
    assert "kinetosis.partial" in (bag / "metadata.yaml").read_text()

    out_dir = tmp_path / "out"
    out_dir.mkdir()
    code, doc, err, out = score(capsys, bag, out_dir)
    assert code == 1 and doc["partial"] and doc["quality"]["truncated"] is True
    assert doc["samples"] == expected
    assert any("recorder --repair" in r for r in doc["partial_reasons"])
    check_outcome(code, doc, err, out, out_dir)

    # the bare .mcap carries the label too (embedded rosbag2 metadata)
    lone = tmp_path / "lone.mcap"
    shutil.copy(bag / "bag.mcap", lone)
    assert main(["score", str(lone), "--json"]) == 1
    assert json.loads(capsys.readouterr()[0])["partial"] is True

    pq = pytest.importorskip("pyarrow.parquet")
    assert main(["score", str(bag), "--json", "--out", str(tmp_path / "r.parquet")]) == 1
    capsys.readouterr()
    meta = pq.read_metadata(tmp_path / "r.parquet").metadata
    assert meta[b"kinetosis.partial"] == b"true" and b"damaged" in meta[b"kinetosis.partial_reasons"]
    assert main(["score", str(bag), "--json", "--out", str(tmp_path / "result_bag")]) == 1
    capsys.readouterr()
    assert "kinetosis.partial" in (tmp_path / "result_bag" / "metadata.yaml").read_text()
    fault_tally.record("repair keeps the partial label (JSON, CSV, Parquet, bag)", True)


def test_complete_result_is_labelled_complete(tmp_path, capsys):
    write_imu_bag(tmp_path / "bag", 5, RATE, MOTION)
    pq = pytest.importorskip("pyarrow.parquet")
    assert main(["score", str(tmp_path / "bag"), "--json", "--out", str(tmp_path / "r.parquet")]) == 0
    assert json.loads(capsys.readouterr()[0])["partial"] is False
    assert pq.read_metadata(tmp_path / "r.parquet").metadata[b"kinetosis.partial"] == b"false"


def test_fleet_scores_every_readable_bag_and_lists_the_others(tmp_path, capsys, fault_tally):
    root = tmp_path / "fleet"
    write_imu_bag(root / "good_a", 10, RATE, MOTION)
    write_imu_bag(root / "good_b", 10, RATE, SineMotion(pitch_amp_rad=0.03))
    src = recorder_bag(tmp_path / "src", "zstd")
    data = src.read_bytes()
    (root / "cut").mkdir()
    (root / "cut" / "cut_0.mcap").write_bytes(data[: int(len(data) * 0.5)])
    (root / "text.mcap").write_text("not a bag\n")
    (root / "empty.mcap").write_bytes(b"")
    flipped = bytearray(data)
    flipped[len(data) // 3] ^= 0xFF
    (root / "flipped.mcap").write_bytes(bytes(flipped))
    code = main(["score", str(root), "--recursive", "--jobs", "2", "--json"])
    out, err = capsys.readouterr()
    doc = json.loads(out)
    rows = {Path(r["bag"]).name: r for r in doc["bags"]}
    assert code == 1 and "Traceback" not in err
    assert {"good_a", "good_b", "cut"} <= {n for n, r in rows.items() if "error" not in r}
    assert rows["cut"]["partial"] and not rows["good_a"]["partial"]
    assert "text file" in rows["text.mcap"]["error"] and "empty" in rows["empty.mcap"]["error"]
    assert doc["scored"] + doc["failed"] == len(rows) == 6
    for name, row in rows.items():
        if "error" in row:
            assert f"{row['bag']}: not scored:" in err
    fault_tally.record("fleet with bad bags", True)
