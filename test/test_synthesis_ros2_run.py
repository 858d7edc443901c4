"""The synthesised gains fly through the real ROS 2 command line (issue 11):
``kinetosis synthesize --out gains.yaml`` then
``ros2 run kinetosis_ros acah_controller --ros-args --params-file gains.yaml`` (the vendored
ros2cli, see ros_fixtures.ros2_cli; skipped with the reason when absent).

Two proofs that the file took effect in the running node: ``ros2 param get`` returns the
synthesised kp/ki/kd of every axis, and the controls the node publishes for a known odometry
state equal those of the synthesised design's own control law (the flight core's
:class:`~kinetosis_ros.flight.sampled.DiscreteACAH` built from the synthesis JSON), and differ
from the preset's.  Isolated: its own ROS domain, LOCALHOST discovery, the process group
stopped with Ctrl-C at teardown (ros_fixtures.ros_processes).
"""
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from ros_fixtures import (rclpy_context, ros2_cli, ros_domain, ros_env,  # noqa: F401
                          ros_processes, spin_until)

RATE_HZ = 100.0
STATE = {"euler_frd_rad": (0.04, -0.03, 0.02), "linear_flu": (0.5, -0.2, 0.1),
         "angular_flu": (0.02, 0.05, -0.01)}
"""A known odometry state: phi, theta, psi (FRD in NED, rad), body velocity and rates (FLU)."""
N_SAMPLES = 5


@pytest.fixture(scope="module")
def synthesised(tmp_path_factory):
    """A short synthesis (pitch free, a few generations, one 60 s seed): the claim is about the
    parameter path, not the optimum.  Returns (its JSON, the gains.yaml path)."""
    tmp = tmp_path_factory.mktemp("synth")
    out = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", "synthesize",
                          "--free", "pitch", "--maxiter", "3", "--seeds", "1", "--duration", "60",
                          "--out", "gains.yaml", "--json"],
                         capture_output=True, text=True, timeout=600, cwd=tmp)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout), tmp / "gains.yaml"


def _ros2_env(env):
    """The test's isolated environment with this venv as an ament prefix (ros2 run finds
    kinetosis_ros there: scripts/bootstrap.sh ran ``kinetosis ros-install``)."""
    prefix = Path(sys.prefix)
    if not (prefix / "share" / "ament_index" / "resource_index" / "packages" /
            "kinetosis_ros").exists() or not (prefix / "lib" / "kinetosis_ros" /
                                               "acah_controller").exists():
        pytest.skip(f"kinetosis_ros is not installed as an ament package in {prefix} "
                    "(run scripts/bootstrap.sh or kinetosis ros-install)")
    out = dict(env)
    out["AMENT_PREFIX_PATH"] = str(prefix) + (
        ":" + env["AMENT_PREFIX_PATH"] if env.get("AMENT_PREFIX_PATH") else "")
    return out


def _param_values(ros2_cli, env, name):
    done = subprocess.run([str(ros2_cli), "param", "get", "--no-daemon", "--timeout", "30",
                           "/acah_controller", name], env=env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, (done.stdout, done.stderr)
    inside = re.search(r"\[(.*)\]", done.stdout)
    assert inside, done.stdout
    return [float(v) for v in inside.group(1).split(",")]


def _expected_controls(doc, preset):
    """The controls of the synthesised design's own discrete law (or the preset's) for
    N_SAMPLES samples of STATE, command 0."""
    from kinetosis_ros.contract import AXES
    from kinetosis_ros.flight.acah import Gains
    from kinetosis_ros.flight.design import ACAHDesign, design_preset
    from kinetosis_ros.flight.sampled import DiscreteACAH
    from kinetosis_ros.models.frames import (body_state_from_odometry_scalar,
                                             quaternion_enu_flu_from_euler)

    base = design_preset(preset)
    design = base
    if doc is not None:
        gains = {a: Gains(doc["design"][a]["kp"], doc["design"][a]["ki"],
                          doc["design"][a]["kd"], doc["design"][a]["tf_s"]) for a in AXES}
        design = ACAHDesign(name="synthesised", targets_rad_s=base.targets_rad_s, gains=gains,
                            decoupling=base.decoupling, plant=base.plant)
    q = quaternion_enu_flu_from_euler(*STATE["euler_frd_rad"])
    x = body_state_from_odometry_scalar(STATE["linear_flu"], STATE["angular_flu"], q)
    law = DiscreteACAH(design, 1.0 / RATE_HZ)
    return np.array([law.step(x, np.zeros(4)) for _ in range(N_SAMPLES)]), q


def test_ros2_run_with_the_synthesised_params_file_flies_the_synthesised_gains(
        synthesised, ros2_cli, ros_processes, rclpy_context, ros_env):
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from kinetosis_ros.contract import AXES
    from kinetosis_ros.io.ros_messages import build_odometry, rclpy_types, stamp_to_ns
    from kinetosis_ros.nodes.qos import reliable_qos

    doc, params_file = synthesised
    ros = yaml.safe_load(params_file.read_text())["acah_controller"]["ros__parameters"]
    env = _ros2_env(ros_env)
    ros_processes.env = env
    ctrl = ros_processes.start([str(ros2_cli), "run", "kinetosis_ros", "acah_controller",
                                "--ros-args", "--params-file", str(params_file),
                                "-p", f"rate_hz:={RATE_HZ}"], name="acah_controller")

    node = Node("test_synthesis_ros2_run", context=rclpy_context)
    pub = node.create_publisher(Odometry, "odom", reliable_qos(100))
    got = []
    node.create_subscription(JointState, "controls",
                             lambda m: got.append((stamp_to_ns(m.header.stamp),
                                                   list(m.position))), reliable_qos(100))
    assert spin_until(node, lambda: pub.get_subscription_count() >= 1 and
                      node.count_publishers("controls") >= 1, 90.0), ctrl.log()

    # ros2 param get: the running node holds the synthesised gains of every axis
    for name in ("kp", "ki", "kd"):
        values = _param_values(ros2_cli, env, name)
        assert values == pytest.approx([doc["design"][a][name] for a in AXES], rel=1e-12), name
        assert values == pytest.approx(ros[name], rel=1e-12)
    preset = ros["preset"]
    assert preset == "aggressive"                       # the PID structure of the synthesis

    # the controls it publishes for a known state are the synthesised law's
    expected, q = _expected_controls(doc, preset)
    preset_controls, _ = _expected_controls(None, preset)
    types = rclpy_types()
    stamps = [1_000_000_000 + k * int(1e9 / RATE_HZ) for k in range(N_SAMPLES)]
    for stamp in stamps:
        pub.publish(build_odometry(types, stamp, (0.0, 0.0, 10.0), q, STATE["linear_flu"],
                                   STATE["angular_flu"]))
    assert spin_until(node, lambda: len(got) >= N_SAMPLES, 60.0), (got, ctrl.log())
    answers = dict(got)
    published = np.array([answers[s] for s in stamps])
    np.testing.assert_allclose(published, expected, rtol=1e-9, atol=1e-9)
    assert np.abs(preset_controls - expected).max() > 1e-3 * np.abs(expected).max(), \
        "the synthesised gains do not change the controls: the test would not see the file"
    node.destroy_node()
