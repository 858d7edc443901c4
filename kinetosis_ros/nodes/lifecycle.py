"""The one lifecycle of every kinetosis_ros node: init, spin, stop, drain, shut down.

Every node's ``main()`` is ``run_node(NodeClass, args, stop=..., drain=...)``:

1. SIGINT/SIGTERM become a stop request
   (:class:`~kinetosis_ros.nodes.signals.StopSignals`, installed before ``rclpy.init``, which
   runs without rclpy's own handlers): rclpy's handler shut the context down under the
   callbacks' feet ("Failed to publish: publisher's context is invalid", "Failed to wait for
   all acknowledgements", issue 14); a signal during start-up (imports, numba compiling,
   building the node) ends the process at once with 0;
2. the node is built (bad parameters, :class:`~kinetosis_ros.errors.InputError` or rclpy's
   parameter errors: exit code 2, the message on stderr, no traceback);
3. it is spun by :func:`make_executor`'s choice for its ``executor_kind`` attribute (its
   ``executor`` parameter; default single-threaded) until a signal, the context shutting
   down, or ``stop(node)`` -- the node's own end (plant_sim: the simulated duration reached;
   bag_player: the bag played);
4. ``drain(node, lifecycle)`` runs with the context still up (the estimator publishes its
   last batch, the recorder spins until its queues are quiet, plant_sim and bag_player wait
   for their reliable subscribers' acknowledgements); a second signal cuts it short
   (``lifecycle.interrupted``);
5. ``node.close()`` if it has one, ``destroy_node``, ``rclpy.try_shutdown``, the DDS
   participant released at once (peers see the node leave); the exit code is
   ``node.exit_code`` (default 0).  A node process then ends through
   :func:`exit_node_process`, without the interpreter's finalisation (1-1.5 s on a loaded
   2-core machine), so that every node stops within 2 s of SIGINT/SIGTERM.
"""
from __future__ import annotations

import sys
import time

from kinetosis_ros.errors import InputError


EXECUTORS = ("auto", "events", "single_threaded")
"""Values of a node's ``executor`` parameter (see :func:`make_executor`)."""


def make_executor(node, kind="single_threaded"):
    """The executor that spins ``node``: returns ``(executor, name)``.

    ``events``: rclpy's C++ events executor (``rclpy.experimental``): per message it costs a
    fraction of the Python ``SingleThreadedExecutor``'s wait-set machinery (the estimator at
    1 kHz: ~0.25 instead of ~0.48 ms of CPU per message, bench/), but its timers do not follow
    ``/clock`` (the same limitation as rclcpp's, ros2/rclcpp#2457).  ``auto`` therefore takes it
    only when ``use_sim_time`` is false, and ``single_threaded`` otherwise (lock-step, replay).
    Without the events executor in the installed rclpy, ``single_threaded`` is used.
    """
    from rclpy.executors import SingleThreadedExecutor

    if kind not in EXECUTORS:
        raise ValueError(f"executor {kind!r}: choose from {EXECUTORS}")
    if kind == "auto":   # the events executor can neither follow /clock nor poll
        sim_time = node.get_parameter("use_sim_time").value
        kind = "single_threaded" if sim_time or getattr(node, "busy_poll", False) else "events"
    if kind == "events":
        try:
            from rclpy.experimental.events_executor import EventsExecutor
        except ImportError:
            node.get_logger().warning("rclpy has no events executor: single_threaded is used")
        else:
            return EventsExecutor(context=node.context), "events"
    return SingleThreadedExecutor(context=node.context), "single_threaded"


class Lifecycle:
    """What a drain hook gets: the node's executor and the signal state."""

    SPIN_TIMEOUT_S = 0.1
    """Longest wait of one spin: how quickly a signal or the stop predicate is noticed (the
    events executor's ``spin()`` does not return on shutdown in Jazzy's rclpy, so every
    executor is spun in short waits)."""

    def __init__(self, node, executor, flag=None):
        self.node = node
        self.executor = executor
        self.flag = flag        # StopSignals
        self.busy_poll = bool(getattr(node, "busy_poll", False))   # its busy_poll parameter

    @property
    def stopped_at(self):
        """time.monotonic() of the first SIGINT/SIGTERM (None without one)."""
        return self.flag.stopped_at if self.flag is not None else None

    @property
    def interrupted(self):
        """True after a second SIGINT/SIGTERM (or when the context is gone): stop draining."""
        import rclpy

        return (self.flag is not None and self.flag.count >= 2) or \
            not rclpy.ok(context=self.node.context)

    @property
    def signalled(self):
        return self.flag is not None and self.flag.stopped

    def spin_once(self, timeout_s=SPIN_TIMEOUT_S):
        """Wait for work at most ``timeout_s`` and do it; polling without a wait, if busy."""
        if not self.busy_poll:
            self.executor.spin_once(timeout_sec=timeout_s)
            return
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.0)

    def spin_until(self, stop, timeout_s=SPIN_TIMEOUT_S):
        """Spin (waits of at most ``timeout_s``) until ``stop()``, a signal, or the context
        shutting down."""
        import rclpy

        while not self.signalled and rclpy.ok(context=self.node.context) and not stop():
            self.spin_once(timeout_s)

    def spin_until_quiet(self, count, quiet_s=0.5, max_s=5.0):
        """Drain: spin until ``count()`` has not changed for ``quiet_s`` (what DDS already
        delivered to our readers is handled), at most ``max_s``, or until interrupted."""
        last, quiet_since = None, time.monotonic()
        end = time.monotonic() + max_s
        while (time.monotonic() - quiet_since < quiet_s and time.monotonic() < end
               and not self.interrupted):
            self.spin_once(0.05)
            now = count()
            if now != last:
                last, quiet_since = now, time.monotonic()


