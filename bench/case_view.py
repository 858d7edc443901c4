"""Case ``view_ws``: publish -> Foxglove WebSocket client latency, and the view node's CPU.

Processes (own ROS domain, localhost discovery): the ``estimator_dds`` case's IMU publisher
(``bench/dds_procs.py publisher``: ``sensor_msgs/Imu`` on ``imu``, stamps on the system-clock
grid, each published when due) and the ``foxglove_view`` node serving only ``/imu`` (its
foxglove.sdk.v1 port; no compat front).  This process is the WebSocket client: it subscribes
to ``/imu`` and records, per message, the receive time minus the message's log time (= its
header stamp = when it was due), i.e. publish lateness + DDS + the node + the SDK + the
socket; the latency reported subtracts the publish lateness the publisher records per
message (publish() call -> client), ``stamp_to_client_p99_ms`` keeps it in.  The view node's CPU comes from /proc over the publishing window (all its threads:
DDS, rclpy, the SDK's Rust server).  The baseline is the publisher's own CPU per message in
the same run.  Runs at 100 Hz and at 1 kHz.
"""
from __future__ import annotations

import asyncio
import json
import os
import socket
import struct
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.common import Check, case_result, log
from kinetosis_ros.processes import ManagedProcess, reserve_domain_id

PROCS = Path(__file__).with_name("dds_procs.py")
RATES_HZ = (100.0, 1000.0)
LATENCY_P99_LIMIT_S = 10e-3
CPU_LIMIT_1KHZ = 0.5  # fraction of one core
TOPIC = "/imu"


def _env(domain):
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")
    env.pop("ROS_STATIC_PEERS", None)
    return env


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpu_s(pid):
    """utime + stime of a process (all threads), s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def _client(port, ready, n, view_pid, timeout_s):
    """Subscribe to /imu; (receive - log time) per message and the view's CPU window."""
    import websockets

    for _ in range(240):
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}",
                                          subprotocols=["foxglove.sdk.v1"], max_size=None)
            break
        except OSError:
            await asyncio.sleep(0.25)
    else:
        raise RuntimeError("foxglove_view never opened its port")
    latency_ns, cpu = [], {}
    async with ws:
        deadline = time.monotonic() + timeout_s
        while len(latency_ns) < n and time.monotonic() < deadline:
            try:
                frame = await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
            except asyncio.TimeoutError:
                break
            now = time.time_ns()
            if isinstance(frame, str):
                doc = json.loads(frame)
                if doc["op"] == "advertise":
                    cid = next(c["id"] for c in doc["channels"] if c["topic"] == TOPIC)
                    await ws.send(json.dumps({"op": "subscribe",
                                              "subscriptions": [{"id": 1, "channelId": cid}]}))
                    await asyncio.sleep(0.3)
                    Path(ready).touch()
            elif frame[0] == 1:
                if not latency_ns:
                    cpu["start"] = (_cpu_s(view_pid), time.monotonic())
                latency_ns.append((struct.unpack_from("<Q", frame, 5)[0], now))
                cpu["end"] = (_cpu_s(view_pid), time.monotonic())
    return np.array(latency_ns, dtype=np.int64).reshape(-1, 2), cpu


