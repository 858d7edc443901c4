"""Frames, signs and the two input paths of the kinetosis model (SPEC §1).

=================  ===========================  ==========================================
frame              axes                         used for
=================  ===========================  ==========================================
body ``f`` (FRD)   x forward, y right, z down   rotorcraft states u v w p q r phi theta psi
head ``E``         x forward, y left, z up      every vector inside the kinetosis model
ROS ``base_link``  x forward, y left, z up      published/recorded messages (REP-103)
world NED / ENU    north-east-down / east-      Euler angles (NED) / ROS odom pose (ENU)
                   north-up
=================  ===========================  ==========================================

``E`` and ``base_link`` coincide: ``v_E = diag(1, -1, -1) v_f``.  Gravity seen in the head is
``g_E = R^T (0, 0, -g)``; small angles give ``(-g theta, -g phi, -g)``.  The model's
translational input is the perturbation specific force (accelerometer reading minus its level
1-g trim value) in ``E``.  Two paths produce the model inputs and must agree:

* state path: :func:`head_inputs_from_body_states` (rigid-body states and their derivatives);
* IMU path: :func:`head_inputs_from_imu` (REP-145 specific force, angular rate, orientation).

The array functions are vectorised: the last axis holds the vector components, everything in
front (batch, time) broadcasts.  The quaternion algebra and the FRD/NED -> FLU/ENU conversions
of flight logs follow them; last come the one-sample ``*_scalar`` versions of the nodes' hot
paths (plain floats; :func:`head_inputs_from_imu_scalar` compiled with numba), each tested equal
to its array version.  This is the only module that converts between frames.
"""
import math
from dataclasses import dataclass

import numpy as np

from kinetosis_ros.contract import STANDARD_GRAVITY_MPS2
from kinetosis_ros.errors import InputError
from kinetosis_ros.models.jit import njit, numba_wanted

