"""``kinetosis report OUTDIR``: every figure of the paper the project reproduces, plus report.md.

Figures (PNG): Fig. 3 (pitch-rate sweep, models CLI), Fig. 4/10 (conflict Bode plots, models CLI),
Fig. 6/7 and 12/13 (DRB sweeps), Fig. 8/11 (sensitivity functions), Fig. 9 (FMSS over time), and
the turbulence-level sensitivity of the reductions.  Figures 1, 2 and 5 are block diagrams.
``report.md`` puts the paper's numbers next to ours; ``report.html`` is the same as one
self-contained page (figures embedded, sweeps interactive); ``report.json`` holds everything.
"""
import json
import os
import time

import numpy as np

from kinetosis_ros.cli.output import emit_json, json_text, progress, sig, wrote
from kinetosis_ros.errors import InputError

QUICK = {"duration": 30.0, "seeds": 1, "sweep_seeds": 1, "fig3_points": 4, "fig3_dt": 0.05,
         "fig3_duration": 120.0, "sweep_drbs": {"pitch": [0.5, 1.58, 4.42], "roll": [0.9, 1.0, 3.28]},
         "sweep_others": 1, "sensitivity_scales": [2.0]}
"""Short settings for smoke tests (``--quick``): same figures, not the paper's exposure."""


def register(subparsers):
    p = subparsers.add_parser(
        "report", epilog="example: kinetosis report out/ --quick",
        help="write every reproducible paper figure (PNG) and report.md to OUTDIR",
        description="Run the studies behind the paper's figures and write PNGs, report.md (paper "
                    "numbers next to ours) and report.json into OUTDIR.")
    p.add_argument("outdir", metavar="OUTDIR", help="directory for the PNGs, report.md and report.json")
    p.add_argument("--seeds", type=int, default=4, help="turbulence seeds of the study (default 4)")
    p.add_argument("--sweep-seeds", type=int, default=2, help="seeds of the DRB sweeps (default 2)")
    p.add_argument("--duration", type=float, default=1200.0, help="exposure, s (default 1200)")
    p.add_argument("--fig3-points", type=int, default=20, help="log grid points of Fig. 3 (default 20)")
    p.add_argument("--quick", action="store_true",
                   help="short smoke-test settings (120 s, 1 seed, coarse Fig. 3): not the paper's numbers")
    p.add_argument("--cabin", metavar="CABIN.yaml",
                   help="also the study seat by seat for this cabin file (e.g. config/cabin.yaml): "
                   "cabin figure (top view, seats coloured by FMSS, one panel per preset)")
    p.add_argument("--json", action="store_true", help="print report.json's content on stdout")
    p.set_defaults(func=cmd_report)


def cmd_report(args):
    from kinetosis_ros.flight.comparison import SENSITIVITY_SCALES

    settings = {"duration": args.duration, "seeds": args.seeds, "sweep_seeds": args.sweep_seeds,
                "fig3_points": args.fig3_points, "fig3_dt": 0.02, "fig3_duration": 1200.0,
                "sweep_drbs": None, "sweep_others": 3, "sensitivity_scales": list(SENSITIVITY_SCALES)}
    if args.quick:
        settings.update(QUICK)
        settings["quick"] = True
    if settings["seeds"] < 1 or settings["sweep_seeds"] < 1 or not settings["duration"] > 0:
        raise InputError("seeds must be >= 1 and the duration positive")
    os.makedirs(args.outdir, exist_ok=True)
    if not os.access(args.outdir, os.W_OK):
        raise InputError(f"cannot write to {args.outdir}")
    from kinetosis_ros.io.cabin import load_cabin

    if args.cabin:
        load_cabin(args.cabin)   # a bad file fails before the long runs
    settings["cabin"] = args.cabin
    doc = build_report(args.outdir, settings)
    with open(os.path.join(args.outdir, "report.json"), "w", encoding="utf-8") as f:
        f.write(json_text(doc))
    markdown = render_markdown(doc)
    with open(os.path.join(args.outdir, "report.md"), "w", encoding="utf-8") as f:
        f.write(markdown)
    from kinetosis_ros.io.html_report import report_page, write_replacing

    write_replacing(os.path.join(args.outdir, "report.html"), report_page(doc, markdown, args.outdir))
    for name in [*doc["figures"].values(), "report.md", "report.html", "report.json"]:
        wrote(os.path.join(args.outdir, name), doc)
    if args.json:
        emit_json(doc)
    else:
        print(f"wrote {len(doc['figures'])} figures, report.md, report.html and report.json "
              f"to {args.outdir}")
    return 0


