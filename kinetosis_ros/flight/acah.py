"""ACAH loop design: PI / PID per decoupled channel, gains solved for a target DRB at PM 60 deg.

Paper (controller sections, Fig. 5, 8, 11) and SPEC §5: after Falb-Wolovich decoupling every
channel is SISO, ``G_i(s) = 1 / den_i(s)``; one controller per channel,

    PI :  K(s) = kp + ki / s
    PID:  K(s) = (kp + ki / s + kd s) / (tf s + 1)      (first-order roll-off, tf = TF_PID_S)

is tuned so that the open loop ``L = K G`` has phase margin 60 deg and the sensitivity
``S = 1 / (1 + L)`` first reaches -3 dB at the target disturbance rejection bandwidth (DRB).
Nothing is tuned by hand:

* PI: for a trial crossover ``w_c`` the phase condition fixes the zero ``ki/kp`` in closed form
  and ``|L(j w_c)| = 1`` fixes ``kp``; a bracketing root finder (Brent) then moves ``w_c`` until
  the DRB equals the target.  PM = 60 deg holds by construction.
* PID (``K = kd (s + z1)(s + z2) / (s (tf s + 1))``): the same, for every placement of the lead
  zero ``z2 = r w_c``; the ratio ``r`` is chosen by a bounded scalar minimisation of the peak of
  |S| (DRP), the paper's "keeping the peak at a low level".

Requirements per loop (:func:`evaluate_loop`): DRB, DRP = max |S| in dB, PM, GM and crossover
(python-control ``stability_margins``), the delay margin, closed-loop stability, and the ADS-33
hover limits (:data:`ADS33_LIMITS`) pass/fail.

The design model has a quasi-static rotor and no actuator or delay (the paper's, SPEC §5), so
its gain margins are infinite.  :class:`UnmodelledDynamics` adds a second-order actuator and a
pure time delay to the same gains for a robustness check (:func:`evaluate_with`): margins from
the exact frequency response, stability from a Pade model of the delay.
"""
import functools
import math
from dataclasses import asdict, dataclass

import numpy as np
import scipy.optimize

from kinetosis_ros.errors import InputError

S_DB_AT_DRB = -3.0
"""The DRB is the first frequency where |S| reaches -3 dB (paper; ADS-33E-PRF)."""
PM_TARGET_DEG = 60.0
"""Open-loop phase margin of every design (paper)."""
TF_PID_S = 0.02
"""Roll-off time constant of the PID, s: its pole (50 rad/s) is an order of magnitude above the
fastest crossover of the aggressive design (~6 rad/s) and makes the controller proper."""

ADS33_LIMITS = {
    "drb_roll_min_rad_s": 0.9,
    "drb_pitch_min_rad_s": 0.5,
    "drp_max_db": 5.0,
    "pm_min_deg": 45.0,
    "gm_min_db": 6.0,
}
"""ADS-33 hover limits used for pass/fail (SPEC §5; paper Table 1, Ref. 2)."""

_OMEGA_GRID = np.logspace(-3, 3, 3001)
"""Frequency grid for |S| scans, rad/s (0.2 % spacing; crossings refined by Brent)."""


@dataclass(frozen=True)
class Gains:
    """Controller gains of one channel.

    kp in (channel input)/(output unit), ki per s, kd times s; ``tf_s`` is the roll-off time
    constant (0 for a PI).  The channel input is the decoupled input v (output unit / s^d).
    """

    kp: float
    ki: float
    kd: float = 0.0
    tf_s: float = 0.0

    @property
    def kind(self):
        return "PID" if self.kd != 0.0 else "PI"

    def numerator_denominator(self):
        """K(s) = num/den, coefficients highest power first."""
        num = np.array([self.kd, self.kp, self.ki], float)
        den = np.array([self.tf_s, 1.0, 0.0], float) if self.tf_s > 0 else np.array([1.0, 0.0])
        return np.trim_zeros(num, "f"), den

    def to_dict(self):
        return {k: float(v) for k, v in asdict(self).items()}


def controller_response(gains, omega_rad_s):
    """K(j w) for an array of frequencies."""
    s = 1j * np.asarray(omega_rad_s, float)
    return (gains.kp + gains.ki / s + gains.kd * s) / (gains.tf_s * s + 1.0)


def plant_response(poles, omega_rad_s):
    """G(j w) = 1 / prod(j w - p) for a channel with the given poles."""
    s = 1j * np.asarray(omega_rad_s, float)[..., None]
    return 1.0 / np.prod(s - np.asarray(poles, complex), axis=-1)


