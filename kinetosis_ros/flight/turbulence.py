"""Control-equivalent turbulence input (CETI) for the hovering rotorcraft.

Structure (Lusardi, Tischler, Blanken & Labows 2004, "Empirically derived helicopter response
model and control system requirements for flight in turbulence", JAHS 49(3), UH-60 hover): the
effect of turbulence on a hovering helicopter is represented by control inputs, one per control
axis, that are white noise through first-order filters, added to the pilot / AFCS inputs:

    d_j(s) = sum_c M_jc * K_c / (s + a_c) * n_c(s),     K_c = sigma_c sqrt(2 a_c)

(``n_c`` independent unit white noise, ``sigma_c`` the stationary rms of the filter output and
``a_c`` its break frequency).  For the decoupled plant the paper multiplies the CETI output by
``M_d^-1`` (``u_d = M_d^-1 d``); adding ``d`` at the plant input is the same signal (:mod:`.study`).

Numbers: a documented stand-in (:func:`ceti_table`, one table)
----------------------------------------------------------------
Lusardi et al. identified gains and break frequencies for the UH-60 in inches of stick; the
published values could not be obtained for this project (searched: literature and code corpora),
and UH-60 inches would not carry over to the Lynx anyway.  The stand-in keeps the CETI structure
and derives every number from public sources and the plant itself:

* gusts ``c = u, v, w, p, q, r``: the Dryden low-altitude model (MIL-F-8785C, MIL-HDBK-1797) at
  hover height h = 100 ft: ``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / k^0.4``,
  ``L_w = h``, ``L_u = L_v = h / k^1.2`` (ft), ``k = 0.177 + 0.000823 h``; gust gradients
  (rates) from the MIL-F-8785C spectra with the rotor diameter as span ``b``:
  ``Phi_p = sigma_w^2/L_w 0.8 (pi L_w/4b)^(1/3) / (1 + (4b Omega/pi)^2)``,
  ``Phi_q = Omega^2 / (1 + (4b Omega/pi)^2) Phi_w``, ``Phi_r = Omega^2 / (1 + (3b Omega/pi)^2) Phi_v``
  (their variances integrated numerically); wind at 20 ft ``W20`` = 15 / 30 / 45 kt for
  light / moderate (= the paper's "medium") / severe.  Each gust is a first-order process with
  the Dryden break frequency, ``V/L`` for u, v, w and ``pi V/(4b)``, ``pi V/(4b)``, ``pi V/(3b)``
  for p, q, r, with ``V`` = the medium mean wind;
* control equivalence: the control deflection that produces, in the axis' own moment (force)
  equation, what the gust produces through the plant's derivatives of the air-relative motion,
  ``M_jc = -A[r_j, c] / B[r_j, j]`` with ``r_j`` = w, p, q, r for collective, lateral,
  longitudinal, pedal (% of the travels of :data:`kinetosis_ros.flight.plant.CONTROL_RANGES_DEG`);
  gust rates act through the rotor damping derivatives (L_p, M_q, ...), which is how a hovering
  rotor feels a gust gradient across its disc;
* levels: like the CETI gains of Lusardi et al. (which scale with the turbulence intensity), only
  the rms values change with the level; the break frequencies stay those of the medium level.

What it is: a Dryden field convected at the mean wind, seen through the hover model's
quasi-static derivatives; it leaves out the dynamic rotor response that made Lusardi et al.
derive CETI from flight data.  The study therefore reports its results for all three levels and
for scaled intensities.
"""
from dataclasses import dataclass

import numpy as np
import scipy.integrate
import scipy.signal

from kinetosis_ros.contract import CONTROL_NAMES
from kinetosis_ros.errors import InputError
from kinetosis_ros.flight.plant import FT_TO_M, STATE_NAMES

KT_TO_MPS = 0.514444
HOVER_HEIGHT_FT = 100.0
"""Height of the hover for the Dryden low-altitude scales, ft (a choice; model valid < 1000 ft)."""
ROTOR_DIAMETER_M = 12.8
"""Span b of the gust-gradient spectra: the Lynx rotor diameter (2 x 6.4 m, Padfield App. 4B)."""
W20_KT = {"light": 15.0, "medium": 30.0, "heavy": 45.0}
"""Wind speed at 20 ft per turbulence level, kt (MIL-F-8785C light / moderate / severe)."""
GUST_NAMES = ("u", "v", "w", "p", "q", "r")
"""Gust components: translational (m/s) and gradient "rates" (rad/s), body axes."""
EQUATION_OF_AXIS = {"collective": "w", "lateral": "p", "longitudinal": "q", "pedal": "r"}
"""The state derivative in which each control's equivalence is taken."""