def build_report(outdir, settings):
    """Run everything and write the figures; returns the JSON-ready document."""
    from kinetosis_ros.cli import afcs
    from kinetosis_ros.cli.models import plot_bode, plot_pitch_sweep, sweep_grid
    from kinetosis_ros.contract import PRESET_NAMES
    from kinetosis_ros.flight import comparison
    from kinetosis_ros.flight.design import (PAPER_DRB_RAD_S, PAPER_FMSS_FINAL,
                                             PAPER_REDUCTION_PCT, design_preset)
    from kinetosis_ros.flight.plant import westland_lynx_hover
    from kinetosis_ros.flight.sweep import drb_sweep, fixed_designs_of_other_axis
    from kinetosis_ros.flight.turbulence import ceti_table
    from kinetosis_ros.models import calibration
    from kinetosis_ros.models.svc_linear import new_drbs_rad_s
    from kinetosis_ros.models.sweeps import pitch_sweep

    t0 = time.perf_counter()
    figures = {}

    def fig(name):
        path = os.path.join(outdir, name)
        figures[name] = path
        return path

    doc = {"settings": settings}
    # Fig. 3 and Fig. 4/10: the lead's model functions.
    freq = sweep_grid(0.01, 3.0, settings["fig3_points"])
    if settings["fig3_points"] < 10:
        freq = np.geomspace(0.05, 1.0, settings["fig3_points"])
    with progress(total=3, desc="report: Fig. 3 pitch sweep") as bar:
        sweep3 = pitch_sweep(freq, 0.2, settings["fig3_duration"], settings["fig3_dt"],
                             progress=bar.update)
    plot_pitch_sweep(fig("fig03_pitch_rate_sweep.png"), sweep3, 0.2, settings["fig3_duration"])
    doc["fig3"] = {"peak_hz_linear": sweep3.peak_hz_linear, "peak_hz_nonlinear": sweep3.peak_hz_nonlinear,
                   "paper_peak_hz": {"linear": calibration.PAPER_FIG3_LINEAR_PEAK_HZ,
                                     "nonlinear": calibration.PAPER_FIG3_NONLINEAR_PEAK_HZ}}
    plot_bode(fig("fig04_10_conflict_bode.png"))
    doc["new_drbs_rad_s"] = new_drbs_rad_s()

    designs = [design_preset(name) for name in PRESET_NAMES]
    doc["designs"] = {d.name: {axis: {k: m[k] for k in ("drb_rad_s", "drp_db", "pm_deg", "gm_db",
                                                         "crossover_rad_s", "delay_margin_s",
                                                         "kp", "ki", "kd", "controller")}
                               for axis, m in d.metrics().items()} for d in designs}
    afcs.plot_sensitivity(fig("fig08_sensitivity_pitch.png"), designs, axes=("pitch",))
    afcs.plot_sensitivity(fig("fig11_sensitivity_roll.png"), designs, axes=("roll",))

    from kinetosis_ros.io.cabin import load_cabin

    cabin = load_cabin(settings["cabin"]) if settings.get("cabin") else None
    _, run, summary, reductions, ceti = comparison.run_presets(
        "medium", 1.0, settings["seeds"], settings["duration"], desc="report: study", cabin=cabin,
        progress_bar=progress)
    afcs.plot_fmss_traces(fig("fig09_fmss_time.png"), run)
    doc["study"] = {"presets": summary, "reduction_pct": reductions, "seeds": list(run.seeds),
                    "duration_s": run.duration_s, "turbulence": ceti.table()}
    if cabin is not None:
        from kinetosis_ros.cli.cabin import plot_cabin, study_seats_document

        doc["cabin"] = study_seats_document(cabin, run)
        plot_cabin(fig("cabin_fmss_seats.png"), cabin, doc["cabin"])

    rows = [{"level": row["level"], "scale": row["scale"],
             "lateral_rms_pct": row["ceti_rms_pct"]["lateral"],
             "fmss_final_mean": row["fmss_final_mean"], "reduction_pct": row["reduction_pct"]}
            for row in comparison.turbulence_sensitivity(
                settings["seeds"], settings["duration"], scales=settings["sensitivity_scales"],
                progress_bar=progress, desc="report:")]
    doc["sensitivity"] = rows
    plot_turbulence_sensitivity(fig("turbulence_sensitivity.png"), rows, settings["duration"])

    plant = westland_lynx_hover()
    medium = ceti_table(plant, "medium")
    doc["sweeps"] = {}
    for axis, figs in (("pitch", ("fig06_fmss_vs_pitch_drb.png", "fig07_dfmss_pitch.png")),
                       ("roll", ("fig12_fmss_vs_roll_drb.png", "fig13_dfmss_roll.png"))):
        with progress(total=round(settings["duration"]), desc=f"report: {axis} sweep") as bar:
            drbs = (settings["sweep_drbs"] or {}).get(axis)
            others = fixed_designs_of_other_axis(axis)[:settings["sweep_others"]]
            sweep = drb_sweep(axis, medium, drbs=drbs, others=others, seeds=range(settings["sweep_seeds"]),
                              duration_s=settings["duration"], plant=plant,
                              progress=lambda s: bar.update(round(s)))
        afcs.plot_drb_sweep(fig(figs[0]), sweep)
        afcs.plot_drb_sweep(fig(figs[1]), sweep, slope=True)
        doc["sweeps"][axis] = sweep
    doc["synthesis"] = synthesis_section(settings)
    doc["paper"] = {"drb_rad_s": PAPER_DRB_RAD_S, "fmss_final": PAPER_FMSS_FINAL,
                    "reduction_pct": PAPER_REDUCTION_PCT}
    doc["figures"] = {k: os.path.basename(v) for k, v in figures.items()}
    doc["runtime_s"] = time.perf_counter() - t0
    return json.loads(json_text(doc))


