"""FMSS after 20 minutes against the DRB of one axis (paper Fig. 6/7 pitch, Fig. 12/13 roll).

For every DRB of the swept axis and every fixed design of the other axis an ACAH design is solved
(PI where a PI reaches the DRB at PM 60 deg, PID beyond, as the presets do), all designs run in
one batch under the same turbulence seeds (:func:`kinetosis_ros.flight.study.simulate_fmss`),
and the derivative ``d FMSS / d log10 DRB`` is taken by central differences (Fig. 7/13).

The turning point (the paper's "further increasing of the bandwidth would only result in smaller
improvement"), made precise here: for a fraction ``f`` the turning point is the smallest DRB,
beyond the FMSS peak, from which doubling the DRB lowers the final FMSS by less than
``f`` times its value.  The inflection (the DRB of the steepest descent per decade) is reported
too.  Both are interpolated on log DRB.
"""
import math

import numpy as np

from kinetosis_ros.errors import InputError
from kinetosis_ros.flight.design import CONTROLLER_KIND, PAPER_DRB_RAD_S, design_acah
from kinetosis_ros.flight.study import DEFAULT_DT_S, simulate_fmss

DEFAULT_SWEEP_DRBS = {
    "pitch": (0.3, 0.4, 0.5, 0.7, 1.0, 1.3, 1.58, 2.0, 2.6, 3.4, 4.42),
    "roll": (0.4, 0.6, 0.9, 1.0, 1.3, 1.7, 2.2, 2.7, 3.28, 4.0),
}
"""Swept DRBs, rad/s: both presets' values of the axis on a roughly log-spaced grid."""
OTHER_AXIS = {"pitch": "roll", "roll": "pitch"}
TURNING_FRACTION = 0.1
"""Default fraction f of the turning point: doubling the DRB buys less than 10 % FMSS."""


def fixed_designs_of_other_axis(axis):
    """The other axis' DRBs of the three presets with their controller kinds."""
    other = OTHER_AXIS[axis]
    return [(name, PAPER_DRB_RAD_S[name][other], CONTROLLER_KIND[name]) for name in PAPER_DRB_RAD_S]


def _design_for(axis, drb, other_drb, other_kind, plant, decoupling):
    other = OTHER_AXIS[axis]
    targets = {axis: drb, other: other_drb}
    try:
        return design_acah(targets, {axis: "PI", other: other_kind}, plant=plant,
                           decoupling=decoupling, name=f"{axis}{drb:g}")
    except InputError:
        return design_acah(targets, {axis: "PID", other: other_kind}, plant=plant,
                           decoupling=decoupling, name=f"{axis}{drb:g}")


def drb_sweep(axis, ceti, drbs=None, others=None, seeds=(0, 1), duration_s=1200.0,
              dt_s=DEFAULT_DT_S, plant=None, decoupling=None, fraction=TURNING_FRACTION,
              progress=None):
    """Final FMSS against the DRB of ``axis`` for several fixed designs of the other axis.

    Parameters
    ----------
    axis : "pitch" or "roll"
    ceti : CETIModel
    drbs : sequence of float, optional
        Swept DRBs (rad/s), increasing; default :data:`DEFAULT_SWEEP_DRBS`.
    others : list of (label, drb, kind), optional
        Fixed designs of the other axis; default the presets' values.

    Returns
    -------
    dict (JSON-ready)
    """
    from kinetosis_ros.flight.design import design_preset

    if axis not in OTHER_AXIS:
        raise InputError(f"axis must be 'pitch' or 'roll', got {axis!r}")
    drbs = np.array(DEFAULT_SWEEP_DRBS[axis] if drbs is None else drbs, float)
    if drbs.size < 3 or np.any(~np.isfinite(drbs)) or np.any(np.diff(drbs) <= 0) or drbs[0] <= 0:
        raise InputError("need at least three increasing positive DRBs")
    others = others or fixed_designs_of_other_axis(axis)
    base = design_preset("ads33", plant=plant, decoupling=decoupling)
    plant, decoupling = base.plant, base.decoupling
    designs, where = [], []
    for j, (label, other_drb, kind) in enumerate(others):
        for i, drb in enumerate(drbs):
            designs.append(_design_for(axis, float(drb), float(other_drb), kind, plant, decoupling))
            where.append((j, i))
    run = simulate_fmss(designs, ceti, duration_s=duration_s, seeds=seeds, dt_s=dt_s,
                        progress=progress)
    fmss = np.zeros((len(others), drbs.size, len(run.seeds)))
    for k, (j, i) in enumerate(where):
        fmss[j, i] = run.fmss_final[k]
    curves = []
    log_drb = np.log10(drbs)
    for j, (label, other_drb, kind) in enumerate(others):
        mean = fmss[j].mean(axis=-1)
        slope = np.gradient(mean, log_drb)
        kinds = [designs[k].kinds[axis] for k, (jj, _) in enumerate(where) if jj == j]
        curves.append({
            "other_axis": OTHER_AXIS[axis],
            "other_label": label,
            "other_drb_rad_s": float(other_drb),
            "other_controller": kind,
            "controller": kinds,
            "fmss_final_mean": mean,
            "fmss_final_std": fmss[j].std(axis=-1, ddof=1) if fmss.shape[-1] > 1 else 0 * mean,
            "dfmss_dlog10drb": slope,
            "turning_point": turning_point(drbs, mean, fraction),
        })
    return {
        "axis": axis,
        "drb_rad_s": drbs,
        "curves": curves,
        "fraction": fraction,
        "seeds": list(run.seeds),
        "duration_s": run.duration_s,
        "dt_s": run.dt_s,
        "turbulence": {"level": ceti.level, "scale": ceti.scale},
        "runtime_s": run.runtime_s,
        "paper_drb_rad_s": {name: PAPER_DRB_RAD_S[name][axis] for name in PAPER_DRB_RAD_S},
    }


def turning_point(drbs, fmss, fraction=TURNING_FRACTION):
    """Turning point and inflection of a final-FMSS-vs-DRB curve (module docstring).

    Returns dict with ``peak_drb_rad_s``, ``inflection_drb_rad_s`` (steepest descent per decade
    beyond the peak), ``turning_drb_rad_s`` (first DRB from which doubling gains < fraction;
    None when the sweep does not reach it) and ``fraction``.
    """
    drbs = np.asarray(drbs, float)
    fmss = np.asarray(fmss, float)
    x = np.log10(drbs)
    k_peak = int(np.argmax(fmss))
    slope = np.gradient(fmss, x)
    k_infl = k_peak + int(np.argmin(slope[k_peak:]))
    fine = np.linspace(x[k_peak], x[-1] - math.log10(2.0), 400)
    turning = None
    if fine.size and fine[-1] > fine[0]:
        here = np.interp(fine, x, fmss)
        doubled = np.interp(fine + math.log10(2.0), x, fmss)
        gain = (here - doubled) / np.maximum(here, 1e-12)
        beyond = np.nonzero((gain < fraction) & (fine >= x[k_infl]))[0]
        if beyond.size:
            turning = float(10 ** fine[beyond[0]])
    return {"peak_drb_rad_s": float(drbs[k_peak]), "inflection_drb_rad_s": float(drbs[k_infl]),
            "turning_drb_rad_s": turning, "fraction": float(fraction),
            # a peak on the lowest or highest grid point is the grid's edge, not a peak
            "interior_peak": bool(0 < k_peak < drbs.size - 1),
            "monotone_decreasing": bool(np.all(np.diff(fmss) <= 0.0))}
