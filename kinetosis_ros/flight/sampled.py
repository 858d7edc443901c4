"""The hover loop sampled in time: plant, turbulence and ACAH law one sample at a time.

``kinetosis_ros.flight.study`` simulates the closed loop exactly (Van Loan) in batches; the ROS
nodes (``plant_sim``, ``acah_controller``) step it one sample per message.  These classes are
that sampled loop, ROS-free: :class:`HoverSimulation` (zero-order-hold plant + the study's CETI
turbulence realisation), :class:`HoverSensors` (what ``plant_sim`` publishes of it: odometry,
IMU and acceleration in the ROS frames), :class:`DiscreteACAH` (Tustin-discretised control law)
and :func:`simulate_loop` (both in one process, for tests and for comparing with the study);
the nodes' timing of it: :class:`SampledRun` (stamp grid, end, exit code),
:class:`LockstepWatch` and :class:`InputTimeout` (a late or silent peer).
"""
from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.signal

from kinetosis_ros.contract import AXES, STANDARD_GRAVITY_MPS2, TURBULENCE_LEVELS
from kinetosis_ros.errors import InputError
from kinetosis_ros.flight import study
from kinetosis_ros.flight.turbulence import ceti_table
from kinetosis_ros.models.frames import (imu_from_body_state_scalar,
                                         quaternion_enu_flu_from_euler_scalar,
                                         rotation_enu_flu_scalar)


class DiscretePlant:
    """The hover plant sampled with a zero-order hold: ``x[k+1] = Ad x[k] + Bd (u[k] + d[k])``.

    Parameters
    ----------
    plant : kinetosis_ros.flight.plant.HoverPlant
        ``x' = A x + B u``; states u v w p q r phi theta psi (FRD, SI), controls in %.
    dt_s : float
        Sample interval, s.

    Notes
    -----
    ``Ad = e^(A dt)``, ``Bd = int_0^dt e^(A s) ds B`` from the exponential of the augmented
    matrix ``[[A, B], [0, 0]] dt`` (exact for inputs held over the interval).
    """

    def __init__(self, plant, dt_s):
        self.plant = plant
        self.dt_s = float(dt_s)
        n, m = plant.B.shape
        aug = np.zeros((n + m, n + m))
        aug[:n, :n], aug[:n, n:] = plant.A, plant.B
        phi = scipy.linalg.expm(aug * self.dt_s)
        self.Ad, self.Bd = phi[:n, :n], phi[:n, n:]

    def derivatives(self, x, u_total):
        """``A x + B u`` (state derivatives at the sample, for accelerations and the IMU)."""
        return self.plant.derivatives(x, u_total)

    def step(self, x, u_total):
        return self.Ad @ x + self.Bd @ u_total


class StudyTurbulence:
    """The CETI turbulence of the flight core's closed-loop study, one sample at a time.

    ``kinetosis_ros.flight.study.simulate_fmss`` integrates the CETI gust filters exactly
    (Van Loan) inside the closed loop, starting from trim (gusts 0 at t = 0), with the gust
    noise of a seed from its own stream (``study.gust_generator``), whatever the designs and
    chunks.  This class draws the same stream through the study's own discretisation, so a
    plant driven by it sees the study's turbulence realisation for a seed, for as long as it
    runs.

    Parameters
    ----------
    plant : HoverPlant
    level : str
        ``none``, ``light``, ``medium``, ``heavy``.
    dt_s : float
    seed : int
    scale : float
        Factor on the CETI gains.
    chunk_s : float
        How much turbulence is drawn at a time, s (the realisation does not depend on it).
    """

    def __init__(self, plant, level, dt_s, seed, scale=1.0, chunk_s=60.0):
        if level not in TURBULENCE_LEVELS:
            raise InputError(f"turbulence {level!r}: use one of {', '.join(TURBULENCE_LEVELS)}")
        self.off = level == "none" or scale == 0
        self.k = 0
        if self.off:
            return

        A_g, G_g, self._C = ceti_table(plant, level, scale).state_space()
        self._Phi, self._S_t = study.gust_discretization(A_g, G_g, dt_s)
        self._gust_increments = study.gust_increments
        self._rng = study.gust_generator(seed)
        self._chunk = max(1, int(round(chunk_s / dt_s)))
        self._g = np.zeros(self._Phi.shape[0])
        self._buffer = [self._C @ self._g]   # d_0 = 0: the study starts from trim

    def _extend(self):
        W = self._gust_increments(self._S_t, self._rng, self._chunk)
        for w in W:
            self._g = self._Phi @ self._g + w
            self._buffer.append(self._C @ self._g)

    def peek(self, ahead=0):
        """d_{k+ahead} (4,) in %, without advancing."""
        if self.off:
            return np.zeros(4)
        while len(self._buffer) <= ahead:
            self._extend()
        return self._buffer[ahead]

    def advance(self):
        """Move on to the next sample."""
        self.k += 1
        if not self.off:
            if len(self._buffer) < 2:
                self._extend()
            self._buffer.pop(0)


