"""AFCS commands: ``design``, ``study``, ``drb-sweep`` (issue 3; paper Fig. 5-9, 11-13).

Thin wrappers over :mod:`kinetosis_ros.flight` (the comparison of the presets is
:mod:`kinetosis_ros.flight.comparison`); the figure functions and the turning-point text here are
also used by ``kinetosis report``.
"""
import contextlib
import math

import numpy as np

from kinetosis_ros.cli.output import emit_json, progress, sig, wrote
from kinetosis_ros.contract import AXES, PRESET_NAMES
from kinetosis_ros.errors import InputError
from kinetosis_ros.flight import comparison
from kinetosis_ros.flight.acah import UnmodelledDynamics, sensitivity_db
from kinetosis_ros.flight.design import (CONTROLLER_KIND, PAPER_FMSS_FINAL, PAPER_REDUCTION_PCT,
                                         design_acah, design_preset, preset_targets)
from kinetosis_ros.flight.plant import westland_lynx_hover
from kinetosis_ros.flight.study import DEFAULT_DT_S, StudyOptionError, check_study_options
from kinetosis_ros.flight.sweep import DEFAULT_SWEEP_DRBS, TURNING_FRACTION, drb_sweep
from kinetosis_ros.flight.turbulence import W20_KT, ceti_table


def register(subparsers):
    p = subparsers.add_parser(
        "design", epilog="example: kinetosis design --preset new --delay 0.1 --actuator-bandwidth 40",
        help="ACAH design of a preset: gains solved for DRB at PM 60 deg, requirements",
        description="Decouple the Lynx hover model (Falb-Wolovich), solve the PI/PID gains of each "
                    "channel for the preset's DRB at phase margin 60 deg, and evaluate DRB, DRP, "
                    "PM, GM, crossover and the ADS-33 hover limits per loop.")
    p.add_argument("--preset", choices=PRESET_NAMES, default="ads33", help="paper preset (default ads33)")
    p.add_argument("--roll-drb", type=float, help="override the roll DRB target, rad/s")
    p.add_argument("--pitch-drb", type=float, help="override the pitch DRB target, rad/s")
    p.add_argument("--controller", choices=("PI", "PID"),
                   help="controller of roll and pitch (default: the preset's)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--plot", metavar="FILE.png", help="draw |S| of roll and pitch (Fig. 8/11 style)")
    _add_unmodelled_args(p)
    p.set_defaults(func=cmd_design)

    p = subparsers.add_parser(
        "study", epilog="example: kinetosis study --seeds 4 --plot fig9.png",
        help="20-min CETI turbulence study: FMSS of ads33 / new / aggressive",
        description="Closed-loop simulation of every preset under the same CETI turbulence "
                    "seeds (exact discretisation), rigid-body states into the nonlinear kinetosis "
                    "model; final FMSS mean/std over seeds and the reductions against ads33.")
    _add_sim_args(p, seeds=4)
    p.add_argument("--linear", action="store_true", help="also run the linear kinetosis model")
    p.add_argument("--model", choices=("paper", "in1", "all"), default="paper",
                   help="paper (FMSS, default); in1 or all add the published IN1 model's MSI %% "
                        "on the same motion (the paper's model always runs: the diagnostics "
                        "come from it)")
    p.add_argument("--sensitivity", action="store_true",
                   help="repeat for light/heavy and medium x 2, 4, 8 (saturation of the Hill term)")
    p.add_argument("--plot", metavar="FILE.png", help="draw the FMSS over time (Fig. 9)")
    p.add_argument("--cabin", metavar="CABIN.yaml",
                   help="also every seat of a cabin file (e.g. config/cabin.yaml): per-seat FMSS "
                   "per preset, whether the ranking holds in every seat, and which DRB (roll or "
                   "pitch, each raised 25 %% from 'new') lowers each seat's FMSS most")
    _add_unmodelled_args(p)
    p.set_defaults(func=cmd_study)

    p = subparsers.add_parser(
        "drb-sweep", epilog="example: kinetosis drb-sweep --axis pitch --seeds 2 --plot fig6.png",
        help="FMSS after 20 min against the pitch or roll DRB (Fig. 6/7, 12/13)",
        description="Sweep the DRB of one axis for the three preset designs of the other axis; "
                    "final FMSS, d FMSS / d log10 DRB and the turning point (smallest DRB from "
                    "which doubling it lowers the FMSS by less than FRACTION).")
    p.add_argument("--axis", choices=("pitch", "roll"), default="pitch",
                   help="the axis whose DRB is swept (default pitch)")
    p.add_argument("--drbs", help="comma-separated DRBs, rad/s (default: a grid with the presets)")
    p.add_argument("--fraction", type=float, default=TURNING_FRACTION,
                   help=f"turning-point fraction (default {TURNING_FRACTION})")
    _add_sim_args(p, seeds=2)
    p.add_argument("--plot", metavar="FILE.png", help="draw FMSS vs DRB (Fig. 6/12)")
    p.add_argument("--plot-slope", metavar="FILE.png", help="draw dFMSS/dlogDRB (Fig. 7/13)")
    p.set_defaults(func=cmd_drb_sweep)


