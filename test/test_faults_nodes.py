"""Fault suite, node side (issue 14): the real node processes over real DDS, hit by signals,
kills and hostile input.

* Recorder crash safety: SIGINT, SIGTERM and SIGKILL at seeded random moments while the
  real-time graph streams ~900 messages/s.  An independent subscriber (this test process,
  its own DDS participant) logs every message it receives with its arrival time; every one
  received more than one flush period before the signal must be in the bag (counted by
  topic and header stamp), the bag opens with rosbags and with the mcap library, and a
  SIGINT/SIGTERM stop takes less than 2 s.
* Node faults: every node exits 0 within 2 s of SIGINT/SIGTERM with data flowing, without a
  traceback; Ctrl-C during start-up (imports, numba compiling from an empty cache); the
  estimator, the controller and the plant killed and restarted mid-run: the loop recovers,
  and while the controller's input is stale it holds neutral controls with an ERROR
  diagnostic.
* Input faults into the live estimator (see test_faults_estimator_input.py).

Each case is recorded in the fault figures printed at the end of the session (conftest).
Timings are checked against the 2 s contract; the load average of the machine is recorded
with each case (2-core machines shared by several developers).
"""
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import record_case
from ros_fixtures import isolated_ros_env, reserve_domain_id

pytestmark = pytest.mark.faults

FLUSH_PERIOD_S = 0.5          # the recorder's default flush period
STOP_CONTRACT_S = 2.0         # the clean-stop contract of issue 14


def stop_limit_s():
    """The 2 s contract, with a margin on an overloaded machine: x1 up to a load average of
    2 per core, growing to x2 at 4 per core (other developers' jobs on the 2 shared cores);
    the old recorder's 5.25 s and the interpreter's exit fail it at any load."""
    per_core = os.getloadavg()[0] / (os.cpu_count() or 1)
    return STOP_CONTRACT_S * min(2.0, max(1.0, per_core / 2.0))
NODES = ("plant_sim", "acah_controller", "kinetosis_estimator")


def _load():
    return "load %.1f" % os.getloadavg()[0]


# ---------------------------------------------------------------------------------------------
# Harness: the graph's nodes with the graph's parameters, an independent subscriber
# ---------------------------------------------------------------------------------------------
def graph_args(**overrides):
    """The options of `kinetosis graph` for a real-time graph that runs until stopped.

    Parsed by the command's own parser, so an option the graph gains later (``--view``) has its
    default here too instead of an AttributeError in ``node_params``."""
    from kinetosis_ros.cli.main import build_parser

    args = build_parser("graph").parse_args(["graph", "--duration", "0", "--rate", "100",
                                             "--preset", "new", "--seed", "1",
                                             "--turbulence", "medium"])
    for name, value in overrides.items():
        setattr(args, name, value)
    return args


class Graph:
    """Node processes of one test on a domain of its own; all stopped (groups) at teardown."""

    def __init__(self, tmp_path):
        self.domain, self._lock = reserve_domain_id()
        self.env = isolated_ros_env(self.domain)
        self.tmp = Path(tmp_path)
        self.procs = {}
        self.args = graph_args()

    def start(self, name, params=None, log_name=None, env=None):
        from kinetosis_ros.cli.graph import NODE_MODULE, node_params
        from kinetosis_ros.processes import ManagedProcess, node_command

        if params is None:
            values = node_params(self.args, name, self.tmp / "unused_bag")
            if name == "plant_sim":     # start when the controller and one IMU reader are up
                values["wait_subscribers"] = ["odom:1", "imu:1"]
        else:
            values = params
        log_name = log_name or name
        argv = node_command(NODE_MODULE.format(name), values)
        proc = ManagedProcess(argv, env or self.env, self.tmp / f"{log_name}.log", log_name)
        self.procs[log_name] = proc
        return proc

    def recorder(self, bag, name="recorder"):
        from kinetosis_ros.cli.graph import node_params

        params = node_params(self.args, "recorder", bag)
        params["flush_period_s"] = FLUSH_PERIOD_S
        params["drain_max_s"] = 1.0     # the node's default, not the graph's "write it all"
        return self.start("recorder", params, log_name=name)

    def close(self):
        from kinetosis_ros.processes import stop_processes

        try:
            stop_processes(list(self.procs.values()), timeout=5.0)
            left = processes_on_domain(self.domain)
            assert not left, f"processes left on domain {self.domain}: {left}"
        finally:
            self._lock.close()