def _plant_phase(poles, omega):
    """Continuous phase of 1/prod(s - p) at s = j w (rad): a sum of factor angles, no wrapping."""
    return -np.sum(np.angle(1j * omega - np.asarray(poles, complex)))


def loop_tf(gains, poles):
    """Open loop L = K G as a python-control TransferFunction."""
    import control

    num, den = gains.numerator_denominator()
    return control.tf(num, np.polymul(den, np.real(np.poly(poles))))


def sensitivity_db(gains, poles, omega_rad_s, extra=None):
    """|S(j w)| in dB; ``extra`` (:class:`UnmodelledDynamics`) multiplies the loop."""
    L = controller_response(gains, omega_rad_s) * plant_response(poles, omega_rad_s)
    if extra is not None:
        L = L * extra.response(omega_rad_s)
    return 20.0 * np.log10(np.abs(1.0 / (1.0 + L)))


def drb_rad_s(gains, poles, level_db=S_DB_AT_DRB, extra=None):
    """First frequency where |S| reaches ``level_db`` (rad/s); NaN if it never does."""
    s_db = sensitivity_db(gains, poles, _OMEGA_GRID, extra)
    above = np.nonzero(s_db >= level_db)[0]
    if above.size == 0:
        return math.nan
    k = above[0]
    if k == 0:
        return float(_OMEGA_GRID[0])
    lo, hi = math.log(_OMEGA_GRID[k - 1]), math.log(_OMEGA_GRID[k])
    f = lambda x: sensitivity_db(gains, poles, math.exp(x), extra) - level_db  # noqa: E731
    return math.exp(scipy.optimize.brentq(f, lo, hi, xtol=1e-12))


def drp_db(gains, poles, extra=None):
    """Peak of |S| in dB (disturbance rejection peak), refined around the grid maximum."""
    s_db = sensitivity_db(gains, poles, _OMEGA_GRID, extra)
    k = int(np.argmax(s_db))
    lo = math.log(_OMEGA_GRID[max(k - 1, 0)])
    hi = math.log(_OMEGA_GRID[min(k + 1, _OMEGA_GRID.size - 1)])
    res = scipy.optimize.minimize_scalar(lambda x: -sensitivity_db(gains, poles, math.exp(x), extra),
                                         bounds=(lo, hi), method="bounded",
                                         options={"xatol": 1e-10})
    return float(max(-res.fun, s_db[k]))


# --------------------------------------------------------------------------------------------
# Solving for the gains
# --------------------------------------------------------------------------------------------

def _extra_phase_magnitude(extra, omega_c):
    """Continuous phase (rad) and magnitude of the unmodelled dynamics at ``omega_c``; (0, 1)
    without them."""
    if extra is None:
        return 0.0, 1.0
    return extra.phase(omega_c), float(np.abs(extra.response(omega_c)))


def required_controller_phase(poles, omega_c, pm_deg, extra=None):
    """Angle of K(j w_c), rad, that gives the loop (with ``extra``) the phase margin ``pm_deg``
    at the crossover ``w_c``: ``PM - 180 deg - arg G(j w_c) - arg extra(j w_c)``."""
    extra_phase, _ = _extra_phase_magnitude(extra, omega_c)
    return math.radians(pm_deg) - math.pi - _plant_phase(poles, omega_c) - extra_phase


def pi_at_crossover(poles, omega_c, pm_deg, extra=None):
    """PI with gain crossover ``omega_c`` and phase margin ``pm_deg``; None if infeasible.

    ``extra`` (:class:`UnmodelledDynamics`) is part of the loop whose crossover and phase margin
    are placed (loop shaping with the actuator and delay in the loop); None = the design model.
    """
    _, extra_mag = _extra_phase_magnitude(extra, omega_c)
    phase_k = required_controller_phase(poles, omega_c, pm_deg, extra)
    # K = kp (1 + z/s): angle = -atan(z/omega), in (-90, 0) deg.
    if not (-math.pi / 2 < phase_k < 0):
        return None
    z = omega_c * math.tan(-phase_k)
    mag = abs(1.0 + z / (1j * omega_c)) * abs(plant_response(poles, omega_c)[()]) * extra_mag
    kp = 1.0 / mag
    return Gains(kp=float(kp), ki=float(kp * z))


