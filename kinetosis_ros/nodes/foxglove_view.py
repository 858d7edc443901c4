"""``foxglove_view`` node: the graph live in Foxglove and Lichtblick, without foxglove_bridge.

Subscribes to the graph's topics as raw CDR (``raw=True``: the bytes as DDS delivered them, no
deserialisation) and hands them to :class:`kinetosis_ros.io.foxglove_ws.FoxgloveView`:
foxglove-sdk's server (``foxglove.sdk.v1``) on ``port``, the ``foxglove.websocket.v1`` front
on ``compat_port``.  Every channel carries its ROS 2 definition (``ros2msg``) and the header
stamp as log time.  Subscriptions are best effort (they match reliable publishers, which
then never wait for this node), and the server never blocks the callback: a slow viewer can
drop frames, it cannot slow the graph.  Once per ``diagnostics_period_s`` the node publishes
its counters on ``/diagnostics`` (status ``foxglove_view``: messages served, clients, frames
dropped for stalled clients; WARN while frames are being dropped).

Parameters (descriptors; ``--ros-args -p name:=value`` or a params file):

=========================  =============  ===================================================
``host``                   ``127.0.0.1``  bind address (``0.0.0.0``: the flight-test network)
``port``                   8765           foxglove.sdk.v1 port (0: any free port)
``compat_port``            0              foxglove.websocket.v1 port; 0: ``port + 1``, -1: none
``topics``                 []             absolute topic names (empty: every graph topic)
``backlog``                1024           messages queued per client before the oldest drops
``qos_depth``              100            depth of the best-effort subscriptions
``diagnostics_period_s``   1.0            period of the ``/diagnostics`` status
``executor``               ``auto``       see nodes/lifecycle.py
``cpu_affinity``           ``''``         CPUs of all its threads (taskset form; '' = as started)
``busy_poll``              ``false``      poll the executor, never wait (with cpu_affinity)
``thread_priority``        0              SCHED_FIFO priority of its spinning thread; 0: none
=========================  =============  ===================================================
"""
from __future__ import annotations

import sys
import time

from rclpy.node import Node

from kinetosis_ros import contract
from kinetosis_ros.errors import InputError
from kinetosis_ros.nodes.parameters import declare, declare_spinning

STATUS_NAME = "foxglove_view"


class FoxgloveViewNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__("foxglove_view", **node_kwargs)
        from kinetosis_ros.io.foxglove_ws import DEFAULT_BACKLOG, DEFAULT_PORT, channel_specs
        from kinetosis_ros.nodes.qos import sensor_qos

        host = declare(self, "host", "127.0.0.1", "bind address (0.0.0.0: every interface)")
        port = declare(self, "port", DEFAULT_PORT, "foxglove.sdk.v1 port (0: any free)",
                       low=0, high=65535)
        compat = declare(self, "compat_port", 0, "foxglove.websocket.v1 port (0: port+1, "
                         "-1: none)", low=-1, high=65535)
        topics = declare(self, "topics", [""], "absolute topics to serve (empty: the graph's)")
        backlog = declare(self, "backlog", DEFAULT_BACKLOG, "messages queued per client",
                          low=1, high=1_000_000)
        depth = declare(self, "qos_depth", 100, "depth of the best-effort subscriptions",
                        low=1, high=100_000)
        period = declare(self, "diagnostics_period_s", 1.0, "period of /diagnostics, s",
                         low=0.05, high=3600.0)
        self.cpus = declare_spinning(self)   # executor, busy_poll, thread_priority, cpu_affinity
        wanted = self._topics([t for t in topics if t])
        self.specs = channel_specs(wanted)
        self.view = self._start_view(host, port, compat, backlog)
        self.stamped = {s.topic: s.stamped for s in self.specs}
        from kinetosis_ros.io.ros_messages import message_class, rclpy_types

        self.types = rclpy_types()
        self._subs = [self.create_subscription(message_class(s.msgtype), s.topic,
                                               self._forwarder(s.topic), sensor_qos(depth),
                                               raw=True) for s in self.specs]
        self.diag_pub = self.create_publisher(message_class(contract.DIAGNOSTIC_ARRAY),
                                              contract.TOPIC_DIAGNOSTICS, 10)
        self._last_dropped = 0
        self.create_timer(float(period), self._publish_diagnostics)
        self.get_logger().info(
            f"serving {len(self.specs)} topics on ws://{host}:{self.view.port} (foxglove.sdk.v1)"
            + (f" and ws://{host}:{self.view.compat_port} (foxglove.websocket.v1)"
               if self.view.compat_port else ""))

    @staticmethod
    def _topics(requested):
        graph = contract.graph_topics()
        if not requested:
            return graph
        unknown = [t for t in requested if t not in graph]
        if unknown:
            raise InputError(f"topics {unknown} are not graph topics ({sorted(graph)})")
        return {t: graph[t] for t in requested}

    def _start_view(self, host, port, compat, backlog):
        from kinetosis_ros.io.foxglove_ws import FoxgloveView

        try:
            return FoxgloveView(self.specs, host=host, port=port,
                                compat_port=None if compat == 0 else compat, backlog=backlog)
        except (OSError, RuntimeError) as exc:
            raise InputError(f"cannot serve on {host}:{port}: {exc}") from None

    def _forwarder(self, topic):
        from kinetosis_ros.io.cdr import cdr_header_stamp_ns

        view, stamped = self.view, self.stamped[topic]

        def forward(data):
            stamp = cdr_header_stamp_ns(data) if stamped else None
            view.publish(topic, data, time.time_ns() if stamp is None else stamp)

        return forward

    def _publish_diagnostics(self):
        from kinetosis_ros.io.ros_messages import build_diagnostic_array, build_diagnostic_status

        stats = self.view.stats()
        dropping = stats["dropped_frames"] > self._last_dropped
        self._last_dropped = stats["dropped_frames"]
        status = build_diagnostic_status(
            self.types, STATUS_NAME, 1 if dropping else 0,
            "dropping frames for a stalled client" if dropping else "ok",
            {**stats, "port": self.view.port, "compat_port": self.view.compat_port or -1})
        self.diag_pub.publish(build_diagnostic_array(
            self.types, self.get_clock().now().nanoseconds, [status]))

    def close(self):
        self.view.close()
        if line := self.view.cut_clients_message():
            self.get_logger().warning(line)


def ros_arguments(args):
    """``--ros-args`` of the node from ``kinetosis view``'s options."""
    argv = ["foxglove_view", "--ros-args", "-p", f"host:={args.host}", "-p", f"port:={args.port}",
            "-p", f"compat_port:={0 if args.compat_port is None else args.compat_port}",
            "-p", f"backlog:={args.backlog}"]
    if args.topics:
        argv += ["-p", "topics:=[" + ",".join(f"'{t}'" for t in args.topics) + "]"]
    return argv


def main(args=None):
    from kinetosis_ros.nodes.lifecycle import run_node

    return run_node(FoxgloveViewNode, args)


if __name__ == "__main__":
    sys.exit(main())
