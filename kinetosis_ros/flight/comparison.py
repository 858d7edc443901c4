"""The paper's comparison of the three ACAH presets (paper Fig. 5-9, 11-13), as data.

What ``kinetosis design`` / ``study`` and ``kinetosis report`` present: the design document of
a preset (per-axis requirements, decoupling, plant, the whole MIMO loop's stability with
unmodelled dynamics), the 20-minute FMSS study of the three presets paired on the same
turbulence seeds (IN1's MSI beside it), its sensitivity to the turbulence intensity, and which
DRB matters most per seat.  No printing, no figures: the commands do that.

Long runs take ``progress_bar(total, desc)``: a context manager whose ``update(seconds)`` is
called as simulated time passes (the CLI gives its stderr progress bar; default: none).
"""
import contextlib

import numpy as np

from kinetosis_ros.contract import PRESET_NAMES
from kinetosis_ros.flight.acah import ADS33_LIMITS
from kinetosis_ros.flight.decoupling import invariant_zeros
from kinetosis_ros.flight.design import (CONTROLLER_KIND, PAPER_FMSS_FINAL, PAPER_REDUCTION_PCT,
                                         design_acah, design_preset)
from kinetosis_ros.flight.study import DEFAULT_DT_S, closed_loop, simulate_fmss, summarize
from kinetosis_ros.flight.turbulence import W20_KT, ceti_table

SENSITIVITY_SCALES = (2.0, 4.0, 8.0)
"""Extra intensity factors on the medium level for the saturation study."""
DRB_LEVERAGE_FACTOR = 1.25
"""How far each axis' DRB is raised from the ``new`` preset to see which one matters most (the
PI pitch loop reaches at most 2.19 rad/s at PM 60 deg, 1.39x the preset's 1.58)."""


class _NoBar:
    def update(self, n):
        pass


@contextlib.contextmanager
def no_progress(total=None, desc=None):
    """The default ``progress_bar``: nothing shown."""
    yield _NoBar()


# ---- design --------------------------------------------------------------------------------

def design_document(design, unmodelled=None):
    """JSON-ready description of an ACAH design: per axis metrics, decoupling, plant."""
    metrics = design.metrics(unmodelled)
    plant, dec = design.plant, design.decoupling
    doc = {"preset": design.name, "targets_source": design.target_source}
    doc.update(metrics)
    if unmodelled is not None:
        doc["unmodelled_dynamics"] = unmodelled.to_dict()
        doc["all_ads33_pass_with_unmodelled"] = all(m["with_unmodelled"]["ads33"]["all"]
                                                    for m in metrics.values())
        doc["full_loop_with_unmodelled"] = full_loop_stability(design, unmodelled)
    doc["ads33_limits"] = ADS33_LIMITS
    doc["all_ads33_pass"] = all(m["ads33"]["all"] for m in metrics.values())
    doc["decoupling"] = {
        "outputs": list(dec.output_names),
        "relative_degrees": list(dec.relative_degrees),
        "channel_poles_rad_s": {k: list(v) for k, v in dec.channel_poles.items()},
        "M_d": dec.M_d,
        "K_d": dec.K_d,
        "zero_dynamics_rad_s": _complex_list(dec.zero_dynamics()),
        "invariant_zeros_rad_s": _complex_list(invariant_zeros(plant.A, plant.B, dec.C)),
        "residual_coupling_max": float(dec.residual_coupling(np.logspace(-2, 2, 41)).max()),
    }
    doc["plant"] = {
        "name": plant.name,
        "source": plant.source,
        "states": list(plant.state_names),
        "controls": list(plant.control_names),
        "control_range_deg": dict(zip(plant.control_names, plant.control_range_deg.tolist())),
        "open_loop_eigenvalues_rad_s": _complex_list(plant.open_loop_eigenvalues()),
    }
    return doc


def full_loop_stability(design, unmodelled):
    """Stability of the whole MIMO loop -- plant, Falb-Wolovich decoupling and controllers --
    with the actuator and delay on every input.  The per-channel margins assume the decoupling
    still cancels the plant; its state feedback K_d x passes through the actuator and delay
    too, which the channels do not see."""
    loop = closed_loop(design, ceti_table(design.plant, "medium"), unmodelled)
    body = slice(0, loop.n - loop.n_ceti)     # the gust filters only drive the loop
    poles = np.linalg.eigvals(loop.F[body, body])
    return {"stable": bool(np.all(poles.real < 0)), "max_real_pole_rad_s": float(poles.real.max()),
            "n_states": int(loop.n - loop.n_ceti)}


def _complex_list(values):
    return [{"re": float(np.real(v)), "im": float(np.imag(v))} for v in values]


# ---- study ---------------------------------------------------------------------------------

def run_presets(level="medium", scale=1.0, seeds=4, duration_s=1200.0, dt_s=DEFAULT_DT_S,
                linear=False, desc=None, unmodelled=None, cabin=None, in1=False,
                progress_bar=no_progress):
    """Run the three presets under one CETI level; returns (designs, run, summary, reductions,
    ceti)."""
    designs = [design_preset(name) for name in PRESET_NAMES]
    ceti = ceti_table(designs[0].plant, level, scale)
    with progress_bar(total=round(duration_s), desc=desc or f"study {level} x{scale:g}") as bar:
        run = simulate_fmss(designs, ceti, duration_s=duration_s, seeds=range(seeds), dt_s=dt_s,
                            linear=linear, progress=lambda s: bar.update(round(s)),
                            unmodelled=unmodelled, cabin=cabin, in1=in1)
    summary = summarize(run, designs)
    base = summary["ads33"]["fmss_final_mean"]
    reductions = {name: 100.0 * (1.0 - summary[name]["fmss_final_mean"] / base)
                  for name in PRESET_NAMES if name != "ads33"}
    return designs, run, summary, reductions, ceti