class Probe:
    """The independent subscriber: every graph topic, reliable, raw; logs
    ``(monotonic ns at arrival, topic, header stamp ns)``.  Its own context (DDS participant),
    spun in a thread."""

    def __init__(self, domain, topics=None):
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node

        from kinetosis_ros.cli.graph import GRAPH_TOPICS
        from kinetosis_ros.io.ros_messages import message_class
        from kinetosis_ros.nodes.qos import reliable_qos

        self.rows = []
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node("fault_probe", context=self.context)
        self.topics = dict(topics or GRAPH_TOPICS)
        self.subscriptions = {}
        for topic, msgtype in self.topics.items():
            self.subscriptions[topic] = self.node.create_subscription(
                message_class(msgtype), topic, self._callback(topic), reliable_qos(10000),
                raw=True)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _callback(self, topic):
        """Log the message and everything else queued on the topic (one executor cycle per
        message would make the probe itself fall behind a burst)."""
        from kinetosis_ros.io.cdr import cdr_header_stamp_ns

        rows = self.rows

        def on_message(data):
            now = time.monotonic_ns()
            rows.append((now, topic, cdr_header_stamp_ns(data), data))
            sub = self.subscriptions[topic]
            while True:
                taken = sub.handle.take_message(sub.msg_type, True)
                if taken is None:
                    return
                rows.append((time.monotonic_ns(), topic, cdr_header_stamp_ns(taken[0]),
                             taken[0]))
        return on_message

    def _spin(self):
        from rclpy.executors import SingleThreadedExecutor

        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self.node)
        while not self._stop:
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()

    def count(self, topic):
        return sum(1 for r in list(self.rows) if r[1] == topic)

    def wait_for(self, predicate, timeout_s, what):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.05)
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")

    def close(self):
        self._stop = True
        self._thread.join(timeout=5)
        self.node.destroy_node()
        self.context.try_shutdown()


def decode(msgtype, data):
    from rclpy.serialization import deserialize_message

    from kinetosis_ros.io.ros_messages import message_class

    return deserialize_message(data, message_class(msgtype))


def diagnostics_of(probe, name, since_ns=0):
    """``[(arrival ns, level, message, values)]`` of the status ``name`` on /diagnostics."""
    from kinetosis_ros.io.ros_messages import level_to_int

    out = []
    for mono, topic, _, data in list(probe.rows):
        if topic != "/diagnostics" or mono < since_ns:
            continue
        for st in decode("diagnostic_msgs/msg/DiagnosticArray", data).status:
            if st.name == name:
                out.append((mono, level_to_int(st.level), st.message,
                            {kv.key: kv.value for kv in st.values}))
    return out


def stopped_within(proc, t_signal, limit_s):
    """Wait for ``proc``; ``(exit code, seconds from the signal)`` (code None if still up)."""
    return wait_all({proc.name: proc}, t_signal, limit_s)[proc.name]


def wait_all(procs, t_signal, limit_s):
    """Poll the processes every 10 ms until all ended (or ``limit_s`` + 10 s passed);
    ``{name: (exit code, seconds from the signal to the exit)}``."""
    out = {}
    deadline = t_signal + limit_s + 10.0
    while len(out) < len(procs) and time.monotonic() < deadline:
        for name, p in procs.items():
            if name not in out and p.poll() is not None:
                out[name] = (p.poll(), time.monotonic() - t_signal)
        time.sleep(0.01)
    return {name: out.get(name, (None, None)) for name in procs}


def assert_clean_log(proc):
    log = proc.log()
    for bad in ("Traceback", "[FATAL]", "Exception in", "RCLError", "context is invalid"):
        assert bad not in log, f"{proc.name}: {bad!r} in its log:\n{proc.tail(30)}"


def processes_on_domain(domain):
    """pids of this user's processes whose environment has ROS_DOMAIN_ID=domain (orphans)."""
    found = []
    needle = f"ROS_DOMAIN_ID={domain}".encode()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if needle in (entry / "environ").read_bytes().split(b"\0"):
                found.append(int(entry.name))
        except OSError:
            continue
    return found