def plot_turbulence_sensitivity(path, rows, duration_s):
    """Final FMSS and reductions of new / aggressive against ads33 over the turbulence intensity.

    Reductions are drawn as the signed change in FMSS (negative = less sick), the sign the
    paper's -28 % / -75 % use, and every point is labelled with its turbulence case.
    """
    from kinetosis_ros.cli import figures

    x = np.array([r["lateral_rms_pct"] for r in rows])
    order = np.argsort(x)
    labels = [_case_label(rows[i]) for i in order]
    fig, (a1, a2) = figures.new_figure("wide", 1, 2)
    for name in ("ads33", "new", "aggressive"):
        a1.plot(x[order], np.array([rows[i]["fmss_final_mean"][name] for i in order]), "-o",
                label=name)
    a1.set_yscale("log")
    figures.label_points(a1, x[order], [rows[i]["fmss_final_mean"]["ads33"] for i in order],
                         labels, offset_pt=(-4, 8))
    for name, paper in (("new", 28.0), ("aggressive", 75.0)):
        change = -np.array([rows[i]["reduction_pct"][name] for i in order])
        line, = a2.plot(x[order], change, "-o", label=f"{name} vs ads33 (paper -{paper:.0f} %)")
        a2.axhline(-paper, color=line.get_color(), ls=":", lw=1)
    figures.label_points(a2, x[order], -np.array([rows[i]["reduction_pct"]["new"] for i in order]),
                         labels, offset_pt=(-4, -14))
    for ax in (a1, a2):
        ax.set_xlabel("lateral CETI turbulence rms (% of control travel)")
        figures.log_axis(ax, "x")
        figures.legend(ax)
    figures.log_axis(a1, "y")
    a1.set_ylabel(f"FMSS after {duration_s / 60:g} min (0-20)")
    a2.set_ylabel("FMSS change vs ads33 (%)")
    a1.set_title("final FMSS over turbulence intensity")
    a2.set_title("FMSS change against ads33 over turbulence intensity")
    figures.caption(fig, f"Mean of the study's seeds, {duration_s / 60:g}-minute exposure, nonlinear "
                    "model. Points: "
                    "light/medium/heavy CETI and medium scaled by the factor shown. Dotted: the "
                    "paper's reductions.")
    figures.save(fig, path)


