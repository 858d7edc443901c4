"""Case 6: a 12-seat cabin against one seat, ``kinetosis score`` on the 1-hour, 100 Hz bag.

* ours: ``kinetosis score BAG --cabin CABIN12 --json`` (12 seats beside the single-point result,
  both models, every seat in one batch per model call) as a subprocess, end to end;
* baseline: ``kinetosis score BAG --json``, the single point (one seat: the IMU's own), same bag,
  interleaved with ours so both see the same machine load;
* ratio: ours / baseline (target <= 3);
* accuracy: the cabin's twelfth seat sits at the IMU and must give exactly the single-point
  result (final and max FMSS of both models, MSDV_z).

For the record (no target) it also times the models alone in this process on 10 minutes of the
same motion: the seat batch of 12 through both models against the one seat, i.e. what the
batch costs where nothing else (reading, decoding, checks) is shared.  The nonlinear model's
cost is per sample and per stream, so that ratio is about 12 / cores.
"""
from __future__ import annotations

import json
import sys

import yaml

from bench.case_score import RATE_HZ, RATIO_DURATION_S, synthetic_bag
from bench.common import (Check, cache_dir, case_result, imu_arrays, log, python_env,
                          run_measured, time_min)

RATIO_LIMIT = 3.0
N_SEATS = 12
IMU_POSITION_M = [0.5, 0.0, 0.3]


def cabin12_file():
    """A 12-seat cabin (cockpit pair, five rows of two; the last seat at the IMU)."""
    seats = [{"name": "pilot", "position_m": [2.1, -0.45, 0.15]},
             {"name": "copilot", "position_m": [2.1, 0.45, 0.15]}]
    for row in range(1, 6):
        for side, y in (("left", 0.6), ("right", -0.6)):
            seats.append({"name": f"row{row}_{side}", "position_m": [1.2 - 0.45 * row, y, 0.15]})
    seats = seats[:N_SEATS - 1] + [{"name": "at_imu", "position_m": list(IMU_POSITION_M)}]
    path = cache_dir() / "cabin12.yaml"
    path.write_text(yaml.safe_dump({"imu_position_m": IMU_POSITION_M, "seats": seats}))
    return path


def kinetosis_score(bag, *extra, timeout_s=900.0):
    argv = [sys.executable, "-m", "kinetosis_ros.cli.main", "score", str(bag), "--json", *extra]
    code, wall, rss, out, err = run_measured(argv, env=python_env(), timeout_s=timeout_s,
                                             warm=[bag])
    if code != 0:
        raise RuntimeError(f"kinetosis score exited {code}: {err.strip()[-800:]}")
    return wall, rss, json.loads(out)


def models_alone(repeats):
    """Seat batch of 12 vs one seat through both models in this process (10 min, 100 Hz)."""
    import numpy as np

    from kinetosis_ros.io.cabin import load_cabin
    from kinetosis_ros.models.cabin import GyroDerivative, seat_inputs
    from kinetosis_ros.models.frames import head_inputs_from_imu
    from kinetosis_ros.models.svc_linear import LinearSVC
    from kinetosis_ros.models.svc_nonlinear import NonlinearSVC

    dt = 1.0 / RATE_HZ
    _, s, w, q = imu_arrays(600.0, RATE_HZ)
    ref = head_inputs_from_imu(s, w, q)
    cabin = load_cabin(cabin12_file())
    r_rel = cabin.offsets_from(cabin.imu_position_m)
    models = (NonlinearSVC(), LinearSVC())

    def one():
        for m in models:
            m.simulate(ref, dt)

    def twelve():
        seats = seat_inputs(ref, GyroDerivative(dt)(ref.omega_head), r_rel)
        for m in models:
            m.simulate(seats, dt)

    one()
    twelve()  # compile / warm
    t1, _, _ = time_min(one, repeats)
    t12, _, _ = time_min(twelve, repeats)
    return t1, t12, np.float64(t12 / t1)


def case_cabin(quick=False):
    bag = synthetic_bag(RATIO_DURATION_S)
    cabin = cabin12_file()
    repeats = 1 if quick else 2
    one_runs, cabin_runs = [], []
    for _ in range(repeats):
        log("cabin: kinetosis score, one seat (the single point)")
        wall, _, single = kinetosis_score(bag)
        one_runs.append(wall)
        log(f"cabin: {wall:.2f} s; now with the 12-seat cabin")
        wall, rss, doc = kinetosis_score(bag, "--cabin", str(cabin))
        cabin_runs.append(wall)
        log(f"cabin: {wall:.2f} s")
    ours_s, baseline_s = min(cabin_runs), min(one_runs)
    ratio = ours_s / baseline_s
    at_imu = {s["name"]: s for s in doc["seats"]}["at_imu"]
    exact = all(at_imu["fmss_final"][m] == single["fmss_final"][m]
                and at_imu["fmss_max"][m] == single["fmss_max"][m] for m in single["models"])
    exact = exact and at_imu["msdv_z"] == single["msdv_z"]
    t1, t12, model_ratio = models_alone(repeats=2 if quick else 3)
    checks = [Check("12-seat score / one-seat score", ratio, f"<= {RATIO_LIMIT:g}",
                    ratio <= RATIO_LIMIT),
              Check("seats scored", len(doc["seats"]), f"== {N_SEATS}", len(doc["seats"]) == N_SEATS),
              Check("seat at the IMU == single point (FMSS final/max, MSDV_z), exactly", float(exact),
                    "== 1", exact)]
    return case_result(
        "cabin_12_seats_vs_one", ours_s, baseline_s, ratio,
        "12 seats <= 3x the cost of one seat (kinetosis score, 1 h 100 Hz bag)", checks,
        ratio_definition="ours_s / baseline_s: wall time of score --cabin (12 seats) over score",
        one_seat_all_s=one_runs, cabin_all_s=cabin_runs, cabin_peak_rss_mb=rss,
        worst_seat=doc["worst_seat"],
        seats_fmss_final_nonlinear={s["name"]: s["fmss_final"]["nonlinear"] for s in doc["seats"]},
        models_alone_one_seat_s=t1, models_alone_12_seats_s=t12,
        models_alone_ratio=model_ratio,
        includes="subprocess wall times: interpreter start, imports and numba cache load "
                 "included, the bag in the page cache (read just before each run, not timed); "
                 "models_alone_*: 10 min of 100 Hz data, both models, in this process")