class HoverSimulation:
    """The plant side of the sampled loop: hover model + the study's CETI turbulence.

    Per sample ``k``: :meth:`derivatives` gives ``x'_k = A x_k + B (u_k + d_k)`` (for the IMU
    and accelerations); :meth:`advance` moves to ``x_k+1`` holding ``u_k`` and the gusts' mean
    ``(d_k + d_k+1)/2`` over the step (the study integrates the gusts exactly; holding their
    mean halves the error of holding ``d_k``).

    Parameters
    ----------
    plant : HoverPlant
    dt_s : float
    turbulence : str
        ``none``, ``light``, ``medium``, ``heavy``.
    seed : int
    scale : float
        Factor on the CETI gains.
    x0 : array (9,), optional
        Initial perturbation state (default trim).
    """

    def __init__(self, plant, dt_s, turbulence="medium", seed=1, scale=1.0, x0=None):
        self.discrete = DiscretePlant(plant, dt_s)
        self.turbulence = StudyTurbulence(plant, turbulence, dt_s, seed, scale)
        self.x = np.zeros(plant.n_states) if x0 is None else np.asarray(x0, float).copy()
        self.k = 0

    @property
    def dt_s(self):
        return self.discrete.dt_s

    def derivatives(self, u):
        return self.discrete.derivatives(self.x, u + self.turbulence.peek(0))

    def advance(self, u):
        d_mean = 0.5 * (self.turbulence.peek(0) + self.turbulence.peek(1))
        self.x = self.discrete.step(self.x, u + d_mean)
        self.turbulence.advance()
        self.k += 1
        return self.x