def _add_unmodelled_args(p, title="robustness check: the same gains with dynamics the design "
                         "model leaves out (quasi-static rotor, no actuator, no delay)"):
    g = p.add_argument_group(title)
    g.add_argument("--delay", type=float, default=None, metavar="S",
                   help="pure time delay on every control input, s (rotor, sensors, computation)")
    g.add_argument("--actuator-bandwidth", type=float, default=None, metavar="RAD_S",
                   help="second-order actuator natural frequency, rad/s")
    g.add_argument("--actuator-damping", type=float, default=0.7, metavar="ZETA",
                   help="actuator damping ratio (default 0.7)")


def _add_sim_args(p, seeds):
    p.add_argument("--seeds", type=int, default=seeds, help=f"turbulence seeds 0..N-1 (default {seeds})")
    p.add_argument("--duration", type=float, default=1200.0, help="exposure, s (default 1200)")
    p.add_argument("--dt", type=float, default=DEFAULT_DT_S, help=f"sample interval, s (default {DEFAULT_DT_S})")
    p.add_argument("--turbulence", choices=tuple(W20_KT), default="medium",
                   help="CETI level (default medium)")
    p.add_argument("--scale", type=float, default=1.0, help="extra factor on the gust intensity")
    p.add_argument("--json", action="store_true", help="print one JSON document")


STUDY_OPTIONS = {"turbulence": "--turbulence", "seeds": "--seeds", "duration_s": "--duration",
                 "dt_s": "--dt", "scale": "--scale"}
"""The study fields (flight.study.check_study_options, SynthesisProblem) by their option names."""


@contextlib.contextmanager
def study_option_errors():
    """Inside: a study option the flight layer refuses is an InputError naming the option."""
    try:
        yield
    except StudyOptionError as exc:
        raise InputError(exc.message(STUDY_OPTIONS)) from None


def _check_sim_args(args):
    with study_option_errors():
        check_study_options(args.turbulence, args.seeds, args.duration, args.dt, args.scale)


# ---- design --------------------------------------------------------------------------------

def _design_from_args(args):
    if args.roll_drb is None and args.pitch_drb is None and args.controller is None:
        return design_preset(args.preset)
    targets, _ = preset_targets(args.preset)
    if args.roll_drb is not None:
        targets["roll"] = args.roll_drb
    if args.pitch_drb is not None:
        targets["pitch"] = args.pitch_drb
    for axis in ("roll", "pitch"):
        if not (np.isfinite(targets[axis]) and targets[axis] > 0):
            raise InputError(f"--{axis}-drb must be a positive rad/s value, got {targets[axis]}")
    kind = args.controller or CONTROLLER_KIND[args.preset]
    return design_acah(targets, kind, name=f"{args.preset}-custom")


def _unmodelled_from_args(args):
    if args.delay is None and args.actuator_bandwidth is None:
        return None
    return UnmodelledDynamics(
        actuator_bandwidth_rad_s=(math.inf if args.actuator_bandwidth is None
                                  else args.actuator_bandwidth),
        actuator_damping=args.actuator_damping, delay_s=args.delay or 0.0)


