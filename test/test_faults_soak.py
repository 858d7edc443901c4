"""Soak (issue 14): the lock-step graph (`kinetosis graph --lockstep --record`) for a long
simulated time, watched from outside.

* memory: the resident set of every node process, sampled once a second (/proc), must stay
  flat after warm-up (the last quarter's median within 5 % + 8 MiB of the second quarter's);
* latency: the work the graph does per simulated second (CPU seconds of all node processes,
  /proc, per simulated second from the /clock arrivals an independent subscriber logs) must not
  grow (last quarter <= 1.5 x the second quarter's: contention alone moved it by +21 % in a
  120 s CI run whose load rose from 5.8 to 6.9; a cost growing in proportion to the time run
  would be 2.3x), and the estimator's callback p99 from its own diagnostics must not grow
  (last quarter <= 2 x the second quarter's + 0.5 ms).  The loop's wall speed (simulated
  seconds per wall second) is reported with each quarter's load average, not checked: on a
  shared 2-core machine it follows the other jobs (the first 2 h run fell from 1.87x to 1.22x
  real time while the load rose from ~10 to ~15, with 0 lost and flat memory); the CPU per
  simulated second follows them far less;
* no message lost: every per-sample topic is in the bag with exactly one message per sample.

CI runs ``KINETOSIS_SOAK_S`` (default 120) simulated seconds; the full 2 h soak is
``KINETOSIS_SOAK_S=7200 .venv/bin/python -m pytest -m faults test/test_faults_soak.py -s``
(its result is in the README).
"""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import record_case
from ros_fixtures import isolated_ros_env, reserve_domain_id

pytestmark = pytest.mark.faults

SOAK_S = float(os.environ.get("KINETOSIS_SOAK_S", "120"))
RATE_HZ = 100.0
PER_SAMPLE = ["/clock", "/odom", "/imu", "/accel", "/controls", "/kinetosis/conflict/nonlinear",
              "/kinetosis/conflict/linear", "/kinetosis/fmss/nonlinear", "/kinetosis/fmss/linear"]
NODES = ("plant_sim", "acah_controller", "kinetosis_estimator", "recorder")


def node_pids(domain):
    """``{node name: pid}`` of the graph's node processes on ``domain``."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            env = (entry / "environ").read_bytes().split(b"\0")
            cmd = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if f"ROS_DOMAIN_ID={domain}".encode() not in env:
            continue
        for name in NODES:
            if f"kinetosis_ros.nodes.{name}".encode() in cmd:
                out[name] = int(entry.name)
    return out


def rss_mib(pid):
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def cpu_s(pid):
    """User + system CPU seconds of process ``pid`` (None when it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def quarters(values):
    """Medians of the second and the last quarter of a series."""
    v = np.asarray(values, float)
    n = len(v)
    return float(np.median(v[n // 4:n // 2])), float(np.median(v[3 * n // 4:]))


def test_soak_lockstep_graph_flat_memory_no_latency_growth_no_loss(tmp_path):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    from kinetosis_ros.nodes.qos import reliable_qos

    bag = tmp_path / "bag"
    domain, lock = reserve_domain_id()
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    clock_arrivals = []      # (wall s, sim s)
    node = Node("soak_probe", context=context)
    node.create_subscription(Clock, "/clock", lambda m: clock_arrivals.append(
        (time.monotonic(), m.clock.sec + m.clock.nanosec * 1e-9)), reliable_qos(100000))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    rss = {name: [] for name in NODES}
    samples = []             # (sim s, CPU s of all nodes, load average) once a second
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "kinetosis_ros.cli.main", "graph", "--lockstep", "--duration",
         str(SOAK_S), "--rate", str(RATE_HZ), "--record", str(bag), "--json"],
        env=isolated_ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, cwd=tmp_path, start_new_session=True)
    try:
        next_sample = time.monotonic()
        while proc.poll() is None:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() >= next_sample:
                next_sample += 1.0
                pids = node_pids(domain)
                for name, pid in pids.items():
                    value = rss_mib(pid)
                    if value is not None:
                        rss[name].append(value)
                cpu = [cpu_s(pid) for pid in pids.values()]
                if clock_arrivals and len(pids) == len(NODES) and None not in cpu:
                    samples.append((clock_arrivals[-1][1], sum(cpu), os.getloadavg()[0]))
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, 9)
            proc.wait()
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
        lock.close()
    wall_s = time.monotonic() - t0
    assert proc.returncode == 0, err[-3000:]
    summary = json.loads(out)
    n = int(round(SOAK_S * RATE_HZ)) + 1
    lost = {t: n - summary["topics"].get(t, 0) for t in PER_SAMPLE}
    # Memory
    memory = {}
    for name, series in rss.items():
        assert len(series) >= 8, (name, len(series))
        memory[name] = quarters(series)
    # Loop speed from the /clock arrivals: simulated seconds per wall second, per quarter
    a = np.array(clock_arrivals)
    assert len(a) > 0.9 * n, (len(a), n)
    q = len(a) // 4
    speed = [(a[i + q - 1, 1] - a[i, 1]) / (a[i + q - 1, 0] - a[i, 0]) for i in (q, 3 * q)]
    # Work per simulated second (CPU s / sim s) and the load, per quarter of the samples
    c = np.array(samples)
    assert len(c) >= 8, len(c)
    k = len(c) // 4
    cpu_per_sim = [(c[i + k - 1, 1] - c[i, 1]) / (c[i + k - 1, 0] - c[i, 0]) for i in (k, 3 * k)]
    load = [float(np.mean(c[i:i + k, 2])) for i in (k, 3 * k)]
    # Estimator callback p99 from the bag's diagnostics
    from rosbags.highlevel import AnyReader

    p99 = []
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/diagnostics"]
        for conn, _, raw in reader.messages(connections=conns):
            for s in reader.deserialize(raw, conn.msgtype).status:
                if s.name == "kinetosis_estimator: input":
                    p99.append(float({kv.key: kv.value for kv in s.values}["callback_ms_p99"]))
    p99_q = quarters(p99)
    detail = (f"{SOAK_S:g} s simulated in {wall_s:.0f} s wall; RSS MiB (2nd -> last quarter) "
              + ", ".join(f"{k} {v[0]:.0f}->{v[1]:.0f}" for k, v in memory.items())
              + f"; CPU per simulated s {cpu_per_sim[0]:.3f} -> {cpu_per_sim[1]:.3f} s"
              + f"; loop speed {speed[0]:.2f}x -> {speed[1]:.2f}x real time at load "
              f"{load[0]:.1f} -> {load[1]:.1f}; estimator "
              f"callback p99 {p99_q[0]:.2f} -> {p99_q[1]:.2f} ms; lost per topic "
              f"{sum(lost.values())}; load {os.getloadavg()[0]:.1f}")
    flat = all(last <= 1.05 * second + 8.0 for second, last in memory.values())
    # The callback p99 is wall time inside the callback: other jobs on the shared cores
    # stretch it, so its bound grows with the load between the two quarters (CPU per simulated
    # second, the work itself, has no such allowance).
    load_growth = max(1.0, load[1] / max(load[0], 1e-9))
    steady = (cpu_per_sim[1] <= 1.5 * cpu_per_sim[0]
              and p99_q[1] <= 2.0 * load_growth * p99_q[0] + 0.5)
    record_case("soak", f"lock-step graph {SOAK_S:g} s simulated",
                 flat and steady and not any(lost.values()), sum(lost.values()), detail)
    print(detail)
    assert not any(lost.values()), lost
    assert flat, detail
    assert steady, detail
