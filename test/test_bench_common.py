"""The bench's own helpers that decide what a timed run sees (bench/common.py)."""
import sys

import pytest

from bench.common import run_measured, warm_page_cache


def test_warm_page_cache_reads_every_file_of_files_and_directories(tmp_path):
    (tmp_path / "bag" / "sub").mkdir(parents=True)
    (tmp_path / "bag" / "a.mcap").write_bytes(b"x" * 3_000_000)
    (tmp_path / "bag" / "sub" / "metadata.yaml").write_bytes(b"y" * 1000)
    alone = tmp_path / "alone.bag"
    alone.write_bytes(b"z" * 20_000)
    mb, seconds = warm_page_cache([tmp_path / "bag", alone])
    assert mb * 2**20 == pytest.approx(3_000_000 + 1000 + 20_000)
    assert seconds >= 0.0


def test_run_measured_warms_its_inputs_before_the_clock_starts(tmp_path):
    bag = tmp_path / "in.mcap"
    bag.write_bytes(b"\0" * 1_500_000)
    details = {}
    code, wall, _, out, _ = run_measured([sys.executable, "-c", "print('ran')"],
                                         details=details, warm=[bag])
    assert (code, out.strip()) == (0, "ran")
    assert details["warm_mb"] * 2**20 == 1_500_000
    assert details["warm_s"] >= 0.0 and wall > 0.0
    details = {}
    run_measured([sys.executable, "-c", "pass"], details=details)
    assert "warm_s" not in details   # nothing asked, nothing read


def test_speed_probe_is_the_fastest_pass_in_ms(monkeypatch):
    import bench.common as common

    passes = iter([0.0, 0.030, 1.0, 1.012, 2.0, 2.020])   # perf_counter at start and end
    monkeypatch.setattr(common.time, "perf_counter", lambda: next(passes))
    monkeypatch.setattr(common, "PROBE_ADDITIONS", 10)
    assert common.speed_probe_ms(repeats=3) == 12.0


def test_a_before_after_pair_reads_as_an_arrow():
    from bench.run import _short, _text

    assert _text([5.482, 7.0]) == "5.482 -> 7" and _short([5.482, 7.0]) == "5.48 -> 7"
    assert _text(0.123456) == "0.1235" and _text("1 of 5") == "1 of 5"