def _print_loop_table(doc, key=None):
    print(f"{'axis':6} {'ctrl':4} {'target':>7} {'DRB':>7} {'DRP dB':>7} {'PM':>6} {'GM dB':>6} "
          f"{'wc':>6} {'DM s':>6} {'kp':>9} {'ki':>9} {'kd':>8}  ADS-33")
    for axis in AXES:
        m = doc[axis]
        e = m[key] if key else m
        gm = "inf" if e["gm_db"] is None else f"{e['gm_db']:.1f}"
        dm = "-" if e["delay_margin_s"] is None else f"{e['delay_margin_s']:.3f}"
        wc = "-" if e["crossover_rad_s"] is None else f"{e['crossover_rad_s']:.2f}"
        print(f"{axis:6} {m['controller']:4} {m['target_drb_rad_s']:7.3f} {e['drb_rad_s']:7.3f} "
              f"{e['drp_db']:7.2f} {e['pm_deg']:6.1f} {gm:>6} {wc:>6} {dm:>6} "
              f"{m['kp']:9.3f} {m['ki']:9.3f} {m['kd']:8.3f}  "
              f"{'pass' if e['ads33']['all'] else 'FAIL'}"
              + ("" if e["stable"] else " (UNSTABLE)"))


def cmd_design(args):
    design = _design_from_args(args)
    doc = comparison.design_document(design, _unmodelled_from_args(args))
    if args.plot:
        plot_sensitivity(args.plot, [design])
        doc["plot"] = wrote(args.plot, doc)
    if args.json:
        emit_json(doc)
        return 0
    print(f"ACAH design '{design.name}' on the decoupled Lynx hover model (PM target 60 deg; "
          f"DM = delay margin)")
    _print_loop_table(doc)
    if "unmodelled_dynamics" in doc:
        u = doc["unmodelled_dynamics"]
        act = ("no actuator" if u["actuator_bandwidth_rad_s"] is None else
               f"actuator {u['actuator_bandwidth_rad_s']:g} rad/s, zeta {u['actuator_damping']:g}")
        print(f"same gains with {act}, delay {u['delay_s']:g} s (margins left):")
        _print_loop_table(doc, "with_unmodelled")
        full = doc["full_loop_with_unmodelled"]
        print(f"whole MIMO loop (decoupling state feedback through the actuator and delay too): "
              f"{'stable' if full['stable'] else 'UNSTABLE'}, largest pole real part "
              f"{full['max_real_pole_rad_s']:.3f} rad/s")
    eig = ", ".join(f"{e['re']:.4f}{e['im']:+.4f}j" if e["im"] else f"{e['re']:.4f}"
                    for e in doc["plant"]["open_loop_eigenvalues_rad_s"])
    plant = doc["plant"]
    print(f"plant: {plant['name']}: {len(plant['states'])} states ({' '.join(plant['states'])}), "
          f"{len(plant['controls'])} controls; open-loop eigenvalues (rad/s): {eig}")
    zd = ", ".join(f"{z['re']:.4f}" for z in doc["decoupling"]["zero_dynamics_rad_s"])
    print(f"zero dynamics (rad/s): {zd}; residual coupling {doc['decoupling']['residual_coupling_max']:.1e}")
    return 0


def plot_sensitivity(path, designs, axes=("pitch", "roll")):
    """|S| of the given designs per axis, with the -3 dB line and the kinetosis peaks (Fig. 8/11)."""
    from kinetosis_ros.cli import figures
    from kinetosis_ros.flight.design import new_drb_targets

    peaks, _ = new_drb_targets()
    w = np.logspace(-2, 2.5, 800)
    fig, panels = figures.new_figure("wide" if len(axes) > 1 else "single", 1, len(axes),
                                     squeeze=False)
    for ax, axis in zip(panels[0], axes):
        for design in designs:
            g = design.gains[axis]
            ax.plot(w, sensitivity_db(g, design.channel_poles(axis), w),
                    label=f"{design.name} ({g.kind}, DRB {design.targets_rad_s[axis]:g} rad/s)")
        ax.axhline(-3.0, color="k", lw=0.8, ls="--", label="-3 dB (the DRB)")
        ax.axvline(peaks[axis], color="tab:purple", lw=1.2,
                   label=f"kinetosis peak {peaks[axis]:.2f} rad/s")
        ax.set_title(f"sensitivity |S|, {axis} (paper Fig. {8 if axis == 'pitch' else 11})")
        ax.set_xlabel("frequency (rad/s)")
        ax.set_ylabel("|S| (dB)")
        ax.set_ylim(-60, 10)
        figures.log_axis(ax, "x")
        figures.legend(ax, loc="lower right")
    figures.save(fig, path)

# ---- study ---------------------------------------------------------------------------------