E_FROM_FRD = np.diag([1.0, -1.0, -1.0])
"""Rotation body FRD -> head E / base_link FLU (its own inverse)."""
NED_FROM_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""Rotation world ENU -> world NED (its own inverse)."""

STATE_NAMES = ("u", "v", "w", "p", "q", "r", "phi", "theta", "psi")
"""Rigid-body state order used everywhere: body FRD velocities (m/s), rates (rad/s), Euler angles
(rad, ZYX, body FRD relative to NED)."""


@dataclass(frozen=True)
class HeadInputs:
    """Inputs of the kinetosis models, arrays of shape (..., T, 3).

    Attributes
    ----------
    a_head : perturbation specific force in the head frame E, m/s^2 (zero at level hover).
    omega_head : angular velocity in E, rad/s.
    gravity_head : gravity vector seen in E, m/s^2 (``(0, 0, -g)`` upright).
    euler_body : body Euler angles (phi, theta, psi), rad, FRD relative to NED (linear model).
    a_body : perturbation specific force in body FRD, m/s^2 (linear model, Eq. 15).
    """

    a_head: np.ndarray
    omega_head: np.ndarray
    gravity_head: np.ndarray
    euler_body: np.ndarray
    a_body: np.ndarray

    def __post_init__(self):
        shape = np.shape(self.a_head)
        for name in ("a_head", "omega_head", "gravity_head", "euler_body", "a_body"):
            value = getattr(self, name)
            if np.shape(value) != shape:
                raise InputError(f"HeadInputs.{name} has shape {np.shape(value)}, expected {shape}")
        if len(shape) < 2 or shape[-1] != 3:
            raise InputError(f"HeadInputs arrays must have shape (..., T, 3), got {shape}")

    @property
    def n_samples(self):
        return self.a_head.shape[-2]

    @property
    def batch_shape(self):
        return self.a_head.shape[:-2]

    def take(self, index):
        """The inputs at time index/slice ``index`` (keeps the time axis)."""
        if isinstance(index, (int, np.integer)):
            index = slice(index, index + 1 if index != -1 else None)
        return HeadInputs(*(getattr(self, n)[..., index, :] for n in _FIELDS))

    def check_finite(self, what="inputs"):
        """Raise InputError naming the first field and sample that is NaN or infinite."""
        for name in _FIELDS:
            value = getattr(self, name)
            if np.isfinite(_distinct_elements(value)).all():
                continue
            bad = ~np.isfinite(value)
            if bad.any():
                sample = np.argwhere(bad.any(axis=-1))[0]
                raise InputError(
                    f"{what}: {name} has {int(bad.any(axis=-1).sum())} non-finite sample(s); "
                    f"first at index {tuple(int(i) for i in sample)}"
                )


_FIELDS = ("a_head", "omega_head", "gravity_head", "euler_body", "a_body")


def _distinct_elements(value):
    """``value`` without the axes it is broadcast along (stride 0): the same elements once
    (a cabin's seats share their rates and gravity: checking them once per seat was waste)."""
    value = np.asarray(value)
    if 0 not in value.strides:
        return value
    return value[tuple(slice(0, 1) if stride == 0 else slice(None) for stride in value.strides)]


def norm3(v):
    """Euclidean norm over the last axis of (..., 3) vectors: ``np.linalg.norm(v, axis=-1)``
    bit for bit (its ``add.reduce`` sums ``x0^2 + x1^2`` then ``+ x2^2``, as here), without
    the reduction loop over a length-3 axis that costs it ~3x (a cabin's seats feel it)."""
    v = np.asarray(v, dtype=float)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.sqrt(x * x + y * y + z * z)


def head_from_body(vector_frd):
    """Vector(s) in body FRD -> head E (= base_link FLU): flip y and z."""
    vector_frd = np.asarray(vector_frd, dtype=float)
    # negate all, then put x back: exact, and 2-5x faster than a broadcast multiply by
    # (1, -1, -1), whose inner loop is three elements long
    flipped = np.negative(vector_frd)
    flipped[..., 0] = vector_frd[..., 0]
    return flipped


body_from_head = head_from_body
"""E -> FRD is the same sign flip."""


def specific_force_head(a_head, g=STANDARD_GRAVITY_MPS2):
    """Accelerometer reading in E (m/s^2, ``+g`` on z at rest) from the perturbation specific
    force ``a_head`` (the reading minus its level 1-g trim, SPEC §1): ``a_head + (0, 0, g)``."""
    return np.asarray(a_head, dtype=float) + np.array([0.0, 0.0, g])


def omega_head_from_body_rates(pqr_frd):
    """Body rates (p, q, r) FRD, rad/s -> ``omega_E = (p, -q, -r)``."""
    return head_from_body(pqr_frd)


def gravity_body_from_euler(phi, theta, g=STANDARD_GRAVITY_MPS2):
    """Gravity vector in body FRD, m/s^2, for Euler angles phi, theta (rad, FRD rel. NED)."""
    phi = np.asarray(phi, dtype=float)
    theta = np.asarray(theta, dtype=float)
    return g * np.stack(
        [-np.sin(theta), np.sin(phi) * np.cos(theta), np.cos(phi) * np.cos(theta)], axis=-1
    )


def gravity_head_from_euler(phi, theta, g=STANDARD_GRAVITY_MPS2):
    """Gravity seen in the head, ``g_E = R_E^T (0, 0, -g)``, m/s^2; small angles:
    ``(-g theta, -g phi, -g)`` (SPEC §1)."""
    return head_from_body(gravity_body_from_euler(phi, theta, g))


def gravity_head_from_rates(omega_head, dt,
                            gravity_head_0=(0.0, 0.0, -STANDARD_GRAVITY_MPS2)):
    """Integrate Eq. 3, ``dg/dt = -omega x g``, over uniformly sampled rates (..., T, 3).

    For data with angular rates but no attitude.  The step is an exact rotation per sample
    (Rodrigues, midpoint rate), so |g| is preserved.

    Returns
    -------
    ndarray (..., T, 3): g_E at every sample, the first being ``gravity_head_0``.
    """
    omega = np.asarray(omega_head, dtype=float)
    g = np.empty_like(omega)
    g[..., 0, :] = gravity_head_0
    mid = 0.5 * (omega[..., 1:, :] + omega[..., :-1, :])
    for k in range(mid.shape[-2]):  # a rotation composition: inherently sequential, cheap
        g[..., k + 1, :] = _rotate(g[..., k, :], -mid[..., k, :] * dt)
    return g


def _rotate(vector, rotation_vector):
    """Rotate ``vector`` by the rotation vector (axis * angle), Rodrigues' formula."""
    angle = np.linalg.norm(rotation_vector, axis=-1, keepdims=True)
    safe = np.where(angle > 1e-12, angle, 1.0)
    axis = rotation_vector / safe
    cos, sin = np.cos(angle), np.sin(angle)
    cross = np.cross(axis, vector)
    dot = np.sum(axis * vector, axis=-1, keepdims=True)
    rotated = vector * cos + cross * sin + axis * dot * (1.0 - cos)
    return np.where(angle > 1e-12, rotated, vector + np.cross(rotation_vector, vector))


def specific_force_body(states, state_derivatives, g=STANDARD_GRAVITY_MPS2):
    """Specific force (accelerometer reading) in body FRD, m/s^2, from rigid-body states.

    ``s_f = d(v_b)/dt + omega x v_b - g_b``: exact rigid-body kinematics; at hover, linearised,
    it reduces to SPEC's ``(udot + g theta, vdot - g phi, wdot - g)``.

    Parameters
    ----------
    states, state_derivatives : array (..., 9)
        ``u v w p q r phi theta psi`` (m/s, rad/s, rad) and their time derivatives.
    """
    x = np.asarray(states, dtype=float)
    xdot = np.asarray(state_derivatives, dtype=float)
    velocity, rates = x[..., 0:3], x[..., 3:6]
    return xdot[..., 0:3] + np.cross(rates, velocity) - gravity_body_from_euler(x[..., 6], x[..., 7], g)


def perturbation_specific_force_body(states, state_derivatives, g=STANDARD_GRAVITY_MPS2):
    """Specific force minus its level-hover trim ``(0, 0, -g)``, body FRD, m/s^2 (Eq. 15 input)."""
    return specific_force_body(states, state_derivatives, g) + np.array([0.0, 0.0, g])


def _check_state_array(name, value, width):
    value = np.asarray(value, dtype=float)
    if value.ndim < 2 or value.shape[-1] != width:
        raise InputError(f"{name} must have shape (..., T, {width}), got {value.shape}")
    return value


def head_inputs_from_body_states(states, state_derivatives, g=STANDARD_GRAVITY_MPS2):
    """Model inputs from rigid-body states (the state path of SPEC §1).

    Parameters
    ----------
    states : array (..., T, 9)
        ``u v w p q r phi theta psi`` in body FRD (m/s, rad/s) and Euler angles rel. NED (rad).
    state_derivatives : array (..., T, 9)
        Their time derivatives (for a linear plant: ``A x + B u``).

    Returns
    -------
    HeadInputs
    """
    x = _check_state_array("states", states, 9)
    xdot = _check_state_array("state_derivatives", state_derivatives, 9)
    if x.shape != xdot.shape:
        raise InputError(f"states {x.shape} and state_derivatives {xdot.shape} differ in shape")
    for name, value in (("states", x), ("state_derivatives", xdot)):
        bad = ~np.isfinite(value).all(axis=-1)
        if bad.any():
            first = tuple(int(i) for i in np.argwhere(bad)[0])
            raise InputError(f"{name}: {int(bad.sum())} non-finite sample(s), first at index {first}")
    a_body = perturbation_specific_force_body(x, xdot, g)
    return HeadInputs(
        a_head=head_from_body(a_body),
        omega_head=omega_head_from_body_rates(x[..., 3:6]),
        gravity_head=gravity_head_from_euler(x[..., 6], x[..., 7], g),
        euler_body=x[..., 6:9].copy(),
        a_body=a_body,
    )


def head_inputs_linear_map(g=STANDARD_GRAVITY_MPS2):
    """Matrix (9, 18) from ``[x, x']`` (body states u v w p q r phi theta psi and their
    derivatives) to the head inputs ``[a_E, omega_E, g_E - (0, 0, -g)]`` linearised at level
    hover: :func:`head_inputs_from_body_states` to first order (``a_f = (u' + g theta,
    v' - g phi, w')``, ``g_E = (-g theta, -g phi, -g)``).  For covariance (Lyapunov) analyses of
    linear loops; the nonlinear path is the reference (tested to first order)."""
    M = np.zeros((9, 18))
    a_body = np.zeros((3, 18))
    a_body[:, 9:12] = np.eye(3)                 # u' v' w'
    a_body[0, 7] = g                            # + g theta
    a_body[1, 6] = -g                           # - g phi
    M[0:3] = E_FROM_FRD @ a_body
    M[3:6, 3:6] = E_FROM_FRD                    # omega_E = (p, -q, -r)
    g_body = np.zeros((3, 18))
    g_body[0, 7] = -g                           # g_f ~ g (-theta, phi, 1)
    g_body[1, 6] = g
    M[6:9] = E_FROM_FRD @ g_body
    return M


# --- quaternions (x, y, z, w), Hamilton convention, as in geometry_msgs/Quaternion -----------

def rotation_matrix_from_quaternion(q_xyzw):
    """Rotation matrices (..., 3, 3) from unit quaternions (..., 4) in (x, y, z, w) order.

    Raises InputError for quaternions far from unit norm (e.g. an all-zero "no orientation").
    """
    q = np.asarray(q_xyzw, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(~np.isfinite(norm)) or np.any(np.abs(norm - 1.0) > 1e-3):
        bad = int(np.sum(~np.isfinite(norm) | (np.abs(norm - 1.0) > 1e-3)))
        raise InputError(f"{bad} orientation quaternion(s) are not unit quaternions (|q| != 1)")
    x, y, z, w = np.moveaxis(q / norm, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quaternion_from_rotation_matrix(R):
    """Unit quaternions (..., 4) (x, y, z, w), w >= 0, from rotation matrices (..., 3, 3).

    Shepperd's method: build the quaternion from the largest of w, x, y, z, so that it stays
    accurate for every rotation (including half turns).
    """
    R = np.asarray(R, dtype=float)
    m = R.reshape(-1, 3, 3)
    trace = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    candidates = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], trace], axis=-1)
    pick = np.argmax(candidates, axis=-1)
    q = np.empty((m.shape[0], 4))
    d = (m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1])
    for i, sel in ((0, pick == 0), (1, pick == 1), (2, pick == 2), (3, pick == 3)):
        if not sel.any():
            continue
        if i == 3:
            r = np.sqrt(1.0 + trace[sel])
            q[sel] = np.stack([d[0][sel] / (2 * r), d[1][sel] / (2 * r), d[2][sel] / (2 * r), r / 2], -1)
            continue
        j, k = (i + 1) % 3, (i + 2) % 3
        r = np.sqrt(1.0 + m[sel, i, i] - m[sel, j, j] - m[sel, k, k])
        comp = np.empty((int(sel.sum()), 4))
        comp[:, i] = r / 2
        comp[:, j] = (m[sel, j, i] + m[sel, i, j]) / (2 * r)
        comp[:, k] = (m[sel, k, i] + m[sel, i, k]) / (2 * r)
        comp[:, 3] = d[i][sel] / (2 * r)
        q[sel] = comp
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return q.reshape(R.shape[:-2] + (4,))


