"""Child processes and DDS isolation for ``kinetosis graph``, the tests and the bench (ROS-free).

* :func:`reserve_domain_id`: a ROS domain id no other test or benchmark on this machine uses
  (a lock file per id), so parallel DDS tests never see each other;
* :class:`ManagedProcess`: a child in its own process group that is always stopped (SIGINT,
  SIGTERM, SIGKILL);
* :func:`node_command`: the argv that runs a node module with ROS parameters;
* :func:`roomy_malloc`: malloc that keeps freed memory during a fleet task (Dask workers);
* :func:`pin_threads` (:func:`parse_cpu_list`): every thread of a process on the CPUs given;
* :func:`exit_skipping_finalisation`: the end of a command or node process, without the
  interpreter's teardown of every module.
"""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

DOMAIN_POOL = [d for d in range(10, 101) if d != 77]
"""ROS domain ids handed out to tests and benchmarks (77 is the contract checks' domain)."""


def reserve_domain_id(pool=DOMAIN_POOL):
    """Reserve a ROS domain id no other test or benchmark on this machine is using.

    Returns
    -------
    (int, file)
        The domain id and its open, locked lock file (in the temp directory); closing the file
        releases the domain.
    """

    start = os.getpid() % len(pool)
    for i in range(len(pool)):
        domain = pool[(start + i) % len(pool)]
        handle = open(Path(tempfile.gettempdir()) / f"kinetosis_ros_domain_{domain}.lock", "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return domain, handle
    raise RuntimeError(f"no free ROS domain id in {pool[0]}..{pool[-1]}")


class ManagedProcess:
    """A child process in its own session (process group), output to a log file.

    :meth:`stop` always ends it: SIGINT (the nodes close cleanly), then SIGTERM, then SIGKILL
    of the whole group, each after ``timeout`` seconds.
    """

    def __init__(self, argv, env, log_path, name):
    
        self.name = name
        self.argv = list(argv)
        self.log_path = Path(log_path)
        self._log = open(self.log_path, "wb")
        self.popen = subprocess.Popen(
            self.argv, env=env, stdout=self._log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, start_new_session=True)

    @property
    def pid(self):
        return self.popen.pid

    def poll(self):
        return self.popen.poll()

    def wait(self, timeout):
        """Wait for the process to end; its exit code (raises subprocess.TimeoutExpired)."""
        return self.popen.wait(timeout=timeout)

    def signal(self, sig):
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                pass

    def stop(self, timeout=10.0):
        """SIGINT, then SIGTERM, then SIGKILL of the group; returns the exit code."""
        return stop_processes([self], timeout)[self.name]

    def close_log(self):
        if not self._log.closed:
            self._log.close()

    def log(self):
        """The output so far (for error messages)."""
        if not self._log.closed:
            self._log.flush()
        try:
            return self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def tail(self, n_lines=15):
        return "\n".join(self.log().splitlines()[-n_lines:])


def stop_processes(processes, timeout=5.0):
    """Stop several :class:`ManagedProcess` at once: SIGINT to all, then SIGTERM, then SIGKILL
    to the groups still running, each after ``timeout`` seconds; ``{name: exit code}``.

    All together, so that stopping a graph takes one timeout, not one per node (the graph's
    Ctrl-C used to take up to 4 x 20 s on a loaded machine, more than the test's 120 s).  A
    KeyboardInterrupt (a second Ctrl-C) during the waits does not leave any process behind:
    the escalation goes on to SIGKILL and the interrupt is raised afterwards.
    """
    interrupted = None
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        running = [p for p in processes if p.poll() is None]
        if not running:
            break
        for p in running:
            p.signal(sig)
        deadline = time.monotonic() + timeout
        for p in running:
            try:
                p.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            except KeyboardInterrupt as exc:   # go on: no orphan
                interrupted = exc
                break
    for p in processes:
        if p.poll() is None:        # SIGKILLed above: reaped in a moment
            try:
                p.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                pass
        p.close_log()
    if interrupted is not None:
        raise interrupted
    return {p.name: p.popen.returncode for p in processes}


def node_command(module, params=None, ros_args=(), python=None):
    """argv that runs node ``module`` (``kinetosis_ros.nodes.<name>``) with ROS parameters.

    ``ros_args`` (e.g. ``--params-file FILE``) come first and ``params`` (a dict, given as
    ``-p name:=value`` with lists and bools in YAML form) after them, so that the values the
    caller sets win over a parameter file.
    """
    argv = [python or sys.executable, "-m", module, "--ros-args", *ros_args]
    for name, value in (params or {}).items():
        argv += ["-p", f"{name}:={_yaml_value(value)}"]
    return argv


def _yaml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_yaml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    return repr(value)


# --------------------------------------------------------------------------------------------
# malloc in worker processes that trim eagerly (Dask)
# --------------------------------------------------------------------------------------------
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3      # glibc mallopt parameters (malloc.h)
_GLIBC_MMAP_THRESHOLD_DEFAULT = 128 * 1024
_ROOMY_MMAP_THRESHOLD = 16 * 2**20


def _glibc():
    import ctypes
    import platform

    if platform.libc_ver()[0] != "glibc":
        return None
    try:
        return ctypes.CDLL("libc.so.6")
    except OSError:
        return None


@contextmanager
def roomy_malloc():
    """Let malloc keep freed memory while the body runs, in a process started with
    ``MALLOC_TRIM_THRESHOLD_`` (Dask's nanny sets 64 KiB for every worker).

    That setting also freezes glibc's mmap threshold at 128 KiB, so every array above it (a
    5000-sample batch of IMU rows is 400 KB) is a fresh mapping whose pages fault in and are
    zeroed again: scoring a bag took 6x the page faults and +15 % CPU (measured).  The two
    thresholds are raised for the body and put back afterwards, with the freed memory
    returned to the OS, so the worker ends each task as its owner configured it.  Elsewhere
    (no such variable, not glibc) nothing changes."""
    limit = os.environ.get("MALLOC_TRIM_THRESHOLD_")
    libc = _glibc() if limit is not None else None
    if libc is None or not limit.isdigit():
        yield
        return
    libc.mallopt(_M_MMAP_THRESHOLD, _ROOMY_MMAP_THRESHOLD)
    libc.mallopt(_M_TRIM_THRESHOLD, 2 * _ROOMY_MMAP_THRESHOLD)
    try:
        yield
    finally:
        libc.mallopt(_M_MMAP_THRESHOLD, _GLIBC_MMAP_THRESHOLD_DEFAULT)
        libc.mallopt(_M_TRIM_THRESHOLD, int(limit))
        libc.malloc_trim(0)


# --------------------------------------------------------------------------------------------
# CPU affinity: a core kept for a real-time node
# --------------------------------------------------------------------------------------------
MAX_CPUS = 8192
"""Linux's largest CPU count (NR_CPUS); a list naming a higher CPU is refused, not expanded."""


def parse_cpu_list(text) -> frozenset[int]:
    """CPUs in taskset's / cpuset's list form (``"1"``, ``"0,2-3"``); empty or blank: none.

    Raises ValueError naming the part it cannot read (a range that runs backwards included)."""
    cpus = set()
    for part in str(text).replace(" ", "").split(","):
        if not part:
            continue
        first, sep, last = part.partition("-")
        if not (first.isdecimal() and first.isascii()
                and (not sep or last.isdecimal() and last.isascii())):
            raise ValueError(f"{part!r} is not a CPU number or a range such as 2-3")
        low, high = int(first), int(last) if sep else int(first)
        if high < low:
            raise ValueError(f"{part!r}: the range runs backwards")
        if high >= MAX_CPUS:
            raise ValueError(f"{part!r}: CPU numbers end at {MAX_CPUS - 1}")
        cpus.update(range(low, high + 1))
    return frozenset(cpus)


def pin_threads(cpus) -> frozenset[int]:
    """Run every thread of this process, and every thread it starts later, on ``cpus`` only.

    Why every thread: ``os.sched_setaffinity(0, ...)`` moves the calling thread alone, and a
    node's DDS threads exist by the time its parameters are read; later threads inherit the
    affinity of the thread that starts them.  Raises ValueError when ``cpus`` is empty or names
    a CPU this process may not use (a container's cpuset, a ``taskset`` it was started under);
    returns the set applied.  Linux only (``/proc/self/task``): elsewhere ValueError."""
    cpus = frozenset(int(c) for c in cpus)
    if not hasattr(os, "sched_setaffinity") or not os.path.isdir("/proc/self/task"):
        raise ValueError("CPU affinity needs Linux (sched_setaffinity, /proc/self/task)")
    allowed = os.sched_getaffinity(0)
    if not cpus or not cpus <= allowed:
        raise ValueError(f"CPUs {sorted(cpus)}: this process may run on CPUs {sorted(allowed)}")
    os.sched_setaffinity(0, cpus)   # first: threads started meanwhile inherit it
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), cpus)
        except ProcessLookupError:   # a thread that ended since the listing
            continue
    return cpus


