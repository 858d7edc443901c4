"""``kinetosis synthesize``: the ACAH gains with the least kinetosis that keep every margin with
the actuator and delay in the loop (issue 11).  Thin wrapper over
:mod:`kinetosis_ros.flight.synthesis`."""
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from kinetosis_ros.cli.output import emit_json, progress, sig, wrote
from kinetosis_ros.errors import InputError
from kinetosis_ros.cli.afcs import (_add_unmodelled_args, _unmodelled_from_args,
                                   study_option_errors)
from kinetosis_ros.contract import AXES
from kinetosis_ros.flight.study import DEFAULT_DT_S
from kinetosis_ros.flight.turbulence import W20_KT

EXAMPLE = """example:
  kinetosis synthesize --delay 0.1 --actuator-bandwidth 40 --out gains.yaml
  kinetosis synthesize --delay 0.1 --actuator-bandwidth 40 --model in1 --json
  kinetosis graph --duration 60 --lockstep --params-file gains.yaml
"""


def register(subparsers):
    from kinetosis_ros.flight import synthesis as core

    p = subparsers.add_parser(
        "synthesize", help="kinetosis-optimal ACAH gains under margin, ADS-33 and activity limits",
        description="Find the roll/pitch ACAH gains that minimise the paired mean 20-minute "
                    "FMSS (--model in1: IN1's MSI) of the study (same CETI seeds as `kinetosis "
                    "study`) while the whole "
                    "MIMO loop is stable and every loop keeps PM, GM, DRB and DRP with the "
                    "actuator and delay in the loop, and no control moves more than "
                    "--rms-factor times the `new` preset's.  Search: differential evolution + "
                    "COBYLA on a covariance surrogate; answer confirmed by the nonlinear study "
                    "against the presets.",
        epilog=EXAMPLE, formatter_class=_Formatter)
    _add_unmodelled_args(p, "vehicle dynamics the design model leaves out, in every loop of "
                            "the synthesis (default: none)")
    g = p.add_argument_group("constraints")
    g.add_argument("--pm-min", type=float, default=core.SynthesisProblem.pm_min_deg, metavar="DEG",
                   help="minimum phase margin of every loop, deg (default 45)")
    g.add_argument("--gm-min", type=float, default=core.SynthesisProblem.gm_min_db, metavar="DB",
                   help="minimum gain margin of every loop, dB (default 6)")
    g.add_argument("--rms-factor", type=float, default=core.DEFAULT_RMS_FACTOR, metavar="F",
                   help="rms of every control at most F x the `new` preset's (default 2; "
                        "inf: no limit)")
    g = p.add_argument_group("problem")
    g.add_argument("--controller", type=str.upper, choices=("PI", "PID"), default="PID",
                   help="roll/pitch controller, pi or pid (default pid)")
    g.add_argument("--free", default="roll,pitch", metavar="AXES",
                   help="axes whose gains are decision variables (default roll,pitch; heave and "
                        "yaw stay at the `new` design unless listed)")
    g.add_argument("--model", choices=core.MODELS, default="paper",
                   help="kinetosis model of the objective: paper (the paper-calibrated 6-DOF "
                        "SVC model, FMSS) or in1 (the published IN1 model, MSI %%; searched on "
                        "its own linear surrogate, confirmed by its nonlinear study) (default "
                        "paper)")
    g.add_argument("--turbulence", choices=tuple(W20_KT), default="medium",
                   help="CETI level (default medium)")
    g.add_argument("--seeds", type=int, default=4, help="turbulence seeds 0..N-1 (default 4)")
    g.add_argument("--duration", type=float, default=1200.0, metavar="S",
                   help="exposure, s (default 1200)")
    g.add_argument("--dt", type=float, default=DEFAULT_DT_S, metavar="S",
                   help=f"study sample interval, s (default {DEFAULT_DT_S})")
    g.add_argument("--maxiter", type=int, default=core.DE_MAXITER,
                   help=f"differential-evolution generations (default {core.DE_MAXITER})")
    g = p.add_argument_group("output")
    g.add_argument("--out", metavar="GAINS.yaml",
                   help="write a ROS 2 parameter file for acah_controller")
    g.add_argument("--pareto", metavar="FIG.png", nargs="?", const="pareto.png",
                   help="also trace the objective against control activity (limits from 0.5x "
                        "`new`'s rms up to --rms-factor) and against PM (--pm-min up 30 deg), "
                        "each point an optimum under that limit, confirmed by the nonlinear "
                        "study: figure, table FIG.csv (default file pareto.png)")
    g.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=cmd_synthesize)


