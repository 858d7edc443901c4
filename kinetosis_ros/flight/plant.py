"""Linear hover model of the rotorcraft: Westland Lynx (Skogestad & Postlethwaite 2005), in SI.

The paper's plant is not published (SPEC §5).  The stand-in is the public Westland Lynx hover
model of Skogestad & Postlethwaite, *Multivariable Feedback Control* (2nd ed., Wiley 2005,
Sec. 13.2), shipped verbatim as ``WestlandLynx.m`` in GNU Octave's control package.  The
matrices are stored digit for digit in ``kinetosis_ros/data/westland_lynx_hover.json``; this
module only converts units, adds the heading and reorders.

================  ===============================  =============================================
quantity          source                           here
================  ===============================  =============================================
states            theta phi p q r v_x v_y v_z      u v w p q r phi theta psi (SPEC §1)
velocity unit     ft/s, body FRD                   m/s, body FRD (x 0.3048)
heading           not a state                      psi_dot = -0.05348 q + r (source C matrix,
                                                   output "psi_dot"), a pure integrator
inputs            main coll., long. cyclic,        collective, lateral, longitudinal, pedal,
                  lat. cyclic, tail coll.          each in % of the travel in CONTROL_RANGES
input unit        not stated                       blade angle in degrees (see below)
================  ===============================  =============================================

Input unit
----------
The source does not state it; the heave control derivative fixes it.  Blade-element/momentum
theory for the Lynx in hover (Padfield, *Helicopter Flight Dynamics*, Lynx data: m = 4313 kg,
R = 6.4 m, Omega R = 218.5 m/s, solidity 0.0778, lift slope 6.0) gives
``dC_T/dtheta_0 = (a0 s/6) / (1 + a0 s / (16 lambda_0))`` with ``C_T = 0.00565``,
``lambda_0 = sqrt(C_T/2) = 0.053``: ``Z_theta0 = -87 m/s^2/rad = -1.52 m/s^2 per degree``.  The
source has ``-4.8206 ft/s^2 = -1.469 m/s^2`` per unit, i.e. the inputs are degrees (per radian it
would be 60 times too weak).  The roll control power ``-2.75 rad/s^2`` per unit is likewise the
per-degree value of a hingeless rotor (158 rad/s^2/rad).  :func:`heave_control_derivative_bemt`
reproduces the check and a test runs it.

Signs are the source's: positive collective raises thrust (``w_dot < 0``, up), positive
longitudinal cyclic pitches nose up, positive lateral cyclic rolls left, positive tail-rotor
collective yaws left.

The model is the "quasi-static rotor" rigid-body model of the paper (no flapping states).  The
source is linearised about the trimmed hover attitude (theta_0 ~ 3.4 deg, phi_0 ~ -3.1 deg, from
its kinematic rows); states here are perturbations from that trim.
"""
import json
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from kinetosis_ros.contract import CONTROL_NAMES
from kinetosis_ros.errors import InputError

FT_TO_M = 0.3048
"""International foot, m."""

STATE_NAMES = ("u", "v", "w", "p", "q", "r", "phi", "theta", "psi")
"""State order (SPEC §1): body FRD velocities m/s, rates rad/s, Euler angles rad.  Controls:
contract.CONTROL_NAMES (paper: u = [d theta, d alpha, d beta, d delta])."""

SOURCE_FILE = "westland_lynx_hover.json"
_SOURCE_STATES = ("theta", "phi", "p", "q", "xi", "v_x", "v_y", "v_z")
_SOURCE_TO_OURS = {"theta": "theta", "phi": "phi", "p": "p", "q": "q", "xi": "r",
                   "v_x": "u", "v_y": "v", "v_z": "w"}
_SOURCE_INPUT_FOR = {"collective": "main_coll", "lateral": "lat_cyc",
                     "longitudinal": "long_cyc", "pedal": "tail_coll"}

CONTROL_RANGES_DEG = {
    "collective": 20.0,
    "lateral": 20.0,
    "longitudinal": 20.0,
    "pedal": 40.0,
}
"""Full travel (100 %) of each control in degrees of blade angle.

Neither source publishes the Lynx travels.  These are typical hover-helicopter values
(main-rotor collective and both cyclics 20 deg, tail-rotor collective 40 deg) and an assumption of
this project: only the product B * travel (control power per %) and the CETI intensity in % depend
on them, and both are derived consistently from this one table.
"""


def _state_index(name):
    return STATE_NAMES.index(name)


