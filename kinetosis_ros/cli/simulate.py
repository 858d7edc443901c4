"""``kinetosis simulate``: a motion CSV (angular velocity, specific force) through the 6-DOF models.

The CSV holds ``t,wx,wy,wz,fx,fy,fz`` in base_link FLU (= head frame E): time in s, angular
velocity in rad/s, specific force as an accelerometer reads it in m/s^2 (+9.81 on z at rest).
``--model in1`` runs the published IN1 model (MSI %), ``paper`` the paper's nonlinear model
(FMSS 0-20; its gravity is tracked from the rates, as for an IMU without orientation), ``all``
both on the same samples.
"""
import argparse
import sys

import numpy as np

from kinetosis_ros.cli.figures import matplotlib_pyplot
from kinetosis_ros.cli.output import emit_json, progress, wrote
from kinetosis_ros.errors import InputError
from kinetosis_ros.io.tables import read_csv_columns
from kinetosis_ros.models.frames import head_inputs_from_rates
from kinetosis_ros.models.svc_in1 import INTEGRATORS, IN1SVC
from kinetosis_ros.models.svc_nonlinear import NonlinearSVC
from kinetosis_ros.models.timeseries import to_uniform

COLUMNS = ("t", "wx", "wy", "wz", "fx", "fy", "fz")
MODEL_CHOICES = ("paper", "in1", "all")
CHUNK_SAMPLES = 60_000
"""Samples per model call: the progress bar moves and memory stays bounded (chunks continue
each other exactly, tested)."""

DESCRIPTION = """\
Run a motion CSV through the published IN1 model (MSI %, Inoue, Liu & Wada 2023)
and/or the paper's nonlinear 6-DOF model (FMSS 0-20), starting adapted to the first
sample.

CSV: a header row with t,wx,wy,wz,fx,fy,fz (other columns ignored): time in s,
angular velocity in rad/s and specific force (accelerometer reading, +9.81 on z at
rest) in m/s^2, base_link FLU. Jittery stamps are resampled uniformly; missing
columns, NaN values, stamps that go backwards or repeat, and time jumps are
rejected with exit code 2.

example:
  kinetosis simulate examples/vertical_0p2hz.csv --model all --json
  -> {"model": "all", "models": {"paper": {"fmss_final": ...},
                                 "in1": {"msi_final_pct": ...}}, ...}"""


