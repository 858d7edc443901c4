"""Kinetosis-optimal ACAH synthesis: the attitude gains with the least FMSS whose loop stays robust
with the actuator and the delay the vehicle actually has (issue 11).

Problem
-------
minimise   paired mean final FMSS of the 20-minute study (same CETI seeds as ``kinetosis study``)
subject to, all with the actuator and the delay in the loop (:class:`acah.UnmodelledDynamics`):

* the whole MIMO loop (plant, Falb-Wolovich decoupling, controllers, actuator, Pade delay on every
  input) stable: every pole of :func:`study.closed_loop` in the open left half plane;
* per loop PM >= ``pm_min_deg`` and GM >= ``gm_min_db`` from the exact-delay frequency response
  (:func:`acah.loop_margins`);
* the ADS-33 hover limits ``kinetosis design`` checks: DRB roll >= 0.9, pitch >= 0.5 rad/s and
  DRP <= 5 dB per loop (:data:`acah.ADS33_LIMITS`, from ``S = 1/(1 + L)`` with the same dynamics);
* control activity: the rms of every control deflection at most ``rms_factor`` times that of the
  ``new`` preset under the same turbulence and unmodelled dynamics.

Decision variables (why this parameterisation)
----------------------------------------------
Per free axis (roll and pitch by default): the gain crossover ``w_c`` (log scale) and the phase
margin at it, *with the actuator and delay in the loop*, and for a PID where the lead zero's
part of the phase lead lies in its feasible range (``lead_share``); the gains follow in closed form (:func:`acah.pi_at_crossover`,
:func:`acah.pid_at_crossover`, the loop-shaping conditions ``|L(j w_c)| = 1`` and
``arg L(j w_c) = PM - 180 deg``).  Raw kp/ki/kd span three decades and are strongly correlated
(a good PID sits on a thin ridge of kd/kp/ki); crossover and PM are what the FMSS and the
robustness respond to, nearly independently: the FMSS falls with bandwidth, the margins fall with
crossover and rise with PM.  The PM bound is then (up to secondary crossovers, which the exact
check still catches) a box bound, and every box point is a well-defined controller or none.

Objective: a surrogate for the search, the nonlinear study for the answer
-------------------------------------------------------------------------
The objective is the final score of the study's nonlinear kinetosis model: FMSS of the paper's
model (``model="paper"``) or the MSI (%) of the published IN1 model (``model="in1"``).  The
search minimises :class:`Surrogate`: the expected final score of the kinetosis model
linearised about its gravity-adapted rest state (the paper's model about hover, which keeps the
canal term that the paper's ``x = 0`` linearisation drops; IN1 the same way about upright rest,
its gravity estimate -- the integral of the rates -- closed through the loop), driven by the
closed loop under CETI.  The stationary covariance of loop and kinetosis states is one block-
triangular Lyapunov system (the closed-loop spectra integrated exactly).

Two effects the plain linear covariance misses, measured on designs of the search: the specific
force of the study carries the rigid-body transport term ``omega_b x V_b``
(:func:`~kinetosis_ros.models.frames.specific_force_body`), and an ACAH loop leaves the body
velocities to slow modes (time constants of minutes) whose variance grows through the whole
exposure: with large gains the drift times the rates dominated the conflict (the surrogate
said 2.6 % MSI where IN1 gave 5.3 %).  The surrogate therefore adds one kinetosis copy per
velocity component driven by ``omega x e_k``, scales it by the (slow) velocity, follows the
velocities' covariance from rest, ``P_V(t) = [P - e^{Ft} P e^{F't}]_V`` over 12 cells of the
exposure, and averages the Hill term over the velocity (its dominant direction by 12-node
Gauss-Hermite, the others in expectation).  Given the velocity the conflict is Gaussian, and
with the Hill exponent 2 its expected Hill value is the one-dimensional integral

    E[h] = 1 - int_0^inf e^-t prod_i (1 + 2 t lambda_i / b^2)^(-1/2) dt     (lambda_i: eig Sigma)

(Gauss-Laguerre, 64 nodes); the lag ``P/(tau_I s + 1)^2`` from rest weighs the cells, and the
weights sum to ``1 - e^(-T/tau_I) (1 + T/tau_I)``.  The same Lyapunov solution gives every
control deflection's rms.  The optimiser is scipy's ``differential_evolution`` (global,
feasibility rules for the constraints, seeded so the answer is reproducible) followed by a local
polish (COBYLA from the best member).  The result is then run through the nonlinear study with the
presets on the same seeds (paired), and the JSON shows both numbers.
"""
import contextlib
import functools
import math
import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg
import scipy.optimize

from kinetosis_ros.errors import InputError
from kinetosis_ros.flight import acah
from kinetosis_ros.contract import AXES, CONTROL_NAMES, PRESET_NAMES
from kinetosis_ros.flight.decoupling import falb_wolovich
from kinetosis_ros.flight.design import CONTROLLER_KIND, ACAHDesign, design_preset
from kinetosis_ros.flight.plant import westland_lynx_hover
from kinetosis_ros.flight.study import (DEFAULT_DT_S, DEFAULT_DURATION_S, N_PLANT,
                                        check_study_options, closed_loop, simulate_fmss)
from kinetosis_ros.flight.turbulence import ceti_table

SYNTHESISED = "synthesised"
"""Name of the synthesised design (also the key of its loop-noise stream in the study)."""
RMS_REFERENCE = "new"
"""Preset whose control activity, times ``rms_factor``, bounds the synthesised design's."""
DEFAULT_RMS_FACTOR = 2.0
CROSSOVER_BOUNDS_RAD_S = (0.2, 15.0)
"""Search range of the gain crossover, rad/s: below every ADS-33 DRB limit to above the
aggressive design's (~7 rad/s) and the 0.1 s delay's phase limit (~8 rad/s)."""
LEAD_SHARE_BOUNDS = (0.0, 1.0)
"""PID: where the lead zero's phase lies in its feasible range (:meth:`Parameterisation._axis_gains`)."""
PM_MAX_DEG = 89.0
"""Upper end of the phase-margin search range."""
MODELS = ("paper", "in1")
DE_POPSIZE = 10
DE_MAXITER = 20
DE_SEED = 11
"""Differential evolution: population per dimension, generations, seed (reproducible)."""
_LAGUERRE = np.polynomial.laguerre.laggauss(64)
EXPOSURE_CELLS = 12
"""Cells of the exposure over which the surrogate follows the velocities' covariance."""


def _hermite(k):
    """Gauss-Hermite nodes and weights (summing to 1) of the standard normal."""
    x, w = np.polynomial.hermite_e.hermegauss(k)
    return x, w / w.sum()


_HERMITE_1D = _hermite(12)