def rotation_ned_frd_from_euler(phi, theta, psi):
    """R_ned<-frd (..., 3, 3) for ZYX Euler angles (rad)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    return np.stack(
        [
            np.stack([ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp], -1),
            np.stack([ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp], -1),
            np.stack([-st, sf * ct, cf * ct], -1),
        ],
        -2,
    )


def euler_from_rotation_ned_frd(R):
    """ZYX Euler angles (phi, theta, psi), rad, from R_ned<-frd (..., 3, 3)."""
    phi = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    theta = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    psi = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([phi, theta, psi], axis=-1)


def quaternion_enu_flu_from_euler(phi, theta, psi):
    """ROS orientation (base_link FLU in world ENU, x y z w) from FRD/NED Euler angles (rad)."""
    R_enu_flu = NED_FROM_ENU @ rotation_ned_frd_from_euler(phi, theta, psi) @ E_FROM_FRD
    return quaternion_from_rotation_matrix(R_enu_flu)


def euler_from_quaternion_enu_flu(q_xyzw):
    """FRD/NED Euler angles (phi, theta, psi), rad, from a ROS orientation (FLU in ENU)."""
    R_ned_frd = NED_FROM_ENU @ rotation_matrix_from_quaternion(q_xyzw) @ E_FROM_FRD
    return euler_from_rotation_ned_frd(R_ned_frd)


def head_inputs_from_imu(specific_force_flu, angular_velocity_flu, orientation_xyzw,
                         g=STANDARD_GRAVITY_MPS2):
    """Model inputs from IMU samples (the IMU path of SPEC §1).

    Parameters
    ----------
    specific_force_flu : array (..., T, 3)
        ``sensor_msgs/Imu.linear_acceleration``, m/s^2, base_link FLU, REP-145 (reads +g up at
        rest).
    angular_velocity_flu : array (..., T, 3)
        ``sensor_msgs/Imu.angular_velocity``, rad/s, FLU.
    orientation_xyzw : array (..., T, 4)
        ``sensor_msgs/Imu.orientation``: base_link FLU relative to world ENU.

    Returns
    -------
    HeadInputs
    """
    s = _check_state_array("specific_force_flu", specific_force_flu, 3)
    omega = _check_state_array("angular_velocity_flu", angular_velocity_flu, 3)
    q = _check_state_array("orientation_xyzw", orientation_xyzw, 4)
    if not (s.shape == omega.shape == q.shape[:-1] + (3,)):
        raise InputError(
            f"IMU arrays disagree in shape: specific force {s.shape}, angular velocity "
            f"{omega.shape}, orientation {q.shape}"
        )
    if s.ndim == 2 and numba_wanted():
        compiled = _head_inputs_from_imu_compiled(s, omega, q, g)
        if compiled is not None:
            return compiled
    for name, value in (("specific force", s), ("angular velocity", omega), ("orientation", q)):
        if not np.all(np.isfinite(value)):
            raise InputError(f"IMU {name} has {int((~np.isfinite(value)).any(-1).sum())} non-finite sample(s)")
    R_enu_flu = rotation_matrix_from_quaternion(q)
    a_head = s - np.array([0.0, 0.0, g])
    gravity_head = np.einsum("...ji,j->...i", R_enu_flu, np.array([0.0, 0.0, -g]))
    euler = euler_from_rotation_ned_frd(NED_FROM_ENU @ R_enu_flu @ E_FROM_FRD)
    return HeadInputs(
        a_head=a_head,
        omega_head=omega,
        gravity_head=gravity_head,
        euler_body=euler,
        a_body=body_from_head(a_head),
    )


def _head_inputs_from_imu_compiled(s, omega, q, g):
    """:func:`head_inputs_from_imu` for one (T, 3) series, one compiled pass over the samples
    (:func:`head_inputs_from_imu_scalar` per sample: ~10x fewer passes over memory than the
    numpy path, which scoring long bags feels).  None when a sample is non-finite or a
    quaternion not of unit norm: the numpy path then names the problem."""
    n = s.shape[0]
    out = np.empty((5, n, 3))
    # any strides: the scorer passes column slices of its (T, 10) samples, copied for nothing
    if not _head_inputs_kernel(np.asarray(s, dtype=float), np.asarray(omega, dtype=float),
                               np.asarray(q, dtype=float), float(g), out):
        return None
    return HeadInputs(a_head=out[0], omega_head=out[1], gravity_head=out[2],
                      euler_body=out[3], a_body=out[4])


@njit(cache=True, signature="b1(f8[:, :], f8[:, :], f8[:, :], f8, f8[:, :, ::1])")
def _head_inputs_kernel(s, omega, q, g, out):
    """Fill ``out`` (5, T, 3) = a_head, omega_head, gravity_head, euler_body, a_body; False
    (``out`` incomplete) at the first non-finite sample or non-unit quaternion (|q| - 1 > 1e-3,
    the tolerance of :func:`rotation_matrix_from_quaternion`)."""
    u9 = np.empty(9)
    for t in range(s.shape[0]):
        qx, qy, qz, qw = q[t, 0], q[t, 1], q[t, 2], q[t, 3]
        norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if not abs(norm - 1.0) <= 1e-3:          # also false for NaN
            return False
        for k in range(3):
            if not (math.isfinite(s[t, k]) and math.isfinite(omega[t, k])):
                return False
        a_body, euler = head_inputs_from_imu_scalar(s[t, 0], s[t, 1], s[t, 2], omega[t, 0],
                                                    omega[t, 1], omega[t, 2], qx, qy, qz, qw,
                                                    g, u9)
        for k in range(3):
            out[0, t, k] = u9[k]
            out[1, t, k] = u9[3 + k]
            out[2, t, k] = u9[6 + k]
            out[3, t, k] = euler[k]
            out[4, t, k] = a_body[k]
    return True


def head_inputs_from_rates(specific_force_flu, angular_velocity_flu, dt, gravity_head_0=None,
                           g=STANDARD_GRAVITY_MPS2):
    """Model inputs from IMU samples without orientation: gravity tracked from the rates.

    The gravity seen in the head follows Eq. 3 (:func:`gravity_head_from_rates`) from
    ``gravity_head_0``, by default opposite the first specific-force sample, scaled to ``g``
    (the head is taken to be at rest then).  Euler angles (for the linear model) come from the
    gravity direction; the heading is not observable and is 0.

    Parameters
    ----------
    specific_force_flu, angular_velocity_flu : array (T, 3)
        Accelerometer reading (m/s^2, +g up at rest) and angular velocity (rad/s), base_link FLU.
    dt : float
        Sample interval, s.
    gravity_head_0 : array (3,), optional
        Gravity seen in E at the first sample, m/s^2.
    """
    s = _check_state_array("specific_force_flu", specific_force_flu, 3)
    omega = _check_state_array("angular_velocity_flu", angular_velocity_flu, 3)
    if s.shape != omega.shape:
        raise InputError(f"specific force {s.shape} and angular velocity {omega.shape} differ in shape")
    if gravity_head_0 is None:
        first = s[..., 0, :]
        norm = np.linalg.norm(first, axis=-1, keepdims=True)
        if np.any(~(norm > 1e-6)):
            raise InputError("the first specific-force sample is zero: no gravity direction to start from")
        gravity_head_0 = -g * first / norm
    gravity = gravity_head_from_rates(omega, dt, gravity_head_0=gravity_head_0)
    # g_E = g (-sin th, -sin ph cos th, -cos ph cos th) (gravity_head_from_euler)
    g_norm = np.linalg.norm(gravity, axis=-1)
    theta = np.arcsin(np.clip(-gravity[..., 0] / g_norm, -1.0, 1.0))
    phi = np.arctan2(-gravity[..., 1], -gravity[..., 2])
    a_head = s - np.array([0.0, 0.0, g])
    return HeadInputs(a_head=a_head, omega_head=omega, gravity_head=gravity,
                      euler_body=np.stack([phi, theta, np.zeros_like(phi)], axis=-1),
                      a_body=body_from_head(a_head))


def imu_from_body_states(states, state_derivatives, g=STANDARD_GRAVITY_MPS2):
    """What an ideal IMU at the head reads for rigid-body motion (the inverse of the IMU path).

    Returns ``(specific_force_flu, angular_velocity_flu, orientation_xyzw)``, REP-145 conventions;
    used by the plant simulator to publish ``sensor_msgs/Imu`` and by tests of the two paths.
    """
    x = np.asarray(states, dtype=float)
    s_frd = specific_force_body(x, state_derivatives, g)
    return (
        head_from_body(s_frd),
        head_from_body(x[..., 3:6]),
        quaternion_enu_flu_from_euler(x[..., 6], x[..., 7], x[..., 8]),
    )


# ---------------------------------------------------------------------------------------------
# Quaternion algebra and the aerospace (FRD/NED) -> ROS (FLU/ENU) conversions of flight logs.
#
# Quaternions are ``(x, y, z, w)`` (ROS order), Hamilton product, and ``q_a_b`` rotates vectors
# given in frame ``b`` into frame ``a``: ``v_a = R(q_a_b) v_b``.  Flight logs (PX4 ULog,
# ArduPilot DataFlash) use body FRD and world NED; an attitude ``q_ned_frd`` (PX4's
# ``vehicle_attitude.q``) becomes ``q_enu_flu = q_enu_ned * q_ned_frd * q_frd_flu``.  An
# accelerometer's specific force and a gyro's rate transform as plain body vectors (FLU <- FRD):
# level at rest an FRD accelerometer reads ``(0, 0, -g)`` and the FLU one ``(0, 0, +g)``
# (REP-145).
# ---------------------------------------------------------------------------------------------
_S = np.sqrt(0.5)
Q_FRD_FLU = np.array([1.0, 0.0, 0.0, 0.0])  # pi about x (its own inverse up to sign)
Q_ENU_NED = np.array([_S, _S, 0.0, 0.0])  # pi about (1, 1, 0)/sqrt(2)


def quaternion_multiply(q1, q2):
    """Hamilton product ``q1 * q2`` of ``(..., 4)`` arrays in ``(x, y, z, w)`` order."""
    q1, q2 = np.asarray(q1, float), np.asarray(q2, float)
    x1, y1, z1, w1 = np.moveaxis(q1, -1, 0)
    x2, y2, z2, w2 = np.moveaxis(q2, -1, 0)
    return np.stack([
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
    ], axis=-1)


def quaternion_normalize(q):
    q = np.asarray(q, float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quaternion_rotate(q, v):
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``: ``R(q) v``."""
    q, v = np.asarray(q, float), np.asarray(v, float)
    u, w = q[..., :3], q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quaternion_conjugate(q):
    q = np.asarray(q, float)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quaternion_make_continuous(q, reference=None):
    """Flip signs so consecutive quaternions (axis -2 is time) lie in the same hemisphere.

    ``q`` and ``-q`` are the same rotation; interpolating between them goes through zero.
    ``reference`` (4,) is the sample before ``q[0]`` (streaming chunk boundary).
    """
    q = np.array(q, dtype=float, copy=True)
    if q.shape[-2] == 0:
        return q
    prev = np.concatenate([q[..., :1, :] if reference is None else
                           np.asarray(reference, float)[..., None, :], q[..., :-1, :]], axis=-2)
    # Sign of each step relative to its predecessor, accumulated along time.
    step = np.where(np.sum(q * prev, axis=-1) < 0.0, -1.0, 1.0)
    return q * np.cumprod(step, axis=-1)[..., None]


