"""Launch the kinetosis_ros node graph in a ROS 2 (Jazzy) install.

    ros2 launch kinetosis_ros kinetosis.launch.py preset:=new lockstep:=true duration:=60 \
        seed:=1 turbulence:=medium record:=/tmp/kinetosis_bag

Arguments: ``preset`` (ads33 | new | aggressive), ``lockstep`` (true: deterministic, driven by
/clock, as fast as possible; false: real time), ``duration`` (simulated s; 0 = until Ctrl-C),
``seed``, ``turbulence`` (none | light | medium | heavy), ``rate`` (Hz), ``record`` (bag
directory; empty = no recorder), ``params_file`` (default: the installed config/kinetosis.yaml).
The launch ends when plant_sim has simulated ``duration`` seconds.

In the project's own environment (no ros2 launch), ``kinetosis graph`` does the same with one
process per node.
"""
try:
    from launch import LaunchDescription
    from launch.actions import (DeclareLaunchArgument, EmitEvent, OpaqueFunction,
                                RegisterEventHandler)
    from launch.event_handlers import OnProcessExit
    from launch.events import Shutdown
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node
except ImportError:  # the project's venv has rclpy but not ros2 launch: keep importable
    LaunchDescription = None

from kinetosis_ros.contract import PRESET_NAMES, TURBULENCE_LEVELS, graph_topics  # noqa: E402
from kinetosis_ros.executables import PACKAGE  # noqa: E402

ARGUMENTS = {
    "preset": ("new", "ACAH design: " + " | ".join(PRESET_NAMES)),
    "lockstep": ("false", "deterministic lock-step mode driven by /clock"),
    "duration": ("0.0", "simulated duration, s (0 = until stopped)"),
    "seed": ("1", "turbulence seed"),
    "turbulence": ("medium", "CETI level: " + " | ".join(TURBULENCE_LEVELS)),
    "rate": ("100.0", "plant / control / IMU rate, Hz"),
    "record": ("", "bag directory to record to (empty = no recorder)"),
    "params_file": ("", "ROS parameter file (default: share/kinetosis_ros/config/kinetosis.yaml)"),
}


def _nodes(context):
    from ament_index_python.packages import get_package_share_directory


    arg = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    lockstep = arg["lockstep"].lower() in ("true", "1", "yes")
    params_file = arg["params_file"] or (
        f"{get_package_share_directory(PACKAGE)}/config/kinetosis.yaml")
    rate, duration = float(arg["rate"]), float(arg["duration"])
    depth = max(1000, int(duration * rate) + 100) if lockstep else 1000
    record = bool(arg["record"])
    common = {"use_sim_time": lockstep, "qos_depth": depth}
    plant = Node(package=PACKAGE, executable="plant_sim", name="plant_sim", output="screen",
                 parameters=[params_file, {
                     "rate_hz": rate, "duration_s": duration, "lockstep": lockstep,
                     "seed": int(arg["seed"]), "turbulence": arg["turbulence"],
                     "qos_depth": depth,
                     # lock-step starts once controller, estimator (and recorder) are matched
                     "wait_subscribers": [f"odom:{1 + record}", f"imu:{1 + record}",
                                          f"accel:{int(record)}"]}])
    nodes = [
        Node(package=PACKAGE, executable="acah_controller", name="acah_controller",
             output="screen", parameters=[params_file, {**common, "preset": arg["preset"],
                                                        "rate_hz": rate}]),
        Node(package=PACKAGE, executable="kinetosis_estimator", name="kinetosis_estimator",
             output="screen", parameters=[params_file, {
                 **common, "input_qos": "reliable" if lockstep else "sensor_data",
                 "sample_rate_hz": rate}]),
        plant,
        RegisterEventHandler(OnProcessExit(target_action=plant,
                                           on_exit=[EmitEvent(event=Shutdown())])),
    ]
    if record:
        nodes.insert(0, Node(
            package=PACKAGE, executable="recorder", name="recorder", output="screen",
            parameters=[params_file, {**common, "output": arg["record"], "stamp_source": "header",
                                      "topic_types": [f"{t}={m}" for t, m
                                                      in graph_topics().items()]}]))
    return nodes


def generate_launch_description():
    if LaunchDescription is None:
        raise ImportError("kinetosis.launch.py needs ROS 2 launch (packages launch, launch_ros); "
                          "without them use `kinetosis graph`")
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=doc)
         for name, (default, doc) in ARGUMENTS.items()] + [OpaqueFunction(function=_nodes)])
