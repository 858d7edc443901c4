"""ROS parameters of the kinetosis_ros nodes: declared with descriptors, applied or refused.

Every parameter is declared by :func:`declare` with a description and, for numbers, a range.
A parameter that can take effect while the node runs is declared with ``apply``: a function of
the new value that puts it into effect (raising :class:`~kinetosis_ros.errors.InputError`
refuses it, with the message as the reason).  Every other parameter is declared read-only, so
``ros2 param set`` on it is refused by rclpy ("parameter ... cannot be set because it is
read-only") instead of being accepted and silently ignored.  Parameter files and ``-p`` on the
command line set read-only parameters as usual: they apply at declaration.
"""
from __future__ import annotations

from kinetosis_ros.errors import InputError


def declare(node, name, default, description, *, low=None, high=None, step=None, apply=None):
    """Declare a ROS parameter with a descriptor; returns its value (after --params-file / -p).

    Parameters
    ----------
    node : rclpy.node.Node
    name, default, description
        Parameter name, default value (its type is the parameter's type), description.
    low, high, step : number, optional
        Range of a numeric parameter (rclpy refuses values outside it).
    apply : callable(value), optional
        Puts a new value into effect while the node runs (raise InputError to refuse it);
        without it the parameter is read-only.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    descriptor = ParameterDescriptor(description=description, read_only=apply is None)
    if low is not None and high is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                     step=int(step or 0))]
        elif isinstance(default, float):
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(low), to_value=float(high), step=float(step or 0.0))]
    value = node.declare_parameter(name, default, descriptor).value
    if apply is not None:
        # Registered after the declaration: the declaration's own value is the caller's to use.
        _live_parameters(node)[name] = apply
    return value


def declare_qos(node, name, default, depth, description):
    """A read-only QoS parameter (``reliable`` or ``sensor_data``): its QoSProfile of ``depth``;
    InputError naming it for any other value, so that a bad one stops the node at start."""
    from kinetosis_ros.nodes.qos import qos_named

    return qos_named(declare(node, name, default, description), depth, name)


def declare_spinning(node):
    """The ``executor``, ``busy_poll``, ``thread_priority`` and ``cpu_affinity`` parameters of
    a node that runs at a high rate (the estimator, the view): sets ``node.executor_kind``,
    ``node.busy_poll`` and ``node.thread_priority`` (for ``lifecycle.run_node``), puts every
    thread of the process on the CPUs asked for, and returns them (None: as started).

    ``cpu_affinity`` in taskset's list form keeps a core for the node -- the real-time layout,
    with the other processes kept off that core (``taskset``, cpusets): the estimator's 1 kHz
    tail, bench/ case ``estimator_dds_isolated``; with ``busy_poll`` the thread never sleeps, so a
    message never finds the CPU halted and its caches cold (case ``estimator_dds_realtime``).
    ``thread_priority`` puts the spinning thread under SCHED_FIFO: on CPUs shared with other
    processes, it runs as soon as input wakes it and is not preempted by them (case
    ``estimator_dds_priority``).  Bad values are refused (InputError: exit 2).
    """
    from kinetosis_ros.nodes.lifecycle import EXECUTORS
    from kinetosis_ros.processes import parse_cpu_list, pin_threads

    node.executor_kind = declare(
        node, "executor", "auto", "executor that spins the node: 'events' (rclpy's C++ events "
        "executor, least CPU per message), 'single_threaded', or 'auto' = events unless "
        "use_sim_time (its timers do not follow /clock)")
    if node.executor_kind not in EXECUTORS:
        raise InputError(f"executor {node.executor_kind!r}: choose from {EXECUTORS}")
    node.busy_poll = declare(
        node, "busy_poll", False, "never block waiting for input: the executor is polled, so "
        "the node's thread keeps its CPU and its caches (with cpu_affinity: the real-time "
        "layout; one CPU at 100 %); needs executor single_threaded or auto")
    if node.busy_poll and node.executor_kind == "events":
        # rclpy's events executor waits inside spin_once(0) (~90 us a call at ~40 % CPU,
        # measured 2026-12-17): it cannot poll, and would be busy_poll in name only.
        raise InputError("busy_poll needs executor 'single_threaded' or 'auto': the events "
                         "executor waits inside a zero-timeout spin")
    node.thread_priority = declare(
        node, "thread_priority", 0, "SCHED_FIFO priority (1-99) of the thread that spins the "
        "node, as ros2_control's thread_priority: input is taken the moment it arrives, before "
        "normally scheduled processes; 0 = the normal scheduler; needs CAP_SYS_NICE or an "
        "rtprio limit (ulimit -r)", low=0, high=99)
    if node.thread_priority and node.busy_poll:
        raise InputError("thread_priority with busy_poll: a real-time thread that never sleeps "
                         "starves the node's own DDS threads on its CPU")
    cpu_list = declare(node, "cpu_affinity", "", "CPUs every thread of the node runs on, in "
                       "taskset's list form ('1', '2-3'): a core kept for the node, the other "
                       "processes kept off it (taskset, cpusets); '' = as started")
    try:
        cpus = parse_cpu_list(cpu_list)
        if not cpus:
            if node.busy_poll:
                node.get_logger().warning("busy_poll without cpu_affinity: the node keeps a "
                                          "CPU busy that the other processes share")
            return None
        cpus = pin_threads(cpus)
    except ValueError as exc:
        raise InputError(f"cpu_affinity {cpu_list!r}: {exc}") from None
    node.get_logger().info(f"every thread on CPU(s) {','.join(map(str, sorted(cpus)))}")
    return cpus


def apply_thread_priority(node):
    """The node's ``thread_priority`` (:func:`declare_spinning`) on the calling thread, the one
    about to spin it (threads it starts later begin under the normal policy).  InputError
    (exit 2) when the system refuses it."""
    from kinetosis_ros.processes import set_thread_priority

    priority = getattr(node, "thread_priority", 0)
    if not priority:
        return
    try:
        set_thread_priority(priority)
    except ValueError as exc:
        raise InputError(f"thread_priority {priority}: {exc}") from None
    except PermissionError:
        raise InputError(f"thread_priority {priority}: not permitted; needs CAP_SYS_NICE or an "
                         f"rtprio limit of at least {priority} (ulimit -r; "
                         "/etc/security/limits.conf)") from None
    node.get_logger().info(f"spinning at SCHED_FIFO priority {priority}")


def setter(obj, attribute, check=None):
    """An ``apply`` that stores the new value in ``obj.<attribute>``, after ``check(value)``
    (which raises InputError to refuse it)."""
    def apply(value):
        if check is not None:
            check(value)
        setattr(obj, attribute, value)
    return apply


def _live_parameters(node):
    """The node's {name: apply} table, with the one on-set callback that runs it."""
    live = getattr(node, "_kinetosis_live_parameters", None)
    if live is None:
        live = {}
        node._kinetosis_live_parameters = live
        node.add_on_set_parameters_callback(lambda params: _apply(node, live, params))
    return live


