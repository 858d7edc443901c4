"""The chunk prefetcher of the MCAP scan (a worker thread that decompresses and CRC-checks the
chunks ahead): the scan with it reads exactly what the scan without it reads -- the same
messages, the same report, the same damage at the same byte -- and it never outlives the scan."""
import threading
from pathlib import Path

import numpy as np
import pytest

from kinetosis_ros.io.mcap_records import Scan
from kinetosis_ros.io.synthetic import rewrite_mcap, write_imu_bag


@pytest.fixture(scope="module")
def zstd_mcap(tmp_path_factory):
    """A 60 s, 100 Hz Imu bag rewritten with zstd chunks of 64 KiB (~40 chunks)."""
    root = tmp_path_factory.mktemp("prefetch")
    write_imu_bag(root / "plain", 60.0, 100.0)
    (src,) = sorted((root / "plain").glob("*.mcap"))
    out = root / "zstd.mcap"
    rewrite_mcap(src, out, "zstd", chunk_size=64 * 1024)
    return out


def _read(path, prefetch):
    scan = Scan(path)
    if prefetch:
        batches = list(scan.batches())
    else:   # the scan alone: its walk with no prefetcher
        import mmap

        with open(path, "rb") as f:
            mapped = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        batches = list(scan._scan(memoryview(mapped), None))
    messages = [(int(t), bytes(r)) for b in batches for t, r in zip(b.log_ns, b.raws())]
    r = scan.report
    return messages, (r.messages, r.error, r.complete, r.unterminated, r.good_bytes)


def _damaged(path, tmp_path, how, where):
    data = bytearray(Path(path).read_bytes())
    at = int(len(data) * where)
    if how == "cut":
        data = data[:at]
    else:
        data[at] ^= 0x10
    out = tmp_path / f"{how}_{where}.mcap"
    out.write_bytes(bytes(data))
    return out


@pytest.mark.parametrize("how, where", [("intact", 0.0), ("cut", 0.37), ("cut", 0.81),
                                        ("flip", 0.22), ("flip", 0.5), ("flip", 0.93)])
def test_scan_with_prefetch_reads_what_the_scan_alone_reads(zstd_mcap, tmp_path, how, where):
    path = zstd_mcap if how == "intact" else _damaged(zstd_mcap, tmp_path, how, where)
    with_prefetch, report = _read(path, True)
    alone, report_alone = _read(path, False)
    assert report == report_alone
    assert with_prefetch == alone
    if how == "intact":
        assert report[0] == 6001 and report[1] is None and report[2]
    else:
        assert report[1] is not None or not report[2]   # the damage is reported, not skipped


def test_the_prefetcher_stops_with_the_scan(zstd_mcap):
    def workers():
        return [t for t in threading.enumerate() if t.name == "mcap-chunk-prefetch"]

    batches = Scan(zstd_mcap).batches()
    first = next(batches)
    assert len(first) > 0 and workers()
    batches.close()             # the consumer stops early (an error, a --max-duration)
    assert not workers()
    assert np.all(np.diff(first.log_ns) > 0)


def test_a_chunk_of_several_zstd_frames_decompresses_whole():
    """python-zstandard (used for its GIL release) reads only a chunk's first zstd frame; a
    writer may emit several: the chunk must still come out whole, not as "damage"."""
    from backports import zstd

    from kinetosis_ros.io.mcap_records import _find_decompressor

    first, second = b"a" * 1000, bytes(range(256)) * 2
    data = zstd.compress(first) + zstd.compress(second)
    assert _find_decompressor("zstd")(data, len(first) + len(second)) == first + second
