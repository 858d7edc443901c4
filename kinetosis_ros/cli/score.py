"""``kinetosis score``: offline FMSS, conflict, MSDV_z/VI and data quality of recorded flight data.

Exit codes (docs/faults.md): 0 scored completely; 1 partial result -- the bag was truncated or
damaged (only the readable part was scored), labelled partial by ``recorder --repair``, or a
model had to restart after a non-finite output -- labelled so in every output (JSON
``"partial"``, CSV column ``partial``, Parquet metadata ``kinetosis.partial``, result-bag
``custom_data``), or, with ``--recursive``, some bags failed or were partial; 2 bad input
(nothing written); 3 internal error (a bug: nothing written, the message says what failed).
"""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from kinetosis_ros.cli.output import plural, progress, sig, wrote
from kinetosis_ros.errors import InputError

MODEL_CHOICES = {"nonlinear": ("nonlinear",), "linear": ("linear",), "both": ("nonlinear", "linear"),
                 "in1": ("in1",), "all": ("nonlinear", "linear", "in1")}
"""--model: the paper's models (FMSS), the published IN1 model (MSI %), or all three."""


def register(subparsers):
    p = subparsers.add_parser(
        "score", epilog="example: kinetosis score bags/graph_new_seed1_lockstep_60s --plot score.png --out scored.csv",
        help="score a bag (or a directory of bags): FMSS, conflict, MSDV_z, data quality",
        description="Score recorded flight data with the kinetosis models. PATH is a rosbag2 "
        "directory (MCAP or SQLite3), a .mcap file or a ROS 1 .bag; with --recursive a directory "
        "searched for bags. The input is sensor_msgs/Imu, or nav_msgs/Odometry plus "
        "geometry_msgs/AccelStamped; it is resampled onto a uniform grid at its median rate by "
        "linear interpolation (docs/data.md).")
    p.add_argument("path", metavar="PATH", help="bag directory/file, or a directory of bags")
    p.add_argument("--imu-topic", help="sensor_msgs/Imu topic (default: the only Imu topic)")
    p.add_argument("--odom-topic", help="nav_msgs/Odometry topic (with --accel-topic)")
    p.add_argument("--accel-topic", help="geometry_msgs/AccelStamped topic paired with --odom-topic")
    p.add_argument("--model", choices=sorted(MODEL_CHOICES), default="both",
                   help="kinetosis model(s): the paper's nonlinear/linear (both, default; FMSS), "
                   "in1 (the published IN1 model, MSI %%) or all")
    p.add_argument("--json", action="store_true", help="print only JSON on stdout")
    p.add_argument("--plot", metavar="FILE.png", help="figure of FMSS and conflict over time")
    p.add_argument("--html", metavar="FILE.html",
                   help="self-contained HTML report (zoomable FMSS/conflict plots, data quality; "
                   "with --recursive a sortable fleet table linking to every flight); opens "
                   "offline in any browser")
    p.add_argument("--out", metavar="RESULT",
                   help="write the scored series: RESULT.csv, RESULT.parquet (needs pyarrow) "
                   "or a rosbag2 MCAP directory (any other name); an existing RESULT is "
                   "refused unless --force")
    p.add_argument("--force", action="store_true",
                   help="replace existing --out/--plot/--html files (atomically, once the new one is "
                   "complete)")
    p.add_argument("--max-gap", type=float, default=1.0, metavar="S",
                   help="longest gap interpolated across, s; longer time jumps are rejected "
                   "(default 1)")
    p.add_argument("--drop-invalid", action="store_true",
                   help="drop NaN/Inf samples (counted as dropped) instead of rejecting the bag")
    p.add_argument("--no-orientation", choices=("error", "gyro"), default="error",
                   help="IMU without orientation (REP-145 covariance -1): reject (default) or "
                   "integrate the gravity direction from the gyro")
    p.add_argument("--chunk-size", type=int, default=20_000, metavar="N",
                   help="messages per streamed chunk (memory vs speed; default %(default)s)")
    p.add_argument("--cabin", metavar="CABIN.yaml",
                   help="also score every seat of a cabin file (seats and IMU position, "
                   "base_link metres; e.g. config/cabin.yaml): per-seat table, worst seat")
    p.add_argument("--recursive", action="store_true",
                   help="score every bag under the directory PATH; print one summary table")
    p.add_argument("--jobs", type=int, default=0, metavar="N",
                   help="parallel processes for --recursive, each scoring a bag on one core "
                   "(default: number of cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="with --recursive: run on this Dask cluster (needs the 'fleet' extra)")
    p.add_argument("--scheduler-timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the Dask scheduler (default 10)")
    p.set_defaults(func=run)


def _options(args):
    from kinetosis_ros.io.quality import QualityPolicy
    from kinetosis_ros.io.scoring import ScoreOptions

    if args.chunk_size < 2:
        raise InputError("--chunk-size must be at least 2")
    if not args.max_gap > 0:
        raise InputError("--max-gap must be positive")
    return ScoreOptions(
        imu_topic=args.imu_topic, odom_topic=args.odom_topic, accel_topic=args.accel_topic,
        models=MODEL_CHOICES[args.model], chunk_size=args.chunk_size,
        policy=QualityPolicy(max_gap_s=args.max_gap, drop_invalid=args.drop_invalid),
        no_orientation=args.no_orientation, cabin=_cabin(args.cabin))


def _cabin(path):
    if not path:
        return None  # the cabin module pulls in the streaming models: only when asked for
    from kinetosis_ros.io.cabin import load_cabin

    return load_cabin(path)


def run(args):
    options = _options(args)
    if args.recursive:
        return run_recursive(args, options)
    if args.scheduler:
        raise InputError("--scheduler needs --recursive")
    return run_single(args, options)


# ---------------------------------------------------------------------------------------------
def run_single(args, options):
    from contextlib import ExitStack

    from kinetosis_ros.io.bags import atomic_output
    from kinetosis_ros.io.results import sink_for
    from kinetosis_ros.io.scoring import score_bag

    with ExitStack() as stack:
        sinks = []
        if args.out:
            tmp_out = stack.enter_context(atomic_output(args.out, overwrite=args.force))
            sink = sink_for(args.out)(tmp_out)
            stack.callback(sink.close)  # closed before the rename (LIFO)
            sinks.append(sink)
        tmp_plot = (stack.enter_context(atomic_output(args.plot, overwrite=args.force))
                    if args.plot else None)
        tmp_html = (stack.enter_context(atomic_output(args.html, overwrite=args.force))
                    if args.html else None)
        with progress(desc="score: messages", unit="msg") as bar:
            result = score_bag(args.path, options, sinks, progress=_bar_update(bar))
        for sink in sinks:
            sink.close(result.summary["partial_reasons"])
        if tmp_plot is not None:
            plot_result(result, tmp_plot)
        if tmp_html is not None:
            from kinetosis_ros.io.html_report import flight_page

            tmp_html.write_text(flight_page(result), encoding="utf-8")
    summary = result.summary
    if args.out:
        summary["out"] = str(args.out)
    for key in ("plot", "html"):
        if getattr(args, key):
            summary[key] = str(getattr(args, key))
    for path in (args.out, args.plot, args.html):
        if path:
            wrote(path, summary)
    if args.json:
        from kinetosis_ros.cli.output import emit_json

        emit_json(summary)
    else:
        print_summary(summary)
    for note in summary["quality"]["notes"]:
        print(f"kinetosis score: note: {note}", file=sys.stderr)
    if summary["quality"].get("warning"):
        print(f"kinetosis score: warning: {summary['quality']['warning']}", file=sys.stderr)
    if summary["partial"]:
        what = ("bag is truncated: scored only the readable " if summary["quality"]["truncated"]
                else "partial result: scored ")
        print(f"kinetosis score: {args.path}: {what}{summary['samples']} samples (exit 1, "
              f"labelled partial in every output): " + "; ".join(summary["partial_reasons"]),
              file=sys.stderr)
        return 1
    return 0


def _bar_update(bar):
    def update(messages, total):
        if total and bar.total != total:
            bar.total = total
        bar.update(messages)
    return update


def print_summary(s):
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    q = s["quality"]
    table = Table(title=escape(f"kinetosis score: {s['bag']}  [{s['topic']}]"),
                  title_justify="left")
    table.add_column("model")
    table.add_column("score")
    table.add_column("final", justify="right")
    table.add_column("max", justify="right")
    table.add_column("conflict final x/y/z (m/s^2)", justify="right")
    table.add_column("conflict RMS x/y/z (m/s^2)", justify="right")
    for m in s["models"]:
        final, peak, kind = _score_of(s, m)
        table.add_row(m, kind, sig(final), sig(peak),
                      " ".join(f"{v:+.3f}" for v in s["conflict_final"][m]),
                      " ".join(f"{v:.3f}" for v in s["conflict_rms"][m]))
    console = Console(file=sys.stdout, soft_wrap=True, width=120)
    console.print(table)
    console.print(escape(
        f"samples {s['samples']}  duration {s['duration_s']:.2f} s  rate {sig(q['rate_hz'], 4)} Hz  "
        f"MSDV_z {sig(s['msdv_z'])} m/s^1.5  VI {sig(s['vi_pct'])} %\n"
        f"quality: gaps {q['gaps']} (longest {q['longest_gap_s']:.3f} s), dropped samples "
        f"{q['dropped_samples']}, NaN/Inf dropped {q['nonfinite_samples']}, "
        f"truncated {q['truncated']}"
        + (f"\nPARTIAL RESULT: {'; '.join(s['partial_reasons'])}" if s.get("partial") else "")))
    if "seats" in s:
        from kinetosis_ros.cli.cabin import seat_table

        Console(file=sys.stdout, soft_wrap=True, width=170).print(seat_table(s))  # 3 models


def _score_of(summary, model):
    """(final, max, label) of a model's score in a summary: FMSS, or IN1's MSI %."""
    if model in summary.get("msi_final_pct", {}):
        return summary["msi_final_pct"][model], summary["msi_max_pct"][model], "MSI %"
    return summary["fmss_final"][model], summary["fmss_max"][model], "FMSS"


def plot_result(result, path):
    """Score per model (FMSS; IN1's MSI % on a second axis) and conflict components, PNG."""
    from kinetosis_ros.cli.figures import matplotlib_pyplot

    plt = matplotlib_pyplot()
    series, s = result.series, result.summary
    t = series["t_s"]
    from kinetosis_ros.io.scoring import series_key

    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    msi_axis = None
    for m, style in zip(s["models"], ("-", "--", ":")):
        final, _, kind = _score_of(s, m)
        ax = axes[0]
        if kind != "FMSS":
            msi_axis = msi_axis or axes[0].twinx()
            ax = msi_axis
            ax.set_ylabel("MSI (%)")
        ax.plot(t, series[series_key(m)], style, color="k" if kind != "FMSS" else None,
                label=f"{m}: final {sig(final)} ({kind})")
        for i, (axis, colour) in enumerate(zip("xyz", ("C0", "C1", "C2"))):
            axes[1].plot(t, series[f"conflict/{m}"][:, i], style, color=colour, lw=0.8,
                         label=f"{m} dv_{axis}")
    axes[0].set_ylabel("FMSS (0-20)")
    axes[0].legend(loc="upper left")
    if msi_axis is not None:
        msi_axis.legend(loc="lower right")
    axes[0].set_title(f"{Path(s['bag']).name} [{s['topic']}]  MSDV_z {sig(s['msdv_z'])} m/s^1.5, "
                      f"VI {sig(s['vi_pct'])} %")
    axes[1].set_ylabel("conflict dv (m/s^2), head frame")
    axes[1].set_xlabel("time from first sample (s)")
    axes[1].legend(loc="upper left", ncol=2, fontsize="small")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
def run_recursive(args, options):
    from kinetosis_ros.io.bags import atomic_output, find_bags
    from kinetosis_ros.io.scoring import display_row, summary_row

    if args.out or args.plot:
        raise InputError("--out and --plot score one bag; they do not combine with --recursive")
    unreadable = []
    bags = find_bags(args.path, unreadable)
    if not bags and not unreadable:
        raise InputError(f"{args.path}: no bags found (rosbag2 directories, .mcap or .bag files)")
    with atomic_output(args.html, overwrite=args.force) if args.html else _no_file() as tmp_html:
        rows = score_many(bags, options, jobs=args.jobs, scheduler=args.scheduler,
                          scheduler_timeout_s=args.scheduler_timeout,
                          row=display_row if args.html else summary_row) if bags else []
        rows += [{"bag": str(path), "error": reason} for path, reason in unreadable]
        if tmp_html is not None:
            from kinetosis_ros.io.html_report import fleet_page

            tmp_html.write_text(fleet_page(rows, options.models), encoding="utf-8")
        rows = [{k: v for k, v in r.items() if k != "display"} for r in rows]
    if args.json:
        from kinetosis_ros.cli.output import emit_json

        emit_json({"bags": rows, "scored": sum("error" not in r for r in rows),
                   "failed": sum("error" in r for r in rows),
                   "partial": sum(bool(r.get("partial")) for r in rows),
                   "written": [wrote(args.html)] if args.html else []})
    else:
        if args.html:
            wrote(args.html)
        print_table(rows, options.models)
    failed = [r for r in rows if "error" in r]
    for r in failed:
        print(f"kinetosis score: {r['bag']}: not scored: {r['error']}", file=sys.stderr)
    for r in rows:
        if r.get("partial"):
            print(f"kinetosis score: {r['bag']}: partial result: "
                  + "; ".join(r["partial_reasons"]), file=sys.stderr)
    print(f"kinetosis score: {len(rows) - len(failed)} of {plural(len(rows), 'bag')} scored"
          f" ({sum(bool(r.get('partial')) for r in rows)} partial), {len(failed)} not scored",
          file=sys.stderr)
    if len(failed) == len(rows):
        return 2
    return 1 if failed or any(r.get("partial") for r in rows) else 0


def _no_file():
    from contextlib import nullcontext

    return nullcontext(None)


def score_many(bags, options, jobs=0, scheduler=None, scheduler_timeout_s=10.0, row=None):
    """Summary rows (or ``{"bag", "error"}``) of many bags, in the order of ``bags``.

    Parallel across local processes (``jobs``, default one per core), or on the Dask cluster
    at ``scheduler`` (``dask.distributed``; each bag is one task, scored where it runs); each bag
    in one thread (``ScoreOptions.threads`` off) unless it is the only one.  ``row`` is the
    per-bag function (default ``io.scoring.summary_row``).  The bags are handed out largest
    first, so that no worker is left scoring a long flight alone at the end.
    """
    from kinetosis_ros.io.scoring import summary_row

    summary_row = row or summary_row

    bags = [str(b) for b in bags]
    order = largest_first(bags)
    # A fleet's parallelism is its workers (--jobs, one per core by default): each scores a bag
    # in one thread, so N workers use N cores (a bag's reading threads would only add hand-offs
    # where the workers fill the cores, and make --jobs 1 take 1.5 cores).  One bag alone is
    # read beside its models, as by kinetosis score BAG.
    per_bag = dataclasses.replace(options, threads=len(bags) == 1)
    if scheduler:
        try:
            from dask.distributed import Client
        except ImportError:
            raise InputError("--scheduler needs dask.distributed: pip install "
                             "'kinetosis_ros[fleet]'") from None
        try:
            client = Client(scheduler, timeout=f"{scheduler_timeout_s}s")
        except OSError as exc:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        with client:
            # Earlier submissions run first (higher priority): the largest bags lead.
            futures = [client.submit(summary_row, bags[i], options=per_bag, pure=False,
                                     priority=len(order) - rank)
                       for rank, i in enumerate(order)]
            return _in_input_order(order, client.gather(futures))
    import os
    from concurrent.futures import ProcessPoolExecutor

    from kinetosis_ros.cli.output import progress

    jobs = jobs or os.cpu_count() or 1
    if jobs == 1 or len(bags) == 1:
        return [summary_row(b, per_bag) for b in progress(bags, desc="bags")]
    # The workers are forked from this process: what it has imported, they need not.
    from kinetosis_ros.models import pipeline  # noqa: F401 - numpy, numba and the models

    with ProcessPoolExecutor(max_workers=min(jobs, len(bags))) as pool:
        rows = list(progress(pool.map(summary_row, [bags[i] for i in order],
                                      [per_bag] * len(bags)), total=len(bags), desc="bags"))
    return _in_input_order(order, rows)


def largest_first(paths):
    """Indices of ``paths`` by decreasing size on disk (a bag directory: its files)."""
    def size(path):
        path = Path(path)
        try:
            if path.is_dir():
                return sum(f.stat().st_size for f in path.iterdir() if f.is_file())
            return path.stat().st_size
        except OSError:
            return 0   # unreadable: scored (and reported) like any other
    sizes = [size(p) for p in paths]
    return sorted(range(len(paths)), key=lambda i: (-sizes[i], i))


def _in_input_order(order, rows):
    out = [None] * len(order)
    for i, r in zip(order, rows):
        out[i] = r
    return out


def print_table(rows, models):
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    table = Table(title=f"kinetosis score: {plural(len(rows), 'bag')}", title_justify="left")
    for col in ["bag", "topic", "duration s",
                *[f"MSI % {m}" if m == "in1" else f"FMSS {m}" for m in models], "MSDV_z",
                "VI %", "rate Hz", "gaps", "dropped", "status"]:
        table.add_column(col, justify="left" if col in ("bag", "topic", "status") else "right")
    for r in rows:
        if "error" in r:
            table.add_row(escape(r["bag"]), "", "", *[""] * len(models), "", "", "", "", "",
                          "error (see stderr)")
            continue
        q = r["quality"]
        table.add_row(escape(r["bag"]), escape(r["topic"]), f"{r['duration_s']:.1f}",
                      *[sig(_score_of(r, m)[0]) for m in models], sig(r['msdv_z']),
                      sig(r['vi_pct']), sig(q['rate_hz'], 4), str(q["gaps"]),
                      str(q["dropped_samples"]),
                      "truncated" if q["truncated"] else "partial" if r.get("partial") else "ok")
    Console(file=sys.stdout, soft_wrap=True, width=200).print(table)
