"""Synthetic rigid-body motion with analytic derivatives, for tests of the input paths."""
import numpy as np

from kinetosis_ros.models.frames import imu_from_body_states


def sine_motion(t, components, seed=0):
    """States (T, 9) and exact derivatives (T, 9) built from sums of sines.

    ``components`` maps a state index (0..8: u v w p q r phi theta psi) to a list of
    (amplitude, frequency_hz) pairs; random phases from ``seed``.  The Euler angles are driven
    directly and the body rates made kinematically consistent with them, so that the state path
    (Euler angles + body rates) and the IMU path (orientation + gyro) see the same motion.
    """
    rng = np.random.default_rng(seed)
    x = np.zeros((t.size, 9))
    xdot = np.zeros((t.size, 9))
    for index, terms in components.items():
        for amplitude, f in terms:
            w = 2 * np.pi * f
            phase = rng.uniform(0, 2 * np.pi)
            x[:, index] += amplitude * np.sin(w * t + phase)
            xdot[:, index] += amplitude * w * np.cos(w * t + phase)
    phi, theta = x[:, 6], x[:, 7]
    dphi, dtheta, dpsi = xdot[:, 6], xdot[:, 7], xdot[:, 8]
    # Body rates from Euler rates (ZYX): p = phi' - psi' sin(theta), etc.
    x[:, 3] = dphi - dpsi * np.sin(theta)
    x[:, 4] = dtheta * np.cos(phi) + dpsi * np.sin(phi) * np.cos(theta)
    x[:, 5] = -dtheta * np.sin(phi) + dpsi * np.cos(phi) * np.cos(theta)
    # Their derivatives by central differences of the analytic rates (smooth, fine enough).
    for i in (3, 4, 5):
        xdot[:, i] = np.gradient(x[:, i], t)
    return x, xdot


def pitch_and_heave_motion(n, dt=0.01, t0_ns=5_000_000_000):
    """An ideal IMU on a body pitching 0.15 rad at 0.25 Hz while heaving 1 m/s^2 at 0.2 Hz."""
    t = np.arange(n) * dt
    wp, wh = 2 * np.pi * 0.25, 2 * np.pi * 0.2
    x = np.zeros((n, 9))
    xdot = np.zeros((n, 9))
    x[:, 7] = 0.15 * np.sin(wp * t)                  # theta
    x[:, 4] = 0.15 * wp * np.cos(wp * t)             # q = theta_dot
    xdot[:, 7] = x[:, 4]
    xdot[:, 4] = -0.15 * wp**2 * np.sin(wp * t)
    x[:, 2] = -1.0 / wh * np.cos(wh * t)             # w with w_dot = sin
    xdot[:, 2] = np.sin(wh * t)
    s, w, q = imu_from_body_states(x, xdot)
    return t0_ns + (np.arange(n) * dt * 1e9).round().astype(np.int64), s, w, q
