"""Model commands: ``linearize``, ``pitch-sweep``, ``msdv``, ``bos-bles``.

The figure functions here (:func:`plot_bode`, :func:`plot_pitch_sweep`) are also used by
``kinetosis report``.
"""
import sys

import numpy as np

from kinetosis_ros.cli.common import emit_json, matplotlib_pyplot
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
        "linearize", help="linearised kinetosis model: A_MS, B_MS, G_MS peaks (new DRBs)",
        description="Linearise the 6-DOF SVC model at x=0, u=0 (Eq. 14/15) and report the peaks "
                    "of dv_y/phi and dv_x/theta: the kinetosis DRBs of Table 1.")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--plot", metavar="FILE.png", help="draw the Bode plots of Fig. 4 / Fig. 10")
    p.add_argument("--numerical", action="store_true",
                   help="report the numerical Jacobian instead of the analytic matrices")
    p.set_defaults(func=cmd_linearize)

    p = subparsers.add_parser(
        "pitch-sweep", help="Fig. 3: FMSS after a pitch-rate sine, linear vs nonlinear",
        description="FMSS after DURATION seconds of a pitch-rate sine of AMPLITUDE rad/s (pitch "
                    "angle its integral from 0), for the linear and the nonlinear model.")
    p.add_argument("--fmin", type=float, default=0.01, help="lowest frequency, Hz (default 0.01)")
    p.add_argument("--fmax", type=float, default=3.0, help="highest frequency, Hz (default 3)")
    p.add_argument("--points", type=int, default=40, help="log-spaced grid points (default 40), "
                   "plus a 0.01 Hz grid in the kinetosis band 0.1-0.5 Hz")
    p.add_argument("--amplitude", type=float, default=0.2, help="pitch-rate amplitude, rad/s")
    p.add_argument("--duration", type=float, default=1200.0, help="exposure, s (default 1200)")
    p.add_argument("--dt", type=float, default=0.01, help="sample interval, s (default 0.01)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--plot", metavar="FILE.png", help="draw Fig. 3")
    p.set_defaults(func=cmd_pitch_sweep)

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
        p.add_argument("csv", metavar="FILE.csv")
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
        doc["plot"] = args.plot
    if args.json:
        emit_json(doc)
    else:
        print(f"new DRBs (peaks of the conflict transfer functions): roll {peaks['roll']:.3f} rad/s, "
              f"pitch {peaks['pitch']:.3f} rad/s")
        print(f"A_MS {A.shape}, B_MS {B.shape}; Jacobian vs analytic: {doc['jacobian_vs_analytic_max_abs_diff']:.1e}")
    return 0