def pid_at_crossover(poles, omega_c, pm_deg, lead_ratio, tf_s=TF_PID_S, extra=None):
    """PID ``kd (s+z1)(s+z2)/(s (tf s+1))`` with z2 = lead_ratio * omega_c, gain crossover
    ``omega_c`` and phase margin ``pm_deg`` (with ``extra`` in the loop, as
    :func:`pi_at_crossover`); None if infeasible."""
    _, extra_mag = _extra_phase_magnitude(extra, omega_c)
    z2 = lead_ratio * omega_c
    phase_k = required_controller_phase(poles, omega_c, pm_deg, extra)
    # angle of K = atan(w/z1) + atan(w/z2) - 90 deg - atan(tf w)
    phase_z1 = phase_k + math.pi / 2 + math.atan(tf_s * omega_c) - math.atan(omega_c / z2)
    if not (0 < phase_z1 < math.pi / 2):
        return None
    z1 = omega_c / math.tan(phase_z1)
    s = 1j * omega_c
    k_shape = (s + z1) * (s + z2) / (s * (tf_s * s + 1.0))
    kd = 1.0 / abs(k_shape * plant_response(poles, omega_c)[()] * extra_mag)
    return Gains(kp=float(kd * (z1 + z2)), ki=float(kd * z1 * z2), kd=float(kd), tf_s=float(tf_s))


def _solve_crossover_for_drb(make_gains, poles, target_drb):
    """Find the crossover whose design has DRB = target (Brent on log w_c); returns Gains."""
    grid = target_drb * np.logspace(-0.7, 1.3, 81)
    values = []
    for wc in grid:
        g = make_gains(wc)
        if g is None or not closed_loop_stable(g, poles):
            values.append(math.nan)
            continue
        values.append(drb_rad_s(g, poles) - target_drb)
    values = np.array(values)
    for k in range(len(grid) - 1):
        a, b = values[k], values[k + 1]
        if np.isfinite(a) and np.isfinite(b) and a * b <= 0:
            f = lambda x: drb_rad_s(make_gains(math.exp(x)), poles) - target_drb  # noqa: E731
            x = scipy.optimize.brentq(f, math.log(grid[k]), math.log(grid[k + 1]), xtol=1e-12)
            return make_gains(math.exp(x))
    raise InputError(
        f"no design reaches DRB {target_drb:g} rad/s at the requested phase margin "
        f"(feasible DRBs {np.nanmin(values) + target_drb:.3g}..{np.nanmax(values) + target_drb:.3g} rad/s)"
        if np.isfinite(values).any() else
        f"no design reaches DRB {target_drb:g} rad/s at the requested phase margin"
    )


def design_pi(poles, target_drb_rad_s, pm_deg=PM_TARGET_DEG):
    """PI gains giving DRB = target and PM = pm_deg on the channel ``1/prod(s - poles)``."""
    _check_target(target_drb_rad_s)
    return _design_pi_cached(tuple(poles), float(target_drb_rad_s), float(pm_deg))


@functools.lru_cache(maxsize=512)
def _design_pi_cached(poles, target_drb_rad_s, pm_deg):
    return _solve_crossover_for_drb(lambda wc: pi_at_crossover(poles, wc, pm_deg), poles,
                                    target_drb_rad_s)


def design_pid(poles, target_drb_rad_s, pm_deg=PM_TARGET_DEG, tf_s=TF_PID_S):
    """PID gains giving DRB = target, PM = pm_deg and the lowest DRP over the lead-zero placement."""
    _check_target(target_drb_rad_s)
    return _design_pid_cached(tuple(poles), float(target_drb_rad_s), float(pm_deg), float(tf_s))


@functools.lru_cache(maxsize=512)
def _design_pid_cached(poles, target_drb_rad_s, pm_deg, tf_s):
    def design(log_ratio):
        ratio = math.exp(log_ratio)
        return _solve_crossover_for_drb(
            lambda wc: pid_at_crossover(poles, wc, pm_deg, ratio, tf_s), poles, target_drb_rad_s)

    def peak(log_ratio):
        try:
            return drp_db(design(log_ratio), poles)
        except InputError:
            return 1e3

    res = scipy.optimize.minimize_scalar(peak, bounds=(math.log(0.3), math.log(30.0)),
                                         method="bounded", options={"xatol": 1e-3})
    return design(res.x)


def _check_target(target):
    if not (np.isfinite(target) and target > 0):
        raise InputError(f"target DRB must be a positive finite rad/s value, got {target}")


