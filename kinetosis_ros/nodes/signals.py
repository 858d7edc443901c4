"""SIGINT and SIGTERM for node processes: a stop request, never a half-dead context.

Kept free of heavy imports (only the standard library), so that a node process installs it
before numpy, scipy and rclpy load: on a loaded machine the estimator's imports alone take
seconds, and a Ctrl-C among them must end the process cleanly too (issue 14).
"""
from __future__ import annotations

import _thread
import contextlib
import os
import signal
import sys
import threading
import time

from kinetosis_ros.errors import raised_because_of   # no imports of its own


class StopRequest(BaseException):
    """Raised by :class:`StopSignals` when SIGINT/SIGTERM arrive while a node is starting.

    A ``BaseException`` like ``KeyboardInterrupt``, so that start-up code does not swallow it.
    Code it passes through may still wrap it: when the signal lands inside a C extension's
    initialisation (rclpy's ``_rclpy_pybind11``), Python reports "ImportError: initialization
    failed" with the stop request as its cause.  :func:`is_stop_request` sees through that.
    """


def is_stop_request(exc):
    """True when ``exc`` is a :class:`StopRequest`, or was raised because of one (its
    ``__cause__`` / ``__context__`` chain holds one)."""
    return raised_because_of(exc, StopRequest) is not None