def quaternion_from_euler_zyx(roll, pitch, yaw):
    """``(x, y, z, w)`` of the aerospace Z-Y-X (yaw, pitch, roll) Euler sequence.

    With roll/pitch/yaw of a body FRD frame relative to NED this is ``q_ned_frd``.
    """
    roll, pitch, yaw = (np.asarray(a, float) for a in (roll, pitch, yaw))
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack([
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ], axis=-1)


def euler_zyx_from_quaternion(q):
    """Inverse of :func:`quaternion_from_euler_zyx`: ``(roll, pitch, yaw)`` arrays, rad."""
    x, y, z, w = np.moveaxis(np.asarray(q, float), -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def vector_flu_from_frd(v_frd):
    """Body vector FRD -> FLU: ``(x, -y, -z)``."""
    return np.asarray(v_frd, float) @ E_FROM_FRD.T


def vector_enu_from_ned(v_ned):
    """World vector NED -> ENU: ``(y, x, -z)``."""
    return np.asarray(v_ned, float) @ NED_FROM_ENU.T


def quaternion_enu_flu_from_ned_frd(q_ned_frd_xyzw):
    """Attitude FRD->NED (``(x, y, z, w)``) -> attitude FLU->ENU (``(x, y, z, w)``)."""
    q = quaternion_multiply(Q_ENU_NED, quaternion_multiply(q_ned_frd_xyzw, Q_FRD_FLU))
    return quaternion_normalize(q)


def wxyz_to_xyzw(q_wxyz):
    """PX4/ArduPilot quaternion order ``(w, x, y, z)`` -> ROS ``(x, y, z, w)``."""
    q = np.asarray(q_wxyz, float)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def specific_force_flu_from_accel(accel, accel_in_world, orientation_xyzw,
                                  g=STANDARD_GRAVITY_MPS2):
    """Ideal-IMU specific force in FLU from kinematic acceleration (FLU, or ENU where
    ``accel_in_world``) and the orientation FLU->ENU: ``s = a_flu - R^T (0, 0, -g)``.

    Arrays: ``accel`` (N, 3), ``accel_in_world`` (N,) bool, ``orientation_xyzw`` (N, 4).
    """
    q = np.asarray(orientation_xyzw, float)
    a = np.asarray(accel, float)
    q_inv = quaternion_conjugate(q)
    a_flu = np.where(np.asarray(accel_in_world, bool)[:, None], quaternion_rotate(q_inv, a), a)
    gravity_flu = quaternion_rotate(q_inv, np.broadcast_to([0.0, 0.0, -g], a.shape))
    return a_flu - gravity_flu


# ---------------------------------------------------------------------------------------------
# One-sample versions for the per-sample hot paths of the nodes: the vectorised functions
# above written out for scalars (numpy's per-call overhead on 3-vectors costs more than the
# arithmetic).  test_models_frames compares every one with its array version.
# ---------------------------------------------------------------------------------------------
Q_ENU_NED_SCALAR = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)
Q_FRD_FLU_SCALAR = (1.0, 0.0, 0.0, 0.0)