@pytest.fixture
def graph(tmp_path):
    g = Graph(tmp_path)
    try:
        yield g
    finally:
        g.close()


@pytest.fixture
def streaming_graph(graph):
    """plant_sim (real time, until stopped), acah_controller and the estimator, data flowing,
    with the probe listening."""
    probe = Probe(graph.domain)
    try:
        for name in ("kinetosis_estimator", "acah_controller", "plant_sim"):
            graph.start(name)
        probe.wait_for(lambda: probe.count("/kinetosis/fmss/nonlinear") > 100
                       and probe.count("/controls") > 100, 90.0,
                       "the graph to stream (fmss, controls)\n"
                       + "\n".join(p.tail(5) for p in graph.procs.values()))
        yield graph, probe
    finally:
        probe.close()


# ---------------------------------------------------------------------------------------------
# Recorder crash safety
# ---------------------------------------------------------------------------------------------
def bag_contents(bag, killed):
    """``{(topic, header stamp)}`` of a bag, after repairing it when the recorder was killed;
    opened with rosbags and, independently, counted with the mcap library."""
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from kinetosis_ros.io.cdr import cdr_header_stamp_ns

    if killed:
        out = subprocess.run([sys.executable, "-m", "kinetosis_ros.nodes.recorder", "--repair",
                              str(bag)], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
    keys = set()
    with AnyReader([Path(bag)]) as reader:
        n_rosbags = 0
        for conn, _, raw in reader.messages():
            keys.add((conn.topic, cdr_header_stamp_ns(raw)))
            n_rosbags += 1
    with open(next(Path(bag).glob("*.mcap")), "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count == n_rosbags
    return keys


@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL],
                         ids=["SIGINT", "SIGTERM", "SIGKILL"])
def test_recorder_keeps_everything_received_before_the_last_flush(streaming_graph, tmp_path,
                                                                   sig, seed):
    graph, probe = streaming_graph
    bag = tmp_path / f"bag_{sig.name}_{seed}"
    rec = graph.recorder(bag, name=f"recorder_{seed}")
    mcap = bag / f"{bag.name}.mcap"
    probe.wait_for(lambda: mcap.exists() and mcap.stat().st_size > 100_000, 60.0,
                   f"the recorder to write\n{rec.tail()}")
    time.sleep(random.Random(seed * 7 + sig).uniform(0.5, 4.0))   # a random moment
    t_signal_ns = time.monotonic_ns()
    t_signal = time.monotonic()
    rec.signal(sig)
    code, stop_s = stopped_within(rec, t_signal, stop_limit_s())
    load = _load()
    in_bag = bag_contents(bag, killed=sig == signal.SIGKILL)
    first = {}
    for topic, stamp in in_bag:
        first[topic] = min(first.get(topic, stamp), stamp)
    cutoff = t_signal_ns - int(FLUSH_PERIOD_S * 1e9)
    expected = {(topic, stamp) for mono, topic, stamp, _ in list(probe.rows)
                if mono < cutoff and topic in first and stamp >= first[topic]}
    lost = expected - in_bag
    clean = sig != signal.SIGKILL
    survived = not lost and (not clean or (code == 0 and stop_s < stop_limit_s()))
    record_case("recorder crash safety", f"{sig.name} seed {seed}", survived, len(lost),
                 f"{len(expected)} messages received by the probe before the flush period, "
                 f"{len(lost)} missing" + (f", stopped in {stop_s:.2f} s" if clean else "")
                 + f", {load}")
    assert len(expected) > 500, "too little data to judge"
    assert not lost, f"{len(lost)} of {len(expected)} lost, e.g. {sorted(lost)[:5]}"
    if clean:
        assert code == 0, rec.log()
        assert stop_s < stop_limit_s(), f"stop took {stop_s:.2f} s ({load})"
        assert (bag / "metadata.yaml").exists()
        assert_clean_log(rec)


