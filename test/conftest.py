"""Shared pytest configuration: figures never open windows; tests run from any directory."""
import os

os.environ.setdefault("MPLBACKEND", "Agg")


# ---------------------------------------------------------------------------------------------
# The faults suite (`pytest -m faults`): every fault test tallies what it tried; the figures are
# printed at the end of the run (faults tried, survived, messages lost).
# ---------------------------------------------------------------------------------------------
FAULT_TALLY = {}  # fault class -> {"tried", "survived", "lost"}
FAULT_DETAILS = []  # (fault class, case, survived, detail): one line per case that has one


class FaultTally:
    def record(self, fault_class, survived, lost=0, case="", detail=""):
        """One fault tried: ``survived`` = the defined behaviour happened; ``lost`` = messages
        that should have been kept but were not; ``case`` and ``detail`` (measured figures,
        machine load) are printed under the table."""
        row = FAULT_TALLY.setdefault(fault_class, {"tried": 0, "survived": 0, "lost": 0})
        row["tried"] += 1
        row["survived"] += bool(survived)
        row["lost"] += int(lost or 0)
        if case or detail:
            FAULT_DETAILS.append((fault_class, case, bool(survived), detail))


def record_case(fault_class, case, survived, lost=0, detail=""):
    """:meth:`FaultTally.record` for tests that report from helpers (no fixture at hand)."""
    FaultTally().record(fault_class, survived, lost, case=case, detail=detail)


def pytest_terminal_summary(terminalreporter):
    if not FAULT_TALLY:
        return
    tr = terminalreporter
    tr.section("faults suite: faults tried, survived, messages lost")
    tr.write_line(f"{'fault class':56s} {'tried':>7s} {'survived':>9s} {'lost msgs':>10s}")
    totals = [0, 0, 0]
    for name in sorted(FAULT_TALLY):
        row = FAULT_TALLY[name]
        tr.write_line(f"{name:56s} {row['tried']:7d} {row['survived']:9d} {row['lost']:10d}")
        totals = [totals[0] + row["tried"], totals[1] + row["survived"], totals[2] + row["lost"]]
    tr.write_line(f"{'total':56s} {totals[0]:7d} {totals[1]:9d} {totals[2]:10d}")
    if FAULT_DETAILS:
        load = os.getloadavg()
        tr.write_line(f"cases (machine: {os.cpu_count()} cores, load average {load[0]:.1f} "
                      f"{load[1]:.1f} {load[2]:.1f} at the end):")
    for fault_class, case, survived, detail in FAULT_DETAILS:
        tr.write_line(f"  {'ok  ' if survived else 'FAIL'} {fault_class}: {case}: {detail}")


import pytest  # noqa: E402


# ---------------------------------------------------------------------------------------------
# Two phases (scripts/test.sh): the pure computations below run on every core (pytest-xdist),
# then everything else runs alone -- DDS graphs and nodes, the browser, the faults suite (its
# tally lives in this process), and every test that times something.  A file not listed here
# is serial: a new test never runs beside a DDS graph by accident.
# ---------------------------------------------------------------------------------------------
PARALLEL_FILES = {
    "test_architecture.py", "test_cli_output.py", "test_flight_acah.py",
    "test_flight_cabin_study.py", "test_flight_cli.py", "test_flight_comparison.py",
    "test_flight_decoupling.py", "test_flight_plant.py", "test_flight_sampled.py",
    "test_flight_study.py", "test_flight_sweep.py", "test_flight_synthesis.py",
    "test_flight_turbulence.py", "test_io_bag_metadata.py", "test_io_envelope.py", "test_io_foxglove_layout.py",
    "test_io_importers.py", "test_io_imu_batch.py", "test_io_mcap_batch.py",
    "test_io_mcap_prefetch.py", "test_io_read_ahead.py", "test_io_resample.py",
    "test_models_bos_bles.py", "test_models_cabin.py", "test_models_cli.py",
    "test_models_filters.py", "test_models_frames.py", "test_models_in1.py",
    "test_models_intervals.py", "test_models_iso2631.py", "test_models_jit.py",
    "test_models_linear.py", "test_models_live_estimator.py", "test_models_nonlinear.py",
    "test_models_online.py", "test_models_streaming.py", "test_score_cabin.py",
    "test_processes.py", "test_simulate_cli.py",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if (item.path.name not in PARALLEL_FILES or item.get_closest_marker("faults")
                or item.get_closest_marker("serial")):
            item.add_marker(pytest.mark.serial)


@pytest.fixture
def fault_tally():
    return FaultTally()


@pytest.fixture(scope="session")
def quick_report(tmp_path_factory):
    """``kinetosis report OUT --quick`` once per session (~1 min): the CLI test checks its
    files and numbers, the browser test renders its page; neither changes it."""
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("quick_report") / "report"
    proc = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", "report", str(out),
                           "--quick"], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out
