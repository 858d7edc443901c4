"""``kinetosis monitor``: live terminal dashboard of the running graph (rich).

Subscribes the ``kinetosis_estimator`` outputs (topic names from kinetosis_ros.contract,
documented in docs/ros.md):

* ``kinetosis/fmss/<model>`` (Vector3Stamped: x FMSS, y |dv|, z Hill drive), for IN1
  ``kinetosis/msi/in1`` (x MSI %; estimator ``models`` with ``in1``),
* ``kinetosis/conflict/<model>`` (Vector3Stamped: dv in base_link, m/s^2),
* ``/diagnostics`` (DiagnosticArray: input rate, gaps, bad samples, FMSS thresholds),

and shows FMSS (IN1: MSI %) per model, the conflict components, the input rate and every diagnostic status;
with a cabin (estimator parameter ``cabin_file``) also every seat's FMSS and the worst seat, from
the estimator's ``kinetosis_estimator: cabin`` status.
``--once`` prints one frame as soon as every model has reported (or at ``--duration``) and
exits: the headless mode for scripts and tests.
"""
from __future__ import annotations

import os
import sys
import time

from kinetosis_ros.errors import InputError

LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
LEVEL_STYLES = {0: "green", 1: "yellow", 2: "red", 3: "magenta"}
CABIN_STATUS = "kinetosis_estimator: cabin"
RATE_MIN_SPAN_S = 1.0
"""Wall-clock span of received messages before the monitor shows an output rate."""


def register(subparsers):
    p = subparsers.add_parser(
        "monitor", help="live terminal dashboard of FMSS, conflict, input rate and diagnostics",
        description="Watch a running kinetosis graph: FMSS per model, conflict components, input "
        "rate and diagnostics of kinetosis_estimator (ROS 2, current ROS_DOMAIN_ID).",
        epilog="example: kinetosis graph --duration 600 &  kinetosis monitor   "
        "(or: kinetosis monitor --once --timeout 20 for one frame in a script)")
    p.add_argument("--models", default="nonlinear,linear",
                   help="comma-separated models: nonlinear, linear, in1 (IN1's MSI %%, when "
                   "the estimator runs it) (default %(default)s)")
    p.add_argument("--namespace", default="", help="namespace of the graph (default: none)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="stop after S seconds (default: run until Ctrl-C)")
    p.add_argument("--once", action="store_true",
                   help="print one frame when every model has reported, then exit (headless; "
                   "exit 1 with the missing topics named if they do not all report in time)")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="with --once: give up after S seconds without every model reporting "
                   "(default %(default)s; --duration, when set, is the limit instead)")
    p.add_argument("--refresh", type=float, default=4.0, metavar="HZ",
                   help="redraws per second (default %(default)s)")
    p.add_argument("--width", type=int, default=120,
                   help="frame width for --once, columns (default %(default)s)")
    p.set_defaults(func=run)


