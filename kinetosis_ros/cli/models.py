"""Model commands: ``linearize``, ``pitch-sweep``, ``vertical-sweep``, ``msdv``, ``bos-bles``.

The figure functions here (:func:`plot_bode`, :func:`plot_pitch_sweep`) are also used by
``kinetosis report``.
"""
import sys

import numpy as np

from kinetosis_ros.cli.output import emit_json, progress, wrote
from kinetosis_ros.errors import InputError
from kinetosis_ros.io.tables import read_csv_columns
from kinetosis_ros.models import calibration
from kinetosis_ros.models.bos_bles import BosBlesParams, simulate_bos_bles
from kinetosis_ros.models.iso2631 import msdv_z
from kinetosis_ros.models.parameters import SVCParams
from kinetosis_ros.models.svc_linear import (
    INPUT_NAMES, analytic_matrices, conflict_transfer_matrix, jacobian_matrices, new_drbs_rad_s)
from kinetosis_ros.models.sweeps import pitch_sweep
from kinetosis_ros.models.timeseries import to_uniform


def register(subparsers):
    p = subparsers.add_parser(
        "linearize", epilog="example: kinetosis linearize --plot fig4_bode.png",
        help="linearised kinetosis model: A_MS, B_MS, G_MS peaks (new DRBs)",
        description="Linearise the 6-DOF SVC model at x=0, u=0 (Eq. 14/15) and report the peaks "
                    "of dv_y/phi and dv_x/theta: the kinetosis DRBs of Table 1.")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--plot", metavar="FILE.png", help="draw the Bode plots of Fig. 4 / Fig. 10")
    p.add_argument("--numerical", action="store_true",
                   help="report the numerical Jacobian instead of the analytic matrices")
    p.set_defaults(func=cmd_linearize)

    p = subparsers.add_parser(
        "pitch-sweep", epilog="example: kinetosis pitch-sweep --points 20 --plot fig3.png",
        help="Fig. 3: FMSS after a pitch-rate sine, linear vs nonlinear (and IN1)",
        description="FMSS after DURATION seconds of a pitch-rate sine of AMPLITUDE rad/s (pitch "
                    "angle its integral from 0), for the paper's linear and nonlinear model "
                    "(--model paper, default), the published IN1 model's MSI % (--model in1), "
                    "or all three (--model all). Example: kinetosis pitch-sweep --model all "
                    "--plot fig3.png")
    p.add_argument("--fmin", type=float, default=0.01, help="lowest frequency, Hz (default 0.01)")
    p.add_argument("--fmax", type=float, default=3.0, help="highest frequency, Hz (default 3)")
    p.add_argument("--points", type=int, default=40, help="log-spaced grid points (default 40), "
                   "plus a 0.01 Hz grid in the kinetosis band 0.1-0.5 Hz")
    p.add_argument("--amplitude", type=float, default=0.2, help="pitch-rate amplitude, rad/s")
    p.add_argument("--duration", type=float, default=1200.0, help="exposure, s (default 1200)")
    p.add_argument("--dt", type=float, default=0.01, help="sample interval, s (default 0.01)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--model", choices=SWEEP_MODEL_CHOICES, default="paper",
                   help="paper (linear + nonlinear, default), in1, or all")
    p.add_argument("--plot", metavar="FILE.png", help="draw Fig. 3")
    p.set_defaults(func=cmd_pitch_sweep)

    p = subparsers.add_parser(
        "vertical-sweep", epilog="example: kinetosis vertical-sweep --model all --json",
        help="score after an upright vertical oscillation against frequency",
        description="Final score after DURATION seconds of an upright vertical oscillation "
                    "(accelerometer z = 9.81 + AMPLITUDE sin(2 pi f t)) at log-spaced "
                    "frequencies: the paper's nonlinear model (FMSS) and IN1 (MSI %), with "
                    "each peak refined. The classic vertical-motion result puts it near "
                    "0.16-0.2 Hz. Example: kinetosis vertical-sweep --duration 7200 --plot v.png")
    p.add_argument("--fmin", type=float, default=0.05, help="lowest frequency, Hz (default 0.05)")
    p.add_argument("--fmax", type=float, default=1.0, help="highest frequency, Hz (default 1)")
    p.add_argument("--points", type=int, default=25, help="log-spaced grid points (default 25)")
    p.add_argument("--amplitude", type=float, default=1.0,
                   help="specific-force amplitude, m/s^2 (default 1)")
    p.add_argument("--duration", type=float, default=7200.0, help="exposure, s (default 7200)")
    p.add_argument("--dt", type=float, default=0.02, help="sample interval, s (default 0.02)")
    p.add_argument("--model", choices=SWEEP_MODEL_CHOICES, default="all",
                   help="paper (nonlinear), in1, or all (default)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--plot", metavar="FILE.png", help="draw score against frequency")
    p.set_defaults(func=cmd_vertical_sweep)

    for name, helptext, func in (
        ("msdv", "ISO 2631-1 MSDV_z and vomiting incidence of a vertical acceleration CSV", cmd_msdv),
        ("bos-bles", "Bos & Bles 1-D model: MSI (percent) of a vertical acceleration CSV", cmd_bos_bles),
    ):
        p = subparsers.add_parser(
            name, help=helptext,
            description=helptext + ". CSV: a header row, time in s, vertical acceleration in m/s^2 "
                        "(gravity removed). Jittery stamps are resampled uniformly; stamps that go "
                        "backwards, repeat or jump, and NaN values, are rejected.",
            epilog=f"example: kinetosis {name} examples/heave_0.2hz_1ms2_10min.csv --json")
        p.add_argument("csv", metavar="FILE.csv", help="motion CSV (columns and units: docs/data.md)")
        p.add_argument("--time-column", default=None, help="time column name (default: 't' or the first)")
        p.add_argument("--column", default=None, help="acceleration column (default: 'az' or the second)")
        p.add_argument("--json", action="store_true", help="print one JSON document")
        if name == "bos-bles":
            p.add_argument("--plot", metavar="FILE.png", help="draw MSI over time")
        p.set_defaults(func=func)