def test_recorder_keeps_up_with_a_burst_on_one_topic(graph, tmp_path):
    """The root cause of the lost seconds: a topic that arrives in a burst (the estimator
    catching up after a stall publishes thousands of outputs at once) while the others stay
    steady.  rclpy's executor takes one message per subscription per wait cycle, so the burst
    drained at ~1000 messages/s while every steady topic looked current; SIGKILL then lost
    what was still queued.  The recorder must have the whole burst on disk one flush period
    after it arrived (the old one had 1111 of 3000 after 1 s on this machine)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from sensor_msgs.msg import Imu

    from kinetosis_ros.nodes.qos import reliable_qos
    from kinetosis_ros.processes import ManagedProcess, node_command

    steady = [f"/steady{i}" for i in range(8)]
    topics = {t: "sensor_msgs/msg/Imu" for t in [*steady, "/burst"]}
    bag = tmp_path / "bag"
    rec = ManagedProcess(node_command("kinetosis_ros.nodes.recorder", {
        "output": str(bag), "stamp_source": "header", "qos_depth": 10000,
        "flush_period_s": FLUSH_PERIOD_S, "topic_types": [f"{t}={m}" for t, m in topics.items()]}),
        graph.env, tmp_path / "recorder.log", "recorder")
    graph.procs["recorder"] = rec
    probe = Probe(graph.domain, topics)
    context = Context()
    rclpy.init(context=context, domain_id=graph.domain)
    try:
        node = Node("burst_source", context=context)
        pubs = {t: node.create_publisher(Imu, t, reliable_qos(10000)) for t in topics}
        probe.wait_for(lambda: all(p.get_subscription_count() >= 2 for p in pubs.values()),
                       60.0, f"the recorder to subscribe\n{rec.tail()}")
        msg = Imu()
        start, k, burst_at = time.monotonic(), 0, None
        margin = stop_limit_s() / STOP_CONTRACT_S     # 1, up to 2 on an overloaded machine
        while burst_at is None or time.monotonic() < burst_at + 2 * FLUSH_PERIOD_S * margin:
            time.sleep(max(0.0, start + k * 0.01 - time.monotonic()))
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(10**12 + k * 10_000_000, 10**9)
            for t in steady:
                pubs[t].publish(msg)
            if k == 200:
                for j in range(3000):
                    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(2 * 10**12 + j, 10**9)
                    pubs["/burst"].publish(msg)
                burst_at = time.monotonic()
            k += 1
        t_kill = time.monotonic_ns()
        rec.signal(signal.SIGKILL)
        rec.wait(timeout=10)
        node.destroy_node()
    finally:
        context.try_shutdown()
        probe.close()
    in_bag = bag_contents(bag, killed=True)
    cutoff = t_kill - int(FLUSH_PERIOD_S * 1e9)
    expected = {(t, stamp) for mono, t, stamp, _ in probe.rows if mono < cutoff}
    burst = {key for key in expected if key[0] == "/burst"}
    lost = expected - in_bag
    record_case("recorder crash safety", "SIGKILL 1-2 s after a 3000-message burst on one topic",
                 not lost, len(lost), f"{len(burst)} burst messages received by the probe in "
                 f"time, {len(burst - in_bag)} missing, {_load()}")
    assert len(burst) == 3000
    assert not lost, f"{len(lost)} lost ({len(burst - in_bag)} of the burst)"


# ---------------------------------------------------------------------------------------------
# Node faults: signals with data flowing, Ctrl-C during start-up, kill and restart
# ---------------------------------------------------------------------------------------------
def _write_replay_bag(path, n=6000, rate_hz=100.0):
    """A bag of ``n`` IMU samples on /replay/imu (long enough to be playing when stopped)."""
    from kinetosis_ros.io.cdr import imu_cdr_from_arrays
    from kinetosis_ros.io.recording import BagWriter

    import numpy as np

    writer = BagWriter(path)
    writer.add_topic("/replay/imu", "sensor_msgs/msg/Imu")
    stamps = np.arange(n, dtype=np.int64) * int(1e9 / rate_hz)
    messages = imu_cdr_from_arrays(stamps, "base_link", np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
                                   np.zeros((n, 3)), np.tile([0.0, 0.0, 9.81], (n, 1)))
    for stamp, data in zip(stamps, messages):
        writer.write("/replay/imu", int(stamp), data)
    writer.close()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_every_node_exits_0_within_2s_with_data_flowing(streaming_graph, tmp_path, sig):
    graph, probe = streaming_graph
    replay = tmp_path / "replay"
    _write_replay_bag(replay)
    graph.start("bag_player", {"bag": str(replay), "topics": ["/replay/imu"]})
    graph.recorder(tmp_path / "bag")
    probe.node.create_subscription  # the probe already listens to the graph's topics
    from kinetosis_ros.io.ros_messages import message_class
    from kinetosis_ros.nodes.qos import reliable_qos

    seen = []
    probe.node.create_subscription(message_class("sensor_msgs/msg/Imu"), "/replay/imu",
                                   lambda m: seen.append(1), reliable_qos(1000))
    probe.wait_for(lambda: len(seen) > 100, 60.0, "the bag player to play")
    time.sleep(random.Random(sig).uniform(0.2, 1.0))
    t_signal = time.monotonic()
    for proc in graph.procs.values():        # all at once, as a launcher's Ctrl-C does
        proc.signal(sig)
    results = wait_all(graph.procs, t_signal, stop_limit_s())
    load = _load()
    for name, (code, stop_s) in results.items():
        ok = code == 0 and stop_s is not None and stop_s < stop_limit_s()
        record_case("node signals", f"{name} {sig.name}", ok, None,
                     f"exit {code} after {stop_s:.2f} s, {load}" if stop_s else "did not stop")
    for name, (code, stop_s) in results.items():
        proc = graph.procs[name]
        assert code == 0, f"{name} exit {code}:\n{proc.tail(30)}"
        assert stop_s < stop_limit_s(), f"{name} took {stop_s:.2f} s ({load})"
        assert_clean_log(proc)


@pytest.mark.parametrize("delay_s", [0.3, 1.5, 4.0])
def test_ctrl_c_during_start_up_exits_0_at_once(graph, tmp_path, delay_s):
    """The estimator with an empty numba cache (a fresh install compiles its kernels): SIGINT
    during the imports, the compilation or the node's construction ends it at once, exit 0."""
    env = dict(graph.env, NUMBA_CACHE_DIR=str(tmp_path / "numba_cache"))
    est = graph.start("kinetosis_estimator", env=env)
    time.sleep(delay_s)
    up = est.poll() is None
    t_signal = time.monotonic()
    est.signal(signal.SIGINT)
    code, stop_s = stopped_within(est, t_signal, stop_limit_s())
    phase = "spinning" if "spinning with" in est.log() else "starting"
    ok = up and code == 0 and stop_s is not None and stop_s < stop_limit_s()
    record_case("node signals", f"estimator SIGINT {delay_s:g} s after start ({phase})", ok,
                 None, f"exit {code} after {stop_s:.2f} s, {_load()}" if stop_s else "hung")
    assert up, est.log()
    assert code == 0, est.log()
    assert stop_s < stop_limit_s(), f"took {stop_s:.2f} s ({_load()})"
    assert_clean_log(est)


