"""kinetosis_ros.processes: the CPU list form, pinning every thread of a process, and the end
of a process without the interpreter's finalisation."""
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


EXIT_CHILD = r"""
import atexit, sys, threading, time, weakref
from kinetosis_ros.processes import exit_skipping_finalisation


class TornDown:
    def __del__(self):
        sys.stderr.write("torn down\n")


class Held:
    pass


KEPT = TornDown()            # collected only when the interpreter clears this module
HELD = Held()
weakref.finalize(HELD, print, "finalized")   # HELD lives to the exit: an exit-time finalizer
atexit.register(print, "atexit handler")
print("buffered")            # stdout is a pipe: still in the buffer at the exit
if sys.argv[3] == "thread":
    threading.Thread(target=lambda: (time.sleep(0.3), print("thread done"))).start()
if sys.argv[1] == "fast":
    exit_skipping_finalisation(int(sys.argv[2]))
sys.exit(int(sys.argv[2]))
"""


def _buffered_env():
    """The environment with stdout block-buffered on a pipe, as it is by default."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}


def _exit_child(mode, thread, code=3):
    return subprocess.run([sys.executable, "-c", EXIT_CHILD, mode, str(code), thread],
                          capture_output=True, text=True, timeout=60, env=_buffered_env())


def _assert_exited_as_sys_exit_does(run, thread):
    assert run.returncode == 3, run.stderr
    lines = run.stdout.splitlines()
    # A running thread is waited for before the exit handlers run, as sys.exit does.
    first = ["buffered", "thread done"] if thread else ["buffered"]
    assert lines[:len(first)] == first, lines
    assert sorted(lines[len(first):]) == ["atexit handler", "finalized"], lines


def test_the_quick_exit_does_what_sys_exit_does_that_anyone_sees_and_skips_the_teardown():
    fast, normal = _exit_child("fast", "none"), _exit_child("normal", "none")
    for run in (fast, normal):
        _assert_exited_as_sys_exit_does(run, thread=False)
    assert "torn down" in normal.stderr        # the control: the teardown this skips
    assert fast.stderr == ""


def test_the_quick_exit_with_a_thread_still_running_waits_for_it_as_sys_exit_does():
    run = _exit_child("fast", "thread")
    _assert_exited_as_sys_exit_does(run, thread=True)
    assert "torn down" in run.stderr           # it took sys.exit's way out


def test_a_profiler_still_gets_the_end_of_the_program(tmp_path):
    script = tmp_path / "child.py"
    script.write_text(EXIT_CHILD)
    run = subprocess.run([sys.executable, "-m", "cProfile", "-s", "ncalls", str(script), "fast",
                          "3", "none"], capture_output=True, text=True, timeout=60,
                         env=_buffered_env())
    assert "function calls" in run.stdout, run.stdout   # cProfile's report, after the script
    assert "torn down" in run.stderr                     # by sys.exit's way out


def test_the_quick_exit_after_the_reader_went_away_exits_with_its_code_and_says_nothing():
    child = r"""
import sys
from kinetosis_ros.processes import exit_skipping_finalisation
print("never read")          # buffered; the reader closes before the exit flushes it
sys.stdin.readline()
exit_skipping_finalisation(4)
"""
    proc = subprocess.Popen([sys.executable, "-c", child], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_buffered_env())
    proc.stdout.close()
    _, err = proc.communicate("go\n", timeout=60)
    assert proc.returncode == 4
    assert err == ""


def test_the_kinetosis_command_ends_through_the_quick_exit_with_its_output_whole(tmp_path):
    """The console script and ``python -m`` both end in :func:`entry`: the JSON on a pipe is
    complete and the exit codes are main's (0 scored, 2 no such bag)."""
    from kinetosis_ros.cli.main import entry  # noqa: F401 - the console script's target

    bag = os.path.join(os.path.dirname(__file__), "..", "bags", "graph_new_seed1_lockstep_60s")
    ok = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", "score", bag, "--json"],
                        capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["samples"] > 0
    missing = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", "score",
                              str(tmp_path / "none")], capture_output=True, text=True,
                             timeout=300)
    assert missing.returncode == 2
    assert "no such bag" in missing.stderr