# ---- linearize -----------------------------------------------------------------------------

def cmd_linearize(args):
    params = SVCParams()
    analytic, numerical = analytic_matrices(params), jacobian_matrices(params)
    (A, B), (A_other, B_other) = (numerical, analytic) if args.numerical else (analytic, numerical)
    peaks = new_drbs_rad_s(params)
    doc = {
        "peak_rad_s": peaks,
        "peak_hz": {k: v / (2 * np.pi) for k, v in peaks.items()},
        "params": params.to_dict(),
        "A": A,
        "B": B,
        "inputs": list(INPUT_NAMES),
        "jacobian_vs_analytic_max_abs_diff": float(max(np.abs(A - A_other).max(), np.abs(B - B_other).max())),
        "source": "numerical Jacobian at x=0, u=0" if args.numerical else "analytic Eq. 14/15",
    }
    if args.plot:
        plot_bode(args.plot, params)
        doc["plot"] = wrote(args.plot, doc)
    if args.json:
        emit_json(doc)
    else:
        print(f"new DRBs (peaks of the conflict transfer functions): roll {peaks['roll']:.3f} rad/s, "
              f"pitch {peaks['pitch']:.3f} rad/s")
        print(f"A_MS {A.shape}, B_MS {B.shape}; Jacobian vs analytic: {doc['jacobian_vs_analytic_max_abs_diff']:.1e}")
    return 0


