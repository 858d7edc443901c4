"""DDS isolation fixtures for tests that talk over real DDS.

Every test that touches DDS gets

* its own ``ROS_DOMAIN_ID``, reserved machine-wide with an ``flock`` on
  ``$TMPDIR/kinetosis_ros_domain_<id>.lock`` so that parallel pytest sessions (other developers,
  CI) never share a domain while the test runs;
* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, so nothing leaves the machine;
* processes started in their own session and always stopped: SIGINT, then SIGTERM, then SIGKILL
  of the whole process group, also when the test fails or is interrupted.

Use from a test module::

    from ros_fixtures import ros_domain, ros_env, ros_processes, rclpy_context  # noqa: F401

``ros_processes.start(argv, name=...)`` returns a :class:`RosProcess`; its log (stdout+stderr)
is in ``tmp_path/<name>.log`` and is printed on failure by :meth:`RosProcess.log`.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pytest

from kinetosis_ros.processes import ManagedProcess, reserve_domain_id  # noqa: F401 (re-exported)

def isolated_ros_env(domain_id, base=None):
    """Environment for a process on ``domain_id`` that only discovers peers on this host."""
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    return env


RosProcess = ManagedProcess
"""A child process in its own process group with its output in a log file (see
kinetosis_ros.processes.ManagedProcess, which ``kinetosis graph`` uses too)."""


class ProcessSet:
    """Processes started by one test; all are stopped at teardown, whatever happened."""

    def __init__(self, env, log_dir):
        self.env = env
        self.log_dir = Path(log_dir)
        self.processes = []

    def start(self, argv, name=None):
        name = name or Path(argv[0]).name
        proc = RosProcess(argv, self.env, self.log_dir / f"{name}.log", name)
        self.processes.append(proc)
        return proc

    def python_module(self, module, *args, name=None):
        """Start ``python -m module args`` with the test's interpreter."""
        return self.start([sys.executable, "-m", module, *args], name=name or module.split(".")[-1])

    def stop_all(self):
        codes = {}
        for proc in reversed(self.processes):
            codes[proc.name] = proc.stop()
        return codes


@pytest.fixture
def ros_domain():
    """A machine-wide unique ROS domain id, held for the duration of the test."""
    domain, handle = reserve_domain_id()
    try:
        yield domain
    finally:
        handle.close()


@pytest.fixture
def ros_env(ros_domain, monkeypatch):
    """Isolated environment (also applied to this process, for in-process rclpy)."""
    env = isolated_ros_env(ros_domain)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    return env


@pytest.fixture
def ros_processes(ros_env, tmp_path):
    """Start node processes on the test's domain; every one is stopped at teardown."""
    procs = ProcessSet(ros_env, tmp_path)
    try:
        yield procs
    finally:
        procs.stop_all()


@pytest.fixture
def rclpy_context(ros_env, ros_domain):
    """An initialised rclpy context of its own on the test's domain (shut down at teardown)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        yield context
    finally:
        if context.ok():
            context.try_shutdown()


def close_node(node, context):
    """End of an in-process node test: the node's own ``close`` (flushes what it holds), its
    destruction, the context's shutdown; ``node`` may be None (its constructor failed)."""
    if node is not None:
        close = getattr(node, "close", None)
        if close:
            close()
        node.destroy_node()
    context.try_shutdown()


def spin_until(node, predicate, timeout_s, context=None):
    """Spin ``node`` until ``predicate()`` is true; returns the last value of ``predicate()``.

    The timeout only bounds a test that would otherwise hang; no assertion depends on time.
    """
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=context or node.context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + timeout_s
        while not predicate() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        return predicate()
    finally:
        executor.remove_node(node)
        executor.shutdown()


# ---------------------------------------------------------------------------------------------
# The real ros2 command line (ros2 run / node / topic / param / pkg), for tests that prove the
# nodes work with it.  The PyPI ROS 2 wheels do not include it; its pure-Python sources are in
# ../shared/vendor next to the clone (docs: that folder's README).  Absent: the tests skip.
# ---------------------------------------------------------------------------------------------
REPO_ROOT = Path(__file__).resolve().parents[1]
ROS2CLI_TARBALL = REPO_ROOT.parent / "shared" / "vendor" / "ros2cli-jazzy-src.tar.gz"
ROS2CLI_PACKAGES = ("ros2cli", "ros2pkg", "ros2run", "rrp", "ros2topic", "ros2node", "ros2param")
ROS2CLI_DEPENDENCIES = ("packaging", "psutil", "netifaces", "catkin_pkg", "pyyaml")


def _ros2_executable():
    return Path(sys.executable).with_name("ros2")


