"""ACAH designs of the paper: presets ads33 / new / aggressive on the decoupled Lynx hover model.

================  =============  ==============  ==========  =========================================
preset            roll DRB       pitch DRB       controller  source
================  =============  ==============  ==========  =========================================
``ads33``         0.9 rad/s      0.5 rad/s       PI          paper Table 1 (ADS-33 limits, Ref. 2)
``new``           1.0 rad/s      1.58 rad/s      PI          paper Table 1; computed here as the peaks
                                                             of dv_y/phi, dv_x/theta of the linearised
                                                             kinetosis model (models.svc_linear)
``aggressive``    3.28 rad/s     4.42 rad/s      PID         paper, "Controller Adaption"
================  =============  ==============  ==========  =========================================

Heave and yaw have no paper number.  Every preset uses the same documented targets for them
(:data:`HEAVE_YAW_DRB_RAD_S`), so that the presets differ only in roll and pitch, as in the paper:
heave 0.5 rad/s and yaw 0.7 rad/s, of the order of the attitude limits (a choice of this
project; the heave conflict peaks at sqrt(K_vc/tau_z) = 1.58 rad/s, yaw does not enter the
conflict at all).  All loops: phase margin 60 deg (paper).
"""
from dataclasses import dataclass, field

from kinetosis_ros.contract import AXES, PRESET_NAMES
from kinetosis_ros.errors import InputError
from kinetosis_ros.flight import acah
from kinetosis_ros.flight.decoupling import CHANNEL_OF_AXIS, falb_wolovich
from kinetosis_ros.flight.plant import westland_lynx_hover

PAPER_DRB_RAD_S = {
    "ads33": {"roll": 0.9, "pitch": 0.5},
    "new": {"roll": 1.0, "pitch": 1.58},
    "aggressive": {"roll": 3.28, "pitch": 4.42},
}
"""Roll/pitch DRB targets as printed in the paper (Table 1 and text); ``new`` is also the fallback
when the linearised kinetosis model is not importable."""
PAPER_FMSS_FINAL = {"ads33": 9.4, "new": 6.8, "aggressive": 2.4}
"""Paper, Simulation Results: FMSS after 20 min of medium turbulence."""
PAPER_REDUCTION_PCT = {"new": 28.0, "aggressive": 75.0}
"""Paper: reduction of the final FMSS against the ADS-33 design."""
HEAVE_YAW_DRB_RAD_S = {"heave": 0.5, "yaw": 0.7}
"""Heave and yaw DRB targets of every preset (module docstring)."""
CONTROLLER_KIND = {"ads33": "PI", "new": "PI", "aggressive": "PID"}


def new_drb_targets():
    """Roll/pitch DRBs of the ``new`` preset: peaks of the linear conflict transfer functions.

    Returns (targets, source) where source says whether the kinetosis model gave them.
    """
    try:
        from kinetosis_ros.models.svc_linear import new_drbs_rad_s
    except ImportError:
        return dict(PAPER_DRB_RAD_S["new"]), "paper Table 1 (fallback)"
    drbs = new_drbs_rad_s()
    return {"roll": float(drbs["roll"]), "pitch": float(drbs["pitch"])}, "models.svc_linear peaks"


def preset_targets(name):
    """DRB targets (rad/s) of all four axes for a preset, and where roll/pitch come from."""
    if name not in PAPER_DRB_RAD_S:
        raise InputError(f"unknown preset {name!r}; choose one of {', '.join(PRESET_NAMES)}")
    if name == "new":
        attitude, source = new_drb_targets()
    else:
        attitude, source = dict(PAPER_DRB_RAD_S[name]), "paper"
    return {**HEAVE_YAW_DRB_RAD_S, **attitude}, source


@dataclass(frozen=True, eq=False)
class ACAHDesign:
    """One ACAH design: targets, solved gains and the decoupled plant they act on."""

    name: str
    targets_rad_s: dict
    gains: dict
    decoupling: object
    plant: object
    kinds: dict = field(default_factory=dict)
    target_source: str = ""

    def channel_poles(self, axis):
        return self.decoupling.channel_poles[CHANNEL_OF_AXIS[axis]]

    def metrics(self, unmodelled=None):
        """Per axis: the requirements evaluation of :func:`acah.evaluate_loop` plus the target;
        with ``unmodelled`` (:class:`acah.UnmodelledDynamics`) also the same gains evaluated
        with that actuator and delay (``with_unmodelled``)."""
        out = {}
        for axis in AXES:
            m = acah.evaluate_loop(self.gains[axis], self.channel_poles(axis), axis)
            m["target_drb_rad_s"] = self.targets_rad_s[axis]
            m["gm_infinite"] = m["gm_db"] is None
            if unmodelled is not None:
                m["with_unmodelled"] = acah.evaluate_with(self.gains[axis],
                                                          self.channel_poles(axis), unmodelled,
                                                          axis)
            out[axis] = m
        return out


def design_acah(targets_rad_s, kinds=None, name="custom", plant=None, decoupling=None,
                pm_deg=acah.PM_TARGET_DEG):
    """Solve the four loops of an ACAH design.

    Parameters
    ----------
    targets_rad_s : dict
        DRB target per axis (heave, roll, pitch, yaw); missing heave/yaw use
        :data:`HEAVE_YAW_DRB_RAD_S`.
    kinds : dict or str, optional
        "PI" or "PID" per axis (a string applies to roll and pitch); default PI.
    """
    plant = plant or westland_lynx_hover()
    decoupling = decoupling or falb_wolovich(plant.A, plant.B)
    targets = {**HEAVE_YAW_DRB_RAD_S, **targets_rad_s}
    if isinstance(kinds, str) or kinds is None:
        kinds = {"roll": kinds or "PI", "pitch": kinds or "PI"}
    kinds = {axis: kinds.get(axis, "PI") for axis in AXES}
    gains = {}
    for axis in AXES:
        poles = decoupling.channel_poles[CHANNEL_OF_AXIS[axis]]
        if kinds[axis] == "PID":
            gains[axis] = acah.design_pid(poles, targets[axis], pm_deg)
        elif kinds[axis] == "PI":
            gains[axis] = acah.design_pi(poles, targets[axis], pm_deg)
        else:
            raise InputError(f"controller kind must be PI or PID, got {kinds[axis]!r}")
    return ACAHDesign(name=name, targets_rad_s=targets, gains=gains, decoupling=decoupling,
                      plant=plant, kinds=kinds)


def design_preset(name, plant=None, decoupling=None):
    """The ACAH design of a paper preset (``ads33``, ``new``, ``aggressive``)."""
    targets, source = preset_targets(name)
    design = design_acah(targets, CONTROLLER_KIND[name], name=name, plant=plant,
                         decoupling=decoupling)
    return ACAHDesign(name=design.name, targets_rad_s=design.targets_rad_s, gains=design.gains,
                      decoupling=design.decoupling, plant=design.plant, kinds=design.kinds,
                      target_source=source)
