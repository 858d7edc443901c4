"""``bag_player`` node: publishes a bag's topics with their original timing, and ``/clock``.

So that ``kinetosis_estimator`` (and anything else) runs on recorded flight data as in flight:
every message is published at ``start + (log_time - first_time - start_offset_s) / rate`` of
wall time, as the serialised bytes from the bag (no re-encoding for ROS 2 bags; ROS 1 bags are
converted to CDR by rosbags). Before each message whose time is later than the last one,
``/clock`` (``rosgraph_msgs/Clock``) is published with the bag time, so nodes started with
``use_sim_time:=true`` follow the bag clock, also when replaying faster than real time.

Parameters (ROS parameters with descriptors; ``--ros-args -p name:=value`` or a params file):

=======================  =======  ===========================================================
``bag``                  ""       rosbag2 directory, .mcap file or ROS 1 .bag (required)
``rate``                 1.0      playback speed factor (2.0 = twice as fast)
``loop``                 false    start again at the end (stamps repeat: consumers see a jump
                                  back in time; kinetosis_estimator restarts its models)
``start_offset_s``       0.0      skip the first seconds of the bag
``topics``               []       topics to play (empty: all except /clock)
``publish_clock``        true     publish /clock with the bag time
``wait_for_subscribers`` 0        before starting, wait until every played topic (and /clock)
                                  has this many subscribers (no lost first messages)
``wait_timeout_s``       30.0     give up waiting after this long (then play anyway)
``qos_depth``            1000     reliable, keep-last depth of every publisher
=======================  =======  ===========================================================

The node exits (code 0) after the last message unless ``loop`` is set.
"""
from __future__ import annotations

from kinetosis_ros.nodes.signals import startup_guard

with startup_guard(__name__):   # Ctrl-C during the imports: exit 0 at once
    import sys
    import time
    from contextlib import ExitStack

    from rclpy.node import Node

    from kinetosis_ros.contract import CLOCK, TOPIC_CLOCK
    from kinetosis_ros.errors import InputError
    from kinetosis_ros.io.bags import open_bag, playback_schedule
    from kinetosis_ros.io.ros_messages import build_clock, message_class, rclpy_types
    from kinetosis_ros.nodes.lifecycle import run_node
    from kinetosis_ros.nodes.parameters import declare
    from kinetosis_ros.nodes.qos import reliable_qos

TICK_S = 0.001
"""Period of the playback timer (steady clock), s: a message goes out at most this late."""


class BagPlayer(Node):
    """Publishes a bag (see module docstring)."""

    def __init__(self, **node_kwargs):
        super().__init__("bag_player", **node_kwargs)
        self.bag_path = declare(self, "bag", "", "bag to play: rosbag2 directory, .mcap or .bag")
        self.rate = declare(self, "rate", 1.0, "playback speed factor", low=1e-3, high=1e4)
        self.loop = declare(self, "loop", False, "start again at the end of the bag")
        self.start_offset_s = declare(self, "start_offset_s", 0.0, "skip the first seconds",
                                      low=0.0, high=1e9)
        self.topics = [t for t in declare(self, "topics", [""], "topics to play (empty: all)") if t]
        self.publish_clock = declare(self, "publish_clock", True, "publish /clock (bag time)")
        self.wait_for_subscribers = declare(self, "wait_for_subscribers", 0, "subscribers every "
                                            "played topic must have before playback starts",
                                            low=0, high=1000)
        self.wait_timeout_s = declare(self, "wait_timeout_s", 30.0, "longest wait for "
                                      "subscribers, s", low=0.0, high=3600.0)
        self.qos_depth = declare(self, "qos_depth", 1000, "publisher queue depth", low=1,
                                 high=100000)
        if not self.bag_path:
            raise InputError("parameter 'bag' is required (-p bag:=PATH)")
        from rclpy.clock import Clock, ClockType

        self.types = rclpy_types()
        self.publishers_by_topic = {}
        self.clock_pub = (self.create_publisher(message_class(CLOCK), TOPIC_CLOCK,
                                                reliable_qos(self.qos_depth))
                          if self.publish_clock else None)
        self.played = 0
        self.finished = False
        self._bag = ExitStack()
        self._start_pass()      # opens the bag: a bad path or topic fails the start (exit 2)
        self._wait_deadline = (time.monotonic() + self.wait_timeout_s
                               if self.wait_for_subscribers else None)
        # A steady-clock timer: the player owns the bag time, so it must not wait on /clock.
        self.create_timer(TICK_S, self.on_tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _publisher(self, topic, msgtype):
        pub = self.publishers_by_topic.get(topic)
        if pub is None:
            pub = self.create_publisher(message_class(msgtype), topic, reliable_qos(self.qos_depth))
            self.publishers_by_topic[topic] = pub
        return pub

    def _start_pass(self):
        """(Re)open the bag and start its schedule from the beginning."""
        self._bag.close()
        bag = self._bag.enter_context(open_bag(self.bag_path))
        topics = self.topics or [t for t in bag.topics if t != TOPIC_CLOCK]
        for topic in topics:
            if topic not in bag.topics:
                raise InputError(f"{self.bag_path}: no topic {topic} "
                                 f"(bag has {', '.join(sorted(bag.topics))})")
            self._publisher(topic, bag.topics[topic].msgtype)
        self._schedule = playback_schedule(bag, topics, self.rate, self.start_offset_s)
        self._next = next(self._schedule, None)
        self._start = None
        self._last_clock = None

    def _subscribers_ready(self):
        pubs = [*self.publishers_by_topic.values(), *([self.clock_pub] if self.clock_pub else [])]
        return all(p.get_subscription_count() >= self.wait_for_subscribers for p in pubs)

    def on_tick(self):
        """Publish every message that is due (after the subscribers are there, first pass)."""
        if self.finished:
            return
        if self._wait_deadline is not None:
            ready = self._subscribers_ready()
            if not ready and time.monotonic() < self._wait_deadline:
                return
            if not ready:
                self.get_logger().warning("not every topic has its subscribers; playing anyway")
            self._wait_deadline = None
        if self._start is None:
            self._start = time.monotonic()
        now = time.monotonic() - self._start
        while self._next is not None and self._next[0] <= now:
            _, topic, _, data, log_ns = self._next
            if self.clock_pub is not None and (self._last_clock is None
                                               or log_ns > self._last_clock):
                self.clock_pub.publish(build_clock(self.types, log_ns))
                self._last_clock = log_ns
            self.publishers_by_topic[topic].publish(data)
            self.played += 1
            self._next = next(self._schedule, None)
        if self._next is None:
            if self.loop:
                self._start_pass()
            else:
                self.finished = True
                self.get_logger().info(f"played {self.played} messages")

    def wait_for_acks(self, timeout_s=5.0):
        """Let reliable subscribers receive the last messages before the publishers go away
        (at most ``timeout_s`` in all)."""
        from kinetosis_ros.nodes.lifecycle import wait_for_acks

        wait_for_acks([*self.publishers_by_topic.values(), self.clock_pub], timeout_s)

    def close(self):
        self._bag.close()


def wait_for_acks_when_finished(node, lifecycle):
    if node.finished:
        node.wait_for_acks()


def main(args=None):
    return run_node(BagPlayer, args, stop=lambda node: node.finished,
                    drain=wait_for_acks_when_finished)


if __name__ == "__main__":
    from kinetosis_ros.nodes.lifecycle import exit_node_process

    exit_node_process(main())