def _case_label(row):
    return row["level"] if row["scale"] == 1 else f"medium x{row['scale']:g}"

def settings_text(settings):
    """The report's settings as 'name value' pairs (not a Python dict)."""
    def value_text(value):
        if isinstance(value, bool) or value is None:
            return {True: "yes", False: "no", None: "none"}[value]
        if isinstance(value, float):
            return sig(value, 4)
        if isinstance(value, dict):
            return "; ".join(f"{k} {value_text(v)}" for k, v in value.items())
        if isinstance(value, (list, tuple)):
            return "[" + ", ".join(value_text(v) for v in value) + "]"
        return str(value)

    return ", ".join(f"{name.replace('_', ' ')} {value_text(v)}" for name, v in settings.items())


def _fmt(value, digits=2):
    if value is None:
        return "inf"
    return f"{value:.{digits}f}"


def _cabin_markdown(cab):
    presets = list(cab["cg"]["fmss_final_mean"])
    lines = ["## The cabin, seat by seat (medium CETI, the same runs)", "",
             "| seat | x, y, z (m) | " + " | ".join(f"FMSS {p}" for p in presets)
             + " | ranking holds |", "|---|---|" + "---|" * len(presets) + "---|",
             "| CG | 0, 0, 0 | " + " | ".join(f"{sig(cab['cg']['fmss_final_mean'][p])}"
                                           for p in presets) + " | - |"]
    for s in cab["seats"]:
        lines.append(f"| {s['name']} | {', '.join(f'{v:g}' for v in s['position_m'])} | "
                     + " | ".join(f"{sig(s['fmss_final_mean'][p])}" for p in presets)
                     + f" | {'yes' if s['ranking_ok'] else 'no'} |")
    lines += ["", "Worst seat: " + ", ".join(f"{p} {n}" for p, n in cab["worst_seat"].items())
              + f"; the ranking {' > '.join(cab['ranking'])} holds in every seat: "
              f"{cab['ranking_holds_in_every_seat']}.", ""]
    return lines


SYNTHESIS_CASES = {"paper setting (no actuator, no delay)": None,
                   "0.1 s delay, 40 rad/s actuator": (40.0, 0.1)}
"""The synthesised designs of the report (``kinetosis synthesize``), next to the presets."""