def run_rate(rate_hz, duration_s, workdir):
    domain, lock = reserve_domain_id()
    procs = []
    try:
        env = _env(domain)
        port = _free_port()
        ready = workdir / f"ready_{rate_hz:.0f}"
        out = workdir / f"publisher_{rate_hz:.0f}.json"
        view = ManagedProcess(
            [sys.executable, "-m", "kinetosis_ros.nodes.foxglove_view", "--ros-args",
             "-p", f"topics:=['{TOPIC}']", "-p", f"port:={port}", "-p", "compat_port:=-1",
             "-p", "qos_depth:=1000"], env, workdir / f"view_{rate_hz:.0f}.log", "foxglove_view")
        procs.append(view)
        pub = ManagedProcess([sys.executable, str(PROCS), "publisher", str(out), "--duration",
                              str(duration_s), "--rate", str(rate_hz), "--ready", str(ready),
                              "--depth", "1000"], env, workdir / f"pub_{rate_hz:.0f}.log",
                             "publisher")
        procs.append(pub)
        n = int(duration_s * rate_hz) + 1
        log(f"view_ws: domain {domain}, {duration_s:.0f} s of IMU at {rate_hz:.0f} Hz")
        got, cpu = asyncio.run(_client(port, ready, n, view.pid, duration_s + 150.0))
        if pub.wait(timeout=60.0) != 0:
            raise RuntimeError(f"publisher failed:\n{pub.tail(20)}")
        published = json.loads(out.read_text())
        # log time = stamp = when the sample was due; the publisher says how late it published
        k = (got[:, 0] - published["t0_ns"]) // published["step_ns"]
        latency_ns = got[:, 1] - got[:, 0]
        from_publish_ns = latency_ns - np.asarray(published["late_ns"], dtype=np.int64)[k]
        window = cpu["end"][1] - cpu["start"][1] if cpu else float("nan")
        view_cpu = (cpu["end"][0] - cpu["start"][0]) / window if cpu else float("nan")
        return {"rate_hz": rate_hz, "sent": published["n"], "received": int(latency_ns.size),
                "latency_p50_ms": float(np.percentile(from_publish_ns, 50) / 1e6),
                "latency_p99_ms": float(np.percentile(from_publish_ns, 99) / 1e6),
                "latency_max_ms": float(from_publish_ns.max() / 1e6),
                "stamp_to_client_p99_ms": float(np.percentile(latency_ns, 99) / 1e6),
                "publish_late_p99_ms": float(np.percentile(published["late_ns"], 99) / 1e6),
                "view_cpu_core_fraction": view_cpu,
                "view_cpu_us_per_msg": view_cpu / rate_hz * 1e6,
                "publisher_cpu_us_per_msg": published["cpu_s"] / published["n"] * 1e6}
    finally:
        for p in reversed(procs):
            p.stop(timeout=10.0)
        lock.close()


def case_view(quick=False):
    duration_s = 10.0 if quick else 30.0
    runs = []
    with tempfile.TemporaryDirectory(prefix="kinetosis_bench_view_") as tmp:
        for rate in RATES_HZ:
            runs.append(run_rate(rate, duration_s, Path(tmp)))
            log(f"view_ws: {rate:.0f} Hz: {runs[-1]}")
    checks = []
    for r in runs:
        hz = f"{r['rate_hz']:.0f} Hz"
        checks.append(Check(f"messages received at {hz}", r["received"], f"== {r['sent']}",
                            r["received"] == r["sent"]))
        checks.append(Check(f"publish -> WS client latency p99 at {hz} (ms)", r["latency_p99_ms"],
                            f"< {LATENCY_P99_LIMIT_S * 1e3:g}",
                            r["latency_p99_ms"] < LATENCY_P99_LIMIT_S * 1e3))
    fast = runs[-1]
    checks.append(Check("view node CPU at 1 kHz (fraction of one core)",
                        fast["view_cpu_core_fraction"], f"< {CPU_LIMIT_1KHZ:g}",
                        fast["view_cpu_core_fraction"] < CPU_LIMIT_1KHZ))
    return case_result(
        "view_ws", fast["view_cpu_us_per_msg"] * 1e-6, fast["publisher_cpu_us_per_msg"] * 1e-6,
        fast["view_cpu_us_per_msg"] / fast["publisher_cpu_us_per_msg"],
        f"latency p99 < {LATENCY_P99_LIMIT_S * 1e3:g} ms at 100 Hz and 1 kHz, nothing lost, "
        f"view CPU < {CPU_LIMIT_1KHZ:g} core at 1 kHz", checks, runs=runs,
        duration_s=duration_s)