def quaternion_multiply_scalar(a, b):
    """Hamilton product of two (x, y, z, w) tuples (= :func:`quaternion_multiply`)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)




def quaternion_enu_flu_from_euler_scalar(phi, theta, psi):
    """ROS orientation (x, y, z, w), w >= 0, of base_link FLU in ENU from ZYX Euler angles (rad)
    of the FRD body in NED (= models.frames.quaternion_enu_flu_from_euler for one sample)."""
    cf, sf = math.cos(0.5 * phi), math.sin(0.5 * phi)
    ct, st = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cp, sp = math.cos(0.5 * psi), math.sin(0.5 * psi)
    q_ned_frd = (sf * ct * cp - cf * st * sp, cf * st * cp + sf * ct * sp,
                 cf * ct * sp - sf * st * cp, cf * ct * cp + sf * st * sp)
    q = quaternion_multiply_scalar(quaternion_multiply_scalar(Q_ENU_NED_SCALAR, q_ned_frd),
                                   Q_FRD_FLU_SCALAR)
    return tuple(-c for c in q) if q[3] < 0 else q


def rotation_enu_flu_scalar(q):
    """Rows of R_enu<-flu (3 tuples) of a quaternion (x, y, z, w), normalised first."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    x, y, z, w = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
            (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
            (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))


