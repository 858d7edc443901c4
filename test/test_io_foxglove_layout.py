"""config/foxglove_layout.json opens on the live graph or a bag with standard types only: every
plotted message path resolves, field by field, in the ROS 2 Jazzy definitions of the topic's
standard message type, and every topic is one the graph publishes or ``kinetosis score --out``
writes (both take their names from kinetosis_ros.contract)."""
import json
import re
from pathlib import Path

import pytest

import numpy as np

from kinetosis_ros import contract
from kinetosis_ros.io import ros_messages as rm
from kinetosis_ros.io.cabin import load_cabin

FMSS_TOPIC = "/" + contract.MODEL_TOPICS["fmss"][0]
CONFLICT_TOPIC = "/" + contract.MODEL_TOPICS["conflict"][0]

LAYOUT = Path(__file__).resolve().parents[1] / "config" / "foxglove_layout.json"

TOPIC_TYPES = {
    "/" + contract.TOPIC_IMU: contract.IMU,
    "/" + contract.TOPIC_ODOM: contract.ODOMETRY,
    "/" + contract.TOPIC_CONTROLS: contract.JOINT_STATE,
    contract.TOPIC_DIAGNOSTICS: contract.DIAGNOSTIC_ARRAY,
    **{"/" + contract.TOPIC_FMSS[m]: contract.VECTOR3_STAMPED for m in contract.TOPIC_FMSS},
    **{"/" + contract.TOPIC_CONFLICT[m]: contract.VECTOR3_STAMPED for m in contract.TOPIC_CONFLICT},
    # the estimator with models [..., in1] (and score --model in1's result bags)
    contract.absolute(contract.score_topic(contract.IN1_MODEL)): contract.MSI_TOPIC[1],
    contract.absolute(contract.model_topic("conflict", contract.IN1_MODEL)):
        contract.VECTOR3_STAMPED,
}
DEFAULT_SEATS = load_cabin(Path(__file__).resolve().parents[1] / "config" / "cabin.yaml").names
TOPIC_TYPES.update(contract.seat_topics(DEFAULT_SEATS))
"""The estimator with ``cabin_file:=config/cabin.yaml`` publishes these seat topics too."""


def _panels(node):
    if isinstance(node, str):
        return [node]
    return _panels(node["first"]) + _panels(node["second"])


def _resolve(typestore, msgtype, fields):
    """Walk ``fields`` through the message definitions; return the final field's node type."""
    for field in fields:
        defs = dict(typestore.fielddefs[msgtype][1])
        assert field in defs, f"{msgtype} has no field {field!r}"
        kind, spec = defs[field]
        if kind.name in ("SEQUENCE", "ARRAY"):
            kind, spec = spec[0]
        if kind.name == "NAME":
            msgtype = spec
        else:
            msgtype = None
    return msgtype


def _paths(config):
    for panel_id, panel in config["configById"].items():
        for path in panel.get("paths", []):
            yield panel_id, path["value"]
        if "topicPath" in panel:
            yield panel_id, panel["topicPath"]
        if "topicToRender" in panel:
            yield panel_id, panel["topicToRender"]


def test_layout_panels_and_message_paths_resolve_in_standard_types():
    config = json.loads(LAYOUT.read_text())
    assert sorted(_panels(config["layout"])) == sorted(config["configById"])
    store = rm.default_typestore()
    seen = set()
    for panel_id, value in _paths(config):
        topic = next(t for t in sorted(TOPIC_TYPES, key=len, reverse=True)
                     if value == t or value.startswith(t + "."))
        seen.add(topic)
        rest = value[len(topic):].lstrip(".")
        fields = [re.sub(r"\[\d+\]$", "", f) for f in rest.split(".") if f and not f.startswith("@")
                  and f not in ("roll", "pitch", "yaw")]
        last = _resolve(store, TOPIC_TYPES[topic], fields)
        if "@rpy" in value:
            assert last == "geometry_msgs/msg/Quaternion", value
        assert TOPIC_TYPES[topic] in store.fielddefs  # a standard type, no custom definition
    # FMSS, conflict, attitude, controls and diagnostics are all shown
    assert {"/imu", "/controls", "/diagnostics", FMSS_TOPIC.format(model="nonlinear"),
            FMSS_TOPIC.format(model="linear"), CONFLICT_TOPIC.format(model="nonlinear"),
            CONFLICT_TOPIC.format(model="linear")} <= seen
    # IN1's MSI
    assert contract.absolute(contract.score_topic(contract.IN1_MODEL)) in seen
    # and every seat of the default cabin
    assert {"/" + contract.seat_topic(seat, "nonlinear") for seat in DEFAULT_SEATS} <= seen


def test_result_bag_topics_match_the_estimator_topics(tmp_path):
    """The scored bag uses the estimator's topic names, so the same layout shows both: a
    result bag written by io.results holds exactly the graph's model topics and types."""
    from rosbags.highlevel import AnyReader

    from kinetosis_ros.io.results import BagSink

    sink = BagSink(tmp_path / "scored")
    sink.open(contract.MODEL_NAMES)
    conflict = {m: np.zeros((2, 3)) for m in contract.MODEL_NAMES}
    sink.write(np.array([0, 10_000_000]), {m: np.zeros(2) for m in contract.MODEL_NAMES},
               conflict)
    sink.close()
    with AnyReader([tmp_path / "scored"]) as reader:
        written = {c.topic: c.msgtype for c in reader.connections}
    graph = contract.graph_topics()
    for m in ("nonlinear", "linear"):
        assert FMSS_TOPIC.format(model=m) == "/" + contract.TOPIC_FMSS[m]
        assert CONFLICT_TOPIC.format(model=m) == "/" + contract.TOPIC_CONFLICT[m]
        for topic in (FMSS_TOPIC.format(model=m), CONFLICT_TOPIC.format(model=m)):
            assert written[topic] == graph[topic]
    assert set(written) == {FMSS_TOPIC.format(model=m) for m in contract.MODEL_NAMES} | \
        {CONFLICT_TOPIC.format(model=m) for m in contract.MODEL_NAMES}
    assert pytest.approx(9.81) == contract.STANDARD_GRAVITY_MPS2
