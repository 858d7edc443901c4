"""Case 5: the ``kinetosis_estimator`` node over real DDS, IMU at 1 kHz.

Three processes on an isolated domain (a machine-wide unique ``ROS_DOMAIN_ID`` reserved with the
same lock files as the DDS test fixtures, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), all
reliable QoS with queues deep enough that nothing may be lost (bench/dds_procs.py):

    publisher (Imu, 1 kHz) --> kinetosis_estimator (both models) --> listener (FMSS, diagnostics)

Publisher and listener are as light as a driver and a consumer written in C++ (the messages
serialised before the run; the FMSS taken in bulk with Fast DDS's receive times): on two cores
their per-message Python would compete with the node measured (``harness='callbacks'``: the
harness until 2026-12-17, for comparisons).

The node as shipped takes every IMU message waiting in one wake-up and runs them as one batch
(parameter ``max_batch``).  Definitions, per run:

* processing time per message = a wake-up's wall time (the node's IMU callback, entry to return:
  decoding, checks, models, every publish) / the messages it took, counted once per message --
  the target (p99 < 0.5 ms) is on this; the wake-up's own time is reported too
  (``wakeup_*``), with the messages per wake-up;
* latency = FMSS receive time at the listener (when its Fast DDS received it) - IMU stamp, for
  every message (the target, p99 < 5 ms; it bounds the publish latency from above), and
  publish time - stamp in the node (``publish_latency_*``);
* waited for wake-up = the entry of the wake-up that took a message - its stamp, per message
  (``waited_for_wakeup_*``): the part of the latency before the node's code runs (transport,
  executor, scheduling);
* dropped = IMU samples without an FMSS of both models, plus gaps the node filled.

Checks: nothing dropped, the two p99 targets, and the FMSS values equal to the offline core
(:func:`kinetosis_ros.models.pipeline.fmss_from_imu`) on the same samples.  The callback's thread
CPU time is reported too (``processing_cpu_*``), to tell the node's work from preemption.

Baseline (first run of an invocation): the one-by-one path in the same run (``max_batch`` 1:
one message per callback), reported under ``one_by_one``; ``ratio`` = its per-message p99 /
ours.  ``bench/run.py --case estimator_dds --repeat 5`` makes five consecutive runs (met only if
all five are).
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
HARNESS = "light"
"""Publisher and listener as light as a C++ driver and consumer (bench/dds_procs.py)."""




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


def layout_cpus(layout):
    """``(estimator, harness)`` CPU lists (taskset form) of a layout; ``shared``: ("", "")."""
    if layout == "shared":
        return "", ""
    if layout != "isolated":
        raise ValueError(f"layout {layout!r}: 'shared' or 'isolated'")
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        raise RuntimeError("the isolated layout needs two CPUs")
    return str(cpus[-1]), ",".join(map(str, cpus[:-1]))


def run_graph(duration_s, workdir, executor="auto", breakdown=False, variant="as-shipped",
              max_batch=None, harness=None, layout="shared", busy_poll=False, thread_priority=0,
              output_qos="reliable"):
    """Start estimator and listener, publish for ``duration_s``; returns the three results.
    ``max_batch``: the node's parameter (None: as shipped); ``harness``: publisher and
    listener, ``light`` (None) or ``callbacks`` (bench/dds_procs.py); ``layout``: ``shared``
    (every process on every CPU) or ``isolated`` (the node on the last CPU by its
    ``cpu_affinity`` parameter, publisher and listener on the others); ``busy_poll`` and
    ``thread_priority`` and ``output_qos``: the node's parameters (the listener's FMSS
    subscriptions ask for the same QoS)."""
    harness = harness or HARNESS
    node_cpus, harness_cpus = layout_cpus(layout)
    pin = ["--cpus", harness_cpus] if harness_cpus else []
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
                 "-p", f"sample_rate_hz:={RATE_HZ}", "-p", "max_gap_s:=1.0",
                 *(["-p", f"max_batch:={max_batch}"] if max_batch else []),
                 *(["-p", f"cpu_affinity:='{node_cpus}'"] if node_cpus else []),
                 *(["-p", "busy_poll:=true"] if busy_poll else []),
                 *(["-p", f"thread_priority:={thread_priority}"] if thread_priority else []),
                 "-p", f"output_qos:={output_qos}"],
                env, workdir / "estimator.log", "estimator")
            procs.append(est)
            lis = ManagedProcess([sys.executable, str(PROCS), "listener", str(out["listener"]),
                                  "--ready", str(ready), "--depth", "20000",
                                  "--harness", harness, "--output-qos", output_qos, *pin],
                                 env, workdir / "listener.log", "listener")
            procs.append(lis)
            pub = ManagedProcess([sys.executable, str(PROCS), "publisher", str(out["publisher"]),
                                  "--duration", str(duration_s), "--rate", str(RATE_HZ),
                                  "--ready", str(ready), "--depth", "20000",
                                  "--harness", harness, *pin],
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


def _ms(values_s):
    """median, p99, p99.9, max of seconds, in ms (None without values)."""
    a = np.asarray(values_s, float)
    if not a.size:
        return dict.fromkeys(("median", "p99", "p999", "max"))
    m = np.percentile(a, [50.0, 99.0, 99.9, 100.0]) * 1e3
    return {"median": float(m[0]), "p99": float(m[1]), "p999": float(m[2]), "max": float(m[3])}


def measure(duration_s, executor="auto", breakdown=False, variant="as-shipped", max_batch=None,
            harness=None, layout="shared", busy_poll=False, thread_priority=0,
            output_qos="reliable"):
    """One run of the graph: the numbers and the checks of the module docstring."""
    from kinetosis_ros.models.pipeline import fmss_from_imu

    with tempfile.TemporaryDirectory(prefix="kinetosis_bench_dds_") as tmp:
        pub, est, lis, domain = run_graph(duration_s, Path(tmp), executor, breakdown, variant,
                                          max_batch, harness, layout, busy_poll,
                                          thread_priority, output_qos)
    if "error" in pub:
        raise RuntimeError(pub["error"])
    n = pub["n"]
    stamps = pub["t0_ns"] + np.arange(n, dtype=np.int64) * pub["step_ns"]
    late_s = np.asarray(pub["late_ns"]) * 1e-9
    wakeup_s = np.asarray(est["callback_s"])
    messages = np.asarray(est.get("callback_messages", np.ones(wakeup_s.size)), np.int64)
    taken = messages > 0
    per_message_s = np.repeat(wakeup_s[taken] / messages[taken], messages[taken])
    callback_cpu_s = np.asarray(est.get("callback_cpu_s", []))
    # How long each message waited before the node woke to it: the wake-up's entry (system
    # clock) - the message's stamp, for every message the wake-up took (in order, none dropped:
    # the checks say so).  Delivery and scheduling, before the node's code runs; the latency
    # minus this is the node's own share.  Per message, so that a stall that a single wake-up
    # catches up on weighs as many messages as it delayed.
    entry_ns = np.asarray(est.get("callback_entry_ns", []), np.int64)
    waited_s = np.array([])
    if entry_ns.size == taken.size:
        counts_taken = messages[taken]
        index = np.arange(int(counts_taken.sum())).clip(max=n - 1)
        waited_s = (np.repeat(entry_ns[taken], counts_taken) - stamps[index]) * 1e-9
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
    publish_latency_s = (np.asarray(est.get("published_ns", []), np.int64)
                         - np.asarray(est.get("published_stamp_ns", []), np.int64)) * 1e-9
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

    p99 = float(np.percentile(per_message_s, 99)) if per_message_s.size else np.inf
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
        Check("processing p99 per message (wake-up time / its messages) (s)", p99,
              f"< {PROCESSING_P99_LIMIT_S:g}", p99 < PROCESSING_P99_LIMIT_S),
        Check("IMU stamp -> FMSS receive latency p99 (s)", lat_p99,
              f"< {LATENCY_P99_LIMIT_S:g}", lat_p99 < LATENCY_P99_LIMIT_S),
        Check("max |FMSS over DDS - offline core|", fmss_diff, f"< {FMSS_TOL:g}",
              fmss_diff < FMSS_TOL),
    ]
    processing, latency = _ms(per_message_s), _ms(latency_s)
    run = {
        "max_batch": max_batch or "as shipped", "harness": harness or HARNESS, "layout": layout,
        "busy_poll": busy_poll, "thread_priority": thread_priority, "output_qos": output_qos,
        "published": n, "received_fmss": int(uniq.size),
        "dropped": dropped, "duplicates": dup, "unexpected_stamps": extra, "node_counts": counts,
        "met": all(c.ok for c in checks), "failing": [c.what for c in checks if not c.ok],
        **{f"processing_{k}_ms": v for k, v in processing.items()},
        **{f"latency_{k}_ms": v for k, v in latency.items()},
        **{f"publish_latency_{k}_ms": v for k, v in _ms(publish_latency_s).items()},
        **{f"wakeup_{k}_ms": v for k, v in _ms(wakeup_s[taken]).items()},
        **{f"waited_for_wakeup_{k}_ms": v for k, v in _ms(waited_s).items()},
        "wakeups": int(taken.sum()),
        "messages_per_wakeup_mean": float(messages[taken].mean()) if taken.any() else None,
        "messages_per_wakeup_max": int(messages.max()) if messages.size else None,
        "processing_cpu_median_ms": _ms(callback_cpu_s)["median"],
        "processing_cpu_p99_ms": _ms(callback_cpu_s)["p99"],
        "latency_from_publish_p99_ms": _ms(latency_from_publish_s)["p99"],
        "publisher_late_p99_ms": _ms(late_s)["p99"], "publisher_late_max_ms": _ms(late_s)["max"],
        "node_reported_callback_p99_ms_max": max(node_p99) if node_p99 else None,
        # CPU of each process over the run (all its threads), s: what the 2 cores were doing.
        "process_cpu_s": {"publisher": pub.get("cpu_s"), "estimator": est.get("cpu_s"),
                          "listener": lis.get("cpu_s")},
        "estimator_cpu_s_before_first_message": est.get("cpu_s_before_first_message"),
        "estimator_gc": est.get("gc"), "fmss_max_abs_diff": fmss_diff,
        "fmss_final": float(fmss_ref[-1]), "domain_id": domain,
    }
    if "breakdown_s" in est:
        run["callback_breakdown_ms"] = {
            k: {"median": _ms(v)["median"], "p99": _ms(v)["p99"], "calls": len(v)}
            for k, v in est["breakdown_s"].items()}
    return run, checks, p99


def case_estimator(quick=False, executor="auto", duration_s=None, breakdown=False,
                   variant="as-shipped", run_index=0, baseline=None):
    """``executor`` is the node's ``executor`` parameter (as shipped: ``auto``, which is the
    events executor here: no ``use_sim_time``); ``variant='fmss-only'`` publishes no conflict
    topics (a proposal, measured; the case uses the node as shipped).  ``baseline`` (default:
    on the first run of an invocation, ``run_index`` 0) also runs the one-by-one path."""
    duration_s = duration_s or (20.0 if quick else 60.0)
    load_at_start = os.getloadavg()[0]
    one_by_one = None
    if baseline if baseline is not None else run_index == 0:
        log("estimator: baseline, the one-by-one path (max_batch 1)")
        one_by_one, _, _ = measure(duration_s, executor, False, variant, max_batch=1)
    run, checks, p99 = measure(duration_s, executor, breakdown, variant)
    base_p99 = one_by_one["processing_p99_ms"] * 1e-3 if one_by_one else None
    return _record(
        "estimator_dds", run, checks, p99, base_p99,
        "one-by-one per-message p99 / batched per-message p99 (same run)",
        "the same for the one-by-one path (max_batch 1)", duration_s, load_at_start,
        estimator_executor=executor, estimator_variant=variant, one_by_one=one_by_one,
        one_by_one_processing_p99_ms=one_by_one["processing_p99_ms"] if one_by_one else None,
        one_by_one_latency_p99_ms=one_by_one["latency_p99_ms"] if one_by_one else None)


def case_estimator_isolated(quick=False, duration_s=None, run_index=0, baseline=None):
    """The node as shipped, on a core of its own: its ``cpu_affinity`` parameter on the last
    CPU, publisher and listener on the others (:func:`layout_cpus`) -- the layout a real-time
    node gets on a flight computer.  Baseline (first run of an invocation): the shared layout,
    the same node, same invocation; ratio = its p99 / this p99."""
    return _compared_case(
        "estimator_dds_isolated", quick, duration_s, run_index, baseline,
        base_name="shared", base_kwargs={}, base_is="the shared layout (every process on every "
        "CPU)", ours_kwargs={"layout": "isolated"}, ours_is="isolated layout: the node",
        ratio_is="shared-layout per-message p99 / isolated per-message p99 (same run)",
        baseline_is="the same with every process on every CPU (estimator_dds as run there)")


def case_estimator_realtime(quick=False, duration_s=None, run_index=0, baseline=None):
    """The real-time layout: the node on a core of its own (``cpu_affinity``, as
    :func:`case_estimator_isolated`) that it never gives up (``busy_poll``: its executor polled,
    never blocking), so that no message finds the CPU halted and its caches cold -- on a VM
    whose idle vCPUs halt (this machine: ``cpuidle_haltpoll`` with ``guest_halt_poll_ns=0``), a
    wake-up from a halt costs more than the message's work.  The price: that core at 100 %.
    Baseline (first run of an invocation): the same layout without ``busy_poll``, same
    invocation; ratio = its p99 / this p99."""
    return _compared_case(
        "estimator_dds_realtime", quick, duration_s, run_index, baseline,
        base_name="isolated", base_kwargs={"layout": "isolated"},
        base_is="the isolated layout without busy_poll",
        ours_kwargs={"layout": "isolated", "busy_poll": True},
        ours_is="real-time layout: the node polling",
        ratio_is="isolated per-message p99 without busy_poll / with it (same run)",
        baseline_is="the same layout without busy_poll (estimator_dds_isolated as run there)")


THREAD_PRIORITY = 50
"""The priority case's SCHED_FIFO priority: ros2_control's controller manager's default."""


