"""Case 4: ``kinetosis score`` on a 1-hour, 100 Hz MCAP bag against reading the bag alone.

* ours: ``kinetosis score BAG --json`` (both models, the default) as a subprocess, end to end
  (interpreter start, imports, numba cache load, read, decode, quality checks, models, MSDV);
* baseline: a subprocess that only reads the same bag with ``rosbags.highlevel.AnyReader``,
  iterating and deserialising every message;
* ratio: ``(ours - baseline) / baseline``, the time scoring adds in units of the read time
  (target < 2);
* memory: peak RSS of ``kinetosis score`` on a 10-hour bag (3.6 M Imu messages) < 300 MB
  (``ru_maxrss`` of that child, from ``os.wait4``);
* accuracy: the final FMSS of both models equals the core models run directly on the arrays the
  bag was written from (the reference path).

Bags are the score helper's synthetic IMU bags (:func:`kinetosis_ros.io.synthetic.write_imu_bag`)
of :class:`bench.common.MultiAxisMotion`, cached under the temp dir keyed by their parameters.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

from bench.common import (Check, MultiAxisMotion, cache_dir, cache_key, case_result, imu_arrays,
                          log, python_env, run_measured)

RATE_HZ = 100.0
RATIO_DURATION_S = 3600.0
RSS_DURATION_S = 36_000.0
RSS_LIMIT_MB = 300.0
ADDED_LIMIT = 2.0
FMSS_TOL = 1e-6
"""The bag holds the reference arrays exactly (float64 CDR, uniform stamps): scoring must give
the directly computed FMSS up to chunking round-off."""
GENERATOR_VERSION = 1

READ_ONLY_SCRIPT = r"""
import sys, time
from pathlib import Path
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
t0 = time.perf_counter()
n = 0
with AnyReader([Path(sys.argv[1])], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
    for connection, t_ns, raw in reader.messages():
        msg = reader.deserialize(raw, connection.msgtype)
        n += 1
print(n, time.perf_counter() - t0)
"""


def synthetic_bag(duration_s, rate_hz=RATE_HZ):
    """Path of a cached MCAP IMU bag of :class:`MultiAxisMotion` (generated on first use)."""
    from kinetosis_ros.io.synthetic import write_imu_bag

    key = cache_key(kind="imu_bag", duration_s=duration_s, rate_hz=rate_hz,
                    motion=repr(MultiAxisMotion()), version=GENERATOR_VERSION)
    path = cache_dir() / f"imu_{int(duration_s)}s_{int(rate_hz)}hz_{key}"
    if (path / "metadata.yaml").exists():
        return path
    tmp = path.with_name(path.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    log(f"score: generating a {duration_s / 3600:.0f} h, {rate_hz:.0f} Hz bag (cached in {path})")
    t0 = time.perf_counter()
    write_imu_bag(tmp, duration_s, rate_hz, motion=MultiAxisMotion())
    tmp.rename(path)  # a killed generation leaves only the .partial directory
    log(f"score: bag written in {time.perf_counter() - t0:.1f} s")
    return path


def reference_fmss_final(duration_s, rate_hz=RATE_HZ):
    """Final FMSS per model from the core models on the arrays the bag holds."""
    from kinetosis_ros.models.frames import head_inputs_from_imu
    from kinetosis_ros.models.svc_linear import LinearSVC
    from kinetosis_ros.models.svc_nonlinear import NonlinearSVC

    _, s, w, q = imu_arrays(duration_s, rate_hz)
    inputs = head_inputs_from_imu(s, w, q)
    del s, w, q
    dt = 1.0 / rate_hz
    return {"nonlinear": float(NonlinearSVC().simulate(inputs, dt).fmss[-1]),
            "linear": float(LinearSVC().simulate(inputs, dt).fmss[-1])}


def kinetosis_score(bag, timeout_s=900.0, details=None):
    """Run ``kinetosis score BAG --json``; returns ``(wall_s, peak_rss_mb, summary)``."""
    argv = [sys.executable, "-m", "kinetosis_ros.cli.main", "score", str(bag), "--json"]
    code, wall, rss, out, err = run_measured(argv, env=python_env(), timeout_s=timeout_s,
                                             details=details, warm=[bag])
    if code != 0:
        raise RuntimeError(f"kinetosis score exited {code}: {err.strip()[-800:]}")
    return wall, rss, json.loads(out)


def read_only(bag, timeout_s=900.0, details=None):
    """Run the read-alone baseline; returns ``(wall_s, peak_rss_mb, messages)``."""
    argv = [sys.executable, "-c", READ_ONLY_SCRIPT, str(bag)]
    code, wall, rss, out, err = run_measured(argv, env=python_env(), timeout_s=timeout_s,
                                             details=details, warm=[bag])
    if code != 0:
        raise RuntimeError(f"read-only baseline exited {code}: {err.strip()[-800:]}")
    return wall, rss, int(out.split()[0])


def _fmss_checks(summary, reference, label):
    diffs = {m: abs(summary["fmss_final"][m] - reference[m]) for m in reference}
    worst = max(diffs.values())
    return worst, [Check(f"|FMSS final score - core| {label}", worst, f"< {FMSS_TOL:g}",
                         worst < FMSS_TOL)]


def case_score(quick=False):
    bag = synthetic_bag(RATIO_DURATION_S)
    n_expected = int(round(RATIO_DURATION_S * RATE_HZ)) + 1
    repeats = 1 if quick else 2
    read_runs, score_runs = [], []
    summary = None
    for _ in range(repeats):  # interleaved: both see the same machine load
        log("score: reading the 1 h bag alone (AnyReader iterate + deserialize)")
        read_wall, read_rss, n_read = read_only(bag)
        log(f"score: read {n_read} messages in {read_wall:.2f} s; now kinetosis score")
        score_wall, score_rss, summary = kinetosis_score(bag)
        log(f"score: kinetosis score took {score_wall:.2f} s")
        read_runs.append((read_wall, read_rss))
        score_runs.append((score_wall, score_rss))
    baseline_s = min(r[0] for r in read_runs)
    ours_s = min(r[0] for r in score_runs)
    added = (ours_s - baseline_s) / baseline_s
    ref_1h = reference_fmss_final(RATIO_DURATION_S)
    diff_1h, checks = _fmss_checks(summary, ref_1h, "1 h")
    checks = [Check("time added by scoring / read time", added, f"< {ADDED_LIMIT:g}",
                    added < ADDED_LIMIT),
              Check("messages read (1 h bag)", n_read, f"== {n_expected}", n_read == n_expected),
              Check("samples scored (1 h bag)", summary["samples"], f"== {n_expected}",
                    summary["samples"] == n_expected)] + checks

    # Memory: the 10-hour bag, streamed.
    bag10 = synthetic_bag(RSS_DURATION_S)
    log("score: kinetosis score on the 10 h bag (peak RSS)")
    split10 = {}
    wall10, rss10, summary10 = kinetosis_score(bag10, timeout_s=1800.0, details=split10)
    log(f"score: 10 h bag scored in {wall10:.1f} s, peak RSS {rss10:.0f} MB")
    n10 = int(round(RSS_DURATION_S * RATE_HZ)) + 1
    ref_10h = reference_fmss_final(RSS_DURATION_S)
    diff_10h, checks10 = _fmss_checks(summary10, ref_10h, "10 h")
    checks += [Check("peak RSS kinetosis score, 10 h bag (MB)", rss10, f"< {RSS_LIMIT_MB:g}",
                     rss10 < RSS_LIMIT_MB),
               Check("samples scored (10 h bag)", summary10["samples"], f"== {n10}",
                     summary10["samples"] == n10)] + checks10
    rss_1h = min(r[1] for r in score_runs)
    return case_result(
        "score_vs_read", ours_s, baseline_s, added,
        "scoring adds < 2x the read time; peak RSS < 300 MB on a 10 h bag", checks,
        ratio_definition="(ours_s - baseline_s) / baseline_s: time added over the read time",
        added_over_read=added, bag_messages=n_read, bag_mb=_size_mb(bag),
        read_all_s=[r[0] for r in read_runs], score_all_s=[r[0] for r in score_runs],
        read_rss_mb=min(r[1] for r in read_runs), score_1h_rss_mb=rss_1h,
        score_10h_s=wall10, score_10h_rss_mb=rss10, bag_10h_messages=n10,
        score_10h_peak_rss_anon_mb=split10.get("peak_rss_anon_mb"),
        score_10h_peak_rss_file_mb=split10.get("peak_rss_file_mb"),
        bag_10h_mb=_size_mb(bag10), rss_growth_1h_to_10h_mb=rss10 - rss_1h,
        score_realtime_factor_10h=RSS_DURATION_S / wall10,
        fmss_final_abs_diff=max(diff_1h, diff_10h),
        fmss_final_1h=summary["fmss_final"], fmss_final_10h=summary10["fmss_final"],
        includes="subprocess wall times: interpreter start, imports and numba cache load "
        "included; the bag in the page cache (read just before each run, not timed)")


def _size_mb(path):
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file()) / 2**20


if __name__ == "__main__":  # python -m bench.case_score: generate the cached bags only
    for d in (RATIO_DURATION_S, RSS_DURATION_S):
        print(synthetic_bag(d))


# ---------------------------------------------------------------------------------------------
# Case: scoring against rosbags and against the floor of reading the chunks (issue 17)
# ---------------------------------------------------------------------------------------------
FLOOR_SCRIPT = r"""
import sys, time
t0 = time.perf_counter()
import struct
import numpy as np
from backports import zstd
data = open(sys.argv[1], "rb").read()
head, n, touched, chunk, pos = struct.Struct("<BQ"), 0, 0, None, 8
while pos < len(data):
    op, length = head.unpack_from(data, pos)
    body = pos + 9
    if op == 0x06:    # Chunk: decompress it
        clen = struct.unpack_from("<I", data, body + 28)[0]
        compression = data[body + 32:body + 32 + clen].decode()
        dlen = struct.unpack_from("<Q", data, body + 32 + clen)[0]
        raw = data[body + 40 + clen:body + 40 + clen + dlen]
        chunk = np.frombuffer(zstd.decompress(raw) if compression == "zstd" else raw, np.uint8)
    elif op == 0x07 and chunk is not None:    # its Message Index: touch every message
        count = struct.unpack_from("<I", data, body + 2)[0] // 16
        offsets = np.frombuffer(data, "<u8", 2 * count, body + 6)[1::2].astype(np.int64)
        lengths = chunk[offsets[:, None] + np.arange(1, 9)].copy().view("<u8").ravel()
        touched += int(chunk[offsets].sum()) + int(chunk[offsets + 8 + lengths.astype(np.int64)].sum())
        n += count
    elif op in (0x0F, 0x02):    # DataEnd, Footer
        break
    pos = body + length
print(n, touched, time.perf_counter() - t0)
"""
"""The floor: decompress every chunk and touch every message (its opcode and last byte, found
through the chunk's Message Index records, all messages of a chunk at once with numpy),
nothing else: no CRC, no deserialisation, no models, no Python per message.  (Until
2026-12-16 the floor was the ``mcap`` library's StreamReader building one Message object per
message, 4x the CPU of this one: a slow Python loop, not a floor.)"""

DECOMPRESS_SCRIPT = r"""
import sys, time
t0 = time.perf_counter()
from mcap.records import Chunk
from mcap.stream_reader import StreamReader
from backports import zstd
size = 0
with open(sys.argv[1], "rb") as stream:
    for record in StreamReader(stream, skip_magic=False, emit_chunks=True).records:
        if type(record) is Chunk:
            size += len(zstd.decompress(record.data) if record.compression == "zstd"
                        else record.data)
print(size, time.perf_counter() - t0)
"""
"""Below the floor, for scale: only the chunks' zstd decompression (not a target)."""

IMPORTS_SCRIPT = r"""
import time
t0 = time.perf_counter()
import kinetosis_ros.cli.score, kinetosis_ros.io.scoring, kinetosis_ros.models.pipeline
print(time.perf_counter() - t0)
"""
"""What ``kinetosis score`` imports before it reads a byte (numpy; numba only when the kernels
are not built ahead of time; no longer scipy.signal or rosbags): the part of its time no
reading path can remove."""

ROSBAGS_FACTOR = 4.0
FLOOR_FACTOR = 2.0


def zstd_bag(duration_s, rate_hz=RATE_HZ):
    """The cached bag of :func:`synthetic_bag` rewritten with zstd-compressed 1 MiB chunks, as
    ``ros2 bag record --storage-preset-profile zstd_fast`` records them (the ``mcap`` writer;
    schemas, channels with their QoS metadata and the rosbag2 metadata record carried over)."""
    from kinetosis_ros.io.synthetic import rewrite_mcap

    source = synthetic_bag(duration_s, rate_hz)
    path = source.with_name(source.name + "_zstd")
    if (path / "metadata.yaml").exists():
        return path
    tmp = path.with_name(path.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    (src_file,) = sorted(source.glob("*.mcap"))
    log(f"score: rewriting {src_file.name} with zstd chunks (cached in {path})")
    out_file = tmp / src_file.name.replace(source.name, path.name)  # as metadata.yaml names it
    rewrite_mcap(src_file, out_file, "zstd", library="kinetosis bench")
    meta = (source / "metadata.yaml").read_text().replace(source.name, path.name)
    (tmp / "metadata.yaml").write_text(meta)
    tmp.rename(path)
    return path


def _script(script, bag, timeout_s=900.0, details=None):
    argv = [sys.executable, "-c", script, str(bag)]
    code, wall, rss, out, err = run_measured(argv, env=python_env(), timeout_s=timeout_s,
                                             details=details, warm=[bag])
    if code != 0:
        raise RuntimeError(f"{script.split()[2]} script exited {code}: {err.strip()[-800:]}")
    return wall, out.split()


def case_score_speed(quick=False):
    import os

    bag = zstd_bag(RATIO_DURATION_S)
    (mcap_file,) = sorted(bag.glob("*.mcap"))
    n_expected = int(round(RATIO_DURATION_S * RATE_HZ)) + 1
    repeats = 2 if quick else 3
    names = ("rosbags", "floor", "ours", "decompress", "imports")
    runs = {k: [] for k in names}
    cpu = {k: [] for k in names}
    summary = n_read = n_floor = None
    for i in range(repeats):  # interleaved: all of them see the same machine load
        log(f"score_speed: round {i + 1}/{repeats}: rosbags read, floor, kinetosis score")
        for name in names:
            split = {}
            if name == "rosbags":
                wall, _, n_read = read_only(bag, details=split)
            elif name == "ours":
                wall, _, summary = kinetosis_score(bag, details=split)
            else:
                script = {"floor": FLOOR_SCRIPT, "decompress": DECOMPRESS_SCRIPT,
                          "imports": IMPORTS_SCRIPT}[name]
                wall, out = _script(script, mcap_file, details=split)
                if name == "floor":
                    n_floor = int(out[0])
            runs[name].append(wall)
            cpu[name].append(split.get("cpu_s"))
        log(f"score_speed: rosbags {runs['rosbags'][-1]:.2f} s, floor {runs['floor'][-1]:.2f} s, "
            f"score {runs['ours'][-1]:.2f} s (CPU {cpu['rosbags'][-1]:.2f} / "
            f"{cpu['floor'][-1]:.2f} / {cpu['ours'][-1]:.2f} s)")
    best = {k: min(v) for k, v in runs.items()}
    best_cpu = {k: min(v) for k, v in cpu.items()}
    vs_rosbags = best["rosbags"] / best["ours"]
    vs_floor = best["ours"] / best["floor"]
    ref = reference_fmss_final(RATIO_DURATION_S)
    diff, fmss_checks = _fmss_checks(summary, ref, "1 h zstd bag")
    checks = [Check("rosbags read+deserialise / kinetosis score (wall)", vs_rosbags,
                    f">= {ROSBAGS_FACTOR:g}", vs_rosbags >= ROSBAGS_FACTOR),
              Check("kinetosis score / floor (decompress + touch every message; wall)", vs_floor,
                    f"<= {FLOOR_FACTOR:g}", vs_floor <= FLOOR_FACTOR),
              Check("messages read by rosbags", n_read, f"== {n_expected}", n_read == n_expected),
              Check("messages touched by the floor", n_floor, f"== {n_expected}",
                    n_floor == n_expected),
              Check("samples scored", summary["samples"], f"== {n_expected}",
                    summary["samples"] == n_expected)] + fmss_checks
    return case_result(
        "score_vs_rosbags_and_floor", best["ours"], best["rosbags"], vs_rosbags,
        f">= {ROSBAGS_FACTOR:g}x rosbags read+deserialise; <= {FLOOR_FACTOR:g}x the floor "
        "(decompress every chunk, touch every message)", checks,
        ratio_definition="baseline_s / ours_s (rosbags AnyReader read + deserialise over "
        "kinetosis score, same zstd bag, same run)",
        floor_s=best["floor"], over_floor=vs_floor, decompress_only_s=best["decompress"],
        score_imports_s=best["imports"],
        cpu_s=best_cpu, rosbags_over_score_cpu=best_cpu["rosbags"] / best_cpu["ours"],
        score_over_floor_cpu=best_cpu["ours"] / best_cpu["floor"],
        all_s=runs, all_cpu_s=cpu, bag_mb=_size_mb(bag), bag_messages=n_expected,
        fmss_final_abs_diff=diff, load_avg_1min_at_end=os.getloadavg()[0],
        includes="every side a subprocess end to end (interpreter start and imports included), "
        "min of the interleaved rounds; score with its filter designs and numba kernels "
        "cached (the first round warms both); the bag in the page cache (read just before "
        "each run, not timed)")