class StopSignals:
    """SIGINT and SIGTERM as a stop request, instead of rclpy's shutdown of the context.

    rclpy's own handler shuts the context down at the signal, under the callbacks' feet: a
    callback that publishes at that moment fails ("publisher's context is invalid"), and so
    does a drain after the spin (acknowledgement waits, last outputs).  Here a signal only
    sets :attr:`stopped`; the node's loop sees it, drains while the context is still valid,
    and ``run_node`` shuts down afterwards.  While the process is still starting
    (:attr:`starting`: imports, numba compiling its kernels, building the node), the signal
    raises :class:`StopRequest` so that start-up ends at once; when C code swallowed it, again
    where that C call returns, and every :attr:`RETRY_S` until start-up's caller caught it.
    A second signal means "stop now": drains look at :attr:`urgent`.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)
    RETRY_S = 0.2
    """While still starting after a stop request, raise it again this often: C code that calls
    back into Python (numba compiling through llvmlite's ctypes callbacks) reports an exception
    raised there as "ignored" and carries on, so one raise may never reach start-up's caller."""
    current = None
    """The process's instance (one per process: signal handlers are process-wide)."""

    def __init__(self):
        self.stopped = False
        self.signum = None
        self.count = 0
        self.starting = True
        self.stopped_at = None          # time.monotonic() of the first signal
        self._raised = False            # the first real signal raised StopRequest
        self._retry_pending = False     # the next handler call is our own retry, not a signal
        self._previous = {sig: signal.signal(sig, self._handler) for sig in self.SIGNALS}
        self._previous_unraisablehook = sys.unraisablehook
        sys.unraisablehook = self._unraisable
        StopSignals.current = self

    @classmethod
    def install(cls):
        """The process's instance, created (handlers installed) on first use."""
        return cls.current if cls.current is not None else cls()

    def _handler(self, signum, frame):
        retry, self._retry_pending = self._retry_pending, False
        if not retry:
            self.count += 1
        if not self.stopped:
            self.stopped, self.signum, self.stopped_at = True, signum, time.monotonic()
        if not self.starting:
            return
        if retry or not self._raised:   # a second Ctrl-C must not break the cleanup after it
            if not self._raised:
                self._raised = True
                threading.Thread(target=self._retry_while_starting, args=(signum,),
                                 name="stop-request-retry", daemon=True).start()
            raise StopRequest(signal.Signals(signum).name)

    def _retry_while_starting(self, signum):
        """Until start-up's caller caught the request (it clears :attr:`starting`)."""
        while True:
            time.sleep(self.RETRY_S)
            if not self.starting:
                return
            self._retry_pending = True
            _thread.interrupt_main(signum)   # runs :meth:`_handler` in the main thread

    def _raise_again_on_return(self, caller):
        """The request was just swallowed: C code that called back into Python (a ctypes
        callback) reported it as "ignored".  Raise it again at the next bytecode of
        ``caller``, the Python frame whose C call that was, once the call returns: not in a
        callback, which would swallow it again.  The timed retry alone rarely gets there: its
        thread takes the GIL when the main thread releases it for a C call, and the main
        thread takes it back inside a callback.

        A local trace function on ``caller`` alone does it (no other frame is traced); a
        global tracer already set (a debugger, coverage) stays, as it must for tracing."""
        def in_caller(frame, event, arg):
            caller.f_trace = None
            if sys.gettrace() is _trace_no_frame:
                sys.settrace(None)
            if self.starting:
                raise StopRequest(self._signame())   # as if raised at this bytecode
        caller.f_trace_opcodes = True
        caller.f_trace = in_caller
        if sys.gettrace() is None:
            sys.settrace(_trace_no_frame)           # turns tracing on for this thread

    def _unraisable(self, unraisable):
        """Keep the "Exception ignored" report of a swallowed stop request off stderr, and
        shorten to one line what the objects that the request left half-built raise later.

        A stop request raised inside a constructor (llvmlite's ``ObjectRef.__init__``, while
        numba compiles) leaves an object whose ``__del__`` fails when it is collected
        ("'PassBuilder' object has no attribute '_as_parameter_'", seen in CI): an
        error of the interruption, not of the program, so no traceback for it."""
        if is_stop_request(unraisable.exc_value):
            if self.starting and sys._getframe(0).f_back is not None:
                # f_back: the Python frame whose C call swallowed it
                self._raise_again_on_return(sys._getframe(0).f_back)
            return
        if not self._raised:
            self._previous_unraisablehook(unraisable)
            return
        obj, exc = unraisable.object, unraisable.exc_value
        where = getattr(obj, "__qualname__", None) or type(obj).__name__
        print(f"{module_name_of_process()}: stopped during start-up ({self._signame()}); "
              f"ignored {type(exc).__name__} ({exc}) in {where}, left half-done by the stop",
              file=sys.stderr)

    def ends_start_up(self, exc):
        """True when ``exc``, escaping start-up, is the stop request's doing: it is one, it was
        raised because of one, or it came while starting after a stop request.  The last case
        is a request swallowed inside C code that calls back into Python (numba's compiler, via
        llvmlite's ctypes callbacks): the interrupted code is left half-done, and the error it
        raises next ("no compiled object yet for <Library ...>") has no link to the request.

        Start-up ends here, before anything else: the caller's handling of ``exc`` (its note,
        the flush, its imports) must not be where the timed retry raises the request again."""
        starting, self.starting = self.starting, False
        return is_stop_request(exc) or (self.stopped and starting)

    def note_interrupted_start_up(self, exc, who):
        """One line on stderr for an error that a stop request explains but is not one."""
        if is_stop_request(exc):
            return
        print(f"{who}: stopped during start-up ({self._signame()}); the interrupted start-up "
              f"then failed with {type(exc).__name__}: {exc}", file=sys.stderr)

    def _signame(self):
        return signal.Signals(self.signum).name if self.signum else "a stop request"

    @property
    def urgent(self):
        return self.count >= 2

    def __call__(self):
        """The stop predicate: True once SIGINT or SIGTERM arrived."""
        return self.stopped

    def restore(self):
        """The previous signal handlers back.  The unraisable hook stays when a stop request
        interrupted start-up code: what that code left half-built is collected later, up to
        the process's end (``run_node``'s ``gc.collect`` among them)."""
        self.starting = False
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        if sys.unraisablehook == self._unraisable and not self._raised:
            sys.unraisablehook = self._previous_unraisablehook
        if StopSignals.current is self:
            StopSignals.current = None


def _trace_no_frame(frame, event, arg):
    """A global trace function that traces no new frame (see ``_raise_again_on_return``)."""
    return None


@contextlib.contextmanager
def startup_guard(module_name):
    """Around a node module's imports: when it runs as the process's ``__main__``, SIGINT or
    SIGTERM during them exit with code 0 at once (no KeyboardInterrupt traceback, no
    "terminated" status); imported as a library, it does nothing.  Console scripts generated
    by pip or colcon import the module before any of this runs: ``python -m`` and the
    ``lib/kinetosis_ros`` wrappers (``ros2 run``) are guarded."""
    if module_name != "__main__":
        yield
        return
    flag = StopSignals.install()
    try:
        yield
    except BaseException as exc:
        if not flag.ends_start_up(exc):
            raise
        flag.note_interrupted_start_up(exc, module_name_of_process())
        # Nothing is open yet (no DDS participant, no file): skip the interpreter's slow
        # finalisation of half-imported numpy/scipy, as run_node's processes do.
        from kinetosis_ros.processes import exit_skipping_finalisation

        exit_skipping_finalisation(0, run_exit_handlers=False)


def module_name_of_process():
    """What the process runs, for its one-line messages: ``python -m pkg.mod`` or a script."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    name = spec.name if spec is not None else os.path.basename(sys.argv[0] or "python")
    return name.rsplit(".", 1)[-1]
