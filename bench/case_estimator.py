"""Case 5: the ``kinetosis_estimator`` node over real DDS, IMU at 1 kHz.

Three processes on an isolated domain (a machine-wide unique ``ROS_DOMAIN_ID`` reserved with the
same lock files as the DDS test fixtures, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), all
reliable QoS with queues deep enough that nothing may be lost (bench/dds_procs.py):

    publisher (Imu, 1 kHz) --> kinetosis_estimator (both models) --> listener (FMSS, diagnostics)

Checks: every published sample comes back as an FMSS message of both models (no drop, no gap
filled), the per-message processing (the node's whole IMU callback, wall time) has p99 < 0.5 ms,
the IMU stamp -> FMSS receive latency has p99 < 5 ms (the receive is at the listener, so this
bounds the publish latency from above), and the FMSS values equal the offline core
(:func:`kinetosis_ros.models.pipeline.fmss_from_imu`) on the same samples.  The callback's thread
CPU time is reported too (``processing_cpu_*``), to tell the node's work from preemption on a
shared machine.

There is no baseline program: ``baseline_s`` is the real-time budget per message (1 / rate) and
``ratio`` = budget / p99 processing time (the head-room).
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.common import Check, case_result, imu_arrays, log
from kinetosis_ros.processes import reserve_domain_id

RATE_HZ = 1000.0
PROCESSING_P99_LIMIT_S = 0.5e-3
LATENCY_P99_LIMIT_S = 5e-3
FMSS_TOL = 1e-9
PROCS = Path(__file__).with_name("dds_procs.py")




def _env(domain):
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


def _load(path, what, proc):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        raise RuntimeError(f"{what} wrote no results; its log:\n{proc.tail(25)}") from None


def _wait_for_outputs(ready, n, patience_s=10.0, limit_s=120.0):
    """Wait until the listener has every FMSS of both models, or nothing arrived for
    ``patience_s`` (a backlog drains; a lost message never comes)."""
    progress = Path(f"{ready}.progress")
    last, last_change, start = None, time.monotonic(), time.monotonic()
    while time.monotonic() - start < limit_s:
        try:
            counts = json.loads(progress.read_text())
        except (OSError, ValueError):
            counts = None
        if counts and min(counts.values()) >= n:
            time.sleep(0.5)
            return
        if counts != last:
            last, last_change = counts, time.monotonic()
        elif time.monotonic() - last_change > patience_s:
            return
        time.sleep(0.2)


def run_graph(duration_s, workdir, executor="auto", breakdown=False, variant="as-shipped"):
    """Start estimator and listener, publish for ``duration_s``; returns the three results."""
    from kinetosis_ros.processes import ManagedProcess

    domain, lock = reserve_domain_id()
    try:
        env = _env(domain)
        ready = workdir / "listener.ready"
        out = {k: workdir / f"{k}.json" for k in ("publisher", "listener", "estimator")}
        procs = []
        try:
            est = ManagedProcess(
                [sys.executable, str(PROCS), "estimator", str(out["estimator"]),
                 "--executor", executor, "--variant", variant,
                 *(["--breakdown"] if breakdown else []), "--ros-args",
                 "-p", "input_qos:=reliable", "-p", "qos_depth:=20000",
                 "-p", f"sample_rate_hz:={RATE_HZ}", "-p", "max_gap_s:=1.0"],
                env, workdir / "estimator.log", "estimator")
            procs.append(est)
            lis = ManagedProcess([sys.executable, str(PROCS), "listener", str(out["listener"]),
                                  "--ready", str(ready), "--depth", "20000"],
                                 env, workdir / "listener.log", "listener")
            procs.append(lis)
            pub = ManagedProcess([sys.executable, str(PROCS), "publisher", str(out["publisher"]),
                                  "--duration", str(duration_s), "--rate", str(RATE_HZ),
                                  "--ready", str(ready), "--depth", "20000"],
                                 env, workdir / "publisher.log", "publisher")
            procs.append(pub)
            log(f"estimator: domain {domain}; publishing {duration_s:.0f} s of IMU at "
                f"{RATE_HZ:.0f} Hz (after discovery)")
            code = pub.wait(timeout=duration_s + 180.0)
            if code != 0:
                raise RuntimeError(f"publisher exited {code}:\n{pub.tail(25)}")
            _wait_for_outputs(ready, int(duration_s * RATE_HZ) + 1)
            est.stop(timeout=15.0)   # SIGINT: the node flushes, the probe writes its timings
            time.sleep(1.0)
            lis.stop(timeout=15.0)
            return (_load(out["publisher"], "publisher", pub), _load(out["estimator"], "estimator", est),
                    _load(out["listener"], "listener", lis), domain)
        finally:
            for p in reversed(procs):
                p.stop(timeout=5.0)
    finally:
        lock.close()


def case_estimator(quick=False, executor="auto", duration_s=None, breakdown=False,
                   variant="as-shipped"):
    """``executor`` is the node's ``executor`` parameter (as shipped: ``auto``, which is the
    events executor here: no ``use_sim_time``); ``variant='fmss-only'`` publishes no conflict
    topics (a proposal, measured; the case uses the node as shipped)."""
    from kinetosis_ros.models.pipeline import fmss_from_imu

    duration_s = duration_s or (20.0 if quick else 60.0)
    with tempfile.TemporaryDirectory(prefix="kinetosis_bench_dds_") as tmp:
        pub, est, lis, domain = run_graph(duration_s, Path(tmp), executor, breakdown, variant)
    if "error" in pub:
        raise RuntimeError(pub["error"])
    n = pub["n"]
    stamps = pub["t0_ns"] + np.arange(n, dtype=np.int64) * pub["step_ns"]
    late_s = np.asarray(pub["late_ns"]) * 1e-9
    callback_s = np.asarray(est["callback_s"])
    callback_cpu_s = np.asarray(est.get("callback_cpu_s", []))
    counts = est["counts"]

    received = {}
    for model in ("nonlinear", "linear"):
        r = lis[model]
        s_ns = np.asarray(r["stamp_ns"], dtype=np.int64)
        received[model] = (s_ns, np.asarray(r["recv_ns"], dtype=np.int64), np.asarray(r["fmss"]))
    s_nl, recv_nl, fmss_nl = received["nonlinear"]
    uniq = np.unique(s_nl)
    missing = int(np.setdiff1d(stamps, uniq).size)
    extra = int(np.setdiff1d(uniq, stamps).size)
    dup = int(s_nl.size - uniq.size)
    missing_linear = int(np.setdiff1d(stamps, np.unique(received["linear"][0])).size)
    latency_s = (recv_nl - s_nl) * 1e-9
    # Latency from the moment the sample was actually handed to DDS (publisher lateness removed).
    index = np.searchsorted(stamps, s_nl).clip(0, n - 1)
    latency_from_publish_s = latency_s - late_s[index]

    # Reference: the offline core on the very samples that were published.
    _, s, w, q = imu_arrays(duration_s, RATE_HZ)
    fmss_ref = fmss_from_imu(s, w, q, 1.0 / RATE_HZ).fmss
    got = np.full(n, np.nan)
    valid = (index < n) & (stamps[index] == s_nl)
    got[index[valid]] = fmss_nl[valid]
    fmss_diff = float(np.nanmax(np.abs(got - fmss_ref))) if np.isfinite(got).any() else np.inf

    p99 = float(np.percentile(callback_s, 99)) if callback_s.size else np.inf
    lat_p99 = float(np.percentile(latency_s, 99)) if latency_s.size else np.inf
    node_p99 = [float(d.get("callback_ms_p99", "nan")) for d in lis.get("diagnostics", [])]
    dropped = missing + counts.get("filled", 0)
    checks = [
        Check("IMU samples without an FMSS (nonlinear)", missing, "== 0", missing == 0),
        Check("IMU samples without an FMSS (linear)", missing_linear, "== 0", missing_linear == 0),
        Check("gaps filled by the node (a lost input)", counts.get("filled", 0), "== 0",
              counts.get("filled", 0) == 0),
        Check("samples the node processed", counts.get("processed", 0), f"== {n}",
              counts.get("processed", 0) == n),
        Check("per-message processing p99 (s)", p99, f"< {PROCESSING_P99_LIMIT_S:g}",
              p99 < PROCESSING_P99_LIMIT_S),
        Check("IMU stamp -> FMSS latency p99 (s)", lat_p99, f"< {LATENCY_P99_LIMIT_S:g}",
              lat_p99 < LATENCY_P99_LIMIT_S),
        Check("max |FMSS over DDS - offline core|", fmss_diff, f"< {FMSS_TOL:g}",
              fmss_diff < FMSS_TOL),
    ]
    budget = 1.0 / RATE_HZ
    pct = (lambda a, p: float(np.percentile(a, p)) * 1e3 if a.size else None)
    return case_result(
        "estimator_dds", p99, budget, budget / p99 if p99 > 0 else None,
        "no input dropped, processing p99 < 0.5 ms, stamp->FMSS p99 < 5 ms", checks,
        ratio_definition="baseline_s / ours_s = real-time budget per message / p99 processing",
        ours_is="p99 of the node's IMU callback (s)", baseline_is="1 / rate (s)",
        duration_s=duration_s, rate_hz=RATE_HZ, domain_id=domain, estimator_executor=executor,
        estimator_variant=variant,
        published=n, received_fmss=int(uniq.size), dropped=dropped, duplicates=dup,
        unexpected_stamps=extra, node_counts=counts,
        processing_median_ms=pct(callback_s, 50), processing_p99_ms=pct(callback_s, 99),
        processing_p999_ms=pct(callback_s, 99.9), processing_max_ms=pct(callback_s, 100),
        processing_cpu_median_ms=pct(callback_cpu_s, 50),
        processing_cpu_p99_ms=pct(callback_cpu_s, 99),
        latency_median_ms=pct(latency_s, 50), latency_p99_ms=pct(latency_s, 99),
        latency_max_ms=pct(latency_s, 100),
        latency_from_publish_p99_ms=pct(latency_from_publish_s, 99),
        publisher_late_p99_ms=pct(late_s, 99), publisher_late_max_ms=pct(late_s, 100),
        node_reported_callback_p99_ms_max=max(node_p99) if node_p99 else None,
        # CPU of each process over the run (all its threads), s: what the 2 cores were doing.
        process_cpu_s={"publisher": pub.get("cpu_s"), "estimator": est.get("cpu_s"),
                       "listener": lis.get("cpu_s")},
        estimator_cpu_s_before_first_message=est.get("cpu_s_before_first_message"),
        estimator_gc=est.get("gc"),
        fmss_max_abs_diff=fmss_diff, fmss_final=float(fmss_ref[-1]),
        **({"callback_breakdown_ms": {
            k: {"median": pct(np.asarray(v), 50), "p99": pct(np.asarray(v), 99), "calls": len(v)}
            for k, v in est["breakdown_s"].items()}} if "breakdown_s" in est else {}))