def run_node(node_class, args=None, *, stop=None, drain=None):
    """``main()`` body of every node (see the module docstring); returns the exit code.

    Parameters
    ----------
    node_class : callable
        Builds the node (no arguments).
    args : list of str, optional
        Command line (default ``sys.argv``), ``--ros-args`` included.
    stop : callable(node) -> bool, optional
        The node's own end: spinning stops when it returns true.
    drain : callable(node, Lifecycle), optional
        Runs after spinning stopped, before shutdown, with the context still up.
    """
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from kinetosis_ros.nodes.parameters import apply_thread_priority
    from kinetosis_ros.nodes.signals import StopRequest, StopSignals

    flag = StopSignals.install()
    node = None
    code = 0
    try:
        if flag.stopped:            # a signal came during the imports
            return 0
        flag.starting = True        # a signal from here to the first spin ends start-up
        rclpy.init(args=args if args is not None else sys.argv,
                   signal_handler_options=SignalHandlerOptions.NO)
        node = node_class()
        executor, name = make_executor(node, getattr(node, "executor_kind", None)
                                       or "single_threaded")
        if getattr(node, "executor_kind", None) is not None:
            node.get_logger().info(f"spinning with the {name} executor")
        executor.add_node(node)
        lifecycle = Lifecycle(node, executor, flag)
        apply_thread_priority(node)   # the thread that spins it, alone
        flag.starting = False
        try:
            lifecycle.spin_until(lambda: stop is not None and stop(node))
            if drain is not None:
                drain(node, lifecycle)
        finally:
            executor.remove_node(node)
            executor.shutdown()
        code = int(getattr(node, "exit_code", 0) or 0)
    except (StopRequest, KeyboardInterrupt, ExternalShutdownException):
        flag.starting = False
    except (InputError, ParameterException) as exc:
        flag.starting = False       # first: no retried stop request inside the message
        print(f"{node_class.__name__}: error: {exc}", file=sys.stderr)
        code = 2
    except Exception as exc:
        if not flag.ends_start_up(exc):  # a signal during start-up, wrapped or swallowed
            raise
        flag.note_interrupted_start_up(exc, node_class.__name__)
    finally:
        flag.starting = False
        try:
            if node is not None:
                close = getattr(node, "close", None)
                if close is not None:
                    close()
                node.destroy_node()
        finally:
            node = None
            rclpy.try_shutdown()
            _release_context()
            flag.restore()
    return code


def wait_for_acks(publishers, timeout_s):
    """Wait until every reliable subscriber acknowledged what ``publishers`` sent, at most
    ``timeout_s`` for all of them together (a subscriber that is itself stopping never
    acknowledges: the waits must not add up per publisher).  True when all acknowledged."""
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout_s
    done = True
    for pub in publishers:
        if pub is None:
            continue
        left = max(0.0, deadline - time.monotonic())
        done = pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and done
    return done


def _release_context():
    """Destroy the default context now (its DDS participant leaves the graph at once, peers
    see it go) instead of at interpreter exit."""
    import gc

    from rclpy.utilities import get_default_context

    gc.collect()        # the node's handles: the context is destroyed when they are gone
    get_default_context().destroy()


def exit_node_process(code):
    """End a node process with ``code`` once :func:`run_node` has returned.

    Everything is closed by then (bag, DDS participant); what is left is the interpreter's
    finalisation of numpy, scipy, numba and the middleware's libraries, which on a loaded
    2-core machine takes 1-1.5 s and would make a clean SIGINT/SIGTERM stop miss its 2 s
    (issue 14).  Logging and the standard streams are flushed first.
    """
    from kinetosis_ros.processes import exit_skipping_finalisation

    exit_skipping_finalisation(code, run_exit_handlers=False)
