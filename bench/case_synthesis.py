"""Case: one kinetosis-optimal ACAH synthesis with the defaults (issue 11), 0.1 s delay and a
40 rad/s actuator, end to end through the command.

* total: ``kinetosis synthesize --delay 0.1 --actuator-bandwidth 40 --json`` (a subprocess:
  start-up, search, nonlinear confirmation of the answer and the presets) must take < 180 s;
* ratio: why a surrogate: one surrogate evaluation (stationary Lyapunov covariance, exact
  Gaussian Hill expectation) of the `new` design against one 4-seed nonlinear study of the same
  design with the same actuator and delay, in this process (minimum of repeats);
* accuracy: the synthesised design meets every constraint, its paired FMSS is lower than every
  preset's on every seed, and surrogate and nonlinear study agree within 10 % on it.
"""
from __future__ import annotations

import json
import sys
import time

from bench.common import Check, case_result, log, python_env, run_measured, time_min

TOTAL_LIMIT_S = 180.0
AGREEMENT = 0.10


def synthesize_cli():
    argv = [sys.executable, "-m", "kinetosis_ros.cli.main", "synthesize", "--delay", "0.1",
            "--actuator-bandwidth", "40", "--json"]
    code, wall, rss, out, err = run_measured(argv, env=python_env(), timeout_s=900.0)
    if code != 0:
        raise RuntimeError(f"kinetosis synthesize exited {code}: {err.strip()[-800:]}")
    return wall, rss, json.loads(out)


def case_synthesis(quick=False):
    from kinetosis_ros.flight.acah import UnmodelledDynamics
    from kinetosis_ros.flight.design import design_preset
    from kinetosis_ros.flight.study import simulate_fmss
    from kinetosis_ros.flight.synthesis import Surrogate
    from kinetosis_ros.flight.turbulence import ceti_table

    extra = UnmodelledDynamics(actuator_bandwidth_rad_s=40.0, delay_s=0.1)
    new = design_preset("new")
    ceti = ceti_table(new.plant, "medium")
    surrogate = Surrogate(ceti, extra)
    simulate_fmss([new], ceti, duration_s=60.0, seeds=range(4), unmodelled=extra)   # warm-up
    repeats = 2 if quick else 3
    ours_s, _, sur = time_min(lambda: surrogate.evaluate(new), repeats * 10)
    baseline_s, _, run = time_min(lambda: simulate_fmss([new], ceti, seeds=range(4),
                                                        unmodelled=extra), repeats)
    log("synthesis: kinetosis synthesize --delay 0.1 --actuator-bandwidth 40 (end to end)")
    t0 = time.perf_counter()
    wall, rss, doc = synthesize_cli()
    log(f"synthesis: {time.perf_counter() - t0:.1f} s")
    agreement = abs(doc["surrogate"]["relative_error_vs_nonlinear"])
    feasible_presets = [p for p in doc["presets"].values() if p["fmss_final_mean"] is not None]
    lower = all(p["synthesised_lower_on_every_seed"] for p in feasible_presets)
    ratio = baseline_s / ours_s
    checks = [
        Check("kinetosis synthesize, end to end (s)", wall, f"< {TOTAL_LIMIT_S:g}",
              wall < TOTAL_LIMIT_S),
        Check("every constraint met", float(all(c["ok"] for c in doc["constraints"])), "1",
              all(c["ok"] for c in doc["constraints"])),
        Check("lower FMSS than every simulated preset on every seed", float(lower), "1", lower),
        Check("|surrogate / nonlinear - 1| of the answer", agreement, f"< {AGREEMENT:g}",
              agreement < AGREEMENT),
        Check("surrogate evaluation faster than a 4-seed study", ratio, "> 1", ratio > 1.0),
    ]
    return case_result(
        "synthesis_robust", ours_s, baseline_s, ratio, "< 180 s end to end; feasible; lower on "
        "every seed; surrogate within 10 % of the nonlinear study", checks,
        ratio_definition="4-seed nonlinear study of `new` / one surrogate evaluation",
        cli_wall_s=wall, cli_peak_rss_mb=rss, reported_wall_s=doc["wall_s"],
        evaluations=doc["evaluations"], fmss_final_mean=doc["fmss_final_mean"],
        fmss_surrogate=doc["surrogate"]["fmss_final"], surrogate_relative_error=agreement,
        surrogate_new=sur["fmss"], study_new=float(run.fmss_final[0].mean()),
        presets={k: v["fmss_final_mean"] for k, v in doc["presets"].items()},
        reduction_pct=doc["reduction_pct"], stages=doc["search"]["stages"])
