"""Shared pytest configuration: figures never open windows; tests run from any directory."""
import os

os.environ.setdefault("MPLBACKEND", "Agg")


# ---------------------------------------------------------------------------------------------
# The faults suite (`pytest -m faults`): every fault test tallies what it tried; the figures are
# printed at the end of the run (faults tried, survived, messages lost).
# ---------------------------------------------------------------------------------------------
FAULT_TALLY = {}  # fault class -> {"tried", "survived", "lost"}


class FaultTally:
    def record(self, fault_class, survived, lost=0):
        """One fault tried: ``survived`` = the defined behaviour happened; ``lost`` = messages
        that should have been kept but were not."""
        row = FAULT_TALLY.setdefault(fault_class, {"tried": 0, "survived": 0, "lost": 0})
        row["tried"] += 1
        row["survived"] += bool(survived)
        row["lost"] += int(lost)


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


import pytest  # noqa: E402


@pytest.fixture
def fault_tally():
    return FaultTally()