@dataclass(frozen=True)
class SynthesisProblem:
    """What ``kinetosis synthesize`` solves; defaults as the command's."""

    unmodelled: acah.UnmodelledDynamics = None
    turbulence: str = "medium"
    seeds: int = 4
    duration_s: float = DEFAULT_DURATION_S
    dt_s: float = DEFAULT_DT_S
    pm_min_deg: float = acah.ADS33_LIMITS["pm_min_deg"]
    gm_min_db: float = acah.ADS33_LIMITS["gm_min_db"]
    controller: str = "PID"
    free_axes: tuple = ("roll", "pitch")
    rms_factor: float = DEFAULT_RMS_FACTOR
    model: str = "paper"
    maxiter: int = DE_MAXITER
    popsize: int = DE_POPSIZE

    def __post_init__(self):
        check_study_options(self.turbulence, self.seeds, self.duration_s, self.dt_s)
        if not (0.0 <= self.pm_min_deg < 90.0):
            raise InputError(f"the minimum phase margin must be in [0, 90) deg, got {self.pm_min_deg}")
        if not (math.isfinite(self.gm_min_db) and 0.0 <= self.gm_min_db <= 60.0):
            raise InputError(f"the minimum gain margin must be in [0, 60] dB, got {self.gm_min_db}")
        if self.controller not in ("PI", "PID"):
            raise InputError(f"controller must be PI or PID, got {self.controller!r}")
        bad = [a for a in self.free_axes if a not in AXES]
        if bad or not self.free_axes or len(set(self.free_axes)) != len(self.free_axes):
            raise InputError(f"free axes must be distinct names of {', '.join(AXES)}, got "
                             f"{', '.join(self.free_axes) or 'none'}")
        if not (self.rms_factor > 0):
            raise InputError(f"the control-activity factor must be > 0 (inf: no limit), got "
                             f"{self.rms_factor}")
        if self.model not in MODELS:
            raise InputError(f"model must be one of {', '.join(MODELS)}, got {self.model!r}")
        if self.maxiter < 1 or self.popsize < 2:
            raise InputError("maxiter must be >= 1 and popsize >= 2")

    def kind(self, axis):
        """Controller of a free axis: the requested one for roll/pitch, PI for heave/yaw."""
        return self.controller if axis in ("roll", "pitch") else "PI"

    def to_dict(self):
        return {"unmodelled_dynamics": None if self.unmodelled is None else self.unmodelled.to_dict(),
                "turbulence": self.turbulence, "seeds": list(range(self.seeds)),
                "duration_s": self.duration_s, "dt_s": self.dt_s,
                "pm_min_deg": self.pm_min_deg, "gm_min_db": self.gm_min_db,
                "controller": self.controller, "free_axes": list(self.free_axes),
                "rms_factor": None if math.isinf(self.rms_factor) else self.rms_factor,
                "model": self.model}


# --------------------------------------------------------------------------------------------
# Parameterisation: crossover, phase margin (and lead share) per free axis -> gains
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Parameterisation:
    """Maps the unit box of the optimiser to per-axis loop-shaping parameters and gains."""

    problem: SynthesisProblem
    poles: dict

    @property
    def names(self):
        out = []
        for axis in self.problem.free_axes:
            out += [f"{axis}.crossover_rad_s", f"{axis}.pm_deg"]
            if self.problem.kind(axis) == "PID":
                out.append(f"{axis}.lead_share")
        return tuple(out)

    def bounds(self):
        """Natural-unit bounds per variable (crossover on a log scale)."""
        pm_lo = self.problem.pm_min_deg
        out = []
        for name in self.names:
            if name.endswith("crossover_rad_s"):
                out.append(tuple(math.log10(b) for b in CROSSOVER_BOUNDS_RAD_S))
            elif name.endswith("pm_deg"):
                out.append((pm_lo, max(PM_MAX_DEG, pm_lo + 0.5)))
            else:
                out.append(LEAD_SHARE_BOUNDS)
        return np.array(out)

    def natural(self, unit):
        """Unit box -> per-axis dict of (crossover rad/s, PM deg, lead share or None)."""
        b = self.bounds()
        v = b[:, 0] + np.clip(np.asarray(unit, float), 0.0, 1.0) * (b[:, 1] - b[:, 0])
        out, k = {}, 0
        for axis in self.problem.free_axes:
            wc, pm = 10.0 ** v[k], v[k + 1]
            k += 2
            share = None
            if self.problem.kind(axis) == "PID":
                share = float(v[k])
                k += 1
            out[axis] = (float(wc), float(pm), share)
        return out

    def unit(self, natural):
        """Inverse of :meth:`natural`."""
        b = self.bounds()
        v = []
        for axis in self.problem.free_axes:
            wc, pm, share = natural[axis]
            v += [math.log10(wc), pm]
            if self.problem.kind(axis) == "PID":
                v.append(share)
        return np.clip((np.array(v) - b[:, 0]) / (b[:, 1] - b[:, 0]), 0.0, 1.0)

    def gains(self, unit):
        """(gains of the free axes or None, shortfall): None when a box point has no controller
        of its kind; ``shortfall`` (>= 0, rad) is how far the phase the controller would have
        to supply lies outside what it can, summed over the axes (guides the search back)."""
        out, shortfall = {}, 0.0
        for axis, (wc, pm, share) in self.natural(unit).items():
            g, short = self._axis_gains(axis, wc, pm, share)
            shortfall += short
            out[axis] = g
        if shortfall > 0 or any(g is None for g in out.values()):
            return None, max(shortfall, 1e-3)
        return out, 0.0

    def _axis_gains(self, axis, wc, pm, share):
        """PI: the phase must lie in (-90, 0) deg.  PID ``kd (s+z1)(s+z2)/(s (tf s+1))``: the
        zeros supply ``theta = arg K + 90 deg + atan(tf w_c)`` in (0, 180) deg between them;
        ``share`` in (0, 1) places the lead zero's part ``theta2 = atan(w_c / z2)`` within its
        feasible range, so every point with a feasible phase is a controller."""
        extra, poles = self.problem.unmodelled, self.poles[axis]
        phase_k = acah.required_controller_phase(poles, wc, pm, extra)
        if share is None:
            short = max(0.0, phase_k, -math.pi / 2 - phase_k)
            return (acah.pi_at_crossover(poles, wc, pm, extra) if short == 0 else None), short
        theta = phase_k + math.pi / 2 + math.atan(acah.TF_PID_S * wc)
        short = max(0.0, -theta, theta - math.pi)
        if short > 0:
            return None, short
        lo, hi = max(0.0, theta - math.pi / 2), min(math.pi / 2, theta)
        theta2 = lo + share * (hi - lo)
        theta2 = min(max(theta2, 1e-6), math.pi / 2 - 1e-6)
        ratio = 1.0 / math.tan(theta2)
        return acah.pid_at_crossover(poles, wc, pm, ratio, extra=extra), 0.0


# --------------------------------------------------------------------------------------------
# Surrogate: expected FMSS of the hover-linearised kinetosis model, exactly integrated
# --------------------------------------------------------------------------------------------

def expected_hill(eigenvalues, b, n=2.0):
    """E[h(|dv|)] for ``dv ~ N(0, Sigma)`` with ``eigenvalues`` of Sigma, Hill ``h = s/(1+s)``,
    ``s = (|dv|/b)^n``.  n = 2: the Laplace-transform identity of the module docstring
    (Gauss-Laguerre); other n: Gauss-Hermite cubature on the principal axes."""
    lam = np.clip(np.asarray(eigenvalues, float), 0.0, None)
    if n == 2.0:
        t, w = _LAGUERRE
        return float(1.0 - np.sum(w * np.prod((1.0 + 2.0 * t[:, None] * lam / b**2) ** -0.5,
                                              axis=1)))
    x, w = np.polynomial.hermite_e.hermegauss(24)
    grids = np.meshgrid(*([x] * lam.size), indexing="ij")
    weights = np.prod(np.meshgrid(*([w] * lam.size), indexing="ij"), axis=0)
    r2 = sum(g**2 * li for g, li in zip(grids, lam))
    s = (np.sqrt(r2) / b) ** n
    return float(np.sum(weights * s / (1.0 + s)) / np.sum(weights))