def plot_bode(path, params=None):
    """Fig. 4 / Fig. 10: |dv_x / a_x|, |dv_x / theta| and |dv_y / a_y|, |dv_y / phi|."""
    from kinetosis_ros.cli import figures

    params = params or SVCParams()
    G = conflict_transfer_matrix(params)
    w = np.logspace(-2, 1.5, 400)
    resp = G(1j * w)
    fig, axes = figures.new_figure("tall", 2, 2, sharex=True)
    cases = [(0, 0, 4, "x", "a_x", r"\theta"), (1, 1, 3, "y", "a_y", r"\phi")]
    drbs = new_drbs_rad_s(params)
    for col, (row, ia, iang, axis, aname, angname) in enumerate(cases):
        phases = []
        for idx, label, style in ((ia, f"$\\Delta v_{axis}/{aname}$ (m/s² per m/s²)", "-"),
                                  (iang, f"$\\Delta v_{axis}/{angname}$ (m/s² per rad)", "--")):
            h = resp[row, idx]
            axes[0, col].plot(w, 20 * np.log10(np.abs(h)), style, label=label)
            phases.append(np.degrees(np.unwrap(np.angle(h))))
            axes[1, col].plot(w, phases[-1], style, lw=2.2 if style == "-" else 1.4, label=label)
        if np.allclose(phases[0], phases[1], atol=0.5):
            axes[1, col].text(0.03, 0.06, "the two phases coincide", transform=axes[1, col].transAxes,
                              fontsize=figures.FONT_SIZES["legend.fontsize"])
        peak = drbs["pitch" if axis == "x" else "roll"]
        for ax in axes[:, col]:
            ax.axvline(peak, color="k", ls=":", lw=1)
            figures.log_axis(ax, "x")
        axes[0, col].set_title(f"conflict {axis}: peak {peak:.2f} rad/s ({peak / 2 / np.pi:.3f} Hz)")
        figures.legend(axes[0, col])
        axes[1, col].set_xlabel("frequency (rad/s)")
    axes[0, 0].set_ylabel("magnitude (dB)")
    axes[1, 0].set_ylabel("phase (deg)")
    fig.suptitle("Linearised kinetosis model, conflict transfer functions (paper Fig. 4 / Fig. 10)")
    figures.caption(fig, "Dotted vertical line: the peak of the angle-to-conflict response, the new "
                    "disturbance rejection bandwidth (DRB) of that axis. Paper-calibrated parameters.")
    figures.save(fig, path)

# ---- pitch-sweep ---------------------------------------------------------------------------

def sweep_grid(fmin, fmax, points):
    if not (0 < fmin < fmax):
        raise InputError(f"need 0 < fmin < fmax, got {fmin}, {fmax}")
    if points < 2:
        raise InputError("need at least 2 points")
    band = np.arange(0.1, 0.5 + 1e-9, 0.01)
    band = band[(band >= fmin) & (band <= fmax)]
    return np.unique(np.round(np.concatenate([np.geomspace(fmin, fmax, points), band]), 12))


SWEEP_MODEL_CHOICES = ("paper", "in1", "all")
PITCH_SWEEP_MODELS = {"paper": ("linear", "nonlinear"), "in1": ("in1",),
                      "all": ("linear", "nonlinear", "in1")}
VERTICAL_SWEEP_MODELS = {"paper": ("nonlinear",), "in1": ("in1",), "all": ("nonlinear", "in1")}


def _check_exposure(duration, dt):
    if not (duration > 0 and dt > 0):
        raise InputError("duration and dt must be positive")
    if dt > duration:
        raise InputError(f"dt {dt} s is longer than the exposure {duration} s")


def cmd_pitch_sweep(args):
    freq = sweep_grid(args.fmin, args.fmax, args.points)
    _check_exposure(args.duration, args.dt)
    models = PITCH_SWEEP_MODELS[args.model]
    with progress(total=1 + len(models), desc="pitch-sweep: grid, then each model's peak") as bar:
        result = pitch_sweep(freq, args.amplitude, args.duration, args.dt, models=models,
                             progress=bar.update)
    doc = {"freq_hz": result.freq_hz, "models": list(models)}
    if "linear" in models:
        doc.update(fmss_linear=result.fmss_linear, fmss_nonlinear=result.fmss_nonlinear,
                   peak_hz_linear=result.peak_hz_linear, peak_hz_nonlinear=result.peak_hz_nonlinear,
                   paper_peak_hz={"linear": calibration.PAPER_FIG3_LINEAR_PEAK_HZ,
                                  "nonlinear": calibration.PAPER_FIG3_NONLINEAR_PEAK_HZ})
    if "in1" in models:
        doc.update(msi_in1_pct=result.msi_in1_pct, peak_hz_in1=result.peak_hz_in1)
    doc.update(amplitude_rad_s=args.amplitude, duration_s=args.duration, dt_s=args.dt)
    if args.plot:
        plot_pitch_sweep(args.plot, result, args.amplitude, args.duration)
        doc["plot"] = wrote(args.plot, doc)
    if args.json:
        emit_json(doc)
    else:
        if "linear" in models:
            print(f"FMSS peak: linear {result.peak_hz_linear:.3f} Hz (paper 0.18), "
                  f"nonlinear {result.peak_hz_nonlinear:.3f} Hz (paper 0.165)")
        if "in1" in models:
            print(f"IN1 MSI peak: {result.peak_hz_in1:.3f} Hz "
                  f"({np.nanmax(result.msi_in1_pct):.2f} % on the grid)")
    return 0


