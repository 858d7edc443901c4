"""kinetosis_estimator over real DDS, batch per wake-up: the published stream is the offline
one-by-one stream, byte for byte.

The node (as shipped: every IMU message waiting is taken in one wake-up and run as one batch)
gets a burst of IMU messages, with a gap it bridges and a jump that restarts its models; every
output topic -- conflict and FMSS of both models, every seat of a cabin, IN1's MSI and conflict
-- is received raw.  The reference is the same samples through the ROS-free
:class:`~kinetosis_ros.models.live_estimator.LiveEstimator` one message at a time (the
one-by-one path), encoded as the node encodes: each topic must carry exactly those messages
(same stamps, same order, same bytes), and the diagnostics must show that wake-ups took more
than one message (so the batch path was what ran).
"""
import numpy as np

from ros_fixtures import rclpy_context, ros_domain, ros_env, ros_processes, spin_until  # noqa: F401

from kinetosis_ros.contract import (FRAME_BODY, IN1_MODEL, MODEL_NAMES, TOPIC_CONFLICT,
                                    TOPIC_FMSS, model_topic, score_topic, seat_topic)
from kinetosis_ros.io.cabin import load_cabin
from kinetosis_ros.io.cdr import Vector3StampedCdr
from kinetosis_ros.models.live_estimator import LiveEstimator, in1_messages, seat_messages
from kinetosis_ros.models.streaming import StreamingEstimator
from motion import pitch_and_heave_motion

CABIN = "examples/cabin_two_rows.yaml"
RATE_HZ = 100.0


class EncodingSink:
    """The one-by-one reference: what the node publishes, as CDR bytes per topic, in order."""

    def __init__(self, cabin):
        self.cabin = cabin
        self.encode = Vector3StampedCdr(FRAME_BODY).encode
        self.topics = {}

    def _put(self, topic, stamp, x, y, z):
        self.topics.setdefault(topic, []).append(self.encode(stamp, x, y, z))

    def one(self, stamp, step):
        for m, (c, fmss, drive, norm) in step.items():
            self._put(TOPIC_CONFLICT[m], stamp, *c)
            self._put(TOPIC_FMSS[m], stamp, fmss, norm, drive)

    def outputs(self, out):          # a gap's held samples and the first after a restart
        if out is None:
            return
        for i, stamp in enumerate(out["stamp_ns"].tolist()):
            for m in MODEL_NAMES:
                r = out[m]
                self._put(TOPIC_CONFLICT[m], stamp, *r["conflict"][i].tolist())
                self._put(TOPIC_FMSS[m], stamp, float(r["fmss"][i]), float(r["norm"][i]),
                          float(r["drive"][i]))

    def seats(self, out):
        if out is not None:
            for (seat, m), stamp, x, y, z in seat_messages(out, self.cabin.names, MODEL_NAMES):
                self._put(seat_topic(seat, m), stamp, x, y, z)

    def in1(self, out):
        if out is not None:
            topics = {"msi": score_topic(IN1_MODEL), "conflict": model_topic("conflict",
                                                                             IN1_MODEL)}
            for key, stamp, x, y, z in in1_messages(out):
                self._put(topics[key], stamp, x, y, z)

    def diagnostics(self, stamp, stale):
        pass


def test_a_topic_is_published_once_someone_subscribed_to_it(rclpy_context):
    """The estimator skips the publish of a topic without subscribers (``qos.heard``: a
    volatile topic nobody matched drops it anyway); once one matches, it gets the messages."""
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.node import Node

    from kinetosis_ros.nodes.qos import heard, reliable_qos

    node = Node("test_heard", context=rclpy_context)
    pub = node.create_publisher(Vector3Stamped, "test_heard", reliable_qos(10))
    assert heard(pub) != pub.publish
    heard(pub)(Vector3Stamped())   # nobody listens: nothing happens
    got = []
    node.create_subscription(Vector3Stamped, "test_heard", got.append, reliable_qos(10))
    assert spin_until(node, lambda: pub.get_subscription_count() == 1, 30.0)
    assert heard(pub) == pub.publish
    message = Vector3Stamped()
    message.vector.x = 1.5
    heard(pub)(message)
    assert spin_until(node, lambda: got, 30.0)
    assert [m.vector.x for m in got] == [1.5]
    node.destroy_node()


def test_batched_node_publishes_the_one_by_one_stream_exactly(ros_processes, rclpy_context):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.node import Node
    from sensor_msgs.msg import Imu

    from kinetosis_ros.io.ros_messages import build_imu, rclpy_types
    from kinetosis_ros.nodes.qos import reliable_qos

    est = ros_processes.python_module(
        "kinetosis_ros.nodes.kinetosis_estimator", "--ros-args", "-p", "input_qos:=reliable",
        "-p", f"sample_rate_hz:={RATE_HZ}", "-p", "qos_depth:=5000",
        "-p", "models:=[nonlinear,linear,in1]", "-p", f"cabin_file:={CABIN}",
        "-p", "seat_period_s:=0.1", "-p", "diagnostics_period_s:=0.5",
        name="kinetosis_estimator")
    n = 1500
    stamps, s, w, q = pitch_and_heave_motion(n)
    keep = np.ones(n, bool)
    keep[400:404] = False                          # a gap of 4 samples: bridged by holding
    stamps = stamps.copy()
    stamps[900:] += 5_000_000_000                  # a 5 s jump forward: the models restart
    sent = np.flatnonzero(keep)

    # The reference: the same samples, one message per wake-up, without ROS.
    cabin = load_cabin(CABIN)
    core = StreamingEstimator(MODEL_NAMES, RATE_HZ, 1.0, cabin=cabin, in1=True)
    core.warm_up()
    sink = EncodingSink(cabin)
    live = LiveEstimator(core, sink, diagnostics_period_s=0.5, seat_period_s=0.1)
    for k in sent:
        live.accept(int(stamps[k]), s[k], w[k], q[k])
        live.end_batch()
    expected = sink.topics
    assert len(expected) == 2 * len(MODEL_NAMES) + len(cabin.names) * len(MODEL_NAMES) + 2

    node = Node("test_batch_stream", context=rclpy_context)
    got = {topic: [] for topic in expected}
    for topic in expected:
        node.create_subscription(Vector3Stamped, topic, got[topic].append, reliable_qos(5000),
                                 raw=True)
    diags = []
    node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, reliable_qos(100))
    pub = node.create_publisher(Imu, "imu", reliable_qos(5000))
    assert spin_until(node, lambda: pub.get_subscription_count() >= 1 and all(
        sub.get_publisher_count() >= 1 for sub in node.subscriptions), 60.0), est.log()
    types = rclpy_types()
    for k in sent:                                 # a burst: the node wakes to many at once
        pub.publish(build_imu(types, int(stamps[k]), "base_link", q[k], w[k], s[k]))

    def complete():
        return all(len(got[t]) >= len(expected[t]) for t in expected)
    assert spin_until(node, complete, 90.0), (
        {t: (len(got[t]), len(expected[t])) for t in expected}, est.log())
    for topic in expected:
        assert [bytes(b) for b in got[topic]] == expected[topic], topic
    assert core.counts["filled"] == 4 and core.counts["time_jumps"] == 1

    def most_per_wakeup():
        values = [int(kv.value) for d in diags for st in d.status
                  if st.name == "kinetosis_estimator: input" for kv in st.values
                  if kv.key == "messages_per_wakeup_max"]
        return max(values, default=0)
    assert spin_until(node, lambda: most_per_wakeup() > 1, 30.0), est.log()
    node.destroy_node()
