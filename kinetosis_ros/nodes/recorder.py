"""``recorder`` node: writes topics to a rosbag2 directory (MCAP storage + metadata.yaml).

The bag is written by :class:`kinetosis_ros.io.recording.BagWriter` (rosbag2 format version 9,
MCAP storage, ROS 2 Jazzy types), so ``rosbags``, the ``mcap`` tooling and ``ros2 bag info``
read it.

Crash safety: the pending MCAP chunk is closed and the file flushed every ``flush_period_s``
seconds (wall clock) and whenever it exceeds ``chunk_bytes``, so a killed recorder (SIGKILL,
power loss) leaves a file whose complete chunks hold everything up to the last flush;
``recorder --repair DIR`` (:func:`kinetosis_ros.io.recording.repair_main`) rebuilds the summary
and metadata.yaml from the readable records.  Every callback takes the whole queue of its topic,
so the recorder stays up with the live stream on a loaded machine.  Ctrl-C and SIGTERM write
what DDS delivered before the signal (at most :data:`DRAIN_MAX_S`) and close the bag cleanly,
within 2 s; a second signal closes it at once.

Parameters: see :class:`Recorder` and docs/ros.md.
"""
from __future__ import annotations

from kinetosis_ros.nodes.signals import startup_guard

with startup_guard(__name__):   # Ctrl-C during the imports: exit 0 at once
    import re
    import sys
    import time

    from rclpy.node import Node

    from kinetosis_ros.errors import InputError
    from kinetosis_ros.io.cdr import cdr_header_stamp_ns
    from kinetosis_ros.io.recording import BagWriter, repair_main, rosbags_qos
    from kinetosis_ros.io.ros_messages import message_class
    from kinetosis_ros.nodes.lifecycle import run_node
    from kinetosis_ros.nodes.parameters import declare, parse_topic_types
    from kinetosis_ros.nodes.qos import reliable_qos, sensor_qos

DEFAULT_EXCLUDE = r"^/(rosout|parameter_events)$"