def expected_hill_batch(eigenvalues, b, n=2.0):
    """:func:`expected_hill` over a batch: ``eigenvalues`` (..., 3) -> (...)."""
    lam = np.clip(np.asarray(eigenvalues, float), 0.0, None)
    if n != 2.0:
        flat = lam.reshape(-1, lam.shape[-1])
        return np.array([expected_hill(row, b, n) for row in flat]).reshape(lam.shape[:-1])
    t, w = _LAGUERRE
    terms = np.prod((1.0 + 2.0 * t[:, None] * lam[..., None, :] / b**2) ** -0.5, axis=-1)
    return 1.0 - terms @ w


def _solve_sylvester_schur(schur_a, schur_b, Q):
    """X with ``A X + X B' = Q`` from the real Schur forms ``(T, U)`` of A and B (LAPACK
    trsyl; Bartels-Stewart as scipy's solvers, without recomputing the Schur forms)."""
    Ta, Ua = schur_a
    Tb, Ub = schur_b
    Y, scale, info = scipy.linalg.lapack.dtrsyl(Ta, Tb, Ua.T @ Q @ Ub, tranb="T")
    if info < 0:
        raise ValueError(f"trsyl: illegal argument {-info}")
    return Ua @ (Y / scale) @ Ub.T


def lag_gain(duration_s, tau_I_s):
    """Step response of ``1/(tau_I s + 1)^2`` at ``duration_s``: ``1 - e^-x (1 + x)``."""
    x = duration_s / tau_I_s
    return 1.0 - math.exp(-x) * (1.0 + x)


OBJECTIVES = {"paper": ("fmss", "FMSS (0-20)"), "in1": ("msi_pct", "IN1 MSI (%)")}
"""Per kinetosis model: the name of the objective's score and its label."""


class Surrogate:
    """Stationary closed-loop + kinetosis covariance of a design (module docstring).

    ``model``: ``"paper"`` (the paper-calibrated 6-DOF SVC model, linearised about its
    gravity-adapted hover state, :func:`~kinetosis_ros.models.svc_linear.
    hover_equilibrium_matrices`) or ``"in1"`` (IN1 linearised the same way about upright rest,
    :func:`~kinetosis_ros.models.svc_linear.in1_conflict_model`; its gravity estimate, the
    integral of the rates, is closed through the loop: in a stable loop the integral of a
    rate without a white-noise part is the static map ``K_g R F^-1`` of the loop states).
    The expected final score is FMSS for the paper's model and MSI (%) for IN1 (same Hill and
    lag, IN1's ``P = 85 %``).
    """

    def __init__(self, ceti, unmodelled=None, params=None, duration_s=DEFAULT_DURATION_S,
                 model="paper"):
        from kinetosis_ros.models.frames import head_inputs_linear_map
        from kinetosis_ros.models.parameters import IN1Params, SVCParams
        from kinetosis_ros.models.svc_linear import (hover_equilibrium_matrices,
                                                     in1_conflict_model,
                                                     observable_conflict_model)

        if model not in MODELS:
            raise InputError(f"model must be one of {', '.join(MODELS)}, got {model!r}")
        self.model = model
        self.ceti, self.unmodelled, self.duration_s = ceti, unmodelled, float(duration_s)
        if model == "in1":
            self.params = params or IN1Params()
            m = in1_conflict_model(self.params)
            self.A_k, self.B_k, self.C_k, self.K_g = m.A, m.B, m.C, m.K_g
        else:
            self.params = params or SVCParams()
            A, B = hover_equilibrium_matrices(self.params)
            self.A_k, self.B_k, self.C_k = observable_conflict_model(A, B)
            self.K_g = None
        self.head_map = head_inputs_linear_map(self.params.g_mps2)

    def description(self):
        if self.model == "in1":
            return ("IN1 linear surrogate: IN1 linearised about upright rest (central "
                    "differences at its adapted fixed point, as the paper model's hover "
                    "linearisation), gravity estimate closed through the loop, stationary "
                    "Lyapunov covariance, exact Gaussian expectation of the Hill term, P = 85 %")
        return ("hover-equilibrium linearisation of the 6-DOF SVC model, stationary "
                "Lyapunov covariance, exact Gaussian expectation of the Hill term")

    def input_rows(self, loop):
        """(9, n): the kinetosis model's linear inputs from the loop state X: the paper's
        ``[a_E, omega_E, g_E - (0, 0, -g)]``; IN1's ``[f_E - (0, 0, g), omega_E, dg]``
        with IN1's gravity estimate ``dg = K_g int omega_E = K_g R F^-1 X`` (R: the rate rows)
        and how much white noise that integral would see (``drift``, 0 when it is stationary)."""
        states_and_derivatives = np.vstack([np.eye(N_PLANT, loop.n), loop.derivative_rows])
        rows = self.head_map @ states_and_derivatives
        if self.K_g is None:
            return rows, 0.0
        integral = np.linalg.solve(loop.F.T, rows[3:6].T).T            # R F^-1
        rows[6:9] = self.K_g @ integral
        drift = float(np.abs(self.K_g @ integral @ loop.G).max())
        return rows, drift

    def _schur_copies(self, m):
        if getattr(self, "_copies", (None,))[0] != m:
            self._copies = (m, scipy.linalg.schur(scipy.linalg.block_diag(*([self.A_k] * m))))
        return self._copies[1]

    def _velocity_covariance_over_exposure(self, F, P_inf):
        """Covariance of the body velocities (Q, 3, 3) at the midpoints of Q cells of the
        exposure, from rest (``P(t) = P_inf - e^{Ft} P_inf e^{F't}``: the velocities' slow
        modes are far from stationary in 20 minutes), and the weights (Q,) of the cells in the
        final score (the lag ``1/(tau_I s + 1)^2``: they sum to its step response at T)."""
        T, q = self.duration_s, EXPOSURE_CELLS
        h = T / q
        step = scipy.linalg.expm(F * h)
        rows = scipy.linalg.expm(F * (0.5 * h))[0:3]          # rows u v w of e^{F t_0}
        out = np.empty((q, 3, 3))
        for i in range(q):
            out[i] = P_inf[0:3, 0:3] - rows @ P_inf @ rows.T
            rows = rows @ step
        tau = self.params.severity.tau_I_s
        age = T - (np.arange(q) + 0.5) * h                     # time from the cell to the end
        K = np.vectorize(lambda x: lag_gain(max(x, 0.0), tau))
        return out, K(age + 0.5 * h) - K(age - 0.5 * h)

    @staticmethod
    def _transport_rows(loop, k):
        """(9, n): the head specific-force input ``E (omega_b x e_k)`` (other inputs 0), the
        part of the rigid-body term ``omega_b x V_b`` (:func:`~kinetosis_ros.models.frames.
        specific_force_body`) that the body velocity component ``V_k`` multiplies."""
        from kinetosis_ros.models.frames import E_FROM_FRD

        e = np.zeros(3)
        e[k] = 1.0
        skew = np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])
        out = np.zeros((9, loop.n))
        out[0:3, 3:6] = E_FROM_FRD @ (-skew)                  # omega x e_k = -[e_k]x omega
        return out

    def evaluate(self, design, loop=None):
        """dict: ``stable``, ``max_real_pole_rad_s`` and, when stable, ``fmss`` (the expected
        final score: FMSS, or IN1's MSI % with ``model="in1"``), ``conflict_rms_mps2``
        (principal axes) and ``deflection_rms_pct`` (per control)."""
        loop = loop or closed_loop(design, self.ceti, self.unmodelled)
        n, nk = loop.n, self.A_k.shape[0]
        body = slice(0, loop.n - loop.n_ceti)
        max_real = float(np.linalg.eigvals(loop.F[body, body]).real.max())
        out = {"stable": max_real < 0, "max_real_pole_rad_s": max_real}
        if not out["stable"]:
            return out
        rows, drift = self.input_rows(loop)
        # copy 0: the linear inputs; copies 1-3: the transport term omega x V_b of the specific
        # force per body velocity component (its gain V_k is slow: scaled in below)
        drives = [rows] + [self._transport_rows(loop, k) for k in range(3)]
        m = len(drives)
        # Z = [[F, 0], [M, A_b]] is block triangular: one Lyapunov equation of the loop, one
        # Sylvester and one Lyapunov equation of the kinetosis copies, on Schur forms (the
        # copies' is computed once), instead of one equation of the whole
        M = np.vstack([self.B_k @ drive for drive in drives])
        schur_f = scipy.linalg.schur(loop.F)
        P11 = _solve_sylvester_schur(schur_f, schur_f, -loop.G @ loop.G.T)
        P21 = _solve_sylvester_schur(self._schur_copies(m), schur_f, -M @ P11)
        Q22 = M @ P21.T
        P22 = _solve_sylvester_schur(self._schur_copies(m), self._schur_copies(m),
                                     -(Q22 + Q22.T))
        P = np.block([[P11, P21.T], [P21, P22]])
        C = scipy.linalg.block_diag(*([self.C_k] * m))
        S = C @ P[n:, n:] @ C.T                                # (3m, 3m) conflict covariances
        S0k = S[0:3, 3:].reshape(3, 3, 3)                      # [i, k, j]: E[y0_i y_k,j]
        Skl = S[3:, 3:].reshape(3, 3, 3, 3)                    # [k, i, l, j]: E[y_k,i y_l,j]
        sev = self.params.severity
        P_V, weights = self._velocity_covariance_over_exposure(loop.F, P[:n, :n])
        # the conflict given V is Gaussian; V's dominant direction by Gauss-Hermite, the
        # others (an order of magnitude smaller) in expectation
        lam_v, U = np.linalg.eigh(P_V)                         # ascending: (Q, 3), (Q, 3, 3)
        z, wz = _HERMITE_1D
        V = np.sqrt(np.clip(lam_v[:, -1], 0.0, None))[:, None, None] * z[None, :, None] \
            * U[:, None, :, -1]                                # (Q, Z, 3)
        rest = np.einsum("qkm,qm,qlm->qkl", U[..., :-1], np.clip(lam_v[:, :-1], 0.0, None),
                         U[..., :-1])
        cross = np.einsum("qzk,ikj->qzij", V, S0k)
        sigma_v = (S[0:3, 0:3] + cross + cross.swapaxes(-1, -2)
                   + np.einsum("qzk,qzl,kilj->qzij", V, V, Skl)
                   + np.einsum("qkl,kilj->qij", rest, Skl)[:, None])
        hill = expected_hill_batch(np.linalg.eigvalsh(sigma_v), sev.b_mps2, sev.n)  # (Q, Z)
        out["fmss"] = float(sev.P * weights @ (hill @ wz))
        sigma = S[0:3, 0:3] + np.einsum("kl,kilj->ij", P_V[-1], Skl)
        lam = np.linalg.eigvalsh(0.5 * (sigma + sigma.T))
        out["conflict_rms_mps2"] = np.sqrt(np.clip(lam, 0.0, None))
        D = loop.deflection_rows
        out["deflection_rms_pct"] = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", D, P[:n, :n], D),
                                                    0.0, None))
        if self.K_g is not None:
            out["gravity_estimate_drift"] = drift
        return out