CITATION = (
    "CETI structure: Lusardi J.A., Tischler M.B., Blanken C.L., Labows S.J. (2004) Empirically "
    "derived helicopter response model and control system requirements for flight in turbulence, "
    "JAHS 49(3). Stand-in numbers: Dryden low-altitude gusts and gust gradients (MIL-F-8785C / "
    "MIL-HDBK-1797, h = 100 ft, W20 = 15/30/45 kt, b = rotor diameter) mapped through the Lynx "
    "hover derivatives (Skogestad & Postlethwaite 2005)."
)


def dryden_low_altitude(w20_kt, height_ft=HOVER_HEIGHT_FT, span_m=ROTOR_DIAMETER_M):
    """Dryden low-altitude gust rms and scale lengths (MIL-F-8785C), SI.

    Returns dict with ``sigma`` (6,) for u v w (m/s) and p q r (rad/s), ``L_{u,v,w}_m``, and the
    inputs.  The gradient variances integrate the one-sided spatial spectra (module docstring).
    """
    if not (0 < height_ft < 1000):
        raise InputError(f"the low-altitude Dryden model needs 0 < h < 1000 ft, got {height_ft}")
    if not (w20_kt > 0 and span_m > 0):
        raise InputError(f"wind speed and span must be positive, got {w20_kt} kt, {span_m} m")
    k = 0.177 + 0.000823 * height_ft
    sigma_w = 0.1 * w20_kt * KT_TO_MPS
    sigma_uv = sigma_w / k**0.4
    L_uv = height_ft / k**1.2 * FT_TO_M
    L_w = height_ft * FT_TO_M
    b = span_m

    def phi_vw(omega, sigma, L):
        return sigma**2 * L / np.pi * (1 + 3 * (L * omega) ** 2) / (1 + (L * omega) ** 2) ** 2

    def variance(f):
        return scipy.integrate.quad(f, 0.0, np.inf, limit=400)[0]

    var_p = sigma_w**2 / L_w * 0.8 * (np.pi * L_w / (4 * b)) ** (1 / 3) * np.pi**2 / (8 * b)
    var_q = variance(lambda o: o**2 / (1 + (4 * b * o / np.pi) ** 2) * phi_vw(o, sigma_w, L_w))
    var_r = variance(lambda o: o**2 / (1 + (3 * b * o / np.pi) ** 2) * phi_vw(o, sigma_uv, L_uv))
    sigma = np.array([sigma_uv, sigma_uv, sigma_w, np.sqrt(var_p), np.sqrt(var_q), np.sqrt(var_r)])
    return {"sigma": sigma, "L_u_m": L_uv, "L_v_m": L_uv, "L_w_m": L_w, "span_m": b,
            "w20_kt": w20_kt, "height_ft": height_ft}


def dryden_break_frequencies(w20_kt, height_ft=HOVER_HEIGHT_FT, span_m=ROTOR_DIAMETER_M):
    """First-order break frequencies (rad/s) of the six gusts at mean wind ``V = W20``."""
    gust = dryden_low_altitude(w20_kt, height_ft, span_m)
    V = w20_kt * KT_TO_MPS
    b = span_m
    return np.array([V / gust["L_u_m"], V / gust["L_v_m"], V / gust["L_w_m"],
                     np.pi * V / (4 * b), np.pi * V / (4 * b), np.pi * V / (3 * b)])