class _Formatter(__import__("argparse").RawDescriptionHelpFormatter):
    pass


def problem_from_args(args):
    from kinetosis_ros.flight.synthesis import SynthesisProblem

    if args.delay is not None and not (math.isfinite(args.delay) and args.delay >= 0):
        raise InputError(f"--delay must be a non-negative number of seconds, got {args.delay}")
    if not (math.isfinite(args.pm_min) and 0.0 <= args.pm_min < 90.0):
        raise InputError(f"--pm-min must be in [0, 90) deg, got {args.pm_min}")
    unmodelled = _unmodelled_from_args(args)
    free = tuple(a.strip() for a in args.free.split(",") if a.strip())
    with study_option_errors():       # the problem checks; the message names the option
        return SynthesisProblem(
            unmodelled=unmodelled, turbulence=args.turbulence, seeds=args.seeds,
            duration_s=args.duration, dt_s=args.dt, pm_min_deg=args.pm_min,
            gm_min_db=args.gm_min, controller=args.controller, free_axes=free,
            rms_factor=args.rms_factor, model=args.model, maxiter=args.maxiter)


def cmd_synthesize(args):
    from kinetosis_ros.flight import synthesis as core

    t0 = time.perf_counter()
    problem = problem_from_args(args)
    if args.out:
        _check_writable(args.out)
    with progress(total=problem.maxiter + round(problem.duration_s), desc="synthesize") as bar:
        try:
            doc = core.synthesize(problem, progress=lambda n: bar.update(round(n)),
                                  stage=lambda text: bar.set_description(text[:40]))
        except core.SynthesisError as exc:
            if args.json and exc.document is not None:
                exc.document["wall_s"] = time.perf_counter() - t0
                emit_json({**exc.document, "error": str(exc)})
            raise
    evaluator = doc.pop("_evaluator")
    if args.pareto:
        with progress(total=round(problem.duration_s), desc="pareto front") as bar:
            doc["pareto"] = core.pareto(problem, evaluator,
                                        progress=lambda n: bar.update(round(n)))
        plot_pareto(args.pareto, doc["pareto"], doc)
        doc["pareto"]["plot"] = wrote(args.pareto, doc)
        table = str(Path(args.pareto).with_suffix(".csv"))
        write_front_table(table, doc["pareto"])
        doc["pareto"]["table"] = wrote(table, doc)
    if args.out:
        write_parameter_file(args.out, doc)
        doc["out"] = wrote(args.out, doc)
    doc["wall_s"] = time.perf_counter() - t0
    if args.json:
        emit_json(doc)
        return 0
    print_summary(doc)
    return 0


def _check_writable(path):
    parent = Path(path).resolve().parent
    if not parent.is_dir():
        raise InputError(f"--out {path}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise InputError(f"--out {path}: directory {parent} is not writable")


def write_parameter_file(path, doc):
    """ROS 2 parameter file for ``acah_controller`` (written whole or not at all)."""
    from kinetosis_ros.flight.synthesis import acah_parameters

    params = acah_parameters(doc)
    obj = doc["objective"]
    lines = [f"# kinetosis synthesize: {doc['problem']}",
             f"# study {obj['label']} {obj['final_mean']:.4g} (seeds {doc['problem']['seeds']}), "
             f"surrogate {doc['surrogate']['objective_final']:.4g}; paper-model FMSS "
             f"{doc['fmss_final_mean']:.4g}",
             "acah_controller:", "  ros__parameters:"]
    for name, value in params.items():
        if isinstance(value, list):
            value = "[" + ", ".join(repr(float(v)) for v in value) + "]"
        elif isinstance(value, str):
            value = f"'{value}'"
        lines.append(f"    {name}: {value}")
    tmp = Path(f"{path}.tmp{os.getpid()}")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)