def _installed_launchers():
    """The two other ways a node process starts: the console script pip/colcon generate
    (``<venv>/bin/<node>``) and the ``lib/kinetosis_ros/<node>`` wrapper ``ros2 run`` starts."""
    prefix = Path(sys.prefix)
    return {"console script": prefix / "bin" / "kinetosis_estimator",
            "ros2 run wrapper": prefix / "lib" / "kinetosis_ros" / "kinetosis_estimator"}


@pytest.mark.parametrize("launcher", sorted(_installed_launchers()))
def test_ctrl_c_during_start_up_of_installed_executables_exits_0(graph, tmp_path, launcher):
    """The console scripts and the ros2-run wrappers import the node module as a library, so
    the module's own start-up guard does not apply: they start through nodes.entry, which
    guards the import.  SIGINT 1 s after start (imports, numba compiling from an empty cache)."""
    from kinetosis_ros.cli.graph import node_params
    from kinetosis_ros.processes import ManagedProcess, node_command

    path = _installed_launchers()[launcher]
    if not path.exists():
        pytest.skip(f"{path} not installed (run scripts/bootstrap.sh or kinetosis ros-install)")
    argv = node_command("kinetosis_ros.nodes.kinetosis_estimator",
                        node_params(graph.args, "kinetosis_estimator", tmp_path / "unused"))
    argv = [str(path), *argv[3:]]           # in place of "python -m module"
    env = dict(graph.env, NUMBA_CACHE_DIR=str(tmp_path / "numba_cache"))
    est = ManagedProcess(argv, env, tmp_path / "est.log", "kinetosis_estimator")
    graph.procs[f"est_{launcher}"] = est
    time.sleep(1.0)
    up = est.poll() is None
    t_signal = time.monotonic()
    est.signal(signal.SIGINT)
    code, stop_s = stopped_within(est, t_signal, stop_limit_s())
    ok = up and code == 0 and stop_s is not None and stop_s < stop_limit_s()
    record_case("node signals", f"estimator SIGINT 1 s after start ({launcher})", ok, None,
                f"exit {code} after {stop_s:.2f} s, {_load()}" if stop_s else "hung")
    assert up, est.log()
    assert code == 0, est.log()
    assert "Traceback" not in est.log() and "KeyboardInterrupt" not in est.log(), est.log()
    assert_clean_log(est)