def case_estimator_priority(quick=False, duration_s=None, run_index=0, baseline=None):
    """The shared layout (every process on every CPU) with the node's ``thread_priority``
    (SCHED_FIFO :data:`THREAD_PRIORITY`): the thread that spins the node runs as soon as input
    wakes it and is never preempted by the publisher's and listener's threads, which share
    its CPUs; nothing is kept busy.  Needs CAP_SYS_NICE or an rtprio limit (root here):
    without, the node refuses to start (exit 2), no FMSS arrive, and the case is not met.
    Baseline (first run of an invocation): the shared layout as shipped, same invocation;
    ratio = its p99 / this p99."""
    return _compared_case(
        "estimator_dds_priority", quick, duration_s, run_index, baseline,
        base_name="shared", base_kwargs={}, base_is="the shared layout as shipped",
        ours_kwargs={"thread_priority": THREAD_PRIORITY},
        ours_is=f"the node's thread at SCHED_FIFO {THREAD_PRIORITY}",
        ratio_is="shared-layout per-message p99 as shipped / with thread_priority (same run)",
        baseline_is="the same without thread_priority (estimator_dds as run there)")


def case_estimator_pinned_priority(quick=False, duration_s=None, run_index=0, baseline=None):
    """The node on a core of its own (``cpu_affinity``, as :func:`case_estimator_isolated`)
    with its spinning thread at SCHED_FIFO :data:`THREAD_PRIORITY` (``thread_priority``), and
    waiting for input as shipped: the layout a flight computer gives a monitoring node.  Its
    core is not kept busy (no ``busy_poll``), and nothing on it preempts the callback.  Needs
    the privilege of :func:`case_estimator_priority`.  Baseline (first run of an invocation):
    the same layout without ``thread_priority``, same invocation; ratio = its p99 / this p99."""
    return _compared_case(
        "estimator_dds_pinned_priority", quick, duration_s, run_index, baseline,
        base_name="isolated", base_kwargs={"layout": "isolated"},
        base_is="the isolated layout without thread_priority",
        ours_kwargs={"layout": "isolated", "thread_priority": THREAD_PRIORITY},
        ours_is=f"the node at SCHED_FIFO {THREAD_PRIORITY} on a core of its own",
        ratio_is="isolated per-message p99 without thread_priority / with it (same run)",
        baseline_is="the same layout without thread_priority (estimator_dds_isolated as run "
                    "there)")


