"""config/kinetosis.yaml loads into every node (``--ros-args --params-file``), and every
parameter of the file is one the node declares (with a description)."""
import math
from pathlib import Path

import pytest
import yaml

from ros_fixtures import close_node, ros_domain, ros_env  # noqa: F401

CONFIG = Path(__file__).resolve().parents[1] / "config" / "kinetosis.yaml"


def _node_classes():
    from kinetosis_ros.nodes.acah_controller import AcahController
    from kinetosis_ros.nodes.foxglove_view import FoxgloveViewNode
    from kinetosis_ros.nodes.kinetosis_estimator import KinetosisEstimator
    from kinetosis_ros.nodes.plant_sim import PlantSim
    from kinetosis_ros.nodes.recorder import Recorder

    return {"plant_sim": PlantSim, "acah_controller": AcahController,
            "kinetosis_estimator": KinetosisEstimator, "recorder": Recorder,
            "foxglove_view": FoxgloveViewNode}


def _same(a, b):
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


@pytest.mark.parametrize("name", ["plant_sim", "acah_controller", "kinetosis_estimator",
                                  "recorder", "foxglove_view"])
def test_params_file_values_reach_the_node(name, ros_env, ros_domain, tmp_path, monkeypatch):
    import rclpy
    from rclpy.context import Context

    monkeypatch.chdir(tmp_path)  # the recorder creates its default bag directory here
    expected = yaml.safe_load(CONFIG.read_text())[name]["ros__parameters"]
    # Change one value so that the test also proves the file is read, not just the defaults.
    path = tmp_path / "params.yaml"
    changed = {"plant_sim": ("seed", 7), "acah_controller": ("preset", "ads33"),
               "kinetosis_estimator": ("fmss_warn", 3.5), "recorder": ("chunk_bytes", 4096),
               "foxglove_view": ("port", 0)}  # any free port
    key, value = changed[name]
    expected[key] = value
    path.write_text(yaml.safe_dump({name: {"ros__parameters": expected}}))
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain,
               args=["test", "--ros-args", "--params-file", str(path)])
    node = None
    try:
        node = _node_classes()[name](context=context)
        for param, value in expected.items():
            got = node.get_parameter(param).value
            if param == "topics":
                got = list(got)
            assert _same(list(got) if isinstance(got, (list, tuple)) else got, value), param
            descriptor = node.describe_parameter(param)
            assert descriptor.description, f"{name}.{param} has no description"
    finally:
        close_node(node, context)


def test_launch_file_is_valid_python_and_guarded():
    """launch/kinetosis.launch.py imports without ROS 2 launch; it says what it needs."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "launch" / "kinetosis.launch.py"
    spec = importlib.util.spec_from_file_location("kinetosis_launch", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert set(module.ARGUMENTS) >= {"preset", "lockstep", "duration", "seed", "turbulence",
                                     "record"}
    if module.LaunchDescription is None:
        with pytest.raises(ImportError, match="kinetosis graph"):
            module.generate_launch_description()
    else:  # a ROS 2 install: the description builds
        assert module.generate_launch_description().entities


def test_topic_entry_parameters_share_one_parser():
    """``topic:count`` (plant_sim wait_subscribers) and ``/topic=pkg/msg/Type`` (recorder
    topic_types): empty entries skipped, a malformed one named in an InputError."""
    from kinetosis_ros.errors import InputError
    from kinetosis_ros.nodes.parameters import parse_topic_counts, parse_topic_types

    assert parse_topic_counts(["", "odom:1", "a:b:3"], "wait_subscribers") == \
        {"odom": 1, "a:b": 3}
    assert parse_topic_types(["", "/imu=sensor_msgs/msg/Imu"], "topic_types") == \
        {"/imu": "sensor_msgs/msg/Imu"}
    for bad in ("odom:x", "odom:\u00b2", "odom:\u0663", "odom:-1", "odom"):   # superscript 2, Arabic 3
        with pytest.raises(InputError) as exc:
            parse_topic_counts([bad], "wait_subscribers")
        assert str(exc.value) == f"wait_subscribers entry {bad!r}: expected 'topic:count'"
    for bad in ("imu=sensor_msgs/msg/Imu", "/imu", "/imu=Imu"):
        with pytest.raises(InputError) as exc:
            parse_topic_types([bad], "topic_types")
        assert str(exc.value) == f"topic_types entry {bad!r}: expected '/topic=pkg/msg/Type'"