def euler_from_quaternion_enu_flu_scalar(q):
    """(phi, theta, psi) of the FRD body in NED from a ROS orientation (FLU in ENU)."""
    r = rotation_enu_flu_scalar(q)
    # R_ned_frd = NED_FROM_ENU R E_FROM_FRD: rows (R1, R0, -R2), columns 1 and 2 negated.
    return (math.atan2(r[2][1], r[2][2]), math.asin(min(1.0, max(-1.0, r[2][0]))),
            math.atan2(r[0][0], r[1][0]))


def body_state_from_odometry_scalar(linear_flu, angular_flu, orientation_xyzw):
    """Odometry (REP-103: body twist FLU, orientation FLU in ENU) -> FRD states
    u v w p q r phi theta psi (SI), one sample."""
    v, w = linear_flu, angular_flu
    return np.array([v[0], -v[1], -v[2], w[0], -w[1], -w[2],
                     *euler_from_quaternion_enu_flu_scalar(orientation_xyzw)])


def imu_from_body_state_scalar(x, xdot, g=STANDARD_GRAVITY_MPS2):
    """Ideal IMU (specific force FLU, angular velocity FLU, orientation) for one sample.

    ``s_f = v_b' + omega x v_b - g_b`` in FRD, then FLU (= models.frames.imu_from_body_states).
    """
    u, v, w, p, q, r, phi, theta, psi = (float(c) for c in x)
    ud, vd, wd = float(xdot[0]), float(xdot[1]), float(xdot[2])
    gx = -g * math.sin(theta)
    gy = g * math.sin(phi) * math.cos(theta)
    gz = g * math.cos(phi) * math.cos(theta)
    s_frd = (ud + (q * w - r * v) - gx, vd + (r * u - p * w) - gy, wd + (p * v - q * u) - gz)
    return ((s_frd[0], -s_frd[1], -s_frd[2]), (p, -q, -r),
            quaternion_enu_flu_from_euler_scalar(phi, theta, psi))