def test_estimator_killed_and_restarted_mid_run_recovers(streaming_graph):
    graph, probe = streaming_graph
    est = graph.procs["kinetosis_estimator"]
    plant_stale_before = graph.procs["plant_sim"].log().count("no control input")
    est.signal(signal.SIGKILL)
    est.wait(timeout=10)
    t_restart = time.monotonic_ns()
    graph.start("kinetosis_estimator", log_name="kinetosis_estimator_2")

    def fmss_again():
        return any(mono > t_restart and topic == "/kinetosis/fmss/nonlinear"
                   for mono, topic, _, _ in list(probe.rows))
    probe.wait_for(fmss_again, 60.0, "the restarted estimator's output")
    # The controller and the plant did not notice: the plant never went without control input
    # for its controls_timeout_s (0.5 s; it would log that and fly neutral controls), the
    # controller lives, and /controls kept arriving at the probe.  The arrival gap is bounded
    # loosely (2 s, against a restart of ~4 s): it includes the probe's own scheduling, and on a
    # loaded 2-core VM the restarting estimator's imports starve the test process too (0.53 s
    # once in CI, at load 2.7, while the plant noticed nothing).
    rows = [(mono, stamp) for mono, topic, stamp, _ in list(probe.rows) if topic == "/controls"]
    arrival_gap = max(b[0] - a[0] for a, b in zip(rows, rows[1:]))
    stamp_gap = max(b[1] - a[1] for a, b in zip(rows, rows[1:]))
    plant_noticed = graph.procs["plant_sim"].log().count("no control input") > plant_stale_before
    ok = (not plant_noticed and arrival_gap < 2e9
          and graph.procs["acah_controller"].poll() is None)
    record_case("node kill/restart", "estimator SIGKILL + restart", ok, None,
                 f"output back after {(time.monotonic_ns() - t_restart) * 1e-9:.1f} s, "
                 f"largest /controls gap {arrival_gap * 1e-9:.2f} s at the probe, "
                 f"{stamp_gap * 1e-9:.2f} s in its stamps, plant "
                 f"{'noticed' if plant_noticed else 'never without controls'}, {_load()}")
    assert ok, graph.procs["plant_sim"].log()
    assert_clean_log(graph.procs["kinetosis_estimator_2"])


def test_controller_killed_plant_holds_neutral_then_loop_recovers(streaming_graph):
    """Controller gone: the plant flies the trim (neutral controls) instead of the last answer;
    a restarted controller closes the loop again."""
    graph, probe = streaming_graph
    ctl = graph.procs["acah_controller"]
    ctl.signal(signal.SIGKILL)
    ctl.wait(timeout=10)
    plant = graph.procs["plant_sim"]
    probe.wait_for(lambda: "neutral controls" in plant.log(), 10.0, "the plant's fail-safe")
    t_restart = time.monotonic_ns()
    graph.start("acah_controller", log_name="acah_controller_2")

    def controls_again():
        return sum(1 for mono, topic, _, _ in list(probe.rows)
                   if mono > t_restart and topic == "/controls") > 50
    probe.wait_for(controls_again, 60.0, "the restarted controller's output")
    assert "control input active" in plant.log().split("neutral controls")[-1]
    record_case("node kill/restart", "controller SIGKILL + restart", True, None,
                 f"plant held neutral controls, loop closed again, {_load()}")
    assert plant.poll() is None
    assert_clean_log(graph.procs["acah_controller_2"])


