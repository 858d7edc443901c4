"""Case: ``kinetosis score DIR --recursive`` over a fleet of 24 one-hour bags, 1 against 2
workers, on the process pool (``--jobs``) and on a Dask ``LocalCluster`` (``--scheduler``).

* ours: 2 workers; baseline: 1 worker, same executor, same run (interleaved);
* ratio: ``t(1 worker) / t(2 workers)`` per executor, each the minimum over interleaved rounds
  (2 with ``--quick``, 3 otherwise) (target >= 1.7 on a 2-core machine);
* accuracy: the summary rows (FMSS, MSDV_z, VI, quality) of all four runs are equal.

The bags are the score case's synthetic IMU bags (:class:`bench.common.MultiAxisMotion`), one
motion scale per bag so that no two rows are alike, cached in the bench cache (~3 GB).
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import time

from bench.common import (Check, MultiAxisMotion, cache_dir, cache_key, case_result, log,
                          python_env, run_measured)

N_BAGS = 24
DURATION_S = 3600.0
RATE_HZ = 100.0
SCALING_LIMIT = 1.7
GENERATOR_VERSION = 1
ROW_KEYS = ("bag", "samples", "fmss_final", "fmss_max", "conflict_rms", "msdv_z", "vi_pct")


def fleet_dir(n_bags=N_BAGS, duration_s=DURATION_S):
    """Directory of ``n_bags`` cached bags (generated on first use, one motion scale each)."""
    from kinetosis_ros.io.synthetic import write_imu_bag

    key = cache_key(kind="fleet", n=n_bags, duration_s=duration_s, rate_hz=RATE_HZ,
                    motion=repr(MultiAxisMotion()), version=GENERATOR_VERSION)
    root = cache_dir() / f"fleet_{n_bags}x{int(duration_s)}s_{key}"
    root.mkdir(exist_ok=True)
    for i in range(n_bags):
        path = root / f"flight_{i:02d}"
        if (path / "metadata.yaml").exists():
            continue
        tmp = root / f".flight_{i:02d}.partial"  # hidden: find_bags never sees a partial one
        shutil.rmtree(tmp, ignore_errors=True)
        log(f"fleet: generating bag {i + 1}/{n_bags} ({duration_s / 3600:.0f} h, {RATE_HZ:.0f} Hz)")
        write_imu_bag(tmp, duration_s, RATE_HZ, motion=MultiAxisMotion(scale=0.5 + i / n_bags))
        for f in tmp.glob(".flight_*"):  # rosbag2 names the file after the directory
            f.rename(tmp / f.name.replace(".partial", "").lstrip("."))
        meta = (tmp / "metadata.yaml").read_text().replace(f".flight_{i:02d}.partial",
                                                            f"flight_{i:02d}")
        (tmp / "metadata.yaml").write_text(meta)
        tmp.rename(path)
    return root


def score_fleet(root, jobs=None, scheduler=None, details=None):
    """``kinetosis score ROOT --recursive --json`` with ``--jobs`` or ``--scheduler``."""
    argv = [sys.executable, "-m", "kinetosis_ros.cli.main", "score", str(root), "--recursive",
            "--json"]
    argv += ["--jobs", str(jobs)] if scheduler is None else ["--scheduler", scheduler]
    code, wall, rss, out, err = run_measured(argv, env=python_env(), timeout_s=1800.0,
                                             details=details, warm=[root])
    if code != 0:
        raise RuntimeError(f"kinetosis score --recursive exited {code}: {err.strip()[-800:]}")
    return wall, json.loads(out)["bags"]


def _rows(rows):
    return [{k: r.get(k) for k in ROW_KEYS} | {"error": r.get("error")} for r in rows]


def _process_cpu_s():
    import resource

    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _dask_runs(root, n_workers, details=None):
    from dask.distributed import Client, LocalCluster

    # One single-threaded worker process per core: the scoring of a bag is one sequential
    # stream; threads would only contend for the GIL.
    with LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        before = client.run(_process_cpu_s)
        result = score_fleet(root, scheduler=cluster.scheduler_address, details=details)
        after = client.run(_process_cpu_s)
    if details is not None:   # the workers' CPU (not children of the command) plus its own
        details["cpu_s"] = details.get("cpu_s", 0.0) + sum(after[w] - before[w] for w in after)
    return result


def case_fleet(quick=False):
    root = fleet_dir()
    runs = {"pool_1": [], "pool_2": [], "dask_1": [], "dask_2": []}
    cpu = {k: [] for k in runs}
    warm_s = {k: [] for k in runs}   # the bags read just before each run (not timed)
    rows = {}
    # Interleaved rounds, the minimum of each: one slow run of either side (a two-worker run
    # took 5.6 s once, against 3.7-4.4 s in every other) would otherwise decide the ratio.
    repeats = 2 if quick else 3
    load_start = os.getloadavg()[0]
    for i in range(repeats):
        for name, run in (("pool_1", lambda split: score_fleet(root, jobs=1, details=split)),
                          ("pool_2", lambda split: score_fleet(root, jobs=2, details=split)),
                          ("dask_1", lambda split: _dask_runs(root, 1, split)),
                          ("dask_2", lambda split: _dask_runs(root, 2, split))):
            log(f"fleet: round {i + 1}/{repeats}: {name} ({os.getloadavg()[0]:.1f} load)")
            split = {}
            wall, got = run(split)
            runs[name].append(wall)
            cpu[name].append(split.get("cpu_s"))
            rows[name] = _rows(got)
            warm_s[name].append(split.get("warm_s"))
            log(f"fleet: {name}: {wall:.1f} s" + (f" ({split['cpu_s']:.1f} s CPU)"
                                                   if "cpu_s" in split else "")
                + f"; its bags read into the page cache first in {split['warm_s']:.1f} s")
    best = {k: min(v) for k, v in runs.items()}
    pool_ratio = best["pool_1"] / best["pool_2"]
    dask_ratio = best["dask_1"] / best["dask_2"]
    # CPU of the whole command, its pool or Dask workers included: 2 workers doing the same
    # work cost the same CPU (ratio ~1); more means start-up or contention per worker.
    pool_cpu_ratio = min(cpu["pool_2"]) / min(cpu["pool_1"])
    dask_cpu_ratio = min(cpu["dask_2"]) / min(cpu["dask_1"])
    reference = rows["pool_1"]
    equal = all(rows[k] == reference for k in rows)
    scored = sum(r["error"] is None for r in reference)
    checks = [Check("process pool: 1 worker / 2 workers", pool_ratio, f">= {SCALING_LIMIT:g}",
                    pool_ratio >= SCALING_LIMIT),
              Check("Dask LocalCluster: 1 worker / 2 workers", dask_ratio,
                    f">= {SCALING_LIMIT:g}", dask_ratio >= SCALING_LIMIT),
              Check("bags scored", scored, f"== {N_BAGS}", scored == N_BAGS),
              Check("summary tables equal (pool 1/2, Dask 1/2)", float(equal), "== 1", equal)]
    return case_result(
        "fleet_scaling", best["pool_2"], best["pool_1"], pool_ratio,
        f"2 workers >= {SCALING_LIMIT:g}x 1 worker (process pool and Dask LocalCluster), "
        "tables equal", checks,
        ratio_definition="t(1 worker) / t(2 workers), process pool; Dask in dask_ratio",
        pool_ratio=pool_ratio, dask_ratio=dask_ratio, pool_cpu_ratio=pool_cpu_ratio,
        dask_cpu_ratio=dask_cpu_ratio, all_s=runs, all_cpu_s=cpu, bags=N_BAGS, bag_hours=DURATION_S / 3600,
        page_cache_warm_s=warm_s,
        load_avg_1min_at_start=load_start, load_avg_1min_at_end=os.getloadavg()[0],
        includes="subprocess wall times of the whole fleet command, its bags in the page "
        "cache (read just before each run, not timed: bench.common.warm_page_cache)")


if __name__ == "__main__":  # python -m bench.case_fleet: generate the cached fleet only
    t0 = time.perf_counter()
    print(fleet_dir(), f"{time.perf_counter() - t0:.0f} s")