def closed_loop_stable(gains, poles):
    """True when every root of den_K den_G + num_K is in the open left half plane."""
    num, den = gains.numerator_denominator()
    char = np.polyadd(np.polymul(den, np.real(np.poly(poles))), num)
    return bool(np.all(np.roots(char).real < 0))


# --------------------------------------------------------------------------------------------
# Requirements evaluation
# --------------------------------------------------------------------------------------------

def evaluate_loop(gains, poles, axis=None):
    """Loop metrics and the ADS-33 checks for one channel.

    Returns a dict with drb_rad_s, drp_db, pm_deg, gm_db (None = infinite), crossover_rad_s,
    phase_crossover_rad_s, delay_margin_s, stable, the gains, and ``ads33`` pass flags for the
    limits that apply to ``axis`` ("roll"/"pitch" also get their DRB limit).
    """
    import control

    out = _margins(control.stability_margins(loop_tf(gains, poles)))
    out.update(drb_rad_s=drb_rad_s(gains, poles), drp_db=drp_db(gains, poles),
               stable=closed_loop_stable(gains, poles), controller=gains.kind, **gains.to_dict())
    out["ads33"] = _ads33_checks(out, axis)
    return out


def _margins(stability_margins):
    """python-control ``stability_margins`` -> our keys; the delay margin is the pure time
    delay the loop tolerates before instability, PM (rad) / crossover (s)."""
    gm, pm, _sm, wpc, wgc, _wms = stability_margins
    gm_db = None if (gm is None or not np.isfinite(gm)) else 20.0 * math.log10(gm)
    crossover = float(wgc) if np.isfinite(wgc) and wgc > 0 else None
    return {
        "pm_deg": float(pm),
        "gm_db": gm_db,
        "crossover_rad_s": crossover,
        "phase_crossover_rad_s": None if not np.isfinite(wpc) else float(wpc),
        "delay_margin_s": math.radians(float(pm)) / crossover if crossover else None,
    }


def _ads33_checks(out, axis):
    gm_db = out["gm_db"]
    checks = {
        "drp": out["drp_db"] <= ADS33_LIMITS["drp_max_db"],
        "pm": out["pm_deg"] >= ADS33_LIMITS["pm_min_deg"],
        "gm": gm_db is None or gm_db >= ADS33_LIMITS["gm_min_db"],
        "stable": out["stable"],
    }
    if axis in ("roll", "pitch"):
        checks["drb"] = out["drb_rad_s"] >= ADS33_LIMITS[f"drb_{axis}_min_rad_s"] * (1 - 1e-9)
    checks["all"] = all(checks.values())
    return checks


# --------------------------------------------------------------------------------------------
# Robustness: the same gains with an actuator and a time delay the design model leaves out
# --------------------------------------------------------------------------------------------
PADE_ORDER = 6
"""Order of the Pade model of the delay used for the closed-loop stability check."""