class HoverSensors:
    """The sensor streams of a :class:`HoverSimulation`, one sample at a time, in the ROS frames:
    ``base_link`` FLU in ``odom`` ENU (REP-103), specific force +g up at rest (REP-145).

    Per sample ``k``: :meth:`odometry` (of ``x_k``, before the input is known), then
    :meth:`motion` (IMU and acceleration, which depend on ``u_k``), then :meth:`advance` (to
    ``x_k+1``, the position integrated from the body velocity in ENU).
    """

    def __init__(self, sim):
        self.sim = sim
        self.position_enu = np.zeros(3)
        self.orientation_xyzw = None     # of x_k: set by odometry(), used by advance()

    @classmethod
    def lynx(cls, dt_s, turbulence="medium", seed=1, scale=1.0, x0=None):
        """The Westland Lynx in hover with the study's turbulence (the level is checked by
        :class:`StudyTurbulence`, the initial state here: InputError)."""
        from kinetosis_ros.flight.plant import westland_lynx_hover

        if x0 is not None and (len(x0) != 9 or not np.all(np.isfinite(x0))):
            raise InputError(f"initial_state needs 9 finite numbers, got {list(x0)}")
        return cls(HoverSimulation(westland_lynx_hover(), dt_s, turbulence, seed, scale, x0))

    def odometry(self):
        """``(position_enu, orientation_xyzw, linear_velocity_flu, angular_velocity_flu)``."""
        x = self.sim.x
        self.orientation_xyzw = quaternion_enu_flu_from_euler_scalar(x[6], x[7], x[8])
        return (self.position_enu, self.orientation_xyzw, (x[0], -x[1], -x[2]),   # FRD -> FLU
                (x[3], -x[4], -x[5]))

    def motion(self, u):
        """``((specific_force_flu, angular_velocity_flu, orientation_xyzw),
        (linear_acceleration_flu, angular_acceleration_flu))`` of sample k with input ``u``."""
        x = self.sim.x
        xdot = self.sim.derivatives(u)
        imu = imu_from_body_state_scalar(x, xdot, STANDARD_GRAVITY_MPS2)
        # Kinematic acceleration of base_link in base_link: v_b' + omega x v_b (gravity excluded).
        a_frd = xdot[0:3] + np.cross(x[3:6], x[0:3])
        return imu, ((a_frd[0], -a_frd[1], -a_frd[2]), (xdot[3], -xdot[4], -xdot[5]))

    def advance(self, u):
        """Move to ``x_k+1`` holding ``u``; returns False when the state is no longer finite."""
        x = self.sim.x
        R = rotation_enu_flu_scalar(self.orientation_xyzw)
        v_flu = (x[0], -x[1], -x[2])
        self.position_enu = self.position_enu + self.sim.dt_s * np.array(
            [sum(R[i][j] * v_flu[j] for j in range(3)) for i in range(3)])
        self.sim.advance(u)
        return bool(np.all(np.isfinite(self.sim.x)))


class LockstepWatch:
    """Lock-step's patience with a missing input, ROS-free: after ``resend_after_s`` without
    the answer to sample k its request goes out again (a restarted peer never saw it), after
    ``timeout_s`` the run gives up.  Times are wall-clock seconds (``time.monotonic``)."""

    def __init__(self, resend_after_s, timeout_s):
        self.resend_after_s = float(resend_after_s)
        self.timeout_s = float(timeout_s)
        self.since = None           # when the request for the current sample went out
        self._resent_after = 0.0

    def start(self, now):
        self.since, self._resent_after = now, 0.0

    def answered(self):
        self.since = None

    def poll(self, now):
        """``(resend, give_up, waited_s)`` at ``now``; nothing while no request is out."""
        if self.since is None:
            return False, False, 0.0
        waited = now - self.since
        resend = waited > self._resent_after + self.resend_after_s
        if resend:
            self._resent_after += self.resend_after_s
        return resend, waited > self.timeout_s, waited


class InputTimeout:
    """Real time's patience with a silent input, ROS-free: the input is stale once nothing came
    for ``timeout_s`` (wall-clock seconds, ``time.monotonic``); never before its first message
    (a peer not started yet is not a peer gone)."""

    def __init__(self, timeout_s):
        self.timeout_s = timeout_s
        self.last = None            # when the latest message came

    def heard(self, now):
        self.last = now

    def age(self, now):
        """Seconds since the latest message (None before the first)."""
        return None if self.last is None else now - self.last

    def stale(self, now):
        return self.last is not None and now - self.last > self.timeout_s

    def active(self, now):
        """Heard, and not stale: a message now is not a come-back."""
        return self.last is not None and not self.stale(now)