def cmd_study(args):
    _check_sim_args(args)
    unmodelled = _unmodelled_from_args(args)
    cabin = _cabin_from_args(args)
    _, run, summary, reductions, ceti = comparison.run_presets(
        args.turbulence, args.scale, args.seeds, args.duration, args.dt, args.linear,
        unmodelled=unmodelled, cabin=cabin, in1=args.model != "paper", progress_bar=progress)
    doc = comparison.study_document(run, summary, reductions, ceti, unmodelled)
    if cabin is not None:
        from kinetosis_ros.cli.cabin import study_seats_document

        doc["cabin"] = study_seats_document(cabin, run)
        doc["cabin"]["drb_leverage"] = comparison.drb_leverage(
            cabin, args.seeds, args.duration, args.dt, ceti, unmodelled, progress_bar=progress)
    if run.msi_in1_final is not None:
        doc["in1"] = comparison.in1_study_document(run)
    if args.sensitivity:
        doc["sensitivity"] = comparison.turbulence_sensitivity(args.seeds, args.duration, args.dt,
                                                               progress_bar=progress)
    if args.plot:
        plot_fmss_traces(args.plot, run)
        doc["plot"] = wrote(args.plot, doc)
    if args.json:
        emit_json(doc)
        return 0
    print(f"study over {args.duration:g} s, CETI {args.turbulence} x{args.scale:g}, "
          f"seeds {list(run.seeds)}, {run.runtime_s:.1f} s"
          + ("" if unmodelled is None else f"; with {unmodelled.to_dict()} (gains not re-tuned)"))
    for name in PRESET_NAMES:
        s = summary[name]
        print(f"  {name:10} FMSS {sig(s['fmss_final_mean'])} +- {sig(s['fmss_final_std'], 2)} "
              f"(paper {PAPER_FMSS_FINAL[name]})  rms phi {s['rms_phi_deg']:.2f} deg, "
              f"theta {s['rms_theta_deg']:.2f} deg")
    for name, value in reductions.items():
        print(f"  reduction {name}: -{sig(value)} % (paper -{PAPER_REDUCTION_PCT[name]:.0f} %)")
    if cabin is not None:
        from kinetosis_ros.cli.cabin import print_study_seats

        print_study_seats(doc["cabin"])
    if "in1" in doc:
        d = doc["in1"]
        print("  IN1 (MSI %): " + ", ".join(
            f"{n} {d['msi_final_mean_pct'][n]:.3f} +- {d['msi_final_std_pct'][n]:.3f}" for n in d['msi_final_mean_pct'])
            + "; reductions " + ", ".join(f"{n} {v:.1f} %" for n, v in d["reduction_pct"].items()))
    return 0


def _cabin_from_args(args):
    from kinetosis_ros.io.cabin import load_cabin

    return load_cabin(args.cabin) if getattr(args, "cabin", None) else None


def plot_fmss_traces(path, run):
    """FMSS over the exposure, mean over seeds with the spread (Fig. 9); with IN1 run, its MSI
    (%) in a second panel."""
    from kinetosis_ros.cli import figures

    panels = [("FMSS (0-20)", run.fmss_trace, "paper's model", PAPER_FMSS_FINAL)]
    if run.msi_in1_trace is not None:
        panels.append(("IN1 MSI (%)", run.msi_in1_trace, "IN1", {}))
    fig, axes = figures.new_figure("single" if len(panels) == 1 else "tall", len(panels), 1,
                                   squeeze=False, sharex=True)
    t_min = run.fmss_time / 60.0
    for ax, (ylabel, trace, model, paper) in zip(axes[:, 0], panels):
        for i, name in enumerate(run.names):
            mean = trace[i].mean(axis=0)
            lo, hi = trace[i].min(axis=0), trace[i].max(axis=0)
            note = f" (paper {paper.get(name, '-')})" if paper else ""
            line, = ax.plot(t_min, mean, label=f"{name}: {mean[-1]:.3g}{note}")
            ax.fill_between(t_min, lo, hi, color=line.get_color(), alpha=0.2)
        ax.set_ylabel(ylabel)
        ax.set_title(f"{model}: simulated kinetosis severity, {len(run.seeds)} seeds"
                     + (" (paper Fig. 9)" if paper else ""))
        figures.legend(ax, loc="upper left")
    axes[-1, 0].set_xlabel("time (min)")
    figures.caption(fig, f"Lines: mean over the {len(run.seeds)} turbulence seeds (the same seeds "
                    "for every design); shaded band: lowest to highest seed; final values in the "
                    "legend.")
    figures.save(fig, path)


# ---- drb-sweep -----------------------------------------------------------------------------