def case_estimator_realtime_best_effort(quick=False, duration_s=None, run_index=0,
                                        baseline=None):
    """The real-time layout (:func:`case_estimator_realtime`) with the node's outputs best
    effort (``output_qos: sensor_data``; the listener subscribes best effort too).  A reliable
    Fast DDS writer restarts a timer of its reader's proxy at every sample it sends (the NACK
    suppression), and each restart wakes the participant's event thread: ~8 200 wake-ups a
    second at 1 kHz with two FMSS topics, each preempting the node's thread on its own core
    (/proc's context switches, 2026-12-17); a best-effort writer keeps no such timers.
    Baseline (first run of an invocation): the real-time layout with reliable outputs, same
    invocation; ratio = its p99 / this p99."""
    realtime = {"layout": "isolated", "busy_poll": True}
    return _compared_case(
        "estimator_dds_realtime_best_effort", quick, duration_s, run_index, baseline,
        base_name="realtime", base_kwargs=realtime,
        base_is="the real-time layout, reliable outputs (as shipped)",
        ours_kwargs={**realtime, "output_qos": "sensor_data"},
        ours_is="real-time layout, outputs best effort",
        ratio_is="real-time per-message p99 with reliable outputs / best effort (same run)",
        baseline_is="the same with reliable outputs (estimator_dds_realtime as run there)")