@dataclass(frozen=True, eq=False)
class HoverPlant:
    """Linear rigid-body hover model ``x_dot = A x + B u`` (SI, body FRD, controls in %).

    Attributes
    ----------
    A : ndarray (9, 9)
        State matrix for ``u v w p q r phi theta psi``.
    B : ndarray (9, 4)
        Input matrix per % of travel of ``collective lateral longitudinal pedal``.
    control_range_deg : ndarray (4,)
        Travel (100 %) of each control in degrees of blade angle.
    source : str
        Citation of the data.
    """

    A: np.ndarray
    B: np.ndarray
    control_range_deg: np.ndarray
    source: str = ""
    name: str = ""
    state_names: tuple = field(default=STATE_NAMES)
    control_names: tuple = field(default=CONTROL_NAMES)

    @property
    def n_states(self):
        return self.A.shape[0]

    @property
    def B_per_deg(self):
        """Input matrix per degree of blade angle (the source's unit)."""
        return self.B * (100.0 / self.control_range_deg)

    def derivatives(self, states, controls_pct):
        """State derivatives ``A x + B u`` for arrays (..., 9) and (..., 4)."""
        x = np.asarray(states, dtype=float)
        u = np.asarray(controls_pct, dtype=float)
        if x.shape[-1] != self.n_states or u.shape[-1] != self.B.shape[1]:
            raise InputError(
                f"plant derivatives need states (..., {self.n_states}) and controls "
                f"(..., {self.B.shape[1]}), got {x.shape} and {u.shape}"
            )
        return x @ self.A.T + u @ self.B.T

    def open_loop_eigenvalues(self):
        """Eigenvalues of A, rad/s, sorted by real part then imaginary part."""
        return np.sort_complex(np.linalg.eigvals(self.A))

    def statespace(self):
        """The plant as a python-control StateSpace with all states as outputs."""
        import control

        return control.ss(self.A, self.B, np.eye(self.n_states), np.zeros(self.B.shape),
                          states=list(self.state_names), inputs=list(self.control_names),
                          outputs=list(self.state_names))


def load_source_data():
    """The published matrices exactly as stored (source units and order), as a dict."""
    text = resources.files("kinetosis_ros").joinpath("data", SOURCE_FILE).read_text("utf-8")
    data = json.loads(text)
    data["A"] = np.array(data["A"], dtype=float)
    data["B"] = np.array(data["B"], dtype=float)
    data["psi_dot_row"] = np.array(data["psi_dot_row"], dtype=float)
    if tuple(data["state_names"]) != _SOURCE_STATES:
        raise InputError(f"{SOURCE_FILE}: unexpected state order {data['state_names']}")
    return data


def westland_lynx_hover(control_ranges_deg=None):
    """The Lynx hover model in SI, states ``u v w p q r phi theta psi``, controls in %.

    Parameters
    ----------
    control_ranges_deg : dict, optional
        Travel of each control (degrees of blade angle for 100 %); defaults to
        :data:`CONTROL_RANGES_DEG`.

    Notes
    -----
    With ``T`` the source->SI scaling (0.3048 on the velocity states), ``A_SI = T A T^-1`` and
    ``B_SI = T B``; the eigenvalues are unchanged.  The heading row is the source's ``psi_dot``
    output row; it adds one eigenvalue at 0.
    """
    src = load_source_data()
    ranges = dict(CONTROL_RANGES_DEG)
    ranges.update(control_ranges_deg or {})
    scale_src = np.array([FT_TO_M if s.startswith("v_") else 1.0 for s in _SOURCE_STATES])
    A_si_src = (scale_src[:, None] * src["A"]) / scale_src[None, :]
    B_si_src = scale_src[:, None] * src["B"]
    psi_row_src = src["psi_dot_row"] / scale_src

    # Row/column j of ours (without psi) comes from source index order[j].
    ours = [name for name in STATE_NAMES if name != "psi"]
    order = [_SOURCE_STATES.index(_src_name_of(name)) for name in ours]
    idx = [_state_index(name) for name in ours]
    n = len(STATE_NAMES)
    A = np.zeros((n, n))
    A[np.ix_(idx, idx)] = A_si_src[np.ix_(order, order)]
    A[_state_index("psi"), idx] = psi_row_src[order]
    input_cols = [src["input_names"].index(_SOURCE_INPUT_FOR[c]) for c in CONTROL_NAMES]
    B_deg = np.zeros((n, len(CONTROL_NAMES)))
    B_deg[idx, :] = B_si_src[np.ix_(order, input_cols)]
    travel = np.array([float(ranges[c]) for c in CONTROL_NAMES])
    if np.any(~np.isfinite(travel)) or np.any(travel <= 0):
        raise InputError(f"control travels must be positive degrees, got {ranges}")
    return HoverPlant(A=A, B=B_deg * travel / 100.0, control_range_deg=travel,
                      source=src["source"], name=src["name"])


def _src_name_of(our_name):
    return next(s for s, o in _SOURCE_TO_OURS.items() if o == our_name)


def heave_control_derivative_bemt(mass_kg=4313.0, radius_m=6.4, tip_speed_mps=218.5,
                                  solidity=0.0778, lift_slope=6.0, rho_kgpm3=1.225, g=9.81):
    """Hover heave control derivative ``Z_theta0`` (m/s^2 per rad) from blade-element/momentum theory.

    ``C_T = (a0 s / 2)(theta_0/3 - lambda/2)`` with uniform inflow ``lambda = sqrt(C_T/2)``
    gives ``dC_T/dtheta_0 = (a0 s/6) / (1 + a0 s/(16 lambda))`` (Padfield, Helicopter Flight
    Dynamics, Ch. 3/4).  Defaults: Lynx data (Padfield, App. 4B).  Used to identify the unit of
    the source's inputs (see the module docstring).
    """
    area = np.pi * radius_m**2
    thrust_scale = rho_kgpm3 * area * tip_speed_mps**2
    ct = mass_kg * g / thrust_scale
    inflow = np.sqrt(ct / 2.0)
    dct_dtheta = (lift_slope * solidity / 6.0) / (1.0 + lift_slope * solidity / (16.0 * inflow))
    return -dct_dtheta * thrust_scale / mass_kg
