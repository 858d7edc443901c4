"""kinetosis_ros.processes: the CPU list form and pinning every thread of a process."""
import json
import os
import subprocess
import sys

import pytest
from hypothesis import given, strategies as st

from kinetosis_ros.processes import parse_cpu_list


def _taskset_form(cpus):
    """A set as taskset writes it: runs of consecutive CPUs as ranges (independent of the
    parser: built from the set)."""
    parts, run = [], []
    for cpu in sorted(cpus):
        if run and cpu != run[-1] + 1:
            parts.append(run)
            run = []
        run.append(cpu)
    if run:
        parts.append(run)
    return ",".join(str(r[0]) if len(r) == 1 else f"{r[0]}-{r[-1]}" for r in parts)


@pytest.mark.parametrize("text, cpus", [("", set()), (" ", set()), ("1", {1}),
                                        ("0,2-3", {0, 2, 3}), ("3-3", {3}), ("0, 1", {0, 1}),
                                        ("2,2", {2}), ("1,", {1})])
def test_the_list_form_reads_as_taskset_does(text, cpus):
    assert parse_cpu_list(text) == cpus


@pytest.mark.parametrize("text, says", [("0-99999999999", "end at 8191"),
                                        ("2-1", "backwards"), ("-1", "not a CPU"),
                                        ("1-", "not a CPU"), ("a", "not a CPU"),
                                        ("\u0663", "not a CPU")])
def test_a_list_it_cannot_read_says_which_part(text, says):
    with pytest.raises(ValueError, match=says):
        parse_cpu_list(text)


@given(st.sets(st.integers(0, 300), max_size=40))
def test_any_set_written_as_taskset_writes_it_reads_back(cpus):
    assert parse_cpu_list(_taskset_form(cpus)) == cpus


@given(st.text(max_size=20))
def test_anything_else_is_a_value_error_never_another_exception(text):
    try:
        cpus = parse_cpu_list(text)
    except ValueError as exc:
        assert str(exc)
    else:
        assert all(isinstance(c, int) and c >= 0 for c in cpus)


PIN_CHILD = r"""
import json, os, sys, threading, time
from kinetosis_ros.processes import pin_threads
started = threading.Event()
before = threading.Thread(target=lambda: (started.set(), time.sleep(5)), daemon=True)
before.start(); started.wait()
pin_threads({int(sys.argv[1])})
after = threading.Thread(target=lambda: time.sleep(5), daemon=True); after.start()
cpus = {t: sorted(os.sched_getaffinity(int(t))) for t in os.listdir("/proc/self/task")}
print(json.dumps(cpus))
"""


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs Linux and two CPUs to tell pinned from unpinned")
def test_pin_threads_moves_the_threads_already_running_and_the_ones_started_after():
    cpu = max(os.sched_getaffinity(0))
    out = subprocess.run([sys.executable, "-c", PIN_CHILD, str(cpu)], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    threads = json.loads(out.stdout)
    assert len(threads) == 3, threads
    assert all(cpus == [cpu] for cpus in threads.values()), threads


def test_pin_threads_refuses_a_cpu_the_process_may_not_use_and_changes_nothing():
    from kinetosis_ros.processes import pin_threads

    before = os.sched_getaffinity(0)
    with pytest.raises(ValueError, match="may run on CPUs"):
        pin_threads({max(before) + 1000})
    with pytest.raises(ValueError, match="may run on CPUs"):
        pin_threads(set())
    assert os.sched_getaffinity(0) == before
