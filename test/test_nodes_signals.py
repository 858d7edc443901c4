"""Start-up signals without DDS: a Ctrl-C that lands inside code which wraps it still ends the
node process with exit 0 and no traceback (CI saw SIGINT inside rclpy's C-extension import,
reported as "ImportError: initialization failed" caused by the stop request)."""
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from ros_fixtures import ros_domain, ros_env  # noqa: F401

from kinetosis_ros.nodes.signals import StopRequest, is_stop_request

pytestmark = pytest.mark.faults


def _wrapped(outer, inner, how):
    try:
        try:
            raise inner
        except BaseException as exc:
            if how == "cause":
                raise outer from exc
            raise outer                      # implicit: __context__
    except BaseException as exc:
        return exc


@pytest.mark.parametrize("how", ["cause", "context"])
def test_a_stop_request_is_seen_through_the_exception_that_wraps_it(how):
    exc = _wrapped(ImportError("initialization failed"), StopRequest("SIGINT"), how)
    assert is_stop_request(exc)
    twice = _wrapped(RuntimeError("outer"), exc, how)
    assert is_stop_request(twice)


def test_other_errors_are_not_stop_requests():
    assert is_stop_request(StopRequest("SIGTERM"))
    assert not is_stop_request(ImportError("no module"))
    assert not is_stop_request(_wrapped(ImportError("x"), ValueError("y"), "cause"))
    assert not is_stop_request(None)
    loop = ValueError("a")
    loop.__context__ = ImportError("b")
    loop.__context__.__context__ = loop      # a cycle ends the walk
    assert not is_stop_request(loop)


def _run_guarded(body):
    """``body`` under ``startup_guard('__main__')`` in a fresh interpreter."""
    code = textwrap.dedent("""
        import signal
        from kinetosis_ros.nodes.signals import StopRequest, startup_guard
        with startup_guard("__main__"):
        """) + textwrap.indent(textwrap.dedent(body), "    ") + "\nprint('after the guard')\n"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)


def test_sigint_inside_an_extension_that_wraps_it_exits_0_without_traceback():
    # What pybind11 does when the module's initialisation raises: ImportError from the error.
    proc = _run_guarded("""
        try:
            signal.raise_signal(signal.SIGINT)
        except BaseException as exc:
            raise ImportError("initialization failed") from exc
        """)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "after the guard" not in proc.stdout


def test_an_import_error_of_its_own_still_fails_loudly():
    proc = _run_guarded("""
        import kinetosis_ros_no_such_module
        """)
    assert proc.returncode == 1
    assert "ModuleNotFoundError" in proc.stderr


def test_a_stop_request_swallowed_by_a_ctypes_callback_is_raised_again():
    # numba compiles through llvmlite's ctypes callbacks: a StopRequest raised inside one is
    # reported as "Exception ignored" and start-up carries on (CI: a SIGINT 4 s into a fresh
    # estimator's start hung).  The stop request comes again until start-up's caller has it,
    # at once where the C call returns: a timed retry alone was swallowed too, every time the
    # main thread took the GIL back inside the callback (this took 1-20 s, failing at 20 s).
    t_start = time.monotonic()
    proc = _run_guarded("""
        import ctypes, time
        calls = []
        def callback():
            calls.append(1)
            if len(calls) == 1:
                signal.raise_signal(signal.SIGINT)   # the handler runs here, in the callback
        c_callback = ctypes.CFUNCTYPE(None)(callback)
        t_end = time.monotonic() + 20.0
        while time.monotonic() < t_end:   # "compiling": mostly Python, now and then a callback
            c_callback()
            x = 0
            for i in range(50000):
                x += i
        """)
    took_s = time.monotonic() - t_start
    assert proc.returncode == 0, proc.stderr
    assert "after the guard" not in proc.stdout, "start-up ran to its end after the Ctrl-C"
    assert "Exception ignored" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert took_s < 8.0, f"took {took_s:.1f} s: the request was swallowed again and again"


def test_a_second_ctrl_c_during_the_cleanup_after_a_stop_request_is_only_counted():
    from kinetosis_ros.nodes.signals import StopSignals
    hook = sys.unraisablehook
    flag = StopSignals.install()
    try:
        with pytest.raises(StopRequest):
            signal.raise_signal(signal.SIGINT)
        signal.raise_signal(signal.SIGINT)          # while the first one unwinds: no raise
        assert flag.stopped and flag.urgent and flag.count == 2
    finally:
        flag.restore()
        sys.unraisablehook = hook   # restore keeps the one-line hook after a stop request
    assert not flag.starting


_HALF_BUILT = """
    class Handle:                           # llvmlite's ObjectRef, in miniature
        def __init__(self):
            signal.raise_signal(signal.SIGINT)   # the stop request, mid-construction
            self._as_parameter_ = 1
        def __del__(self):
            del self._as_parameter_              # fails on the half-built one
    try:
        Handle()
    except BaseException:                   # what the compiler around it did: carried on
        pass
    import gc, time
    gc.collect()
    time.sleep(10)                          # the request comes again and ends start-up
    """