def cmd_vertical_sweep(args):
    from kinetosis_ros.models.sweeps import vertical_sweep

    if not (0 < args.fmin < args.fmax) or args.points < 3:
        raise InputError(f"need 0 < fmin < fmax and at least 3 points, got {args.fmin}, "
                         f"{args.fmax}, {args.points}")
    _check_exposure(args.duration, args.dt)
    if args.fmax > 0.25 / args.dt:
        raise InputError(f"fmax {args.fmax} Hz needs dt <= {0.25 / args.fmax:.3g} s "
                         "(4 samples per period)")
    freq = np.geomspace(args.fmin, args.fmax, args.points)
    models = VERTICAL_SWEEP_MODELS[args.model]
    with progress(total=1 + len(models), desc="vertical-sweep: grid, then each model's peak") as bar:
        result = vertical_sweep(freq, args.amplitude, args.duration, args.dt, models=models,
                                band_hz=(args.fmin, args.fmax), progress=bar.update)
    doc = {"freq_hz": result.freq_hz, "models": list(models),
           "amplitude_mps2": args.amplitude, "duration_s": args.duration, "dt_s": args.dt,
           "peak_hz": result.peak_hz}
    if "nonlinear" in models:
        doc["fmss_nonlinear"] = result.scores["nonlinear"]
    if "in1" in models:
        doc["msi_in1_pct"] = result.scores["in1"]
    if args.plot:
        plot_vertical_sweep(args.plot, result)
        doc["plot"] = wrote(args.plot, doc)
    if args.json:
        emit_json(doc)
    else:
        for name, peak in result.peak_hz.items():
            label = "IN1 MSI" if name == "in1" else "paper's model FMSS"
            print(f"{label} peak: {peak:.3f} Hz (max on the grid {np.max(result.scores[name]):.3g})")
    return 0


def plot_vertical_sweep(path, result):
    """Final score against the frequency of a vertical oscillation, the two 6-DOF models."""
    from kinetosis_ros.cli import figures

    fig, ax = figures.new_figure("single")
    band = ax.axvspan(0.16, 0.2, color="0.88", label="classic peak 0.16-0.2 Hz")
    lines = []
    if "nonlinear" in result.scores:
        lines += ax.plot(result.freq_hz, result.scores["nonlinear"], "-s", ms=3, color="tab:orange",
                         label=f"paper's model, FMSS (peak {result.peak_hz['nonlinear']:.3f} Hz)")
        ax.set_ylabel("FMSS after exposure (0-20)")
    ax2 = ax
    if "in1" in result.scores:
        ax2 = ax.twinx() if "nonlinear" in result.scores else ax
        lines += ax2.plot(result.freq_hz, result.scores["in1"], "-o", ms=3, color="tab:blue",
                          label=f"IN1, MSI % (peak {result.peak_hz['in1']:.3f} Hz)")
        ax2.set_ylabel("IN1 MSI after exposure (%)")
    figures.log_axis(ax, "x")
    ax.set_xlabel("vertical oscillation frequency (Hz)")
    ax.set_title(f"Vertical oscillation, {result.amplitude_mps2:g} m/s² for "
                 f"{result.duration_s / 3600:.3g} h")
    figures.legend(ax2, handles=[band, *lines], loc="upper right")
    figures.caption(fig, f"Each point: a vertical sine of amplitude {result.amplitude_mps2:g} m/s² "
                    f"for {result.duration_s / 3600:.3g} h, score at the end of the exposure. Grey "
                    "band: where the classic vertical-motion data put the most provocative "
                    "frequency.")
    figures.save(fig, path)


