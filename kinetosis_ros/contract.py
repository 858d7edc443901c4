"""The names and constants every layer agrees on: topics, message types, frames, models,
presets, control channels, turbulence levels, gravity.

ROS-free and dependency-free, so models/, flight/, io/, nodes/, cli/, the launch file, the bench
and the tests all import the same values (docs/ros.md has the table for users).

Topic names are relative (``odom``), so a namespace moves the whole graph; :func:`absolute`
gives the name a bag records (``/odom``).  To add an output (a model, a view, a seat), add
its entry to the table it belongs to -- :data:`MODEL_TOPICS` for a kinetosis model, or
:data:`TOPIC_TYPES` for any other topic -- and every consumer (the estimator, ``kinetosis
graph``'s recorder list, the result bags, the launch file, the Foxglove layout test) sees it.
"""
from __future__ import annotations

# ---------------------------------------------------------------------------------------------
# Physical constants
# ---------------------------------------------------------------------------------------------
STANDARD_GRAVITY_MPS2 = 9.81
"""Gravity used throughout the project, m/s^2 (SPEC §1; the paper's value, not 9.80665)."""

NS_PER_S = 1_000_000_000

# ---------------------------------------------------------------------------------------------
# Frames (REP-103)
# ---------------------------------------------------------------------------------------------
FRAME_WORLD = "odom"        # ENU
FRAME_BODY = "base_link"    # FLU (= head frame E of SPEC §1)
WORLD_FRAMES = ("odom", "map", "world", "earth")
"""frame_ids accepted as a world (ENU) frame on input."""

# ---------------------------------------------------------------------------------------------
# Names of models, designs, control channels, turbulence levels
# ---------------------------------------------------------------------------------------------
MODEL_NAMES = ("nonlinear", "linear")
"""Kinetosis models run by the estimator and the scorer (models.pipeline.make_model)."""

IN1_MODEL = "in1"
"""The published IN1 6-DOF SVC model (Inoue, Liu & Wada 2023): MSI (%) instead of FMSS."""

SCORED_MODEL_NAMES = MODEL_NAMES + (IN1_MODEL,)
"""Models ``kinetosis score`` can run (``--model in1|all`` adds IN1)."""

PRESET_NAMES = ("ads33", "new", "aggressive")
"""ACAH design presets of the paper (flight.design.design_preset)."""

CONTROL_NAMES = ("collective", "lateral", "longitudinal", "pedal")
"""Control channels, % of stick travel (sensor_msgs/JointState names on ``controls``)."""

COMMAND_NAMES = ("w", "phi", "theta", "psi")
"""ACAH command channels (sensor_msgs/JointState names on ``command``): m/s, rad."""

AXES = ("heave", "roll", "pitch", "yaw")
"""Decoupled ACAH axes, in the order of COMMAND_NAMES."""

TURBULENCE_LEVELS = ("none", "light", "medium", "heavy")
"""CETI turbulence levels (flight.turbulence.ceti_table)."""

# ---------------------------------------------------------------------------------------------
# Message types (rosbag2 / rosbags spelling pkg/msg/Type)
# ---------------------------------------------------------------------------------------------
CLOCK = "rosgraph_msgs/msg/Clock"
ODOMETRY = "nav_msgs/msg/Odometry"
IMU = "sensor_msgs/msg/Imu"
ACCEL_STAMPED = "geometry_msgs/msg/AccelStamped"
ACCEL_WITH_COVARIANCE_STAMPED = "geometry_msgs/msg/AccelWithCovarianceStamped"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
DIAGNOSTIC_STATUS = "diagnostic_msgs/msg/DiagnosticStatus"
KEY_VALUE = "diagnostic_msgs/msg/KeyValue"
FLOAT64 = "std_msgs/msg/Float64"

DIAG_OK, DIAG_WARN, DIAG_ERROR, DIAG_STALE = 0, 1, 2, 3
"""Diagnostic levels (diagnostic_msgs/DiagnosticStatus constants) as plain ints."""

