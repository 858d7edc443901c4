"""``kinetosis score DIR --recursive``: one table over many bags, in parallel processes and on a
(local) Dask cluster; each row equals scoring that bag alone (the independent path)."""
import json

import pytest

from kinetosis_ros.cli.main import main
from kinetosis_ros.io.synthetic import SineMotion, write_imu_bag


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    root = tmp_path_factory.mktemp("fleet")
    write_imu_bag(root / "day1" / "flight_a", 20, 50.0, SineMotion(pitch_amp_rad=0.05))
    write_imu_bag(root / "day1" / "flight_b", 20, 50.0, SineMotion(pitch_amp_rad=0.10))
    (root / "day2").mkdir()
    write_imu_bag(root / "day2" / "flight_c.bag", 20, 50.0, SineMotion(heave_amp_mps2=2.0),
                  ros1=True)
    (root / "day2" / "broken.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\0" * 100)
    return root


def _single(path, capsys):
    assert main(["score", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _check_rows(fleet, doc, capsys):
    rows = {r["bag"]: r for r in doc["bags"]}
    assert (doc["scored"], doc["failed"]) == (3, 1)
    assert "cannot read bag" in rows[str(fleet / "day2" / "broken.mcap")]["error"]
    for name in ("day1/flight_a", "day1/flight_b", "day2/flight_c.bag"):
        alone = _single(fleet / name, capsys)
        row = rows[str(fleet / name)]
        assert row["fmss_final"] == pytest.approx(alone["fmss_final"], rel=1e-12)
        assert row["msdv_z"] == pytest.approx(alone["msdv_z"], rel=1e-12)


def test_recursive_parallel_processes(fleet, capsys):
    code = main(["score", str(fleet), "--recursive", "--jobs", "2", "--json"])
    captured = capsys.readouterr()
    assert code == 1  # one bag failed: reported, the others scored
    assert "broken.mcap" in captured.err
    _check_rows(fleet, json.loads(captured.out), capsys)


def test_recursive_table_output(fleet, capsys):
    code = main(["score", str(fleet), "--recursive", "--jobs", "1"])
    out = capsys.readouterr().out
    assert code == 1 and "flight_a" in out and "flight_c.bag" in out and "error" in out


def test_recursive_on_a_local_dask_cluster(fleet, capsys):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        code = main(["score", str(fleet), "--recursive", "--json",
                     "--scheduler", cluster.scheduler_address])
        captured = capsys.readouterr()
    assert code == 1
    _check_rows(fleet, json.loads(captured.out), capsys)


def test_scheduler_unreachable_is_bad_input(fleet, capsys):
    pytest.importorskip("distributed")
    code = main(["score", str(fleet), "--recursive", "--scheduler", "tcp://127.0.0.1:9",
                 "--scheduler-timeout", "1"])
    assert code == 2 and "cannot reach the Dask scheduler" in capsys.readouterr().err


ROOMY_PROBE = r"""
import resource, sys
from kinetosis_ros.io.scoring import score_bag
from kinetosis_ros.processes import roomy_malloc
score_bag(sys.argv[1])  # warm: imports, kernels
def minflt():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
def faults(roomy):
    before = minflt()
    if roomy:
        with roomy_malloc():
            summary = score_bag(sys.argv[1]).summary
    else:
        summary = score_bag(sys.argv[1]).summary
    return minflt() - before, summary["fmss_final"]
plain, fmss_plain = faults(False)
roomy, fmss_roomy = faults(True)
print(plain, roomy, fmss_plain == fmss_roomy)
"""


def test_fleet_task_keeps_malloc_roomy_on_a_trimming_worker(tmp_path):
    """A Dask worker's MALLOC_TRIM_THRESHOLD_ makes every batch array a fresh mapping; the
    fleet task lifts it while it scores (far fewer page faults, same result) and restores
    it afterwards."""
    import os
    import platform
    import subprocess
    import sys

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("mallopt thresholds are glibc's")
    bag = tmp_path / "bag"
    write_imu_bag(bag, 300, 100.0, SineMotion(pitch_amp_rad=0.05))
    run = subprocess.run([sys.executable, "-c", ROOMY_PROBE, str(bag)], capture_output=True,
                         text=True, timeout=300,
                         env=dict(os.environ, MALLOC_TRIM_THRESHOLD_="65536"))
    assert run.returncode == 0, run.stderr
    plain, roomy, same = run.stdout.split()
    assert same == "True"
    # Since decoding, resampling and the head-frame inputs are compiled passes, a batch makes
    # far fewer temporary arrays: the trimming worker's extra faults fell from >3x to ~3x.
    assert int(roomy) * 2 < int(plain), run.stdout


def test_roomy_malloc_puts_the_workers_thresholds_back(monkeypatch):
    """Raised for the body, the worker's own values afterwards (an exception in the body
    too), freed memory returned.  (Page faults after a roomy task cannot show it: malloc
    serves big arrays from the heap the task grew before it maps fresh ones.)"""
    from kinetosis_ros import processes

    calls = []

    class FakeLibc:
        def mallopt(self, param, value):
            calls.append((param, value))
            return 1

        def malloc_trim(self, pad):
            calls.append(("trim", pad))
            return 1

    monkeypatch.setattr(processes, "_glibc", lambda: FakeLibc())
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "65536")
    with pytest.raises(RuntimeError):
        with processes.roomy_malloc():
            assert calls[-2:] == [(processes._M_MMAP_THRESHOLD, processes._ROOMY_MMAP_THRESHOLD),
                                  (processes._M_TRIM_THRESHOLD,
                                   2 * processes._ROOMY_MMAP_THRESHOLD)]
            raise RuntimeError("a bag's bug")
    assert calls[-3:] == [(processes._M_MMAP_THRESHOLD, processes._GLIBC_MMAP_THRESHOLD_DEFAULT),
                          (processes._M_TRIM_THRESHOLD, 65536), ("trim", 0)]
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_")
    calls.clear()
    with processes.roomy_malloc():
        pass
    assert calls == []                          # no such variable: nothing changes