# --------------------------------------------------------------------------------------------
# Constraints
# --------------------------------------------------------------------------------------------

def loop_constraints(design, problem):
    """Per-loop metrics with the unmodelled dynamics in the loop (fast path of the search:
    margins, DRB, DRP; the per-channel Pade stability is left to the whole-loop check)."""
    return {axis: _loop_metrics(design.gains[axis], tuple(design.channel_poles(axis)),
                                problem.unmodelled) for axis in AXES}


@functools.lru_cache(maxsize=64)
def _loop_metrics(gains, poles, extra):
    """(cached: the fixed axes recur at every point of the search)"""
    m = acah.loop_margins(gains, poles, extra)
    m["drb_rad_s"] = acah.drb_rad_s(gains, poles, extra=extra)
    m["drp_db"] = acah.drp_db(gains, poles, extra=extra)
    return m


def constraint_rows(loops, mimo_max_real, rms, rms_limit, problem):
    """The constraint table ``[{name, value, limit, ok, kind}]`` (kind: min or max);
    ``rms``/``rms_limit`` per control (None when the loop is unstable)."""
    lim = acah.ADS33_LIMITS
    rows = [{"name": "mimo_stable_max_real_pole_rad_s", "value": mimo_max_real, "limit": 0.0,
             "kind": "max_strict"}]
    for axis in AXES:
        m = loops[axis]
        rows.append({"name": f"pm_{axis}_deg", "value": m["pm_deg"], "limit": problem.pm_min_deg,
                     "kind": "min"})
        rows.append({"name": f"gm_{axis}_db", "value": m["gm_db"], "limit": problem.gm_min_db,
                     "kind": "min"})
        if axis in ("roll", "pitch"):
            rows.append({"name": f"drb_{axis}_rad_s", "value": m["drb_rad_s"],
                         "limit": lim[f"drb_{axis}_min_rad_s"], "kind": "min"})
        rows.append({"name": f"drp_{axis}_db", "value": m["drp_db"], "limit": lim["drp_max_db"],
                     "kind": "max"})
    if not math.isinf(problem.rms_factor):
        for i, name in enumerate(CONTROL_NAMES):
            rows.append({"name": f"rms_{name}_pct",
                         "value": None if rms is None else float(rms[i]),
                         "limit": float(rms_limit[i]), "kind": "max"})
    for row in rows:
        row["ok"] = _row_ok(row)
    return rows


def _row_ok(row):
    v, limit = row["value"], row["limit"]
    if v is None:       # GM without a phase crossover is infinite; an rms without a stable loop
        return row["name"].startswith("gm_")
    if not math.isfinite(v):
        return row["kind"] == "min" and v > 0
    if row["kind"] == "min":
        return v >= limit
    if row["kind"] == "max":
        return v <= limit
    return v < limit


def slack(row):
    """Normalised slack of a constraint row (>= 0 satisfied) for the optimiser."""
    v, limit, name = row["value"], row["limit"], row["name"]
    if v is None:
        return 1.0 if name.startswith("gm_") else -1.0
    if not math.isfinite(v):
        return 1.0 if (row["kind"] == "min" and v > 0) else -1.0
    if name.startswith("mimo"):
        return min(1.0, -v)
    if name.startswith("pm_"):
        return (v - limit) / 10.0
    if name.startswith("gm_"):
        return (v - limit) / 6.0
    if name.startswith("drb_"):
        return math.log(max(v, 1e-9) / limit) / math.log(2.0)
    if name.startswith("drp_"):
        return (limit - v) / 5.0
    return math.log(limit / max(v, 1e-12)) / math.log(2.0)         # rms


def violated(rows):
    return [r["name"] for r in rows if not r["ok"]]


# --------------------------------------------------------------------------------------------
# The search
# --------------------------------------------------------------------------------------------