def synthesis_section(settings):
    """``kinetosis synthesize`` for each case of :data:`SYNTHESIS_CASES` at the report's seeds
    and exposure: the synthesised gains and margins, and its FMSS next to every preset's."""
    from kinetosis_ros.flight.acah import UnmodelledDynamics
    from kinetosis_ros.flight.synthesis import DE_MAXITER, SynthesisError, SynthesisProblem, synthesize

    out = {}
    for label, dyn in SYNTHESIS_CASES.items():
        extra = None if dyn is None else UnmodelledDynamics(actuator_bandwidth_rad_s=dyn[0],
                                                            delay_s=dyn[1])
        problem = SynthesisProblem(unmodelled=extra, seeds=settings["seeds"],
                                   duration_s=settings["duration"],
                                   maxiter=3 if settings.get("quick") else DE_MAXITER)
        with progress(total=problem.maxiter + round(problem.duration_s),
                      desc=f"report: synthesis, {label[:20]}") as bar:
            try:
                res = synthesize(problem, progress=lambda n: bar.update(round(n)))
            except SynthesisError as exc:
                out[label] = {"error": str(exc)}
                continue
        res.pop("_evaluator", None)
        out[label] = {k: res[k] for k in ("design", "constraints", "fmss_final_mean",
                                          "fmss_final_std", "reduction_pct", "presets",
                                          "evaluations", "wall_s", "problem")}
        out[label]["fmss_surrogate"] = res["surrogate"]["fmss_final"]
    return out