@dataclass(frozen=True, eq=False)
class CETIModel:
    """CETI stand-in: six first-order gust processes mapped onto the four controls (%).

    Attributes
    ----------
    gust_rms : ndarray (6,)
        Stationary rms of u v w (m/s) and p q r (rad/s) gusts.
    gust_break_rad_s : ndarray (6,)
        Break frequencies a_c, rad/s.
    mapping : ndarray (4, 6)
        Control-equivalent % per gust unit, rows collective lateral longitudinal pedal.
    """

    gust_rms: np.ndarray
    gust_break_rad_s: np.ndarray
    mapping: np.ndarray
    level: str = "medium"
    scale: float = 1.0

    @property
    def n_states(self):
        return self.gust_rms.size

    @property
    def gain(self):
        """K_c = sigma_c sqrt(2 a_c): gust filter gains for unit-intensity white noise."""
        return self.gust_rms * np.sqrt(2.0 * self.gust_break_rad_s)

    @property
    def rms_pct(self):
        """Stationary rms of each control-equivalent input, % of travel."""
        return np.sqrt((self.mapping**2) @ (self.gust_rms**2))

    def state_space(self):
        """(A_g, G_g, C_g): ``g' = A_g g + G_g n``, ``d = C_g g`` (d in %)."""
        return -np.diag(self.gust_break_rad_s), np.diag(self.gain), self.mapping.copy()

    def covariance_pct2(self):
        """Stationary covariance of the four CETI inputs, %^2."""
        return self.mapping @ np.diag(self.gust_rms**2) @ self.mapping.T

    def sample(self, n_samples, dt_s, seed=None, batch_shape=()):
        """Exactly sampled CETI inputs (..., n_samples, 4) in %, stationary from the first sample.

        Each gust is an Ornstein-Uhlenbeck process, exactly discretised as
        ``g_k+1 = e^(-a dt) g_k + sigma sqrt(1 - e^(-2 a dt)) xi_k``.
        """
        if n_samples < 1 or not (dt_s > 0):
            raise InputError("need at least one sample and a positive dt")
        rng = np.random.default_rng(seed)
        phi = np.exp(-self.gust_break_rad_s * dt_s)
        innovation = self.gust_rms * np.sqrt(1.0 - phi**2)
        xi = rng.standard_normal(tuple(batch_shape) + (n_samples, self.n_states))
        g = np.empty_like(xi)
        g[..., 0, :] = self.gust_rms * xi[..., 0, :]
        for c in range(self.n_states):  # one first-order recursion per gust, run in C by lfilter
            zi = phi[c] * g[..., 0, c][..., None]
            g[..., 1:, c] = scipy.signal.lfilter([1.0], [1.0, -phi[c]], innovation[c] * xi[..., 1:, c],
                                                 axis=-1, zi=zi)[0]
        return g @ self.mapping.T

    def table(self):
        """The one cited table: per gust and per control axis."""
        return {
            "citation": CITATION,
            "level": self.level,
            "scale": self.scale,
            "gusts": [{"gust": n, "rms": float(s), "unit": "m/s" if n in "uvw" else "rad/s",
                       "break_rad_s": float(a)}
                      for n, s, a in zip(GUST_NAMES, self.gust_rms, self.gust_break_rad_s)],
            "controls": [{"axis": n, "rms_pct": float(r),
                          "pct_per_gust": {g: float(m) for g, m in zip(GUST_NAMES, row)}}
                         for n, r, row in zip(CONTROL_NAMES, self.rms_pct, self.mapping)],
        }


def control_equivalence(plant):
    """Mapping (4, 6): % of each control per unit gust, ``-A[r_j, c] / B[r_j, j]``."""
    M = np.zeros((len(CONTROL_NAMES), len(GUST_NAMES)))
    for j, control_name in enumerate(CONTROL_NAMES):
        row = STATE_NAMES.index(EQUATION_OF_AXIS[control_name])
        b = plant.B[row, j]
        if b == 0:
            raise InputError(f"control {control_name} has no effect on "
                             f"{EQUATION_OF_AXIS[control_name]}_dot")
        for c, gust in enumerate(GUST_NAMES):
            M[j, c] = -plant.A[row, STATE_NAMES.index(gust)] / b
    return M


def ceti_table(plant, level="medium", scale=1.0, height_ft=HOVER_HEIGHT_FT,
               span_m=ROTOR_DIAMETER_M):
    """The CETI stand-in for ``plant`` at a turbulence ``level`` (light / medium / heavy).

    Parameters
    ----------
    plant : HoverPlant
    level : str
        "light", "medium" or "heavy" (MIL-F-8785C light / moderate / severe).
    scale : float
        Extra factor on the gust intensities (sensitivity studies); 1 = the level as defined.

    Returns
    -------
    CETIModel
    """
    if level not in W20_KT:
        raise InputError(f"turbulence level must be one of {sorted(W20_KT)}, got {level!r}")
    if not (np.isfinite(scale) and scale >= 0):
        raise InputError(f"turbulence scale must be a non-negative number, got {scale}")
    gust = dryden_low_altitude(W20_KT[level], height_ft, span_m)
    breaks = dryden_break_frequencies(W20_KT["medium"], height_ft, span_m)
    return CETIModel(gust_rms=scale * gust["sigma"], gust_break_rad_s=breaks,
                     mapping=control_equivalence(plant), level=level, scale=float(scale))