class SynthesisError(InputError):
    """No feasible design (exit 2); ``document`` holds what was found, ``binding`` the
    constraint that binds."""

    def __init__(self, message, document=None, binding=None):
        super().__init__(message)
        self.document = document
        self.binding = binding


@dataclass
class Candidate:
    """One evaluated point of the search."""

    unit: np.ndarray
    gains: dict = None
    design: object = None
    loops: dict = None
    surrogate: dict = None
    rows: list = None
    slacks: np.ndarray = None

    @property
    def feasible(self):
        return self.slacks is not None and bool(np.all(self.slacks >= 0))

    @property
    def fmss(self):
        return (self.surrogate or {}).get("fmss", math.inf)


@dataclass
class Evaluator:
    """Evaluates box points (with a cache: DE asks for constraints and objective separately)."""

    problem: SynthesisProblem
    base: ACAHDesign
    surrogate: Surrogate
    rms_limit: np.ndarray
    parameterisation: Parameterisation
    evaluations: int = 0
    archive: list = field(default_factory=list)
    _cache: dict = field(default_factory=dict)
    n_rows: int = 0
    best_fmss: float = math.inf
    rms_reference: np.ndarray = None

    def design(self, gains, name=SYNTHESISED):
        full = dict(self.base.gains)
        full.update(gains)
        kinds = {a: full[a].kind for a in AXES}
        return ACAHDesign(name=name, targets_rad_s=dict(self.base.targets_rad_s), gains=full,
                          decoupling=self.base.decoupling, plant=self.base.plant, kinds=kinds,
                          target_source="synthesis")

    def __call__(self, unit):
        key = np.asarray(unit, float).round(12).tobytes()
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        self.evaluations += 1
        c = Candidate(unit=np.array(unit, float))
        c.gains, shortfall = self.parameterisation.gains(unit)
        if c.gains is not None:
            c.design = self.design(c.gains)
            c.loops = loop_constraints(c.design, self.problem)
            c.surrogate = self.surrogate.evaluate(c.design)
            c.rows = constraint_rows(c.loops, c.surrogate["max_real_pole_rad_s"],
                                     c.surrogate.get("deflection_rms_pct"), self.rms_limit,
                                     self.problem)
            c.slacks = np.array([slack(r) for r in c.rows])
            self.archive.append(c)
            if c.feasible and c.fmss < self.best_fmss:
                self.best_fmss = c.fmss
        else:
            c.slacks = np.full(self.n_rows, -1.0 - shortfall)
        if len(self._cache) > 4096:
            self._cache.clear()
        self._cache[key] = c
        return c

    def objective(self, unit):
        """Surrogate FMSS wherever the loop is stable (the optimisers handle the constraints
        themselves; a smooth objective across the boundary lets COBYLA walk along it)."""
        c = self(unit)
        return c.fmss if math.isfinite(c.fmss) else 1e3

    def constraints(self, unit):
        return self(unit).slacks


def _preset_unit(parameterisation, problem, design):
    """Box point of a PI preset's loops (its crossover and PM with the unmodelled dynamics in
    the loop; a PID starts with its lead zero in the middle of the range), to seed the search;
    None if it lies outside the box."""
    natural = {}
    for axis in problem.free_axes:
        m = acah.loop_margins(design.gains[axis], design.channel_poles(axis), problem.unmodelled)
        if m["crossover_rad_s"] is None or not (problem.pm_min_deg <= m["pm_deg"] <= PM_MAX_DEG):
            return None
        natural[axis] = (m["crossover_rad_s"], m["pm_deg"],
                         0.5 if problem.kind(axis) == "PID" else None)
    return parameterisation.unit(natural)


def search(evaluator, seed_design=None, progress=None):
    """Differential evolution on the unit box, then a COBYLA polish; returns the best feasible
    :class:`Candidate` (or the least infeasible one) and a log of the stages."""
    problem, par = evaluator.problem, evaluator.parameterisation
    dim = len(par.names)
    x0 = None if seed_design is None else _preset_unit(par, problem, seed_design)
    if x0 is not None:
        evaluator(x0)
    constraint = scipy.optimize.NonlinearConstraint(evaluator.constraints, 0.0, np.inf)
    t0 = time.perf_counter()
    generation = [0]

    history = []

    def callback(*_args, **_kwargs):
        generation[0] += 1
        history.append((evaluator.evaluations, evaluator.best_fmss))
        if progress is not None:
            progress(1)

    de = scipy.optimize.differential_evolution(
        evaluator.objective, [(0.0, 1.0)] * dim, constraints=(constraint,), seed=DE_SEED,
        popsize=problem.popsize, maxiter=problem.maxiter, tol=1e-4, atol=1e-6, polish=False,
        init="sobol", x0=x0, callback=callback)
    de_evals = evaluator.evaluations
    best = _best(evaluator.archive)
    stages = {"differential_evolution": {"evaluations": de_evals, "generations": int(de.nit),
                                         "history_evaluations_best": history,
                                         "best_fmss_surrogate": best.fmss if best else None,
                                         "wall_s": time.perf_counter() - t0}}
    t1 = time.perf_counter()
    if best is not None and best.feasible:
        cons = [{"type": "ineq", "fun": evaluator.constraints}]
        scipy.optimize.minimize(evaluator.objective, best.unit, method="COBYLA",
                                constraints=cons, bounds=[(0.0, 1.0)] * dim,
                                options={"rhobeg": 0.05, "maxiter": 100 * dim, "tol": 1e-6})
    polished = _best(evaluator.archive)
    stages["polish"] = {"method": "COBYLA", "evaluations": evaluator.evaluations - de_evals,
                        "best_fmss_surrogate": polished.fmss if polished else None,
                        "wall_s": time.perf_counter() - t1}
    if polished is None or not polished.feasible:
        # least violating, among the stable loops first (their every constraint has a value)
        polished = min((c for c in evaluator.archive),
                       key=lambda c: (not c.surrogate["stable"],
                                      float(np.sum(np.clip(-c.slacks, 0, None)))), default=None)
    return polished, stages


def _best(archive):
    feasible = [c for c in archive if c.feasible]
    return min(feasible, key=lambda c: c.fmss) if feasible else None


# --------------------------------------------------------------------------------------------
# The whole synthesis: search, nonlinear confirmation, presets
# --------------------------------------------------------------------------------------------

def preset_designs(plant, decoupling):
    return {name: design_preset(name, plant=plant, decoupling=decoupling) for name in PRESET_NAMES}


def build_evaluator(problem):
    """The search's :class:`Evaluator` for ``problem`` (plant, decoupling, CETI, surrogate,
    activity limits), the presets and the CETI model."""
    plant = westland_lynx_hover()
    decoupling = falb_wolovich(plant.A, plant.B)
    ceti = ceti_table(plant, problem.turbulence)
    presets = preset_designs(plant, decoupling)
    surrogate = Surrogate(ceti, problem.unmodelled, duration_s=problem.duration_s,
                          model=problem.model)
    reference = surrogate.evaluate(presets[RMS_REFERENCE])
    if not reference["stable"] and not math.isinf(problem.rms_factor):
        raise SynthesisError(
            f"the control-activity reference, preset {RMS_REFERENCE!r}, is unstable with "
            f"{_unmodelled_text(problem)}; bound the activity differently (--rms-factor inf "
            "switches the limit off)", binding="mimo_stable")
    rms_limit = (np.full(4, math.inf) if math.isinf(problem.rms_factor)
                 else problem.rms_factor * reference["deflection_rms_pct"])
    base = presets["aggressive" if problem.controller == "PID" else "new"]
    poles = {axis: tuple(base.channel_poles(axis)) for axis in AXES}
    evaluator = Evaluator(problem, base, surrogate, rms_limit, Parameterisation(problem, poles))
    evaluator.rms_reference = reference.get("deflection_rms_pct")
    evaluator.n_rows = len(_check_fixed_axes(evaluator, problem))
    return evaluator, presets, ceti