def _synthesis_markdown(section):
    lines = ["## Kinetosis-optimal synthesis (`kinetosis synthesize`) next to the presets", ""]
    for label, r in section.items():
        lines.append(f"### {label}")
        lines.append("")
        if "error" in r:
            lines += [f"No feasible design: {r['error']}", ""]
            continue
        lines += ["| design | FMSS (mean +- std) | meets every constraint | violated |",
                  "|---|---|---|---|",
                  f"| synthesised | {sig(r['fmss_final_mean'])} +- {sig(r['fmss_final_std'])} | yes | - |"]
        for name, p in r["presets"].items():
            f = "unstable" if p["fmss_final_mean"] is None else f"{sig(p['fmss_final_mean'])}"
            lines.append(f"| {name} | {f} | {'yes' if p['feasible'] else 'no'} | "
                         f"{', '.join(p['violated']) or '-'} |")
        red = ", ".join(f"{k} {v:.1f} %" for k, v in r["reduction_pct"].items() if v is not None)
        lines += ["", f"Reduction {red}; surrogate {sig(r['fmss_surrogate'])}; "
                  f"{r['evaluations']} evaluations, {r['wall_s']:.0f} s.", "",
                  "| axis | controller | kp | ki | kd | DRB | DRP (dB) | PM (deg) | GM (dB) | delay margin (s) |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for axis, a in r["design"].items():
            lines.append(f"| {axis} | {a['controller']} | {a['kp']:.3f} | {a['ki']:.3f} | "
                         f"{a['kd']:.3f} | {_fmt(a['drb_rad_s'], 3)} | {_fmt(a['drp_db'])} | "
                         f"{_fmt(a['pm_deg'], 1)} | {_fmt(a['gm_db'])} | "
                         f"{_fmt(a['delay_margin_s'], 3)} |")
        lines.append("")
    return lines


def render_markdown(doc):
    """report.md: paper numbers next to ours, with the figures."""
    from kinetosis_ros.cli import afcs

    paper = doc["paper"]
    st = doc["study"]
    lines = ["# kinetosis_ros report", "",
             f"Settings: {settings_text(doc['settings'])}. Runtime {doc['runtime_s']:.0f} s.", "",
             "## Requirements (Table 1) and designs", "",
             "| preset | axis | paper DRB (rad/s) | our DRB | DRP (dB) | PM (deg) | GM (dB) | delay margin (s) | kp | ki | kd |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, axes in doc["designs"].items():
        for axis, m in axes.items():
            pdrb = paper["drb_rad_s"].get(name, {}).get(axis, "-")
            lines.append(f"| {name} | {axis} | {pdrb} | {_fmt(m['drb_rad_s'], 3)} | {_fmt(m['drp_db'])} | "
                         f"{_fmt(m['pm_deg'], 1)} | {_fmt(m['gm_db'])} | "
                         f"{_fmt(m['delay_margin_s'], 3)} | {_fmt(m['kp'], 3)} | "
                         f"{_fmt(m['ki'], 3)} | {_fmt(m['kd'], 3)} |")
    nd = doc["new_drbs_rad_s"]
    f3 = doc["fig3"]
    lines += ["", "GM is infinite in the design model (quasi-static rotor, no actuator, no delay, as "
              "in the paper); the delay margin is the pure delay each loop tolerates. "
              "`kinetosis design --preset P --delay S --actuator-bandwidth W` evaluates the same "
              "gains with an actuator and a delay."]
    lines += ["", f"New DRBs from the linearised model: roll {nd['roll']:.3f}, pitch {nd['pitch']:.3f} rad/s "
              "(paper 1.0 / 1.58).",
              f"Fig. 3 peaks: linear {f3['peak_hz_linear']:.3f} Hz (paper {f3['paper_peak_hz']['linear']}), "
              f"nonlinear {f3['peak_hz_nonlinear']:.3f} Hz (paper {f3['paper_peak_hz']['nonlinear']}).", "",
              f"## 20-minute study (Fig. 9), medium CETI, seeds {st['seeds']}", "",
              "| preset | paper FMSS | our FMSS (mean +- std) | paper reduction | our reduction | rms phi (deg) | rms theta (deg) |",
              "|---|---|---|---|---|---|---|"]
    for name, s in st["presets"].items():
        red = st["reduction_pct"].get(name)
        pred = paper["reduction_pct"].get(name)
        lines.append(f"| {name} | {paper['fmss_final'][name]} | {sig(s['fmss_final_mean'])} +- "
                     f"{sig(s['fmss_final_std'])} | {'-' if pred is None else f'-{pred:.0f} %'} | "
                     f"{'-' if red is None else f'-{sig(red)} %'} | {s['rms_phi_deg']:.2f} | "
                     f"{s['rms_theta_deg']:.2f} |")
    lines += ["", "Absolute FMSS differ from the paper: its plant, CETI numbers and Ref. 6 parameters are "
              "unpublished; our conflict stays well below the Hill constant b = 0.5 m/s^2, the paper's "
              "9.4 needs an almost saturated Hill term. The ranking and the reductions are the claims.", "",
              "## Sensitivity of the reductions to the turbulence level", "",
              "| level | scale | lateral CETI rms (%) | FMSS ads33 / new / aggressive | reduction new | reduction aggressive |",
              "|---|---|---|---|---|---|"]
    for r in doc["sensitivity"]:
        f = r["fmss_final_mean"]
        lines.append(f"| {r['level']} | {r['scale']:g} | {r['lateral_rms_pct']:.2f} | {sig(f['ads33'])} / "
                     f"{sig(f['new'])} / {sig(f['aggressive'])} | -{sig(r['reduction_pct']['new'])} % | "
                     f"-{sig(r['reduction_pct']['aggressive'])} % |")
    lines += ["", "## DRB sweeps (Fig. 6/7, 12/13)", ""]
    for axis, sw in doc["sweeps"].items():
        lines.append(f"{axis}: DRBs {', '.join(f'{d:g}' for d in sw['drb_rad_s'])} rad/s")
        for c in sw["curves"]:
            tp = c["turning_point"]
            lines.append(f"- {c['other_axis']} {c['other_drb_rad_s']:g} ({c['other_label']}): FMSS "
                         + ", ".join(f"{v:.3f}" for v in c["fmss_final_mean"])
                         + "; " + afcs.turning_point_text(tp))
        lines.append("")
    if doc.get("synthesis"):
        lines += _synthesis_markdown(doc["synthesis"])
    if "cabin" in doc:
        lines += _cabin_markdown(doc["cabin"])
    lines += ["## Figures", ""]
    for name in doc["figures"].values():
        lines.append(f"![{name}]({name})")
    return "\n".join(lines) + "\n"