class Recorder(Node):
    """Record topics raw (CDR bytes) into a rosbag2 MCAP bag.

    Parameters (ROS)
    ----------------
    output : str
        Bag directory to create.
    topics : string[]
        Topics to record; empty = every topic discovered (except ``exclude``).
    topic_types : string[]
        ``/topic=pkg/msg/Type`` entries subscribed at start-up, before any publisher is
        discovered (so the first message is not missed).
    exclude : str
        Regular expression of topics not to record when recording all.
    stamp_source : str
        ``receive`` (log time = node clock at reception, like rosbag2) or ``header``
        (log time = header stamp of the message, receive time when it has none).
    """

    def __init__(self, output=None, **node_kwargs):
        from rclpy.clock import Clock, ClockType

        super().__init__("recorder", **node_kwargs)
        default_out = output or f"kinetosis_bag_{time.strftime('%Y%m%d_%H%M%S')}"
        self.output = declare(self, "output", default_out, "bag directory to create")
        self.topics = [t for t in declare(self, "topics", [""],
                       "topics to record; empty = all") if t]
        types = parse_topic_types(declare(self, "topic_types", [""],
                                  "'/topic=pkg/msg/Type' entries subscribed at start"),
                                  "topic_types")
        self.exclude = re.compile(declare(self, "exclude", DEFAULT_EXCLUDE,
                                          "regex of topics not recorded with 'all'"))
        self.stamp_source = declare(self, "stamp_source", "receive",
                                    "log time: 'receive' (node clock) or 'header'")
        if self.stamp_source not in ("receive", "header"):
            raise InputError(f"stamp_source {self.stamp_source!r}: use receive|header")
        self.depth = declare(self, "qos_depth", 1000, "subscription queue depth",
                             low=1, high=100000)
        discovery = declare(self, "discovery_period_s", 0.5,
                            "seconds between topic discovery scans", low=0.01, high=60.0)
        self.flush_period_s = flush = declare(self, "flush_period_s", 0.5,
                        "seconds between chunk flushes (data at risk on a kill)",
                        low=0.01, high=60.0)
        self.drain_max_s = declare(self, "drain_max_s", DRAIN_MAX_S, "after SIGINT/SIGTERM, "
                                   "write what was delivered before it for at most this long, s "
                                   "(a supervisor that stops a finished run and wants every "
                                   "message sets it longer)", low=0.0, high=3600.0)
        chunk = declare(self, "chunk_bytes", 256 * 1024, "MCAP chunk size (bytes)",
                        low=1024, high=64 * 1024 * 1024)
        compression = declare(self, "compression", "none", "MCAP chunk compression: none | zstd")
        self.bag = BagWriter(self.output, chunk_bytes=chunk, compression=compression)
        self.subscriptions_by_topic = {}
        self._pending_topics = {}
        self._stamped = {}
        for topic, msgtype in types.items():
            self._subscribe(topic, msgtype, reliable=True)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(discovery, self.on_discovery_timer, clock=steady)
        self.create_timer(flush, self.on_flush_timer, clock=steady)
        self._next_flush = time.monotonic() + flush
        self.on_discovery_timer()
        self.get_logger().info(f"recording to {self.output}")

    def _wanted(self, topic):
        if self.topics:
            return topic in self.topics
        return not self.exclude.search(topic)

    def _subscribe(self, topic, msgtype, reliable):
        if topic in self.subscriptions_by_topic:
            return
        if not self.bag.has_type(msgtype):
            self.get_logger().warning(f"not recording {topic}: type {msgtype} unknown")
            self.subscriptions_by_topic[topic] = None
            return
        qos = reliable_qos(self.depth) if reliable else sensor_qos(self.depth)
        cls = message_class(msgtype)
        # The bag connection is added with the first message: a topic that never carries data
        # does not appear in the bag as an empty connection.
        self._pending_topics[topic] = (msgtype, [rosbags_qos(qos)])
        has_header = "header" in cls.get_fields_and_field_types() or msgtype == "rosgraph_msgs/msg/Clock"
        self._stamped[topic] = has_header
        self.subscriptions_by_topic[topic] = self.create_subscription(
            cls, topic, lambda data, t=topic: self.on_message(t, data), qos, raw=True)
        self.get_logger().info(f"subscribed {topic} [{msgtype}]"
                               f" {'reliable' if reliable else 'best effort'}")

    def on_discovery_timer(self):
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subscriptions_by_topic or not self._wanted(topic):
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            # Like rosbag2: reliable only when every publisher offers it, else best effort
            # (a reliable reader would not match a best-effort writer).
            from rclpy.qos import ReliabilityPolicy

            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                           for i in infos)
            self._subscribe(topic, types[0], reliable)

    def on_message(self, topic, data):
        """One message from the executor, then every message already queued on that topic.

        Taking the queue in one go is what keeps the recorder up with the live stream: rclpy's
        executor takes one message per subscription per wait cycle and rebuilds its wait set
        each time (~0.1 ms of Python), so a topic that arrives in a burst (the estimator
        catching up after a stall) drained at ~1000 messages/s while the steady topics looked
        current, and a SIGKILL lost the seconds still in the DDS queue (issue 14: 1111 of a
        3000-message burst on disk 1 s later).  Here that cost is paid once per batch.
        """
        self._write(topic, data)
        self._take_queued(topic)
        if time.monotonic() >= self._next_flush:
            self.on_flush_timer()

    def _take_queued(self, topic, received_before_ns=None, limit=100_000):
        """Write what the subscription of ``topic`` has queued (at most ``limit`` messages);
        with ``received_before_ns``, stop after the first one received later (system clock).
        Returns the number written."""
        sub = self.subscriptions_by_topic.get(topic)
        if sub is None:
            return 0
        n = 0
        with sub.handle:
            while n < limit:
                taken = sub.handle.take_message(sub.msg_type, True)
                if taken is None:
                    break
                data, info = taken
                self._write(topic, data)
                n += 1
                if received_before_ns is not None and \
                        info.get("received_timestamp", 0) > received_before_ns:
                    break
        return n

    def _write(self, topic, data):
        if topic in self._pending_topics:
            self.bag.add_topic(topic, *self._pending_topics.pop(topic))
        t_ns = None
        if self.stamp_source == "header" and self._stamped[topic]:
            t_ns = cdr_header_stamp_ns(data)
        if t_ns is None:
            t_ns = self.get_clock().now().nanoseconds
        self.bag.write(topic, t_ns, data)

    def on_flush_timer(self):
        self.bag.flush()
        self._next_flush = time.monotonic() + self.flush_period_s

    def drain_delivered(self, received_before_ns, deadline):
        """Write what DDS delivered before ``received_before_ns`` (system clock, ns): each
        topic's queue up to its first later message, until ``deadline`` (monotonic s).

        Publishers may still be running: what arrives after the stop request is not waited
        for, so the stop takes as long as the queues, not the publishers (the recorder used
        to drain "until quiet" for up to 5 s while it kept recording, issue 14)."""
        # Round robin over the topics, so that a drain cut by its deadline loses the newest
        # messages of every topic, not whole topics.
        pending = list(self.subscriptions_by_topic)
        while pending and time.monotonic() < deadline:
            pending = [t for t in pending
                       if self._take_queued(t, received_before_ns, limit=200) == 200]

    def close(self):
        self.bag.close()
        total = sum(self.bag.counts.values())
        self.get_logger().info(f"closed {self.output}: {total} messages, "
                               f"{len(self.bag.counts)} topics")



DRAIN_MAX_S = 1.0
"""Default longest drain after SIGINT/SIGTERM (parameter ``drain_max_s``): the recorder stops
(bag closed) well within 2 s."""


def drain_delivered(node, lifecycle):
    """After Ctrl-C / SIGTERM: write what DDS delivered before the signal (at most
    :data:`DRAIN_MAX_S`), then run_node closes the bag; a second signal skips it."""
    if lifecycle.interrupted:
        return
    stopped_at = lifecycle.stopped_at
    received_before_ns = time.time_ns() - (int((time.monotonic() - stopped_at) * 1e9)
                                           if stopped_at is not None else 0)
    node.drain_delivered(received_before_ns, time.monotonic() + node.drain_max_s)


def main(args=None):
    """Entry point: ``recorder [--repair BAG_DIR] [--ros-args ...]``."""
    argv = list(sys.argv[1:] if args is None else args)
    if argv and argv[0] == "--repair":     # ROS-free: io.recording.repair_main
        return repair_main(argv)
    return run_node(Recorder, [sys.argv[0], *argv], drain=drain_delivered)


if __name__ == "__main__":
    from kinetosis_ros.nodes.lifecycle import exit_node_process

    exit_node_process(main())