def small_matrix_blas():
    """Context: BLAS on one thread.  The search's matrices are at most ~100 x 100, where
    threads only contend; on a loaded 2-core machine two BLAS threads made every evaluation
    5-20x slower (measured)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:                     # a dependency; without it: the default threads
        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")


def synthesize(problem, progress=None, stage=None):
    """Run the synthesis (:func:`_synthesize`) with :func:`small_matrix_blas`."""
    with small_matrix_blas():
        return _synthesize(problem, progress, stage)


def _synthesize(problem, progress=None, stage=None):
    """Run the synthesis; returns the JSON-ready document (see ``kinetosis synthesize``).

    ``progress(n)`` is called per optimiser generation and per simulated study second;
    ``stage(text)`` when a stage starts.  Raises :class:`SynthesisError` without a feasible
    design (the document then names the binding constraint).
    """
    t0 = time.perf_counter()
    say = stage or (lambda _text: None)
    evaluator, presets, ceti = build_evaluator(problem)
    surrogate, rms_limit, par = evaluator.surrogate, evaluator.rms_limit, evaluator.parameterisation
    say(f"search: differential evolution over {len(par.names)} variables")
    best, stages = search(evaluator, presets[RMS_REFERENCE], progress)
    if best is None or not best.feasible:
        rows = best.rows if best is not None and best.rows else []
        binding = _binding(rows)
        doc = {"feasible": False, "problem": problem.to_dict(), "constraints": rows,
               "binding_constraint": binding, "evaluations": evaluator.evaluations,
               "wall_s": time.perf_counter() - t0}
        row = next((r for r in rows if r["name"] == binding), None)
        detail = ("no controller in the search box" if row is None else
                  f"{binding} = {_fmt(row['value'])} against the limit {_fmt(row['limit'])}")
        raise SynthesisError(f"no feasible design: {detail} binds (the least-violating of "
                             f"{evaluator.evaluations} evaluated designs)", doc, binding)
    say("confirmation: nonlinear 20-minute study of the synthesised design and the presets")
    doc = confirm(problem, best, presets, ceti, surrogate, rms_limit_factor=problem.rms_factor,
                  progress=progress)
    if not doc["feasible"]:
        # the study's sampled rms can exceed the surrogate's expectation: tighten once and retry
        ratio = doc["_rms_overshoot"]
        say(f"control activity in the study {ratio:.3f} x the surrogate's: tightened, re-polished")
        evaluator.rms_limit = rms_limit / ratio
        evaluator._cache.clear()
        evaluator.archive = [c for c in evaluator.archive if c.rows]
        for c in evaluator.archive:
            c.rows = constraint_rows(c.loops, c.surrogate["max_real_pole_rad_s"],
                                     c.surrogate.get("deflection_rms_pct"), evaluator.rms_limit,
                                     problem)
            c.slacks = np.array([slack(r) for r in c.rows])
        best2 = _best(evaluator.archive)
        if best2 is not None:
            doc = confirm(problem, best2, presets, ceti, surrogate,
                          rms_limit_factor=problem.rms_factor, progress=progress)
            best = best2
    doc.pop("_rms_overshoot", None)
    doc["search"] = {"variables": list(par.names), "bounds": par.bounds().tolist(),
                     "optimum": {a: {"crossover_rad_s": v[0], "pm_deg": v[1], "lead_share": v[2]}
                                 for a, v in par.natural(best.unit).items()},
                     "stages": stages, "parameterisation":
                         "per free axis: gain crossover (log) and phase margin with the actuator "
                         "and delay in the loop (and, PID, the lead zero's share of the phase "
                         "lead); gains in closed form"}
    doc["evaluations"] = evaluator.evaluations
    doc["wall_s"] = time.perf_counter() - t0
    if not doc["feasible"]:
        binding = _binding(doc["constraints"])
        raise SynthesisError(f"no feasible design: the nonlinear study violates {binding}", doc,
                             binding)
    doc["_evaluator"] = evaluator
    return doc


def _check_fixed_axes(evaluator, problem):
    """Constraints on axes that are not decision variables cannot be helped by the search."""
    fixed = [a for a in AXES if a not in problem.free_axes]
    loops = loop_constraints(evaluator.base, problem)
    rows = constraint_rows(loops, -1.0, None, evaluator.rms_limit, problem)
    for row in rows:
        axis = row["name"].split("_")[1] if row["name"].count("_") >= 2 else None
        if axis in fixed and not row["ok"]:
            raise SynthesisError(
                f"no feasible design: {row['name']} = {_fmt(row['value'])} against the limit "
                f"{_fmt(row['limit'])}, and {axis} is not a decision variable (free it with "
                f"--free {','.join(problem.free_axes + (axis,))})", binding=row["name"])
    return rows


def _binding(rows):
    """The most violated constraint (by normalised slack)."""
    bad = [(slack(r), r["name"]) for r in rows if not r["ok"]]
    return min(bad)[1] if bad else None


def _fmt(v):
    return "none" if v is None else f"{v:.4g}"


def _unmodelled_text(problem):
    u = problem.unmodelled
    if u is None:
        return "no actuator and no delay"
    act = "no actuator" if not u.has_actuator else f"a {u.actuator_bandwidth_rad_s:g} rad/s actuator"
    return f"{act} and a {u.delay_s:g} s delay"


def axis_document(design, axis, unmodelled):
    """kp, ki, kd, tf_s and the loop metrics of one axis (with the unmodelled dynamics)."""
    g, poles = design.gains[axis], design.channel_poles(axis)
    m = (acah.evaluate_with(g, poles, unmodelled, axis) if unmodelled is not None
         else acah.evaluate_loop(g, poles, axis))
    return {"controller": g.kind, "kp": g.kp, "ki": g.ki, "kd": g.kd, "tf_s": g.tf_s,
            "drb_rad_s": m["drb_rad_s"], "drp_db": m["drp_db"], "pm_deg": m["pm_deg"],
            "gm_db": m["gm_db"], "delay_margin_s": m["delay_margin_s"],
            "crossover_rad_s": m["crossover_rad_s"], "channel_stable": m["stable"],
            "ads33_pass": m["ads33"]["all"]}


def _per_seed_stats(values):
    """mean, std (ddof 1) and the per-seed list of a (seeds,) array."""
    values = np.asarray(values, float)
    return (float(np.mean(values)), float(np.std(values, ddof=1)) if values.size > 1 else 0.0,
            [float(v) for v in values])


def confirm(problem, best, presets, ceti, surrogate, rms_limit_factor, progress=None):
    """Nonlinear study of the synthesised design and every stable preset on the same seeds;
    constraints of all of them from the exact loop checks and the study's control rms.

    The objective is the paper model's final FMSS or, with ``problem.model == "in1"``, IN1's
    final MSI (%) of the same study (both are reported either way for IN1 runs)."""
    designs = dict(presets)
    designs[SYNTHESISED] = best.design
    loops, mimo = {}, {}
    for name, d in designs.items():
        loops[name] = loop_constraints(d, problem)
        mimo[name] = surrogate.evaluate(d)
    stable = [n for n in designs if mimo[n]["stable"]]
    in1 = problem.model == "in1"
    run = simulate_fmss([designs[n] for n in stable], ceti, duration_s=problem.duration_s,
                        seeds=range(problem.seeds), dt_s=problem.dt_s,
                        progress=progress, unmodelled=problem.unmodelled, in1=in1)
    index = {n: i for i, n in enumerate(run.names)}
    rms = {n: run.rms["deflection_pct"][index[n]].mean(axis=0) for n in stable}
    ref = rms.get(RMS_REFERENCE)
    limit = (np.full(4, math.inf) if math.isinf(rms_limit_factor) or ref is None
             else rms_limit_factor * ref)
    rows = {n: constraint_rows(loops[n], mimo[n]["max_real_pole_rad_s"], rms.get(n), limit,
                               problem) for n in designs}
    fmss = {n: run.fmss_final[index[n]] for n in stable}
    msi = {n: run.msi_in1_final[index[n]] for n in stable} if in1 else {}
    score = msi if in1 else fmss
    synth = score[SYNTHESISED]
    presets_doc = {}
    for name in presets:
        entry = {"feasible": not violated(rows[name]), "violated": violated(rows[name]),
                 "fmss_final_mean": float(np.mean(fmss[name])) if name in fmss else None,
                 "fmss_final_per_seed": [float(v) for v in fmss[name]] if name in fmss else None,
                 "controller": CONTROLLER_KIND[name]}
        if in1:
            entry["msi_in1_final_mean_pct"] = float(np.mean(msi[name])) if name in msi else None
            entry["msi_in1_final_per_seed_pct"] = ([float(v) for v in msi[name]]
                                                   if name in msi else None)
            entry["msi_surrogate_pct"] = mimo[name].get("fmss")
        else:
            entry["fmss_surrogate"] = mimo[name].get("fmss")
        if name in rms and ref is not None:
            entry["max_rms_ratio_vs_new"] = float(np.max((rms[name] / ref)[free_controls(problem)]))
        entry["min_pm_free_deg"] = float(min(loops[name][a]["pm_deg"] for a in problem.free_axes))
        if name in score:
            entry["synthesised_lower_on_every_seed"] = bool(np.all(synth < score[name]))
            entry["reduction_pct_per_seed"] = [float(v) for v in
                                               100.0 * (1.0 - synth / score[name])]
        presets_doc[name] = entry
    s_rms = rms[SYNTHESISED]
    sur = best.surrogate
    key, label = OBJECTIVES[problem.model]
    mean, std, per_seed = _per_seed_stats(synth)
    f_mean, f_std, f_per_seed = _per_seed_stats(fmss[SYNTHESISED])
    surrogate_doc = {
        "model": surrogate.description(),
        "objective_final": sur["fmss"],
        "relative_error_vs_nonlinear": sur["fmss"] / mean - 1.0,
        "deflection_rms_pct": [float(v) for v in sur["deflection_rms_pct"]],
        "study_deflection_rms_pct": [float(v) for v in s_rms],
        "presets_relative_error_vs_nonlinear": {
            n: mimo[n]["fmss"] / float(np.mean(score[n])) - 1.0 for n in presets if n in score},
    }
    surrogate_doc["msi_final_pct" if in1 else "fmss_final"] = sur["fmss"]
    if in1:
        surrogate_doc["gravity_estimate_drift"] = sur.get("gravity_estimate_drift")
    doc = {
        "feasible": not violated(rows[SYNTHESISED]),
        "problem": problem.to_dict(),
        "objective": {"model": problem.model, "score": key, "label": label, "final_mean": mean,
                      "final_std": std, "final_per_seed": per_seed},
        "design": {axis: axis_document(best.design, axis, problem.unmodelled) for axis in AXES},
        "constraints": rows[SYNTHESISED],
        "fmss_final_mean": f_mean,
        "fmss_final_std": f_std,
        "fmss_final_per_seed": f_per_seed,
        "surrogate": surrogate_doc,
        "reduction_pct": {f"vs_{n}": (100.0 * (1.0 - mean / float(np.mean(score[n])))
                                      if n in score else None) for n in ("ads33", "new")},
        "presets": presets_doc,
        "rms_limit_pct": None if np.isinf(limit).all() else [float(v) for v in limit],
        "study_runtime_s": run.runtime_s,
    }
    if in1:
        doc.update(msi_in1_final_mean_pct=mean, msi_in1_final_std_pct=std,
                   msi_in1_final_per_seed_pct=per_seed)
    over = [r for r in rows[SYNTHESISED] if r["name"].startswith("rms_") and not r["ok"]]
    doc["_rms_overshoot"] = float(np.max(s_rms / limit)) * 1.01 if over else 1.0
    return doc


def acah_parameters(doc):
    """ROS parameters of ``acah_controller`` that fly the synthesised design: the preset whose
    controller structure (PI, or PID with roll-off ``acah.TF_PID_S``) the roll/pitch gains share,
    and kp/ki/kd of all four axes [heave, roll, pitch, yaw]."""
    design = doc["design"]
    pid = any(design[a]["kd"] > 0 for a in AXES)
    if pid and any(design[a]["kd"] > 0 and design[a]["tf_s"] != acah.TF_PID_S for a in AXES):
        raise InputError("acah_controller flies PIDs with the roll-off of the presets only")
    return {"preset": "aggressive" if pid else "new",
            "kp": [design[a]["kp"] for a in AXES],
            "ki": [design[a]["ki"] for a in AXES],
            "kd": [design[a]["kd"] for a in AXES]}


# --------------------------------------------------------------------------------------------
# Trade-off: FMSS against control activity and against phase margin (epsilon-constraint)
# --------------------------------------------------------------------------------------------
PARETO_RMS_FACTORS = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.25, 1.5, 1.75, 2.0, 3.0, 4.0)
"""Activity limits of the front, x the `new` preset's rms (those up to the problem's limit)."""
PARETO_PM_STEPS_DEG = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0)
"""Phase-margin limits of the front, deg above ``pm_min_deg``."""
PARETO_DE_MAXITER = 8
"""Generations of the differential evolution a front point gets when no design of the search
meets its limit and a local search from the least violating one does not either."""


def _relimited(c, evaluator, rms_factor=None, pm_min=None):
    """Slacks of candidate ``c`` with the activity limit and/or the PM limit replaced."""
    return np.array([slack(r) for r in _relimited_rows(c, evaluator, rms_factor, pm_min)])


def free_controls(problem):
    """Indices of the controls the free axes drive (the decoupled channels: control i answers
    axis i of AXES): the activity the front trades; the fixed axes' controls cannot be."""
    return [AXES.index(a) for a in problem.free_axes]