def _compared_case(name, quick, duration_s, run_index, baseline, *, base_name, base_kwargs,
                   base_is, ours_kwargs, ours_is, ratio_is, baseline_is):
    """A case that compares two variants of the node: :func:`measure` with ``ours_kwargs``,
    and as baseline (first run of an invocation, or ``baseline``) with ``base_kwargs``, kept
    as ``<base_name>_layout`` with its p99 and latency beside."""
    duration_s = duration_s or (20.0 if quick else 60.0)
    load_at_start = os.getloadavg()[0]
    base = None
    if baseline if baseline is not None else run_index == 0:
        log(f"estimator: baseline, {base_is}")
        base, _, _ = measure(duration_s, **base_kwargs)
    node_cpus, harness_cpus = layout_cpus(ours_kwargs.get("layout", "shared"))
    log(f"estimator: {ours_is}" + (f" on CPU {node_cpus}, the harness on {harness_cpus}"
                                   if node_cpus else ", every process on every CPU"))
    run, checks, p99 = measure(duration_s, **ours_kwargs)
    base_p99 = base["processing_p99_ms"] * 1e-3 if base else None
    return _record(
        name, run, checks, p99, base_p99, ratio_is, baseline_is, duration_s, load_at_start,
        estimator_cpus=node_cpus or "all", harness_cpus=harness_cpus or "all", **{
            f"{base_name}_layout": base,
            f"{base_name}_processing_p99_ms": base["processing_p99_ms"] if base else None,
            f"{base_name}_latency_p99_ms": base["latency_p99_ms"] if base else None})


def _record(name, run, checks, p99, base_p99, ratio_is, baseline_is, duration_s, load_at_start,
            **extra):
    budget = 1.0 / RATE_HZ
    return case_result(
        name, p99, base_p99 if base_p99 else budget,
        (base_p99 if base_p99 else budget) / p99 if p99 > 0 else None,
        "no input dropped, processing p99 < 0.5 ms, stamp->FMSS p99 < 5 ms", checks,
        ratio_definition=(f"baseline_s / ours_s = {ratio_is}" if base_p99 else
                          "baseline_s / ours_s = real-time budget per message / p99 processing"),
        ours_is="p99 of the per-message processing time (wake-up time / its messages) (s)",
        baseline_is=baseline_is if base_p99 else "1 / rate (s)",
        duration_s=duration_s, rate_hz=RATE_HZ, **extra,
        load_avg_1min_at_start=load_at_start, load_avg_1min_at_end=os.getloadavg()[0],
        **{k: v for k, v in run.items() if k not in ("met", "failing")})