def plot_pitch_sweep(path, result, amplitude_rad_s=None, duration_s=None):
    """Fig. 3: final FMSS against frequency, the paper's two models (and IN1's MSI on a second
    axis), kinetosis band shaded."""
    from kinetosis_ros.cli import figures

    fig, ax = figures.new_figure("single")
    handles = [ax.axvspan(0.1, 0.5, color="0.9", label="kinetosis band 0.1-0.5 Hz"),
               ax.axvspan(result.freq_hz[0], 0.1, color="tab:red", alpha=0.06,
                          label="pitch excursions > 0.6 rad (outside the linearisation)")]
    paper_models = np.isfinite(result.peak_hz_linear)
    if paper_models:
        handles += ax.plot(result.freq_hz, result.fmss_linear, "-o", ms=3,
                           label=f"linear (peak {result.peak_hz_linear:.3f} Hz; paper 0.18)")
        handles += ax.plot(result.freq_hz, result.fmss_nonlinear, "-s", ms=3,
                           label=f"nonlinear (peak {result.peak_hz_nonlinear:.3f} Hz; paper 0.165)")
        ax.set_ylabel("FMSS after exposure (0-20)")
    top = ax
    if result.msi_in1_pct is not None:
        top = ax.twinx() if paper_models else ax
        handles += top.plot(result.freq_hz, result.msi_in1_pct, "-^", ms=3, color="tab:green",
                            label=f"IN1, MSI % (peak {result.peak_hz_in1:.3f} Hz)")
        top.set_ylabel("IN1 MSI after exposure (%)")
    figures.log_axis(ax, "x")
    ax.set_xlabel("pitch-rate frequency (Hz)")
    ax.set_title("Sickness after pitch-rate sines (paper Fig. 3)")
    figures.legend(top, handles=handles)
    if amplitude_rad_s is not None and duration_s is not None:
        figures.caption(fig, f"Each point: a pitch-rate sine of amplitude {amplitude_rad_s:g} rad/s "
                        f"for {duration_s / 60:g} min, score at the end of the exposure; "
                        "paper-calibrated parameters.")
    figures.save(fig, path)

# ---- msdv / bos-bles -----------------------------------------------------------------------

def read_acceleration_csv(path, time_column=None, column=None):
    """(t_s, a_z) arrays from a CSV with a header row; raises InputError naming the problem."""
    chosen = []

    def choose(header):
        chosen.append(time_column or ("t" if "t" in header else header[0]))
        chosen.append(column or ("az" if "az" in header else (header[1] if len(header) > 1 else None)))
        return chosen

    columns = read_csv_columns(path, choose)
    return columns[chosen[0]], columns[chosen[1]]


def _uniform_acceleration(args):
    t, a = read_acceleration_csv(args.csv, args.time_column, args.column)
    series = to_uniform(t, a, what=args.csv)
    if series.resampled:
        print(f"note: {args.csv}: uneven stamps (largest interval {series.max_interval_s:.4g} s) "
              f"resampled to a uniform {series.dt_s:.4g} s grid", file=sys.stderr)
    return series


def cmd_msdv(args):
    series = _uniform_acceleration(args)
    res = msdv_z(series.values, series.dt_s)
    doc = {"msdv_z": res.msdv_z, "vi_pct": res.vi_pct, "duration_s": res.duration_s,
           "samples": int(series.values.size), "dt_s": series.dt_s, "resampled": series.resampled}
    if args.json:
        emit_json(doc)
    else:
        print(f"MSDV_z {res.msdv_z:.3f} m/s^1.5, VI {res.vi_pct:.2f} % over {res.duration_s:.1f} s")
    return 0


def cmd_bos_bles(args):
    series = _uniform_acceleration(args)
    params = BosBlesParams()
    res = simulate_bos_bles(series.values, series.dt_s, params)
    doc = {"msi_pct_final": float(res.msi_pct[-1]), "msi_pct_max": float(res.msi_pct.max()),
           "duration_s": float(series.t_s[-1] - series.t_s[0]), "samples": int(series.values.size),
           "dt_s": series.dt_s, "resampled": series.resampled,
           "params": {"tau_s": params.tau_s, "K": params.K, **params.severity.to_dict()}}
    if getattr(args, "plot", None):
        from kinetosis_ros.cli import figures

        fig, ax = figures.new_figure("single")
        ax.plot(series.t_s - series.t_s[0], res.msi_pct)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("MSI (%)")
        ax.set_title("Bos & Bles 1-D model")
        figures.caption(fig, f"{args.csv}: vertical acceleration, {doc['duration_s']:g} s; MSI = "
                        "percentage of unadapted people who would vomit.")
        figures.save(fig, args.plot)
        doc["plot"] = wrote(args.plot, doc)
    if args.json:
        emit_json(doc)
    else:
        print(f"MSI final {doc['msi_pct_final']:.2f} %, max {doc['msi_pct_max']:.2f} %")
    return 0