def plot_bode(path, params=None):
    """Fig. 4 / Fig. 10: |dv_x / a_x|, |dv_x / theta| and |dv_y / a_y|, |dv_y / phi|."""
    plt = matplotlib_pyplot()
    params = params or SVCParams()
    G = conflict_transfer_matrix(params)
    w = np.logspace(-2, 1.5, 400)
    resp = G(1j * w)
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    cases = [(0, 0, 4, "x", "a_x", r"\theta"), (1, 1, 3, "y", "a_y", r"\phi")]
    drbs = new_drbs_rad_s(params)
    for col, (row, ia, iang, axis, aname, angname) in enumerate(cases):
        for idx, label in ((ia, f"$\\Delta v_{axis}/{aname}$ (m/s² per m/s²)"),
                           (iang, f"$\\Delta v_{axis}/{angname}$ (m/s² per rad)")):
            h = resp[row, idx]
            axes[0, col].semilogx(w, 20 * np.log10(np.abs(h)), label=label)
            axes[1, col].semilogx(w, np.degrees(np.unwrap(np.angle(h))), label=label)
        peak = drbs["pitch" if axis == "x" else "roll"]
        for ax in axes[:, col]:
            ax.axvline(peak, color="k", ls=":", lw=1)
            ax.grid(True, which="both", alpha=0.3)
        axes[0, col].set_title(f"conflict {axis}: peak {peak:.2f} rad/s ({peak / 2 / np.pi:.3f} Hz)")
        axes[0, col].legend(fontsize=8)
        axes[1, col].set_xlabel("frequency (rad/s)")
    axes[0, 0].set_ylabel("magnitude (dB)")
    axes[1, 0].set_ylabel("phase (deg)")
    fig.suptitle("Linearised kinetosis model, conflict transfer functions (paper Fig. 4 / Fig. 10)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---- pitch-sweep ---------------------------------------------------------------------------

def sweep_grid(fmin, fmax, points):
    if not (0 < fmin < fmax):
        raise InputError(f"need 0 < fmin < fmax, got {fmin}, {fmax}")
    if points < 2:
        raise InputError("need at least 2 points")
    band = np.arange(0.1, 0.5 + 1e-9, 0.01)
    band = band[(band >= fmin) & (band <= fmax)]
    return np.unique(np.round(np.concatenate([np.geomspace(fmin, fmax, points), band]), 12))


def cmd_pitch_sweep(args):
    freq = sweep_grid(args.fmin, args.fmax, args.points)
    if args.duration <= 0 or args.dt <= 0:
        raise InputError("duration and dt must be positive")
    result = pitch_sweep(freq, args.amplitude, args.duration, args.dt)
    doc = {
        "freq_hz": result.freq_hz,
        "fmss_linear": result.fmss_linear,
        "fmss_nonlinear": result.fmss_nonlinear,
        "peak_hz_linear": result.peak_hz_linear,
        "peak_hz_nonlinear": result.peak_hz_nonlinear,
        "paper_peak_hz": {"linear": calibration.PAPER_FIG3_LINEAR_PEAK_HZ,
                          "nonlinear": calibration.PAPER_FIG3_NONLINEAR_PEAK_HZ},
        "amplitude_rad_s": args.amplitude,
        "duration_s": args.duration,
        "dt_s": args.dt,
    }
    if args.plot:
        plot_pitch_sweep(args.plot, result)
        doc["plot"] = args.plot
    if args.json:
        emit_json(doc)
    else:
        print(f"FMSS peak: linear {result.peak_hz_linear:.3f} Hz (paper 0.18), "
              f"nonlinear {result.peak_hz_nonlinear:.3f} Hz (paper 0.165)")
    return 0


def plot_pitch_sweep(path, result):
    """Fig. 3: final FMSS against frequency, both models, kinetosis band shaded."""
    plt = matplotlib_pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.axvspan(0.1, 0.5, color="0.9", label="kinetosis band 0.1-0.5 Hz")
    ax.semilogx(result.freq_hz, result.fmss_linear, "-o", ms=3, label=f"linear (peak {result.peak_hz_linear:.3f} Hz)")
    ax.semilogx(result.freq_hz, result.fmss_nonlinear, "-s", ms=3,
                label=f"nonlinear (peak {result.peak_hz_nonlinear:.3f} Hz)")
    ax.axvspan(result.freq_hz[0], 0.1, color="tab:red", alpha=0.06)
    ax.text(0.012, ax.get_ylim()[1] * 0.05, "pitch excursions > 0.6 rad:\noutside the linearisation",
            fontsize=8, color="tab:red")
    ax.set_xlabel("pitch-rate frequency (Hz)")
    ax.set_ylabel("FMSS after exposure (0-20)")
    ax.set_title("FMSS for pitch-rate sines (paper Fig. 3)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
        plt = matplotlib_pyplot()
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.plot(series.t_s - series.t_s[0], res.msi_pct)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("MSI (%)")
        ax.set_title("Bos & Bles 1-D model")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        plt.close(fig)
        doc["plot"] = args.plot
    if args.json:
        emit_json(doc)
    else:
        print(f"MSI final {doc['msi_pct_final']:.2f} %, max {doc['msi_pct_max']:.2f} %")
    return 0