def _relimited_rows(c, evaluator, rms_factor=None, pm_min=None):
    """Constraint rows of ``c`` with the activity limit of the free axes' controls at
    ``rms_factor`` x `new`'s rms (the others keep the problem's) and/or the free loops' PM
    limit at ``pm_min``."""
    problem = evaluator.problem
    limit = evaluator.rms_limit
    if rms_factor is not None:
        limit = np.array(limit, float)
        free = free_controls(problem)
        limit[free] = evaluator.rms_reference[free] * rms_factor
    rows = constraint_rows(c.loops, c.surrogate["max_real_pole_rad_s"],
                           c.surrogate.get("deflection_rms_pct"), limit,
                           problem if rms_factor is None else replace_rms(problem, rms_factor))
    if pm_min is not None:          # the PM limit of the front applies to the free loops
        for row in rows:
            if row["name"] in {f"pm_{a}_deg" for a in problem.free_axes}:
                row["limit"] = pm_min
                row["ok"] = _row_ok(row)
    return rows


def replace_rms(problem, rms_factor):
    """``problem`` with another activity factor (the rows then carry the rms limits)."""
    return replace(problem, rms_factor=rms_factor)


def _free_min_pm(c, problem):
    return float(min(c.loops[a]["pm_deg"] for a in problem.free_axes))