@dataclass(frozen=True)
class UnmodelledDynamics:
    """Actuator ``w_a^2 / (s^2 + 2 zeta_a w_a s + w_a^2)`` and delay ``e^(-s delay)`` in series
    with every channel's input, for :func:`evaluate_with`.

    Nothing here has a default from the paper (its model has neither): give the values of the
    vehicle.  Rotorcraft flight-control texts put servo-actuator bandwidths at tens of rad/s
    and the equivalent delay of rotor, sensors, filters and computation at ~0.05-0.15 s
    (e.g. Tischler et al. 2017, *Practical Methods for Aircraft and Rotorcraft Flight Control
    Design*, ch. on time delay); ``actuator_bandwidth_rad_s = inf`` means no actuator.
    """

    actuator_bandwidth_rad_s: float = math.inf
    actuator_damping: float = 0.7
    delay_s: float = 0.0

    def __post_init__(self):
        if not (self.actuator_bandwidth_rad_s > 0):
            raise InputError(f"actuator bandwidth must be > 0 rad/s, got "
                             f"{self.actuator_bandwidth_rad_s}")
        if not (0 < self.actuator_damping < 10):
            raise InputError(f"actuator damping must be in (0, 10), got {self.actuator_damping}")
        if not (0 <= self.delay_s < 10) or not math.isfinite(self.delay_s):
            raise InputError(f"delay must be in [0, 10) s, got {self.delay_s}")

    @property
    def has_actuator(self):
        return math.isfinite(self.actuator_bandwidth_rad_s)

    def response(self, omega_rad_s):
        """Frequency response at ``omega_rad_s`` (exact delay)."""
        s = 1j * np.asarray(omega_rad_s, float)
        out = np.exp(-s * self.delay_s)
        if self.has_actuator:
            w, z = self.actuator_bandwidth_rad_s, self.actuator_damping
            out = out * w * w / (s * s + 2.0 * z * w * s + w * w)
        return out

    def phase(self, omega_rad_s):
        """Continuous phase of :meth:`response`, rad: ``-omega delay`` plus the actuator's
        angle in (-pi, 0) (no wrapping, whatever the delay)."""
        omega = np.asarray(omega_rad_s, float)
        out = -omega * self.delay_s
        if self.has_actuator:
            w, z = self.actuator_bandwidth_rad_s, self.actuator_damping
            out = out - np.arctan2(2.0 * z * w * omega, w * w - omega * omega)
        return out

    def transfer_function(self):
        """python-control state-space model: the actuator in series with the Pade [N/N] model
        of the delay as real second-order all-pass sections.  The sections are the unit-delay
        Pade's poles scaled by 1/delay, so their coefficients stay moderate for any delay (one
        polynomial of degree N would span ~delay^-N and lose its poles)."""
        import control

        sys = control.ss([], [], [], [[1.0]])
        if self.has_actuator:
            w, z = self.actuator_bandwidth_rad_s, self.actuator_damping
            sys = control.series(sys, control.ss(control.tf([w * w], [1.0, 2.0 * z * w, w * w])))
        if self.delay_s > 0:
            for num, den in _pade_sections(self.delay_s):
                sys = control.series(sys, control.ss(control.tf(num, den)))
        return sys

    def to_dict(self):
        return {"actuator_bandwidth_rad_s": (self.actuator_bandwidth_rad_s if self.has_actuator
                                             else None),
                "actuator_damping": self.actuator_damping if self.has_actuator else None,
                "delay_s": self.delay_s, "pade_order": PADE_ORDER if self.delay_s > 0 else None}


def _pade_sections(delay_s, order=PADE_ORDER):
    """Pade [order/order] of ``e^(-s delay)`` as (num, den) second-order all-pass sections
    (zeros mirror the poles; unit DC gain each); ``order`` even."""
    import control

    _, den = control.pade(1.0, order)
    poles = np.roots(den)
    upper = sorted((p for p in poles if p.imag > 0), key=lambda p: abs(p))
    if len(upper) * 2 != order:
        raise ValueError(f"Pade order {order}: expected {order // 2} complex pole pairs")
    sections = []
    for p in upper:
        a1, a0 = -2.0 * p.real / delay_s, abs(p) ** 2 / delay_s ** 2
        sections.append(([1.0, -a1, a0], [1.0, a1, a0]))
    return sections


def loop_phase(gains, poles, omega_rad_s, extra=None):
    """Continuous phase of L = K G (times ``extra``) at ``omega_rad_s``, rad: a sum of factor
    angles, so crossings of -180 deg - k 360 deg are found without unwrapping."""
    return _LoopFactors(gains, poles, extra).phase(omega_rad_s)


class _LoopFactors:
    """L = K G extra as factors (controller zeros, poles, roll-off, extra), for fast exact
    magnitude and continuous phase at many frequencies."""

    def __init__(self, gains, poles, extra=None):
        num, _ = gains.numerator_denominator()
        self.gains, self.extra = gains, extra
        self.zeros = np.roots(num) if len(num) > 1 else np.zeros(0)
        self.lead = float(num[0])
        self.poles = np.asarray(poles, complex)

    def phase(self, omega_rad_s):
        omega = np.asarray(omega_rad_s, float)
        jw = 1j * omega[..., None]
        phase = (np.sum(np.angle(jw - self.zeros), axis=-1) + math.atan2(0.0, self.lead)
                 - math.pi / 2 - np.arctan(self.gains.tf_s * omega)       # integrator, roll-off
                 - np.sum(np.angle(jw - self.poles), axis=-1))
        if self.extra is not None:
            phase = phase + self.extra.phase(omega)
        return phase

    def log_magnitude(self, omega_rad_s):
        omega = np.asarray(omega_rad_s, float)
        jw = 1j * omega[..., None]
        out = (np.sum(np.log(np.abs(jw - self.zeros)), axis=-1) + math.log(abs(self.lead))
               - np.log(omega) - 0.5 * np.log1p((self.gains.tf_s * omega) ** 2)
               - np.sum(np.log(np.abs(jw - self.poles)), axis=-1))
        if self.extra is not None and self.extra.has_actuator:
            out = out + np.log(np.abs(self.extra.response(omega)))
        return out


