"""rosbag2's metadata.yaml read without PyYAML where it is plain: the same verdict as the YAML
parser on every form, real and generated (bags._plain_info_scalars, bags._is_mcap_metadata)."""
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from kinetosis_ros.io import bags

KEYS = ("storage_identifier", "compression_mode")
DEMO_BAG = Path(__file__).resolve().parent.parent / "bags" / "graph_new_seed1_lockstep_60s"

ROS2_JAZZY_METADATA = """\
rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 60000000000
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 6001
  topics_with_message_count:
    - topic_metadata:
        name: /imu
        type: sensor_msgs/msg/Imu
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 10
        type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
      message_count: 6001
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - flight_0.mcap
  files:
    - path: flight_0.mcap
      message_count: 6001
  custom_data: ~
  ros_distro: jazzy
"""
"""The layout ``ros2 bag record`` (yaml-cpp) writes: keys unsorted, sequences indented."""


def yaml_verdict(text):
    """What the YAML parser says (the reference the plain reader must agree with)."""
    try:
        info = yaml.safe_load(text)["rosbag2_bagfile_information"]
        return info.get("storage_identifier") == "mcap" and not info.get("compression_mode")
    except (yaml.YAMLError, KeyError, TypeError, AttributeError):
        return False


def verdict(tmp_path, text):
    (tmp_path / "metadata.yaml").write_text(text, encoding="utf-8")
    return bags._is_mcap_metadata(tmp_path)


@pytest.mark.parametrize("source", ["demo bag (rosbags)", "ros2 bag record (yaml-cpp)"])
def test_real_metadata_is_read_plainly_with_the_yaml_verdict(tmp_path, source):
    text = ((DEMO_BAG / "metadata.yaml").read_text(encoding="utf-8")
            if source.startswith("demo") else ROS2_JAZZY_METADATA)
    assert bags._plain_info_scalars(text, KEYS) == {"storage_identifier": "mcap",
                                                    "compression_mode": ""}
    assert verdict(tmp_path, text) is True is yaml_verdict(text)


@pytest.mark.parametrize("text", [
    "rosbag2_bagfile_information: {storage_identifier: mcap, compression_mode: ''}\n",
    "rosbag2_bagfile_information:\n  storage_identifier: mcap\n  compression_mode: ''\n"
    "  storage_identifier: sqlite3\n",
    "rosbag2_bagfile_information:\n  storage_identifier: &s mcap\n  compression_mode: *s\n",
    "other: 1\nrosbag2_bagfile_information:\n  storage_identifier: mcap\n  compression_mode: ''\n",
    "rosbag2_bagfile_information:\n  storage_identifier: mcap # the storage\n"
    "  compression_mode: ''\n",
], ids=["flow mapping", "duplicate key", "anchor and alias", "two top-level keys", "comment"])
def test_anything_but_the_plain_form_goes_to_the_yaml_parser(tmp_path, text):
    assert bags._plain_info_scalars(text, KEYS) is None
    assert verdict(tmp_path, text) is yaml_verdict(text)


VALUES = st.sampled_from(["mcap", "sqlite3", "''", '""', "message", "MESSAGE", "file", "'mcap'",
                          '"mcap"', "null", "~", "", " ", "mcap\n    extra: 1", "[mcap]", "{a: 1}",
                          "'zstd'", "mcap # c", "|\n    mcap", "'me''ssage'"])
FILLER = st.sampled_from(["  version: 9\n", "  custom_data: null\n", "  files:\n  - path: a.mcap\n",
                          "  # a comment\n", "\n", "  duration:\n    nanoseconds: 1\n",
                          "    storage_identifier: sqlite3\n"])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(KEYS + ("other",)), VALUES), max_size=4),
       st.lists(FILLER, max_size=4), st.randoms(use_true_random=False))
def test_generated_metadata_gets_the_yaml_verdict(tmp_path_factory, entries, filler, random):
    lines = [f"  {key}: {value}\n" if value else f"  {key}:\n" for key, value in entries] + filler
    random.shuffle(lines)
    text = "rosbag2_bagfile_information:\n" + "".join(lines)
    plain = bags._plain_info_scalars(text, KEYS)
    try:
        info = yaml.safe_load(text)["rosbag2_bagfile_information"]
    except yaml.YAMLError:   # not YAML: no reference verdict (the plain reader may still read)
        assert verdict(tmp_path_factory.mktemp("meta"), text) in (True, False)
        return
    if plain is not None:   # when it answers, it reads what the parser reads
        assert {k: "" if info[k] is None else str(info[k]) for k in KEYS} == plain
    assert verdict(tmp_path_factory.mktemp("meta"), text) is yaml_verdict(text)