def test_plant_killed_controller_holds_neutral_with_error_then_recovers(streaming_graph):
    """Odometry stale: the controller publishes neutral controls and an ERROR diagnostic; a
    restarted plant (time starting again) brings it back to OK."""
    graph, probe = streaming_graph
    plant = graph.procs["plant_sim"]
    plant.signal(signal.SIGKILL)
    plant.wait(timeout=10)
    t_kill = time.monotonic_ns()
    name = "acah_controller: loop"
    probe.wait_for(lambda: any(lvl == 2 for _, lvl, _, _ in diagnostics_of(probe, name, t_kill)),
                   10.0, "the controller's ERROR diagnostic")
    err = [d for d in diagnostics_of(probe, name, t_kill) if d[1] == 2][0]
    assert "holding neutral controls" in err[2]

    def controls_after(t_ns):
        return [decode("sensor_msgs/msg/JointState", data).position
                for mono, topic, _, data in list(probe.rows)
                if topic == "/controls" and mono > t_ns]
    probe.wait_for(lambda: len(controls_after(err[0])) >= 5, 10.0, "neutral controls")
    neutral = controls_after(err[0])
    assert neutral and all(list(p) == [0.0, 0.0, 0.0, 0.0] for p in neutral)
    t_restart = time.monotonic_ns()
    graph.start("plant_sim", log_name="plant_sim_2")
    probe.wait_for(lambda: any(lvl == 0 for _, lvl, _, _ in diagnostics_of(probe, name,
                                                                             t_restart)),
                   60.0, "the controller's OK after the plant came back")
    probe.wait_for(lambda: any(
        mono > t_restart and topic == "/controls"
        and any(decode("sensor_msgs/msg/JointState", data).position)
        for mono, topic, _, data in list(probe.rows)[-200:]), 30.0, "active controls again")
    record_case("node kill/restart", "plant SIGKILL + restart", True, None,
                 f"controller: ERROR + {len(neutral)} neutral controls, then OK, {_load()}")


def test_interrupted_plant_exit_code_and_graph_names_it(tmp_path):
    """`kinetosis graph` whose plant_sim is interrupted: it says so at once (no 30 s wait, no
    blame on the estimator); the plant's own exit code is 130."""
    domain, lock = reserve_domain_id()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "kinetosis_ros.cli.main", "graph", "--duration", "600",
             "--turbulence", "none", "--log-dir", str(tmp_path / "logs")],
            env=isolated_ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, cwd=tmp_path, start_new_session=True)
        try:
            deadline = time.monotonic() + 120
            pids = []
            while not pids and time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.5)
                pids = [pid for pid in processes_on_domain(domain)    # ours only
                        if b"kinetosis_ros.nodes.plant_sim" in
                        Path(f"/proc/{pid}/cmdline").read_bytes()]
            assert pids, "plant_sim never started"
            plant_log = tmp_path / "logs" / "plant_sim.log"
            while "loop starts" not in plant_log.read_text() and time.monotonic() < deadline:
                time.sleep(0.2)     # mid-run, not during its start-up (that ends with 0)
            time.sleep(2.0)
            t_signal = time.monotonic()
            os.killpg(int(pids[0]), signal.SIGINT)
            out, err = proc.communicate(timeout=60)
            took = time.monotonic() - t_signal
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    finally:
        lock.close()
    ok = proc.returncode == 1 and "interrupted (SIGINT)" in err and "estimator" not in err
    record_case("node signals", "plant_sim SIGINT inside `kinetosis graph`", ok, None,
                 f"graph exit {proc.returncode} after {took:.1f} s, {_load()}")
    assert proc.returncode == 1, err[-2000:]
    assert "plant_sim was interrupted (SIGINT)" in err, err[-2000:]
    assert "did not answer" not in err
    assert took < 20.0, f"graph took {took:.1f} s to report it"
    assert "interrupted at sample" in (tmp_path / "logs" / "plant_sim.log").read_text()
    assert not processes_on_domain(domain), "node processes left behind"