def _parse_drbs(text, axis):
    if text is None:
        return list(DEFAULT_SWEEP_DRBS[axis])
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise InputError(f"--drbs must be comma-separated numbers: {exc}") from None
    return values


def cmd_drb_sweep(args):
    _check_sim_args(args)
    if not (0 < args.fraction < 1):
        raise InputError(f"--fraction must be in (0, 1), got {args.fraction}")
    drbs = _parse_drbs(args.drbs, args.axis)
    plant = westland_lynx_hover()
    ceti = ceti_table(plant, args.turbulence, args.scale)
    with progress(total=round(args.duration), desc=f"drb-sweep {args.axis}") as bar:
        doc = drb_sweep(args.axis, ceti, drbs=drbs, seeds=range(args.seeds), duration_s=args.duration,
                        dt_s=args.dt, plant=plant, fraction=args.fraction,
                        progress=lambda s: bar.update(round(s)))
    if args.plot:
        plot_drb_sweep(args.plot, doc)
        doc["plot"] = wrote(args.plot, doc)
    if args.plot_slope:
        plot_drb_sweep(args.plot_slope, doc, slope=True)
        doc["plot_slope"] = wrote(args.plot_slope, doc)
    if args.json:
        emit_json(doc)
        return 0
    print(f"final FMSS against the {args.axis} DRB ({len(doc['seeds'])} seeds, {doc['runtime_s']:.1f} s)")
    print("DRB rad/s: " + " ".join(f"{d:6.2f}" for d in doc["drb_rad_s"]))
    for c in doc["curves"]:
        print(f"{c['other_axis']} {c['other_drb_rad_s']:g} ({c['other_label']}): "
              + " ".join(f"{v:6.3f}" for v in c["fmss_final_mean"]))
        print("   " + turning_point_text(c["turning_point"]))
    return 0


def turning_point_text(tp):
    """One line on a DRB sweep's turning point (``flight.sweep.turning_point``), in rad/s; a
    maximum on the grid's edge is not called a peak."""
    turning = tp["turning_drb_rad_s"]
    tail = (f"turning point {sig(turning)} rad/s" if turning is not None
            else "turning point not reached on the grid") + f" (fraction {tp['fraction']:g} per doubling)"
    if tp.get("interior_peak", True):
        return (f"peak at {sig(tp['peak_drb_rad_s'])}, inflection "
                f"{sig(tp['inflection_drb_rad_s'])}, " + tail)
    shape = ("monotone over the grid" if tp.get("monotone_decreasing")
             else f"highest at the grid edge {sig(tp['peak_drb_rad_s'])}")
    return (f"no interior peak: {shape}; steepest descent at {sig(tp['inflection_drb_rad_s'])}, "
            + tail)


def plot_drb_sweep(path, doc, slope=False):
    """Fig. 6/12 (final FMSS vs DRB) or Fig. 7/13 (dFMSS/dlog10 DRB)."""
    from kinetosis_ros.cli import figures

    axis = doc["axis"]
    fig, ax = figures.new_figure("single")
    drbs = np.asarray(doc["drb_rad_s"])
    for c in doc["curves"]:
        y = np.asarray(c["dfmss_dlog10drb"] if slope else c["fmss_final_mean"])
        ax.plot(drbs, y, "-o", ms=3,
                label=f"{c['other_axis']} DRB {c['other_drb_rad_s']:g} rad/s ({c['other_label']})")
        tp = c["turning_point"]["turning_drb_rad_s"]
        if tp and not slope:
            ax.plot([tp], [np.interp(np.log10(tp), np.log10(drbs), y)], "kx")
    figures.log_axis(ax, "x")
    top = ax.get_ylim()[1]
    for name, value in doc["paper_drb_rad_s"].items():
        ax.axvline(value, color="0.5", ls=":", lw=1)
        ax.annotate(name, (value, top), xytext=(3, -3), textcoords="offset points", fontsize=7,
                    va="top", rotation=90)
    fig_no = {("pitch", False): 6, ("pitch", True): 7, ("roll", False): 12, ("roll", True): 13}[(axis, slope)]
    ax.set_xlabel(f"{axis} DRB (rad/s)")
    ax.set_ylabel("dFMSS / dlog10(DRB)" if slope else "FMSS after exposure")
    ax.set_title(f"{'Change in FMSS' if slope else 'Final FMSS'} vs {axis} DRB (paper Fig. {fig_no})"
                 + ("" if slope else "; x = turning point"))
    figures.legend(ax)
    figures.save(fig, path)