def test_an_object_left_half_built_by_a_stop_request_fails_in_one_line():
    # CI: Ctrl-C 1.5 s into a fresh estimator's start landed in llvmlite's ObjectRef.__init__;
    # collecting the half-built object printed "Exception ignored in: ObjectRef.__del__" and
    # its traceback ("'PassBuilder' object has no attribute '_as_parameter_'").
    line = _the_line_of_a_clean_stop(_HALF_BUILT, "AttributeError")
    assert "Handle.__del__" in line and "stopped during start-up (SIGINT)" in line, line


def _the_line_of_a_clean_stop(body, marker):
    """``body`` guarded: it ends with exit 0, before the guard's end, without a traceback;
    returns the one line of stderr that holds ``marker``."""
    proc = _run_guarded(body)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr, proc.stderr
    assert "after the guard" not in proc.stdout
    lines = [line for line in proc.stderr.splitlines() if marker in line]
    assert len(lines) == 1, proc.stderr
    return lines[0]


def test_an_unraisable_error_without_a_stop_request_keeps_its_traceback():
    proc = _run_guarded(_HALF_BUILT.replace("signal.raise_signal(signal.SIGINT)", "raise "
                                            "ValueError('a bug of its own')").replace(
                                                "time.sleep(10)", "pass"))
    assert proc.returncode == 0, proc.stderr
    assert "after the guard" in proc.stdout
    assert "Exception ignored" in proc.stderr and "Traceback" in proc.stderr, proc.stderr


def test_a_stop_request_swallowed_by_a_ctypes_callback_comes_back_where_the_c_call_returns():
    proc = _run_guarded("""
        import ctypes
        def callback():
            signal.raise_signal(signal.SIGINT)   # the handler's StopRequest dies in the callback
        ctypes.CFUNCTYPE(None)(callback)()
        print("ran on after the C call")
        """)
    assert proc.returncode == 0, proc.stderr
    assert "ran on" not in proc.stdout, "the request did not come back at the C call's return"
    assert "Exception ignored" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


_SWALLOWED_THEN_BROKEN = """
    try:
        signal.raise_signal(signal.SIGINT)
    except BaseException:       # code that catches everything, the stop request included
        pass
    # What numba did next in CI: the interrupted compilation left a library half-built, and
    # saving the outer function to the cache failed with an error of its own.
    raise RuntimeError("no compiled object yet for <Library '_kernel_constants'>")
    """


def test_an_error_after_a_swallowed_stop_request_ends_start_up_with_exit_0():
    # Honest about what happened: the signal, and the error the interruption led to.
    note = _the_line_of_a_clean_stop(_SWALLOWED_THEN_BROKEN, "stopped during start-up")
    assert "SIGINT" in note and "RuntimeError" in note, note


def test_no_retried_stop_request_lands_in_the_handling_of_the_one_that_ended_start_up():
    # The guard's own handling (its note, the flush) once ran while start-up was still on: a
    # timed retry (every 0.2 s) landing there escaped as a traceback.  Made slow here (0.5 s
    # in the note), a retry would land in it every time.
    proc = _run_guarded(textwrap.dedent("""
        import time
        import kinetosis_ros.nodes.signals as signals
        named = signals.module_name_of_process
        signals.module_name_of_process = lambda: (time.sleep(0.5), named())[1]
        """) + textwrap.dedent(_SWALLOWED_THEN_BROKEN))
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    assert "stopped during start-up (SIGINT)" in proc.stderr, proc.stderr


def test_the_same_error_without_a_stop_request_still_fails_loudly():
    proc = _run_guarded("""
        raise RuntimeError("no compiled object yet for <Library '_kernel_constants'>")
        """)
    assert proc.returncode == 1
    assert "Traceback" in proc.stderr and "RuntimeError" in proc.stderr
    assert "stopped during start-up" not in proc.stderr


def _run_node_in_subprocess(env, node_body):
    """``run_node`` with a node class whose construction runs ``node_body``."""
    code = textwrap.dedent("""
        import signal, sys
        from kinetosis_ros.nodes.lifecycle import run_node
        class StartingNode:
            def __init__(self):
        """) + textwrap.indent(textwrap.dedent(node_body), "        ") + textwrap.dedent("""
        code = run_node(StartingNode, ["x"])
        print("run_node returned", code)
        sys.exit(code)
        """)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, env=env)


@pytest.mark.serial
def test_run_node_ends_start_up_with_exit_0_on_an_error_after_a_swallowed_stop_request(ros_env):
    # The CI failure (SIGINT 4 s into a fresh estimator's start): the request was swallowed in
    # numba's compiler, whose next step failed; the node printed that traceback and exited 1.
    proc = _run_node_in_subprocess(ros_env, _SWALLOWED_THEN_BROKEN)
    assert proc.returncode == 0, proc.stderr
    assert "run_node returned 0" in proc.stdout
    assert "Traceback" not in proc.stderr, proc.stderr
    assert "StartingNode: stopped during start-up (SIGINT)" in proc.stderr, proc.stderr
    assert "RuntimeError" in proc.stderr

    alone = _run_node_in_subprocess(ros_env, """
        raise RuntimeError("a bug of the node's own")
        """)
    assert alone.returncode == 1
    assert "Traceback" in alone.stderr and "a bug of the node's own" in alone.stderr
    assert "stopped during start-up" not in alone.stderr