@pytest.fixture(scope="session")
def ros2_cli(tmp_path_factory):
    """Path of a working ``ros2`` executable in this interpreter's environment.

    Installs the vendored ros2cli sources into the environment once (pip, no deps for the
    vendored packages) when ``ros2`` is not there yet; skips, saying why, when the tarball is
    absent or the installation fails.
    """
    import subprocess
    import tarfile

    ros2 = _ros2_executable()
    if not ros2.exists():
        if not ROS2CLI_TARBALL.exists():
            pytest.skip(f"the real ros2 CLI is not installed and its sources are absent "
                        f"({ROS2CLI_TARBALL} not found; see ../shared/vendor/README.md)")
        src = tmp_path_factory.mktemp("ros2cli")
        with tarfile.open(ROS2CLI_TARBALL) as tar:
            tar.extractall(src, filter="data")
        pip = [sys.executable, "-m", "pip", "install", "-q"]
        steps = [pip + list(ROS2CLI_DEPENDENCIES)]
        steps += [pip + ["--no-deps", str(src / p)] for p in ROS2CLI_PACKAGES]
        for argv in steps:
            done = subprocess.run(argv, capture_output=True, text=True, timeout=600)
            if done.returncode != 0:
                pytest.skip(f"could not install the ros2 CLI ({' '.join(argv[-2:])}): "
                            f"{done.stderr.strip()[-400:]}")
    if not ros2.exists():
        pytest.skip(f"pip installed ros2cli but {ros2} does not exist")
    return ros2


# ---------------------------------------------------------------------------------------------
# The live estimator over DDS, fed IMU samples by the test (test_nodes_estimator, _cabin, _in1)
# ---------------------------------------------------------------------------------------------
class EstimatorFeed:
    """A ``kinetosis_estimator`` process on the test's domain (reliable input, 100 Hz nominal,
    plus the test's parameters) and an in-process node that publishes IMU samples to it and
    collects what it publishes: topics by :meth:`collect`, ``/diagnostics`` from
    :meth:`publish` on (subscribed last: the executor then takes the outputs of a period before
    its diagnostics, as the tests' predicates expect)."""

    def __init__(self, processes, context, node_name, params):
        from rclpy.node import Node
        from sensor_msgs.msg import Imu

        from kinetosis_ros.nodes.qos import reliable_qos

        args = ["--ros-args", "-p", "input_qos:=reliable", "-p", "sample_rate_hz:=100.0"]
        for name, value in params.items():
            args += ["-p", f"{name}:={value}"]
        self.process = processes.python_module("kinetosis_ros.nodes.kinetosis_estimator", *args,
                                               name="kinetosis_estimator")
        self.node = Node(node_name, context=context)
        self.pub = self.node.create_publisher(Imu, "imu", reliable_qos(1000))
        self.diags = []

    def collect(self, topic, on_message=None):
        """Every ``geometry_msgs/Vector3Stamped`` on ``topic`` by header stamp (ns), or handed
        to ``on_message``; returns the dict it fills."""
        from geometry_msgs.msg import Vector3Stamped

        from kinetosis_ros.io.ros_messages import stamp_to_ns
        from kinetosis_ros.nodes.qos import reliable_qos

        book = {}
        callback = on_message or (lambda msg: book.__setitem__(stamp_to_ns(msg.header.stamp),
                                                               msg))
        self.node.create_subscription(Vector3Stamped, topic, callback, reliable_qos(1000))
        return book

    def publish(self, stamps, s, w, q, frame_id="base_link"):
        """Subscribe to ``/diagnostics``, wait until the estimator subscribes, then publish
        every sample (a burst)."""
        from diagnostic_msgs.msg import DiagnosticArray

        from kinetosis_ros.io.ros_messages import build_imu, rclpy_types
        from kinetosis_ros.nodes.qos import reliable_qos

        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append,
                                      reliable_qos(100))
        assert spin_until(self.node, lambda: self.pub.get_subscription_count() >= 1, 30.0), \
            self.process.log()
        types = rclpy_types()
        for k in range(len(stamps)):
            self.pub.publish(build_imu(types, int(stamps[k]), frame_id, q[k], w[k], s[k]))
        return types

    def status(self, name, level=None):
        """The values of the newest ``/diagnostics`` status called ``name`` (at ``level``)."""
        from kinetosis_ros.io.ros_messages import level_to_int

        for d in reversed(self.diags):
            for st in d.status:
                if st.name == name and (level is None or level_to_int(st.level) == level):
                    return {kv.key: kv.value for kv in st.values}
        return None

    def spin_until(self, predicate, timeout_s):
        return spin_until(self.node, predicate, timeout_s)


@pytest.fixture
def estimator_feed(ros_processes, rclpy_context):
    """``estimator_feed(node_name, **params)`` -> :class:`EstimatorFeed`; its node is destroyed
    and the estimator stopped at teardown."""
    feeds = []

    def start(node_name, **params):
        feeds.append(EstimatorFeed(ros_processes, rclpy_context, node_name, params))
        return feeds[-1]

    try:
        yield start
    finally:
        for feed in feeds:
            feed.node.destroy_node()