# ---------------------------------------------------------------------------------------------
# Topics (relative names; see docs/ros.md)
# ---------------------------------------------------------------------------------------------
TOPIC_CLOCK = "/clock"
TOPIC_ODOM = "odom"
TOPIC_IMU = "imu"
TOPIC_ACCEL = "accel"
TOPIC_CONTROLS = "controls"
TOPIC_COMMAND = "command"
TOPIC_DIAGNOSTICS = "/diagnostics"

MODEL_TOPICS = {
    "conflict": ("kinetosis/conflict/{model}", VECTOR3_STAMPED),
    "fmss": ("kinetosis/fmss/{model}", VECTOR3_STAMPED),
}
"""Per-model outputs of the estimator (and of ``kinetosis score --out`` result bags):
conflict dv in base_link (m/s^2); FMSS in x, |dv| in y, the Hill drive ``P h`` in z."""

MSI_TOPIC = ("kinetosis/msi/{model}", VECTOR3_STAMPED)
"""IN1's score output (``kinetosis score --out`` result bags): MSI (%) in x, |dv| in y, the
Hill drive ``P h`` (P = 85 %) in z; its conflict goes to ``kinetosis/conflict/in1``."""


def model_topic(kind, model):
    """Relative topic of output ``kind`` (``conflict`` or ``fmss``) of kinetosis ``model``."""
    return MODEL_TOPICS[kind][0].format(model=model)


def score_topic(model):
    """Relative topic of a model's score: ``kinetosis/fmss/<model>``, IN1 ``kinetosis/msi/in1``."""
    return MSI_TOPIC[0].format(model=model) if model == IN1_MODEL else model_topic("fmss", model)


TOPIC_CONFLICT = {m: model_topic("conflict", m) for m in MODEL_NAMES}
TOPIC_FMSS = {m: model_topic("fmss", m) for m in MODEL_NAMES}


SEAT_TOPICS = {
    "fmss": ("kinetosis/seats/{seat}/fmss/{model}", VECTOR3_STAMPED),
}
"""Per-seat outputs of the estimator with a cabin (parameter ``cabin_file``; the seat names come
from the cabin file, so these topics are not in :data:`TOPIC_TYPES`): FMSS of the seat in x,
|dv| in y, the Hill drive ``P h`` in z, as :data:`MODEL_TOPICS` ``fmss``."""


def seat_topic(seat, model, kind="fmss"):
    """Relative topic of output ``kind`` of kinetosis ``model`` at seat ``seat``."""
    return SEAT_TOPICS[kind][0].format(seat=seat, model=model)


def seat_topics(seats, models=MODEL_NAMES):
    """``{absolute topic: type}`` of every seat output of a cabin (seat names)."""
    return {absolute(seat_topic(seat, m, kind)): msgtype for kind, (_, msgtype) in
            SEAT_TOPICS.items() for seat in seats for m in models}


def absolute(topic):
    """The topic as a node in the root namespace resolves it (``odom`` -> ``/odom``)."""
    return topic if topic.startswith("/") else "/" + topic


TOPIC_TYPES = {
    TOPIC_CLOCK: CLOCK,
    TOPIC_ODOM: ODOMETRY,
    TOPIC_IMU: IMU,
    TOPIC_ACCEL: ACCEL_STAMPED,
    TOPIC_CONTROLS: JOINT_STATE,
    TOPIC_COMMAND: JOINT_STATE,
    **{model_topic(kind, m): msgtype for kind, (_, msgtype) in MODEL_TOPICS.items()
       for m in MODEL_NAMES},
    TOPIC_DIAGNOSTICS: DIAGNOSTIC_ARRAY,
}
"""Every topic of the closed-loop graph (relative name) and its message type."""


def graph_topics():
    """``{absolute topic: type}`` of the graph: what ``kinetosis graph`` and the launch file
    tell the recorder to subscribe at start (docs/ros.md has the full table)."""
    return {absolute(topic): msgtype for topic, msgtype in TOPIC_TYPES.items()}