# --------------------------------------------------------------------------------------------
# SCHED_FIFO: the thread that spins a real-time node
# --------------------------------------------------------------------------------------------
def set_thread_priority(priority):
    """Run the calling thread, alone, under SCHED_FIFO at ``priority``; the threads it starts
    afterwards run under the normal policy.

    A SCHED_FIFO thread runs the moment it is woken, before any normally scheduled thread
    (CFS), and is never preempted by one: an input that arrives while other processes share
    the CPU is taken at once, and its callback is not cut into by theirs.  Raises ValueError
    outside the policy's range (1-99 on Linux) or off Linux, PermissionError when the process
    may not (no CAP_SYS_NICE and an RLIMIT_RTPRIO below ``priority``)."""
    if not hasattr(os, "sched_setscheduler"):
        raise ValueError("needs Linux (sched_setscheduler)")
    low = os.sched_get_priority_min(os.SCHED_FIFO)
    high = os.sched_get_priority_max(os.SCHED_FIFO)
    if not low <= int(priority) <= high:
        raise ValueError(f"SCHED_FIFO priorities are {low}-{high}")
    # 0: this thread.  SCHED_RESET_ON_FORK: a thread or process it starts later (an executor's
    # timer thread, DDS's) begins under the normal policy instead of inheriting this one.
    os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                          os.sched_param(int(priority)))


