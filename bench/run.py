#!/usr/bin/env python3
"""Speed and memory benchmarks of kinetosis_ros, with their targets.

Usage::

    python bench/run.py [--quick] [--json] [--markdown FILE.md] [--case NAME ...] [--repeat N]
                        [--list]

Every case measures our code and a baseline in the same run (ratios from the minimum of
repeats: the machine is shared), checks the result against a reference path, and reports
``met`` false with a reason when a target or an accuracy check fails.  Exit code 0 when every
case that ran is met, 1 otherwise, 2 for bad arguments.  ``--json`` prints only the JSON
document on stdout; progress and the table go to stderr.  See docs/bench.md.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
import traceback

if __package__ in (None, ""):  # run as a script: make ``bench`` importable as a package
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.common import (cpu_ticks, failed_case, log, machine_info, speed_probe_ms,  # noqa: E402
                          steal_percent)


CASES = {
    "nonlinear_vs_solve_ivp": (">= 100x solve_ivp (FMSS diff < 1e-3), >= 10000x real time",
                               "case_models", "case_nonlinear"),
    "linear_vs_nonlinear": (">= 10x our nonlinear path", "case_models", "case_linear"),
    "in1_vs_solve_ivp": (">= 100x solve_ivp (MSI diff < 5e-3 %), >= 10000x real time",
                         "case_models", "case_in1"),
    "study_batched_vs_one_by_one": ("< 20 s total, batched faster than one by one",
                                    "case_study", "case_study"),
    "score_vs_read": ("adds < 2x the bag read time; peak RSS < 300 MB on a 10 h bag",
                      "case_score", "case_score"),
    "estimator_dds": ("no input dropped, processing p99 < 0.5 ms, stamp->FMSS p99 < 5 ms",
                      "case_estimator", "case_estimator"),
    "estimator_dds_isolated": ("the same on a core of its own (cpu_affinity; publisher and "
                               "listener on the other CPUs)", "case_estimator",
                               "case_estimator_isolated"),
    "estimator_dds_realtime": ("the same, the node on its core polling (cpu_affinity + "
                               "busy_poll)", "case_estimator", "case_estimator_realtime"),
    "estimator_dds_priority": ("the same on shared CPUs, the node's thread at SCHED_FIFO 50 "
                               "(thread_priority)", "case_estimator", "case_estimator_priority"),
    "estimator_dds_pinned_priority": ("the same on a core of its own, the node's thread at "
                                      "SCHED_FIFO 50, waiting (cpu_affinity + thread_priority)",
                                      "case_estimator", "case_estimator_pinned_priority"),
    "estimator_dds_realtime_best_effort": ("the same in the real-time layout, its outputs best "
                                           "effort (output_qos sensor_data)", "case_estimator",
                                           "case_estimator_realtime_best_effort"),
    "synthesis_robust": ("< 180 s end to end, feasible, lower FMSS than every preset on every "
                         "seed, surrogate within 10 %", "case_synthesis", "case_synthesis"),
    "cabin_12_seats_vs_one": ("12 seats <= 3x the cost of one seat (kinetosis score, 1 h bag)",
                              "case_cabin", "case_cabin"),
    "score_vs_rosbags_and_floor": (">= 4x rosbags read+deserialise, <= 2x the chunk floor",
                                   "case_score", "case_score_speed"),
    "fleet_scaling": ("24 x 1 h bags: 2 workers >= 1.7x 1 worker (pool and Dask), tables equal",
                      "case_fleet", "case_fleet"),
    "view_ws": ("publish -> WebSocket client latency p99 < 10 ms at 100 Hz and 1 kHz IMU, nothing "
                "lost, foxglove_view CPU < 0.5 core at 1 kHz", "case_view", "case_view"),
}
"""Case name -> (target, module in bench/, function(quick) -> record); imported when run."""


def case_function(name):
    import importlib

    _, module, function = CASES[name]
    return getattr(importlib.import_module(f"bench.{module}"), function)


CASE_NAMES = tuple(CASES)


def run_cases(names=None, quick=False, repeat=1):
    """Run the named cases (default all), each ``repeat`` times in a row (met only when every
    run is); returns the JSON document ``{machine, cases}``."""
    names = list(names or CASE_NAMES)
    doc = {"machine": machine_info(), "quick": bool(quick), "repeat": int(repeat), "cases": []}
    t_start = time.perf_counter()
    for name in names:
        runs = []
        for index in range(repeat):
            what = f" run {index + 1} of {repeat}" if repeat > 1 else ""
            log(f"case {name} ({'quick' if quick else 'full'}){what} ...")
            runs.append(_run_case(name, quick, index))
            record = runs[-1]
            log(f"case {name}{what}: {'met' if record['met'] else 'NOT MET'} "
                f"({record['case_wall_s']:.1f} s)"
                f"{'' if record['met'] else ': ' + record['reason']}")
        doc["cases"].append(_repeated(runs) if repeat > 1 else runs[0])
    doc["total_wall_s"] = round(time.perf_counter() - t_start, 3)
    return doc


def _run_case(name, quick, index):
    import inspect

    function = case_function(name)
    probe_before = speed_probe_ms()
    ticks = cpu_ticks()
    t0 = time.perf_counter()
    try:   # a case that keeps a baseline for the first run only takes run_index
        takes_index = "run_index" in inspect.signature(function).parameters
        record = function(quick=quick, **({"run_index": index} if takes_index else {}))
    except Exception as exc:  # a broken case fails loudly, the others still run
        traceback.print_exc(file=sys.stderr)
        record = failed_case(name, CASES[name][0], f"{type(exc).__name__}: {exc}")
    record["case_wall_s"] = round(time.perf_counter() - t0, 3)
    record["cpu_steal_pct"] = steal_percent(ticks, cpu_ticks())
    record["speed_probe_ms"] = [probe_before, speed_probe_ms()]   # before, after
    return record


def _repeated(runs):
    """One record for consecutive runs of a case: the last run's numbers, ``repeated_runs``
    with every run, met only if all are.  (Not ``runs``: a case may have its own, e.g.
    view_ws's per-rate runs.)"""
    record = dict(runs[-1])
    record["repeated_runs"] = runs
    record["met"] = all(r["met"] for r in runs)
    failing = [f"run {i + 1}: {r['reason']}" for i, r in enumerate(runs) if not r["met"]]
    record["reason"] = "; ".join(failing)
    record["runs_met"] = f"{sum(r['met'] for r in runs)} of {len(runs)}"
    record["case_wall_s"] = round(sum(r["case_wall_s"] for r in runs), 3)
    return record


def _fmt_s(value):
    if value is None:
        return "-"
    if value >= 1:
        return f"{value:.2f} s"
    if value >= 1e-3:
        return f"{value * 1e3:.2f} ms"
    return f"{value * 1e6:.1f} us"


def format_table(doc):
    """Short human table of the cases."""
    m = doc["machine"]
    lines = [f"kinetosis_ros bench ({'quick' if doc.get('quick') else 'full'}) - {m['date']} - "
             f"{m['cores']} cores, {m['cpu_model']}, Python {m['python']}, numpy {m['numpy']}, "
             f"numba {m['numba']}"]
    header = f"{'case':30s} {'ours':>10s} {'baseline':>10s} {'ratio':>9s}  {'met':4s} target"
    lines += [header, "-" * len(header)]
    for c in doc["cases"]:
        ratio = "-" if c.get("ratio") is None else f"{c['ratio']:.1f}x"
        lines.append(f"{c['name']:30s} {_fmt_s(c.get('ours_s')):>10s} "
                     f"{_fmt_s(c.get('baseline_s')):>10s} {ratio:>9s}  "
                     f"{'yes' if c['met'] else 'NO':4s} {c['target']}")
        for key in (*_SHOWN_EXTRAS.get(c["name"], ()), *_ALWAYS_SHOWN):
            if c.get(key) is not None:
                lines.append(f"{'':32s}{key} = {_text(c[key])}")
        for i, run in enumerate(c.get("repeated_runs", [])):
            lines.append(f"{'':32s}run {i + 1}: {'met' if run['met'] else 'NOT MET'}"
                         + "".join(f", {key} {_short(run.get(key))}"
                                   for key in _RUN_EXTRAS.get(c["name"], ())))
        if not c["met"]:
            lines.append(f"{'':32s}NOT MET: {c['reason']}")
    lines.append(f"total {doc.get('total_wall_s', 0):.1f} s")
    return "\n".join(lines)


def _fmt_load(value):
    return "unknown" if value is None else f"{value:.1f}"


def format_markdown(doc):
    """The cases as a markdown table (the README's speed table): one row per case, its
    shown extras in the last column, the machine and load in the caption line."""
    m = doc["machine"]
    lines = [f"{'Quick' if doc.get('quick') else 'Full'} bench, {m['date']}: {m['cores']} cores, "
             f"{m['cpu_model']}, load {_fmt_load(m.get('load_avg_1min_at_start'))} at the start; "
             f"Python {m['python']}, numpy {m['numpy']}, numba {m['numba']}.", "",
             "| case | ours | baseline | ratio | target | met | also measured |",
             "|---|---|---|---|---|---|---|"]
    for c in doc["cases"]:
        ratio = "-" if c.get("ratio") is None else f"{c['ratio']:.2f}x"
        extras = []
        for key in (*_SHOWN_EXTRAS.get(c["name"], ()), *_ALWAYS_SHOWN):
            if c.get(key) is not None:
                extras.append(f"{key} {_text(c[key])}")
        lines.append(f"| {c['name']} | {_fmt_s(c.get('ours_s'))} | {_fmt_s(c.get('baseline_s'))} "
                     f"| {ratio} | {c['target']} | {'yes' if c['met'] else 'no: ' + c['reason']} "
                     f"| {'; '.join(extras)} |")
    return "\n".join(lines)


def _short(value):
    return _text(value, digits=3)


def _text(value, digits=4):
    """A shown value: floats to ``digits`` significant digits, a before/after pair as
    ``a -> b``."""
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    if isinstance(value, list) and len(value) == 2 and all(isinstance(v, float) for v in value):
        return f"{value[0]:.{digits}g} -> {value[1]:.{digits}g}"
    return str(value)


_ALWAYS_SHOWN = ("cpu_steal_pct", "speed_probe_ms")
"""Shown for every case: what the machine was doing while it ran (bench.common)."""


_RUN_EXTRAS = {
    "estimator_dds": ("processing_median_ms", "processing_p99_ms", "processing_p999_ms",
                      "processing_max_ms", "latency_p99_ms", "dropped", *_ALWAYS_SHOWN),
}
"""Case -> values shown per run when a case is repeated (``--repeat``)."""
_RUN_EXTRAS["estimator_dds_isolated"] = _RUN_EXTRAS["estimator_dds"]
_RUN_EXTRAS["estimator_dds_realtime"] = _RUN_EXTRAS["estimator_dds"]
_RUN_EXTRAS["estimator_dds_priority"] = _RUN_EXTRAS["estimator_dds"]
_RUN_EXTRAS["estimator_dds_pinned_priority"] = _RUN_EXTRAS["estimator_dds"]
_RUN_EXTRAS["estimator_dds_realtime_best_effort"] = _RUN_EXTRAS["estimator_dds"]

_SHOWN_EXTRAS = {
    "nonlinear_vs_solve_ivp": ("realtime_factor", "fmss_max_abs_diff", "conflict_max_abs_diff_mps2",
                               "numba_compile_cold_s", "baseline_extrapolated_from_s"),
    "linear_vs_nonlinear": ("conflict_max_abs_diff_mps2", "fmss_max_abs_diff"),
    "in1_vs_solve_ivp": ("realtime_factor", "msi_max_abs_diff_pct", "conflict_max_abs_diff_mps2",
                         "baseline_extrapolated_from_s"),
    "study_batched_vs_one_by_one": ("batched_total_s", "one_by_one_s", "fmss_max_abs_diff"),
    "score_vs_read": ("added_over_read", "score_1h_rss_mb", "score_10h_rss_mb",
                      "score_10h_peak_rss_anon_mb", "score_10h_peak_rss_file_mb",
                      "fmss_final_abs_diff"),
    "score_vs_rosbags_and_floor": ("floor_s", "over_floor", "decompress_only_s",
                                   "score_imports_s", "rosbags_over_score_cpu",
                                   "score_over_floor_cpu", "fmss_final_abs_diff",
                                   "load_avg_1min_at_end"),
    "fleet_scaling": ("pool_ratio", "dask_ratio", "pool_cpu_ratio", "dask_cpu_ratio",
                      "load_avg_1min_at_start", "load_avg_1min_at_end"),
    "estimator_dds": ("published", "received_fmss", "dropped", "processing_median_ms",
                      "processing_p99_ms", "processing_p999_ms", "processing_max_ms",
                      "wakeup_p99_ms", "messages_per_wakeup_mean", "latency_median_ms",
                      "latency_p99_ms", "latency_p999_ms", "latency_max_ms",
                      "publish_latency_p99_ms", "one_by_one_processing_p99_ms",
                      "one_by_one_latency_p99_ms", "load_avg_1min_at_end"),
    "estimator_dds_isolated": ("estimator_cpus", "harness_cpus", "dropped",
                               "processing_median_ms", "processing_p99_ms", "processing_p999_ms",
                               "processing_max_ms", "processing_cpu_p99_ms", "latency_p99_ms",
                               "messages_per_wakeup_mean", "shared_processing_p99_ms",
                               "shared_latency_p99_ms", "load_avg_1min_at_end"),
    "estimator_dds_realtime": ("estimator_cpus", "harness_cpus", "dropped",
                               "processing_median_ms", "processing_p99_ms", "processing_p999_ms",
                               "processing_max_ms", "processing_cpu_p99_ms", "latency_p99_ms",
                               "messages_per_wakeup_mean", "isolated_processing_p99_ms",
                               "isolated_latency_p99_ms", "load_avg_1min_at_end"),
    "estimator_dds_priority": ("thread_priority", "dropped", "processing_median_ms",
                               "processing_p99_ms", "processing_p999_ms", "processing_max_ms",
                               "processing_cpu_p99_ms", "latency_p99_ms",
                               "messages_per_wakeup_mean", "shared_processing_p99_ms",
                               "shared_latency_p99_ms", "load_avg_1min_at_end"),
    "estimator_dds_pinned_priority": ("estimator_cpus", "harness_cpus", "thread_priority",
                                      "dropped", "processing_median_ms", "processing_p99_ms",
                                      "processing_p999_ms", "processing_max_ms",
                                      "processing_cpu_p99_ms", "latency_p99_ms",
                                      "messages_per_wakeup_mean", "isolated_processing_p99_ms",
                                      "isolated_latency_p99_ms", "load_avg_1min_at_end"),
    "estimator_dds_realtime_best_effort": ("estimator_cpus", "harness_cpus", "output_qos",
                                           "dropped", "processing_median_ms",
                                           "processing_p99_ms", "processing_p999_ms",
                                           "processing_max_ms", "processing_cpu_p99_ms",
                                           "latency_p99_ms", "messages_per_wakeup_mean",
                                           "realtime_processing_p99_ms",
                                           "realtime_latency_p99_ms", "load_avg_1min_at_end"),
}


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="bench/run.py", description="kinetosis_ros speed and memory benchmarks: each case against a baseline measured in the same run (docs/bench.md)")
    parser.add_argument("--quick", action="store_true",
                        help="shorter baselines/streams where allowed (< 5 min in all)")
    parser.add_argument("--json", action="store_true", help="print only JSON on stdout")
    parser.add_argument("--case", action="append", choices=CASE_NAMES, metavar="NAME",
                        help=f"run only this case (repeatable): {', '.join(CASE_NAMES)}")
    parser.add_argument("--markdown", metavar="FILE.md",
                        help="also write the results as a markdown table (the README's)")
    parser.add_argument("--repeat", type=int, default=1, metavar="N",
                        help="run each case N times in a row; met only if every run is "
                             "(default 1; e.g. --case estimator_dds --repeat 5)")
    parser.add_argument("--list", action="store_true", help="list the cases and exit")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    if args.list:
        for name in CASE_NAMES:
            print(name)
        return 0
    doc = run_cases(args.case, quick=args.quick, repeat=args.repeat)
    table = format_table(doc)
    if args.markdown:
        with open(args.markdown, "w", encoding="utf-8") as f:
            f.write(format_markdown(doc) + "\n")
    if args.json:
        print(table, file=sys.stderr)
        json.dump(doc, sys.stdout, indent=1, allow_nan=False)
        sys.stdout.write("\n")
    else:
        print(table)
    return 0 if all(c["met"] for c in doc["cases"]) else 1


if __name__ == "__main__":
    sys.exit(main())