def loop_margins(gains, poles, extra=None, omega_rad_s=_OMEGA_GRID):
    """Phase and gain margins of L = K G (times ``extra``, exact delay) from its frequency
    response: every gain crossover (|L| = 1) and phase crossover (phase = -180 deg mod 360)
    on the grid, refined by Brent on the exact response; like python-control's
    ``stability_margins``, PM is the smallest in magnitude over the gain crossovers and GM the
    one closest to 0 dB.  Returns the keys of :func:`_margins` (GM None = no phase crossover)."""
    factors = _LoopFactors(gains, poles, extra)
    log_mag = factors.log_magnitude

    def phase_turns(w):                     # (phase + 180 deg) in turns: crossings at integers
        return (factors.phase(w) + math.pi) / (2.0 * math.pi)

    w = np.asarray(omega_rad_s, float)
    lm, turns = log_mag(w), phase_turns(w)
    gain_x = _refined_crossings(w, lm, log_mag)
    pms = [math.degrees(2.0 * math.pi * (t - math.floor(t + 0.5)))
           for t in (phase_turns(x) for x in gain_x)]
    # A delay makes the phase cross -180 deg (mod 360) at every turn up the grid; only the
    # crossings whose grid |L| is within 1 dB of the closest to 0 dB can hold the margin, so
    # only those are refined.
    k_turn = np.floor(turns)
    cross = np.nonzero(k_turn[1:] != k_turn[:-1])[0]
    gms, phase_x = [], []
    if cross.size:
        approx_db = np.abs(20.0 / math.log(10.0) * 0.5 * (lm[cross] + lm[cross + 1]))
        for k in cross[approx_db <= approx_db.min() + 1.0]:
            level = max(k_turn[k], k_turn[k + 1])
            x = _refined_crossings(w[k:k + 2], turns[k:k + 2] - level,
                                   lambda v, level=level: phase_turns(v) - level)[0]
            phase_x.append(x)
            gms.append(-20.0 * float(log_mag(x)) / math.log(10.0))
    pm = min(pms, key=abs) if pms else math.inf
    crossover = gain_x[pms.index(pm)] if pms else None
    gm = min(gms, key=abs) if gms else None
    return {
        "pm_deg": float(pm),
        "gm_db": gm,
        "crossover_rad_s": crossover,
        "phase_crossover_rad_s": phase_x[gms.index(gm)] if gms else None,
        "delay_margin_s": math.radians(pm) / crossover if crossover else None,
    }


def _refined_crossings(w, values, fun):
    """Frequencies where the sampled ``values`` change sign, each refined by Brent on
    ``fun`` (log frequency)."""
    out = []
    signs = np.signbit(values)
    for k in np.nonzero(signs[1:] != signs[:-1])[0]:
        lo, hi = math.log(w[k]), math.log(w[k + 1])
        out.append(math.exp(scipy.optimize.brentq(lambda x: float(fun(math.exp(x))), lo, hi,
                                                  xtol=1e-12)))
    return out


def channel_closed_loop_stable(gains, poles, extra):
    """Stability of one channel with ``extra`` in the loop, from the Pade model's closed-loop
    poles (characteristic polynomial of the rational loop)."""
    import control

    closed = control.feedback(loop_tf(gains, poles) * extra.transfer_function(), 1)
    return bool(np.all(np.real(closed.poles()) < 0))


def evaluate_with(gains, poles, extra, axis=None):
    """:func:`evaluate_loop` of the same gains with ``extra`` (:class:`UnmodelledDynamics`) in
    the loop: margins from the exact frequency response (:func:`loop_margins`; python-control's
    FRD margins are the independent check of the tests), DRB/DRP from ``S = 1 / (1 + L)``,
    stability from the Pade model's closed-loop poles."""
    out = loop_margins(gains, poles, extra)
    out.update(drb_rad_s=drb_rad_s(gains, poles, extra=extra),
               drp_db=drp_db(gains, poles, extra=extra),
               stable=channel_closed_loop_stable(gains, poles, extra))
    out["ads33"] = _ads33_checks(out, axis)
    return out