def exit_skipping_finalisation(code, run_exit_handlers=True):
    """End this process with exit status ``code``, skipping the interpreter's finalisation.

    Finalisation clears every module and collects what they hold, which nobody observes: 0.03 s
    after one bag's ``kinetosis score``, 0.1 s after a fleet scored on a Dask cluster (the
    ``dask.distributed`` modules alone take 0.07 s), 1-1.5 s in a node process on a loaded
    2-core machine.  What ``sys.exit`` does that can be observed still happens:

    * with ``run_exit_handlers``: a non-daemon thread still running is waited for, and a
      profiler or tracer gets the end of the program (``python -m cProfile``, ``-m trace``
      report after it): both make the exit fall back to ``sys.exit``; the atexit handlers run
      (logging's flush, ``weakref.finalize``, multiprocessing's, coverage's), in the order
      ``sys.exit`` runs them;
    * without (a node process: its middleware, whose own handler would run, is shut down by
      then), logging is flushed;
    * the standard streams are flushed last; a reader that went away is not an error.
    """
    import atexit
    import logging
    import threading

    code = int(code or 0)
    if run_exit_handlers:
        watched = sys.getprofile() is not None or sys.gettrace() is not None
        if watched or any(t.is_alive() and not t.daemon for t in threading.enumerate()
                          if t is not threading.main_thread()):
            sys.exit(code)
        atexit._run_exitfuncs()   # what Py_FinalizeEx runs before it tears the modules down
    else:
        logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):   # a closed pipe (`| head`) or a closed stream
            pass
    os._exit(code)