class MonitorState:
    """Latest values seen on the topics (ROS-free, fed by the subscription callbacks)."""

    def __init__(self, models):
        self.models = list(models)
        self.fmss = {m: None for m in self.models}      # (stamp_s, fmss, norm, drive)
        self.conflict = {m: None for m in self.models}  # (stamp_s, (x, y, z))
        self.fmss_count = {m: 0 for m in self.models}
        self.diagnostics = {}                           # name -> dict
        self.first_wall = {m: None for m in self.models}
        self.last_wall = {m: None for m in self.models}

    def on_fmss(self, model, stamp_ns, xyz):
        now = time.monotonic()
        self.fmss[model] = (stamp_ns * 1e-9, *map(float, xyz))
        self.fmss_count[model] += 1
        self.first_wall[model] = self.first_wall[model] or now
        self.last_wall[model] = now

    def on_conflict(self, model, stamp_ns, xyz):
        self.conflict[model] = (stamp_ns * 1e-9, tuple(map(float, xyz)))

    def on_diagnostics(self, statuses):
        for status in statuses:
            self.diagnostics[status["name"]] = status

    def complete(self):
        return all(self.fmss[m] is not None and self.conflict[m] is not None for m in self.models)

    def output_rate_hz(self, model, min_span_s=RATE_MIN_SPAN_S):
        """Messages per wall-clock second, once they span ``min_span_s`` (None before).

        Two messages that arrive in one DDS burst say nothing about the rate: the first
        second of data would show thousands of Hz.
        """
        first, last, n = self.first_wall[model], self.last_wall[model], self.fmss_count[model]
        if n < 2 or first is None or last - first < min_span_s:
            return None
        return (n - 1) / (last - first)

    def missing_topics(self):
        """The output topics that have not reported yet (for an honest 'nothing came' message)."""
        from kinetosis_ros.contract import model_topic, score_topic

        return [topic for m in self.models
                for topic, seen in ((score_topic(m), self.fmss[m]),
                                    (model_topic("conflict", m), self.conflict[m]))
                if seen is None]

    def seats(self):
        """``(worst seat, {seat: {model: FMSS}})`` from the cabin status, or None without one."""
        status = self.diagnostics.get(CABIN_STATUS)
        if status is None or "worst_seat" not in status["values"]:
            return None
        table = {}
        for key, value in status["values"].items():
            parts = key.split(" ")
            if len(parts) == 3 and parts[0] == "fmss":
                table.setdefault(parts[1], {})[parts[2]] = float(value)
        return status["values"]["worst_seat"], table

    def input_rate_hz(self):
        for name, status in self.diagnostics.items():
            if name.endswith(": input") and "rate_hz" in status["values"]:
                return float(status["values"]["rate_hz"])
        return None


def _fmt(value, spec):
    return "-" if value is None else format(value, spec)


def render(state: MonitorState):
    """The dashboard as a rich renderable."""
    from rich.console import Group
    from rich.markup import escape
    from rich.table import Table

    models = Table(title="kinetosis estimator", title_justify="left", expand=True)
    for col in ("model", "FMSS (0-20)|MSI %", "|dv| m/s^2", "drive P*h", "dv_x", "dv_y", "dv_z",
                "stamp s", "msgs", "out Hz"):
        models.add_column(col, justify="left" if col == "model" else "right", no_wrap=True,
                          min_width=len(col))
    for m in state.models:
        f, c = state.fmss[m], state.conflict[m]
        xyz = c[1] if c else (None, None, None)
        models.add_row(m, _fmt(f and f[1], ".4f"), _fmt(f and f[2], ".4f"), _fmt(f and f[3], ".3f"),
                       *[_fmt(v, "+.4f") for v in xyz], _fmt(f and f[0], ".2f"),
                       str(state.fmss_count[m]), _fmt(state.output_rate_hz(m), ".1f"))
    parts = [models]
    seats = state.seats()
    if seats is not None:
        worst, table = seats
        cabin = Table(title=f"cabin: worst seat {escape(worst)}", title_justify="left",
                      expand=True)
        cabin.add_column("seat")
        for m in state.models:
            cabin.add_column(f"FMSS {m}", justify="right")
        for seat, values in table.items():
            mark = " *" if seat == worst else ""
            cabin.add_row(escape(seat + mark), *[_fmt(values.get(m), ".4f") for m in state.models])
        parts.append(cabin)
    diag = Table(title=f"diagnostics (input rate {_fmt(state.input_rate_hz(), '.2f')} Hz)",
                 title_justify="left", expand=True)
    for col in ("status", "level", "message", "values"):
        diag.add_column(col)
    for name, s in sorted(state.diagnostics.items()):
        keys = ("rate_hz", "gaps", "non_finite", "malformed", "out_of_order", "time_jumps",
                "processed", "callback_ms_p99", "fmss", "worst_seat", "worst_fmss")
        values = ", ".join(f"{k}={s['values'][k]}" for k in keys if k in s["values"])
        level = s["level"]
        diag.add_row(escape(name), f"[{LEVEL_STYLES.get(level, 'white')}]"
                     f"{LEVEL_NAMES.get(level, level)}[/]", escape(s["message"]), escape(values))
    return Group(*parts, diag)