def print_summary(doc):
    u = doc["problem"]["unmodelled_dynamics"]
    setting = ("no actuator, no delay" if u is None else
               f"actuator {u['actuator_bandwidth_rad_s'] or 'none'} rad/s, delay {u['delay_s']:g} s")
    print(f"synthesised ACAH ({doc['problem']['controller']} roll/pitch; {setting}; "
          f"{doc['evaluations']} evaluations, {doc['wall_s']:.0f} s)")
    print(f"{'axis':6} {'ctrl':4} {'kp':>9} {'ki':>9} {'kd':>8} {'DRB':>6} {'DRP dB':>6} "
          f"{'PM':>5} {'GM dB':>6} {'DM s':>6}")
    for axis in AXES:
        a = doc["design"][axis]
        gm = "inf" if a["gm_db"] is None else f"{a['gm_db']:.1f}"
        dm = "-" if a["delay_margin_s"] is None else f"{a['delay_margin_s']:.3f}"
        print(f"{axis:6} {a['controller']:4} {a['kp']:9.3f} {a['ki']:9.3f} {a['kd']:8.3f} "
              f"{a['drb_rad_s']:6.3f} {a['drp_db']:6.2f} {a['pm_deg']:5.1f} {gm:>6} {dm:>6}")
    print("constraints:")
    for row in doc["constraints"]:
        v = "inf" if row["value"] is None else f"{row['value']:.4g}"
        print(f"  {row['name']:34} {v:>9} limit {row['limit']:.4g}  {'ok' if row['ok'] else 'VIOLATED'}")
    s, obj = doc["surrogate"], doc["objective"]
    in1 = obj["model"] == "in1"
    print(f"{obj['label']} after {doc['problem']['duration_s']:g} s: {sig(obj['final_mean'])} "
          f"+- {sig(obj['final_std'])} (nonlinear study), surrogate {sig(s['objective_final'])} "
          f"({100 * s['relative_error_vs_nonlinear']:+.1f} %)"
          + (f"; paper-model FMSS {sig(doc['fmss_final_mean'])}" if in1 else ""))
    for name, p in doc["presets"].items():
        value = p["msi_in1_final_mean_pct"] if in1 else p["fmss_final_mean"]
        f = "unstable" if value is None else f"{sig(value)}"
        state = "feasible" if p["feasible"] else "violates " + ", ".join(p["violated"])
        lower = p.get("synthesised_lower_on_every_seed")
        print(f"  {name:10} {'MSI %' if in1 else 'FMSS'} {f:>8}  {state}"
              + ("" if lower is None else f"; synthesised lower on every seed: {lower}"))
    r = doc["reduction_pct"]
    print("reduction: " + ", ".join(f"{k} {sig(v)} %" for k, v in r.items() if v is not None))
    if "pareto" in doc:
        print_pareto(doc["pareto"])
    if "out" in doc:
        print(f"parameters for acah_controller: {doc['out']}")


def print_pareto(front):
    label = front["objective"]["label"]
    print(f"Pareto front ({label} vs activity of {', '.join(front['activity_controls'])}; "
          f"{front['plot']}, table {front['table']}):")
    _print_front(front["activity"], "rms factor", "rms_factor")
    print(f"Pareto front ({label} vs phase margin of the free loops):")
    _print_front(front["phase_margin"], "PM limit", "pm_min_deg")


def _print_front(rows, limit_name, key):
    print(f"  {limit_name:>10} {'surrogate':>9} {'study':>8} {'max rms/new':>11} {'min PM':>7}")
    for row in rows:
        if row["score_surrogate"] is None:
            print(f"  {row[key]:10.3g}  no design meets it: {row['binding']} binds")
            continue
        study = row.get("score_study")
        print(f"  {row[key]:10.3g} {sig(row['score_surrogate']):>9} "
              f"{'-' if study is None else sig(study):>8} "
              f"{row.get('max_rms_ratio_study', row['max_rms_ratio']):11.3f} "
              f"{row['min_pm_deg']:7.1f}")