class SampledRun:
    """Where a sampled run is and how it ended, ROS-free: sample ``k`` on the stamp grid
    ``t0_ns + k * dt_ns`` (``t0_ns`` set when the run starts), ``n_samples`` for a run with a
    duration (0 = until stopped), and the process exit code of its end."""

    def __init__(self, rate_hz, duration_s):
        self.duration_s = duration_s
        self.dt_s = 1.0 / rate_hz
        self.dt_ns = int(round(self.dt_s * 1e9))
        self.n_samples = int(round(duration_s * rate_hz)) + 1 if duration_s else 0
        self.k = 0
        self.t0_ns = None
        self.done = False
        self.failed = None              # the reason the run failed
        self.interrupted_by = None      # the signal that cut a run with a duration short

    def stamp_ns(self, k):
        return self.t0_ns + k * self.dt_ns

    def advance(self):
        """Sample k is out: on to k + 1.  At the end of the duration the run is done: True."""
        self.k += 1
        if self.n_samples and self.k >= self.n_samples:
            self.done = True
            return True
        return False

    def fail(self, reason):
        self.failed, self.done = reason, True

    def interrupt(self, signum):
        """A stop signal before the end: True (and remembered) when the run had a duration."""
        if self.n_samples:
            self.interrupted_by = signum
        return bool(self.n_samples)

    @property
    def exit_code(self):
        """1: failed (diverged, lock-step input missing); 128 + signal (the shell's convention):
        a run with a duration interrupted before its end (``kinetosis graph`` tells it from a
        complete one, ``cli.graph.plant_failure``); else 0."""
        if self.failed:
            return 1
        if self.interrupted_by is not None:
            return 128 + int(self.interrupted_by)
        return 0


def simulate_loop(design, n_samples, dt_s, turbulence="medium", seed=1, scale=1.0):
    """The lock-step loop of plant_sim and acah_controller, in one process (no ROS).

    Returns states and state derivatives (n_samples, 9): what the graph publishes as Odometry /
    Imu, for tests and for comparing with the flight core's study.
    """
    sim = HoverSimulation(design.plant, dt_s, turbulence, seed, scale)
    law = DiscreteACAH(design, dt_s)
    states = np.empty((n_samples, sim.x.size))
    derivs = np.empty_like(states)
    for k in range(n_samples):
        u = law.step(sim.x, np.zeros(4))
        states[k], derivs[k] = sim.x, sim.derivatives(u)
        sim.advance(u)
    return states, derivs


class DiscreteACAH:
    """ACAH control law of one design, discretised for a sampled loop.

    ``e = r - y``, ``y = (w, phi, theta, psi) = C x``; per channel ``v_i = K_i(z) e_i`` with the
    design's PI/PID ``K_i(s)`` mapped by the bilinear (Tustin) transform; plant input
    ``u = M_d v + K_d x`` (Falb-Wolovich decoupling), controls in % of travel.

    Parameters
    ----------
    design : kinetosis_ros.flight.design.ACAHDesign
    dt_s : float
    gains : dict, optional
        Per axis (heave, roll, pitch, yaw) gains overriding the design's.
    """

    def __init__(self, design, dt_s, gains=None):
        self.design = design
        self.dt_s = float(dt_s)
        self.gains = dict(design.gains)
        self.gains.update(gains or {})
        blocks = []
        for axis in AXES:
            num, den = self.gains[axis].numerator_denominator()
            numd, dend, _ = scipy.signal.cont2discrete((num, den), self.dt_s, method="bilinear")
            blocks.append(scipy.signal.tf2ss(np.ravel(numd), np.ravel(dend)))
        self.Ac = scipy.linalg.block_diag(*[b[0] for b in blocks])
        self.Bc = scipy.linalg.block_diag(*[b[1] for b in blocks])
        self.Cc = scipy.linalg.block_diag(*[b[2] for b in blocks])
        self.Dc = scipy.linalg.block_diag(*[b[3] for b in blocks])
        dec = design.decoupling
        self.C, self.M_d, self.K_d = dec.C, dec.M_d, dec.K_d
        self.z = np.zeros(self.Ac.shape[0])

    def reset(self):
        self.z[:] = 0.0

    def step(self, x, r):
        """Controls (4,) in % for states ``x`` (9,) and command ``r`` (4,) = (w, phi, theta, psi)."""
        e = r - self.C @ x
        v = self.Cc @ self.z + self.Dc @ e
        self.z = self.Ac @ self.z + self.Bc @ e
        return self.M_d @ v + self.K_d @ x