def _violation(c, evaluator, **limits):
    return float(np.sum(np.clip(-_relimited(c, evaluator, **limits), 0.0, None)))


def _front_point(evaluator, **limits):
    """Search for the least surrogate score under the changed limit (epsilon constraint):
    COBYLA from the best archived design that meets it (or, if none does, from the least
    violating one); if that ends infeasible, a short differential evolution under the limit,
    then COBYLA again.  Every evaluation joins the archive (:func:`_front_pick` reads it)."""
    dim = len(evaluator.parameterisation.names)

    def slacks(unit):
        c = evaluator(unit)
        return _relimited(c, evaluator, **limits) if c.gains is not None else c.slacks

    def polish(unit):
        scipy.optimize.minimize(evaluator.objective, unit, method="COBYLA",
                                constraints=[{"type": "ineq", "fun": slacks}],
                                bounds=[(0.0, 1.0)] * dim,
                                options={"rhobeg": 0.05, "maxiter": 40 * dim})

    def best_meeting():
        ok = [c for c in evaluator.archive
              if c.rows and np.all(_relimited(c, evaluator, **limits) >= 0)]
        return min(ok, key=lambda c: c.fmss) if ok else None

    start = best_meeting()
    if start is None:
        start = min((c for c in evaluator.archive if c.rows),
                    key=lambda c: _violation(c, evaluator, **limits))
    polish(start.unit)
    best = best_meeting()
    if best is None:
        constraint = scipy.optimize.NonlinearConstraint(slacks, 0.0, np.inf)
        scipy.optimize.differential_evolution(
            evaluator.objective, [(0.0, 1.0)] * dim, constraints=(constraint,), seed=DE_SEED,
            popsize=evaluator.problem.popsize, maxiter=PARETO_DE_MAXITER, polish=False,
            init="sobol", x0=start.unit, tol=1e-4, atol=1e-6)
        best = best_meeting()
        if best is not None:
            polish(best.unit)


def _front_pick(evaluator, **limits):
    """The front point under ``limits``: the best archived design meeting them (after every
    limit's search, so a looser limit is never worse than a tighter one), or None."""
    ok = [c for c in evaluator.archive
          if c.rows and np.all(_relimited(c, evaluator, **limits) >= 0)]
    if not ok:
        return None
    best = min(ok, key=lambda c: c.fmss)
    ratio = (best.surrogate["deflection_rms_pct"] / evaluator.rms_reference)[
        free_controls(evaluator.problem)]
    return {"score_surrogate": best.fmss, "max_rms_ratio": float(np.max(ratio)),
            "min_pm_deg": _free_min_pm(best, evaluator.problem),
            "gains": {a: best.gains[a].to_dict() for a in best.gains}, "_candidate": best}


def _front_binding(evaluator, **limits):
    """The constraint that binds where no design meets a front limit (least violating design)."""
    c = min((c for c in evaluator.archive if c.rows),
            key=lambda c: _violation(c, evaluator, **limits))
    return _binding(_relimited_rows(c, evaluator, **limits))


def pareto(problem, evaluator, progress=None):
    """:func:`_pareto` with :func:`small_matrix_blas`."""
    with small_matrix_blas():
        return _pareto(problem, evaluator, progress)


def _pareto(problem, evaluator, progress=None):
    """The trade-off of the objective against control activity (max over the free axes'
    controls of rms / `new`'s: :func:`free_controls`) and against the smallest phase margin of the free loops.  Each point is the
    optimum under that one limit with every other constraint kept (epsilon constraint):
    activity limits from half `new`'s rms up to the problem's limit, PM limits from
    ``pm_min_deg`` up 30 deg.  Every point found is then confirmed by one nonlinear study
    (the problem's seeds and exposure).  Also the cloud of every feasible evaluation (score, activity ratio, smallest PM)."""
    top = problem.rms_factor if math.isfinite(problem.rms_factor) else max(PARETO_RMS_FACTORS)
    factors = sorted({f for f in PARETO_RMS_FACTORS if f <= top} | {top}, reverse=True)
    pm_limits = [problem.pm_min_deg + step for step in PARETO_PM_STEPS_DEG
                 if problem.pm_min_deg + step < 90.0]
    for factor in factors:
        _front_point(evaluator, rms_factor=factor)
    for limit in pm_limits:
        _front_point(evaluator, pm_min=limit)

    def point(key, value, **limits):
        found = _front_pick(evaluator, **limits)
        return {key: value, **(found or {"score_surrogate": None,
                                         "binding": _front_binding(evaluator, **limits)})}

    activity = [point("rms_factor", f, rms_factor=f) for f in reversed(factors)]
    phase = [point("pm_min_deg", m, pm_min=m) for m in pm_limits]
    _confirm_front(problem, evaluator, activity + phase, progress)
    cloud = []
    for c in evaluator.archive:
        if c.rows and c.surrogate.get("fmss") is not None and \
                np.all(_relimited(c, evaluator, rms_factor=math.inf) >= 0):
            ratio = float(np.max((c.surrogate["deflection_rms_pct"] / evaluator.rms_reference)[
                free_controls(problem)]))
            cloud.append([c.fmss, ratio, _free_min_pm(c, problem)])
    key, label = OBJECTIVES[problem.model]
    return {"objective": {"model": problem.model, "score": key, "label": label},
            "activity_controls": [CONTROL_NAMES[i] for i in free_controls(problem)],
            "activity": activity, "phase_margin": phase, "cloud": cloud,
            "rms_factors": factors, "evaluations": evaluator.evaluations}


def _confirm_front(problem, evaluator, points, progress=None):
    """One nonlinear study (the problem's seeds and exposure) of every distinct front design:
    ``score_study`` (mean over seeds) and ``max_rms_ratio_study`` per point."""
    found = [p for p in points if p.get("_candidate") is not None]
    designs, index = [], {}
    for p in found:
        key = p["_candidate"].unit.round(12).tobytes()
        if key not in index:
            index[key] = len(designs)
            designs.append(evaluator.design(p["_candidate"].gains, name=f"front_{len(designs)}"))
        p["_index"] = index[key]
    if designs:
        ceti = evaluator.surrogate.ceti
        run = simulate_fmss(designs, ceti, duration_s=problem.duration_s,
                            seeds=range(problem.seeds), dt_s=problem.dt_s, progress=progress,
                            unmodelled=problem.unmodelled, in1=problem.model == "in1")
        score = run.msi_in1_final if problem.model == "in1" else run.fmss_final
        free = free_controls(problem)
        rms = run.rms["deflection_pct"].mean(axis=1)[:, free]      # (designs, free controls)
        reference = evaluator.rms_reference[free]
        for p in found:
            i = p.pop("_index")
            p["score_study"] = float(np.mean(score[i]))
            p["max_rms_ratio_study"] = float(np.max(rms[i] / reference))
    for p in points:
        p.pop("_candidate", None)