def specific_force_flu_from_accel_scalar(accel_flu, orientation_xyzw,
                                         g=STANDARD_GRAVITY_MPS2):
    """What an IMU reads, ``s = a - R^T (0, 0, -g)``, from base_link's kinematic acceleration
    (one sample; = :func:`specific_force_flu_from_accel` with the acceleration in FLU).

    ``accel_flu`` is the inertial acceleration expressed in base_link (gravity excluded, as on
    ``geometry_msgs/AccelStamped`` from a state estimator); ``orientation_xyzw`` FLU in ENU.
    """
    R_enu_flu = rotation_matrix_from_quaternion(orientation_xyzw)
    return np.asarray(accel_flu, float) - R_enu_flu.T @ np.array([0.0, 0.0, -g])


@njit(cache=True)
def head_inputs_from_imu_scalar(s0, s1, s2, w0, w1, w2, qx, qy, qz, qw, g, u9):
    """One IMU sample (FLU specific force, FLU rates, FLU->ENU quaternion xyzw) -> ``u9`` (9,) =
    [a_head, omega_head, gravity_head] in place; returns ``(a_body FRD (3), euler_body (3))``.

    The single-quaternion form of :func:`head_inputs_from_imu`, compiled: the live estimator's
    hot path (models.online) calls it inside its own compiled kernel.
    """
    inv = 1.0 / math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    qx, qy, qz, qw = qx * inv, qy * inv, qz * inv, qw * inv
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r10 = 2.0 * (qx * qy + qz * qw)
    r20 = 2.0 * (qx * qz - qy * qw)
    r21 = 2.0 * (qy * qz + qx * qw)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    u9[0], u9[1], u9[2] = s0, s1, s2 - g              # a_E = s - (0, 0, g)
    u9[3], u9[4], u9[5] = w0, w1, w2
    u9[6], u9[7], u9[8] = -g * r20, -g * r21, -g * r22   # g_E = R^T (0, 0, -g)
    # R_ned_frd = NED_FROM_ENU R E_FROM_FRD: rows (R1, R0, -R2), columns 1 and 2 negated.
    euler = (math.atan2(r21, r22), math.asin(min(1.0, max(-1.0, r20))), math.atan2(r00, r10))
    a_body = (u9[0], -u9[1], -u9[2])
    return a_body, euler