def _apply(node, live, params):
    """rclpy has checked ranges and read-only flags already; apply what is live.

    All or nothing: when one value is refused, the ones of the same call applied before it are
    put back to their current values (rclpy stores none of them)."""
    from rcl_interfaces.msg import SetParametersResult

    applied = []
    for param in params:
        apply = live.get(param.name)
        if apply is None:
            continue
        try:
            apply(param.value)
        except InputError as exc:
            for name in reversed(applied):
                live[name](node.get_parameter(name).value)
            return SetParametersResult(successful=False, reason=f"{param.name}: {exc}")
        applied.append(param.name)
    return SetParametersResult(successful=True)


def parse_topic_entries(entries, name, form, split):
    """A string-array parameter of ``topic<sep>value`` entries -> ``{topic: value}``.

    ``split(entry)`` returns ``(topic, value)``, or None when the entry is malformed: then
    InputError ``"<name> entry '<entry>': expected '<form>'"``.  Empty entries are skipped (a
    ROS string array cannot be empty, so the default of such a parameter is ``[""]``).
    """
    out = {}
    for entry in entries:
        if not entry:
            continue
        parsed = split(entry)
        if parsed is None:
            raise InputError(f"{name} entry {entry!r}: expected '{form}'")
        topic, value = parsed
        out[topic] = value
    return out


def parse_topic_counts(entries, name):
    """``['topic:count', ...]`` -> ``{topic: count}`` (:func:`parse_topic_entries`)."""
    def split(entry):
        topic, sep, count = entry.rpartition(":")
        # isdecimal, not isdigit: "²" is a digit that int() refuses (a traceback, not an error)
        return (topic, int(count)) if sep and count.isdecimal() and count.isascii() else None
    return parse_topic_entries(entries, name, "topic:count", split)


def parse_topic_types(entries, name):
    """``['/topic=pkg/msg/Type', ...]`` -> ``{topic: type}`` (:func:`parse_topic_entries`)."""
    def split(entry):
        topic, sep, msgtype = entry.partition("=")
        ok = sep and topic.startswith("/") and msgtype.count("/") == 2
        return (topic, msgtype) if ok else None
    return parse_topic_entries(entries, name, "/topic=pkg/msg/Type", split)