def _zoom_to_fronts(a, b, front, doc, in1):
    """Axes limits around the fronts and the presets (the cloud's far outliers would squash
    them)."""
    values = [r[k] for r in front["activity"] + front["phase_margin"]
              for k in ("score_surrogate", "score_study") if r.get(k) is not None]
    values += [p.get("msi_in1_final_mean_pct") if in1 else p.get("fmss_final_mean")
               for p in doc["presets"].values()]
    values = [v for v in values if v is not None]
    if values:
        for ax in (a, b):
            ax.set_ylim(0.0, 1.25 * max(values))
    xs = [r[k] for r in front["activity"] for k in ("max_rms_ratio", "max_rms_ratio_study")
          if r.get(k) is not None]
    xs += [p["max_rms_ratio_vs_new"] for p in doc["presets"].values()
           if p.get("max_rms_ratio_vs_new") is not None]
    if xs:
        a.set_xlim(0.8 * min(xs), 1.25 * max(xs))


FRONT_COLUMNS = ("front", "limit", "score_surrogate", "score_study", "max_rms_ratio",
                 "max_rms_ratio_study", "min_pm_deg", "binding")


def write_front_table(path, front):
    """The two fronts as one CSV (written whole or not at all)."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(FRONT_COLUMNS)
    for name, key in (("activity", "rms_factor"), ("phase_margin", "pm_min_deg")):
        for row in front[name]:
            w.writerow([name, row[key]] + ["" if row.get(c) is None else row[c]
                                           for c in FRONT_COLUMNS[2:]])
    tmp = Path(f"{path}.tmp{os.getpid()}")
    tmp.write_text(buf.getvalue())
    os.replace(tmp, path)


def plot_pareto(path, front, doc):
    from kinetosis_ros.cli.figures import matplotlib_pyplot

    plt = matplotlib_pyplot()
    label = front["objective"]["label"]
    in1 = front["objective"]["model"] == "in1"
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.4))
    pts = np.array(front["cloud"])
    if pts.size:
        a.scatter(pts[:, 1], pts[:, 0], s=4, color="0.8", label="feasible evaluations (surrogate)")
        b.scatter(pts[:, 2], pts[:, 0], s=4, color="0.8", label="feasible evaluations (surrogate)")
    for ax, rows, x_key in ((a, front["activity"], "max_rms_ratio"),
                            (b, front["phase_margin"], "min_pm_deg")):
        found = [r for r in rows if r["score_surrogate"] is not None]
        ax.plot([r[x_key] for r in found], [r["score_surrogate"] for r in found], "o-",
                color="C0", label="front, surrogate (min at each limit)")
        confirmed = [r for r in found if r.get("score_study") is not None]
        x_study = "max_rms_ratio_study" if x_key == "max_rms_ratio" else x_key
        ax.plot([r[x_study] for r in confirmed], [r["score_study"] for r in confirmed], "s--",
                color="C1", label="front, nonlinear study")
    for name, p in doc["presets"].items():
        value = p.get("msi_in1_final_mean_pct") if in1 else p.get("fmss_final_mean")
        if value is None:
            continue
        for ax, x in ((a, p.get("max_rms_ratio_vs_new")), (b, p.get("min_pm_free_deg"))):
            if x is not None:
                ax.plot([x], [value], "k^", ms=6)
                ax.annotate(f" {name}" + ("" if p["feasible"] else " (infeasible)"), (x, value),
                            fontsize=7)
    _zoom_to_fronts(a, b, front, doc, in1)
    a.set_xlabel(f"control activity: max over {', '.join(front['activity_controls'])} of "
                 "rms / rms of `new`")
    b.set_xlabel("smallest phase margin of the synthesised loops (deg)")
    for ax in (a, b):
        ax.set_ylabel(f"final {label}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    u = doc["problem"]["unmodelled_dynamics"]
    setting = ("no actuator, no delay" if u is None else
               f"actuator {u['actuator_bandwidth_rad_s'] or 'none'} rad/s, delay {u['delay_s']:g} s")
    fig.suptitle(f"Kinetosis-optimal ACAH: {label} against control activity and phase margin "
                 f"({setting}; {len(doc['problem']['seeds'])} seeds, "
                 f"{doc['problem']['duration_s']:g} s; presets: nonlinear study)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("run as: kinetosis synthesize")