def study_document(run, summary, reductions, ceti, unmodelled=None):
    """The study's JSON document: per preset (with the paper's value and the controller), the
    reductions against ads33 (of the means, and paired per seed), the ranking, the turbulence
    and the run's settings; IN1's when it ran."""
    for name in PRESET_NAMES:
        summary[name]["paper_fmss_final"] = PAPER_FMSS_FINAL[name]
        summary[name]["controller"] = CONTROLLER_KIND[name]
    paired = {name: 100.0 * (1.0 - run.fmss_final[i] / run.fmss_final[0])
              for i, name in enumerate(run.names) if i}
    doc = {
        "presets": summary,
        "reduction_pct": reductions,
        "reduction_pct_paired": {k: {"mean": float(np.mean(v)), "std": float(np.std(v, ddof=1))
                                     if v.size > 1 else 0.0} for k, v in paired.items()},
        "ranking_ok": bool(summary["ads33"]["fmss_final_mean"] > summary["new"]["fmss_final_mean"]
                           > summary["aggressive"]["fmss_final_mean"]),
        "paper": {"fmss_final": PAPER_FMSS_FINAL, "reduction_pct": PAPER_REDUCTION_PCT},
        "turbulence": ceti.table(),
        "seeds": list(run.seeds),
        "duration_s": run.duration_s,
        "dt_s": run.dt_s,
        "runtime_s": run.runtime_s,
    }
    if unmodelled is not None:
        doc["unmodelled_dynamics"] = unmodelled.to_dict()
    return doc


def in1_study_document(run):
    """IN1's MSI per preset, reductions against ads33 (of the means, and paired) and ranking."""
    msi = {name: run.msi_in1_final[i] for i, name in enumerate(run.names)}
    mean = {n: float(np.mean(v)) for n, v in msi.items()}
    base = run.names[0]
    paired = {n: 100.0 * (1.0 - msi[n] / msi[base]) for n in run.names[1:]}
    return {
        "msi_final_mean_pct": mean,
        "msi_final_std_pct": {n: float(np.std(v, ddof=1)) if v.size > 1 else 0.0 for n, v in msi.items()},
        "reduction_pct": {n: 100.0 * (1.0 - mean[n] / mean[base]) for n in run.names[1:]},
        "reduction_pct_paired": {n: {"mean": float(np.mean(v)),
                                     "std": float(np.std(v, ddof=1)) if v.size > 1 else 0.0}
                                 for n, v in paired.items()},
        "ranking": sorted(mean, key=mean.get, reverse=True),
        "ranking_ok": bool(mean["ads33"] > mean["new"] > mean["aggressive"]),
    }


def turbulence_sensitivity(seeds, duration_s, dt_s=DEFAULT_DT_S, scales=SENSITIVITY_SCALES,
                           progress_bar=no_progress, desc="study"):
    """Final FMSS and reductions for light / medium / heavy and medium x ``scales``."""
    cases = [(level, 1.0) for level in W20_KT] + [("medium", s) for s in scales]
    rows = []
    for level, scale in cases:
        _, _, summary, reductions, ceti = run_presets(level, scale, seeds, duration_s, dt_s,
                                                      desc=f"{desc} {level} x{scale:g}",
                                                      progress_bar=progress_bar)
        rows.append({
            "level": level, "scale": scale,
            "ceti_rms_pct": dict(zip(("collective", "lateral", "longitudinal", "pedal"),
                                     ceti.rms_pct.tolist())),
            "fmss_final_mean": {n: summary[n]["fmss_final_mean"] for n in PRESET_NAMES},
            "reduction_pct": reductions,
        })
    return rows


def drb_leverage(cabin, seeds, duration_s, dt_s, ceti, unmodelled=None,
                 progress_bar=no_progress):
    """Per seat: FMSS reduction (%) of raising the roll DRB, and of raising the pitch DRB, by
    :data:`DRB_LEVERAGE_FACTOR` from the ``new`` preset (same seeds, paired); which of the two
    matters most there."""
    base = design_preset("new")
    variants = [base]
    for axis in ("roll", "pitch"):
        targets = {**base.targets_rad_s, axis: DRB_LEVERAGE_FACTOR * base.targets_rad_s[axis]}
        variants.append(design_acah(targets, base.kinds, name=f"new_{axis}_x{DRB_LEVERAGE_FACTOR:g}"))
    with progress_bar(total=round(duration_s), desc="study: DRB leverage per seat") as bar:
        run = simulate_fmss(variants, ceti, duration_s=duration_s, seeds=range(seeds),
                            dt_s=dt_s, progress=lambda s: bar.update(round(s)),
                            unmodelled=unmodelled, cabin=cabin)
    points = [("cg", run.fmss_final)] + [
        (name, run.seat_fmss_final[..., i]) for i, name in enumerate(run.seat_names)]
    out = {"factor": DRB_LEVERAGE_FACTOR, "from": "new",
           "drb_rad_s": {v.name: {a: float(v.targets_rad_s[a]) for a in ("roll", "pitch")}
                         for v in variants}, "points": []}
    for name, fmss in points:   # fmss (designs, seeds)
        roll = float(np.mean(100.0 * (1.0 - fmss[1] / fmss[0])))
        pitch = float(np.mean(100.0 * (1.0 - fmss[2] / fmss[0])))
        out["points"].append({"name": name, "reduction_pct": {"roll": roll, "pitch": pitch},
                              "matters_most": "roll" if roll > pitch else "pitch"})
    out["same_drb_everywhere"] = len({p["matters_most"] for p in out["points"]}) == 1
    return out
