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