def render_to_text(state: MonitorState, width=100):
    """One frame as plain text (no colour codes)."""
    from rich.console import Console

    console = Console(width=width, record=True, file=open("/dev/null", "w"), color_system=None)
    console.print(render(state))
    return console.export_text()


def make_node(state, context, namespace=""):
    """An rclpy node whose subscriptions feed ``state``."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.node import Node

    from kinetosis_ros.contract import (SCORED_MODEL_NAMES, TOPIC_DIAGNOSTICS, model_topic,
                                        score_topic)
    from kinetosis_ros.io.ros_messages import diagnostic_array_to_dicts, stamp_to_ns
    from kinetosis_ros.nodes.qos import reliable_qos

    node = Node("kinetosis_monitor", namespace=namespace or None, context=context)
    for m in state.models:
        if m not in SCORED_MODEL_NAMES:
            raise InputError(f"unknown model {m!r}; choose from {sorted(SCORED_MODEL_NAMES)}")
        node.create_subscription(
            Vector3Stamped, score_topic(m),
            lambda msg, m=m: state.on_fmss(m, stamp_to_ns(msg.header.stamp),
                                           (msg.vector.x, msg.vector.y, msg.vector.z)),
            reliable_qos(100))
        node.create_subscription(
            Vector3Stamped, model_topic("conflict", m),
            lambda msg, m=m: state.on_conflict(m, stamp_to_ns(msg.header.stamp),
                                               (msg.vector.x, msg.vector.y, msg.vector.z)),
            reliable_qos(100))
    node.create_subscription(DiagnosticArray, TOPIC_DIAGNOSTICS,
                             lambda msg: state.on_diagnostics(diagnostic_array_to_dicts(msg)),
                             reliable_qos(10))
    return node


def run(args):
    try:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
    except ImportError:
        raise InputError("kinetosis monitor needs ROS 2 (rclpy)") from None
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    state = MonitorState(models)
    context = Context()
    rclpy.init(context=context)
    node = None
    executor = SingleThreadedExecutor(context=context)
    try:
        node = make_node(state, context, args.namespace)
        executor.add_node(node)
        deadline = time.monotonic() + args.duration if args.duration > 0 else None

        def running():
            return context.ok() and (deadline is None or time.monotonic() < deadline)

        if args.once:
            if deadline is None:
                deadline = time.monotonic() + args.timeout
            while running() and not state.complete():
                executor.spin_once(timeout_sec=0.05)
            # Diagnostics are periodic: a short grace period to pick up the first array.
            grace = time.monotonic() + 1.5
            while running() and not state.diagnostics and time.monotonic() < grace:
                executor.spin_once(timeout_sec=0.05)
            sys.stdout.write(render_to_text(state, args.width))
            sys.stdout.flush()
            if state.complete():
                return 0
            waited = args.duration if args.duration > 0 else args.timeout
            sys.stderr.write(
                f"kinetosis monitor: no message within {waited:g} s on "
                f"{', '.join(state.missing_topics())} (ROS_DOMAIN_ID="
                f"{os.environ.get('ROS_DOMAIN_ID', '0')}): is kinetosis_estimator running "
                "(kinetosis graph) in this domain and namespace?\n")
            return 1
        from rich.live import Live

        with Live(render(state), refresh_per_second=args.refresh, screen=False) as live:
            next_draw = 0.0
            while running():
                executor.spin_once(timeout_sec=0.05)
                if time.monotonic() >= next_draw:
                    live.update(render(state))
                    next_draw = time.monotonic() + 1.0 / args.refresh
        return 0
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        context.try_shutdown()
