"""Case 3: the 20-minute study, 3 presets x 8 seeds, batched against the same runs one by one.

* ours: one call of the flight helper's :func:`kinetosis_ros.flight.study.simulate_fmss` for all
  presets (ads33, new, aggressive) and seeds 0-7, 1200 s each at the study's dt (closed loop,
  exact discretisation, CETI medium turbulence, nonlinear FMSS);
* baseline: 24 calls of the same function, one design and one seed at a time;
* total: ``kinetosis study --seeds 8 --json`` end to end (a subprocess: start-up, design, study)
  must take < 20 s, and the batched call must beat the one-by-one runs;
* accuracy: every batched final FMSS equals the same run done alone (the baseline's own
  results: a run depends on its seed and design only, ``flight.study.NoiseStreams``).
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np

from bench.common import Check, case_result, log, python_env, run_measured

DURATION_S = 1200.0
N_SEEDS = 8
TOTAL_LIMIT_S = 20.0
FMSS_TOL = 1e-9


def _designs():
    from kinetosis_ros.contract import PRESET_NAMES
    from kinetosis_ros.flight.design import design_preset
    from kinetosis_ros.flight.turbulence import ceti_table

    designs = [design_preset(name) for name in PRESET_NAMES]
    return designs, ceti_table(designs[0].plant, "medium", 1.0)


def kinetosis_study_cli():
    argv = [sys.executable, "-m", "kinetosis_ros.cli.main", "study", "--seeds", str(N_SEEDS),
            "--duration", str(DURATION_S), "--json"]
    code, wall, rss, out, err = run_measured(argv, env=python_env(), timeout_s=600.0)
    if code != 0:
        raise RuntimeError(f"kinetosis study exited {code}: {err.strip()[-800:]}")
    return wall, rss, json.loads(out)


def case_study(quick=False):
    from kinetosis_ros.flight.study import DEFAULT_DT_S, simulate_fmss

    t0 = time.perf_counter()
    designs, ceti = _designs()
    setup_s = time.perf_counter() - t0
    seeds = list(range(N_SEEDS))
    D = len(designs)
    # Warm-up: both compiled paths of the nonlinear model (serial for one stream, parallel for
    # a batch) and the loop recursion; numba compile/cache-load time is excluded from timings.
    t0 = time.perf_counter()
    simulate_fmss(designs, ceti, duration_s=120.0, seeds=seeds, dt_s=DEFAULT_DT_S)
    simulate_fmss(designs[:1], ceti, duration_s=60.0, seeds=[0], dt_s=DEFAULT_DT_S)
    warm_up_s = time.perf_counter() - t0

    repeats = 3 if quick else 5
    batched_times, one_times = [], []
    run, one = None, np.zeros((D, N_SEEDS))
    for _ in range(repeats):   # interleaved, minimum of each
        log(f"study: batched {D} presets x {N_SEEDS} seeds x {DURATION_S:.0f} s")
        t0 = time.perf_counter()
        run = simulate_fmss(designs, ceti, duration_s=DURATION_S, seeds=seeds, dt_s=DEFAULT_DT_S)
        batched_times.append(time.perf_counter() - t0)
        log(f"study: batched {batched_times[-1]:.2f} s; now the {D * N_SEEDS} runs one by one")
        t0 = time.perf_counter()
        for d in range(D):
            for s in seeds:
                one[d, s] = simulate_fmss([designs[d]], ceti, duration_s=DURATION_S, seeds=[s],
                                          dt_s=DEFAULT_DT_S).fmss_final[0, 0]
        one_times.append(time.perf_counter() - t0)
        log(f"study: one by one {one_times[-1]:.2f} s")
    ours_s, baseline_s = min(batched_times), min(one_times)

    # Accuracy: each batched result against the same run alone (the baseline's results).
    diff = float(np.max(np.abs(run.fmss_final - one)))

    log("study: kinetosis study --seeds 8 (end to end)")
    cli_wall, cli_rss, cli_doc = kinetosis_study_cli()
    cli_means = {k: v["fmss_final_mean"] for k, v in cli_doc["presets"].items()}
    cli_diff = max(abs(cli_means[name] - float(np.mean(run.fmss_final[i])))
                   for i, name in enumerate(run.names))
    ratio = baseline_s / ours_s
    checks = [
        Check("kinetosis study --seeds 8, end to end (s)", cli_wall, f"< {TOTAL_LIMIT_S:g}",
              cli_wall < TOTAL_LIMIT_S),
        Check("batched simulate_fmss + designs (s)", ours_s + setup_s, f"< {TOTAL_LIMIT_S:g}",
              ours_s + setup_s < TOTAL_LIMIT_S),
        Check("speed-up batched vs one by one", ratio, "> 1", ratio > 1.0),
        Check("max |FMSS batched - same run alone|", diff, f"< {FMSS_TOL:g}", diff < FMSS_TOL),
        Check("max |FMSS mean CLI - batched API|", cli_diff, f"< {FMSS_TOL:g}", cli_diff < FMSS_TOL),
    ]
    return case_result(
        "study_batched_vs_one_by_one", ours_s, baseline_s, ratio,
        "< 20 s total, batched faster than one by one", checks,
        ratio_definition="baseline_s / ours_s", presets=list(run.names), seeds=N_SEEDS,
        duration_s=DURATION_S, dt_s=DEFAULT_DT_S,
        samples_total=int(D * N_SEEDS * (round(DURATION_S / DEFAULT_DT_S) + 1)),
        batched_all_s=batched_times, one_by_one_all_s=one_times, design_setup_s=setup_s,
        warm_up_s=warm_up_s, batched_total_s=ours_s + setup_s, one_by_one_s=baseline_s,
        cli_wall_s=cli_wall, cli_peak_rss_mb=cli_rss, cli_runtime_s=cli_doc.get("runtime_s"),
        fmss_max_abs_diff=diff,
        fmss_final_mean={n: float(np.mean(run.fmss_final[i])) for i, n in enumerate(run.names)})