def register(subparsers):
    p = subparsers.add_parser(
        "simulate", epilog="example: kinetosis simulate examples/vertical_0p2hz.csv --model all --plot simulate.png",
        help="run the IN1 and/or the paper's 6-DOF model on a motion CSV",
        description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("csv", metavar="FILE.csv", help="motion CSV (see the format above)")
    p.add_argument("--model", choices=MODEL_CHOICES, default="in1",
                   help="in1 (MSI %%), paper (FMSS) or all (default in1)")
    p.add_argument("--integrator", choices=sorted(INTEGRATORS), default="rk4",
                   help="IN1 integration: rk4 with first-order hold (default) or euler, the "
                        "MATLAB reference's forward Euler with the input held over each step")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--plot", metavar="FILE.png", help="draw the scores and |conflict| over time")
    p.set_defaults(func=cmd_simulate)


def read_motion_csv(path):
    """Uniform (t_s, f_head (T, 3), omega_head (T, 3), series) from a motion CSV."""
    columns = read_csv_columns(path, COLUMNS)
    values = np.column_stack([columns[n] for n in COLUMNS[1:]])
    series = to_uniform(columns["t"], values, what=str(path))
    if series.resampled:
        print(f"note: {path}: uneven stamps (largest interval {series.max_interval_s:.4g} s) "
              f"resampled to a uniform {series.dt_s:.4g} s grid", file=sys.stderr)
    return series, series.values[:, 3:6], series.values[:, 0:3]


def _run_chunked(simulate, n, desc):
    """Call ``simulate(slice, state)`` chunk by chunk; returns (score, |conflict|) arrays."""
    score, norm, state = np.empty(n), np.empty(n), None
    starts = range(0, n, CHUNK_SAMPLES)
    for start in progress(starts, total=len(starts), desc=desc):
        part = slice(start, min(n, start + CHUNK_SAMPLES))
        result = simulate(part, state)
        if not (np.all(np.isfinite(result.score)) and np.all(np.isfinite(result.conflict_head))):
            raise InputError(f"{desc} diverged (non-finite output) from t index {start}: the "
                             "inputs are far outside any physical motion")
        state = result.state
        score[part] = result.score
        norm[part] = np.linalg.norm(result.conflict_head, axis=-1)
    return score, norm


def simulate_in1(f_head, omega_head, dt, integrator="rk4"):
    model = IN1SVC(integrator=integrator)
    return _run_chunked(lambda part, state: model.simulate_specific_force(
        f_head[part], omega_head[part], dt, state), len(f_head), "IN1")


def simulate_paper(f_head, omega_head, dt):
    inputs = head_inputs_from_rates(f_head, omega_head, dt)
    model = NonlinearSVC()
    return _run_chunked(lambda part, state: model.simulate(inputs.take(part), dt, state),
                        len(f_head), "paper model")


def model_document(name, score, norm, integrator):
    doc = {"model": name}
    if name == "in1":
        doc.update(msi_final_pct=float(score[-1]), msi_max_pct=float(score.max()),
                   integrator=integrator, score="MSI (%), P = 85")
    else:
        doc.update(fmss_final=float(score[-1]), fmss_max=float(score.max()),
                   integrator="rk4", score="FMSS (0-20), P = 20")
    doc["conflict_max"] = float(norm.max())
    doc["conflict_final"] = float(norm[-1])
    return doc


def cmd_simulate(args):
    series, f_head, omega_head = read_motion_csv(args.csv)
    dt = series.dt_s
    names = ("paper", "in1") if args.model == "all" else (args.model,)
    runs = {}
    for name in names:
        if name == "in1":
            runs[name] = simulate_in1(f_head, omega_head, dt, args.integrator)
        else:
            runs[name] = simulate_paper(f_head, omega_head, dt)
    common = {"samples": int(len(series.t_s)), "duration_s": float(series.t_s[-1] - series.t_s[0]),
              "dt_s": dt, "resampled": series.resampled, "csv": str(args.csv)}
    docs = {n: model_document(n, *runs[n], args.integrator) for n in names}
    if args.model == "all":
        doc = {"model": "all", **common, "models": docs}
    else:
        doc = {**docs[args.model], **common}
    if args.plot:
        plot_simulation(args.plot, series.t_s - series.t_s[0], runs, args.csv)
        doc["plot"] = wrote(args.plot, doc)
    if args.json:
        emit_json(doc)
    else:
        for name, d in docs.items():
            score = (f"MSI {d['msi_final_pct']:.3f} % (max {d['msi_max_pct']:.3f} %)" if name == "in1"
                     else f"FMSS {d['fmss_final']:.3f} (max {d['fmss_max']:.3f})")
            print(f"{name:5} {score}, max |conflict| {d['conflict_max']:.3f} m/s^2 over "
                  f"{common['duration_s']:.1f} s")
    return 0


def plot_simulation(path, t_s, runs, title):
    plt = matplotlib_pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    scale, unit = (60.0, "min") if t_s[-1] > 600 else (1.0, "s")
    labels = {"in1": "IN1: MSI (%)", "paper": "paper's model: FMSS (0-20)"}
    for name, (score, norm) in runs.items():
        axes[0].plot(t_s / scale, score, label=f"{labels[name]}, final {score[-1]:.3g}")
        axes[1].plot(t_s / scale, norm, lw=0.6, label=name)
    axes[0].set_ylabel("sickness score")
    axes[0].legend(fontsize=8)
    axes[1].set_ylabel("|conflict| (m/s²)")
    axes[1].set_xlabel(f"time ({unit})")
    axes[1].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].set_title(f"kinetosis simulate {title}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
