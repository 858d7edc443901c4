"""Semicircular canals and their internal model: the part both 6-DOF SVC models share.

Both the paper's model (:mod:`~kinetosis_ros.models.svc_nonlinear`) and IN1
(:mod:`~kinetosis_ros.models.svc_in1`) use the same canal transfer function and the same
internal canal model (Kamiji et al. 2007; Inoue, Liu & Wada 2023), per head axis:

* canals, Eq. 5 of the paper: ``omega_s = tau_d tau_a s^2 / ((tau_d s + 1)(tau_a s + 1)) omega``,
  in controllable form ``xi1' = xi2``, ``xi2' = omega_s``,
  ``omega_s = omega - (tau_d + tau_a)/(tau_d tau_a) xi2 - xi1/(tau_d tau_a)``;
* internal canal model, Eq. 6: ``omega_hat = K_omega omega + K_omegac (omega_s - omega_hat_s)``
  with ``omega_hat_s = tau_d s/(tau_d s + 1) omega_hat = omega_hat - z``,
  ``z' = (omega_hat - z)/tau_d``; solved for ``omega_hat``:
  ``omega_hat = (K_omega omega + K_omegac (omega_s + z)) / (1 + K_omegac)``.

The MATLAB reference of IN1 writes the internal canal with ``x_hscc = -z``; the models differ
in which rate turns the internal vertical (``omega_hat`` in the paper's, ``omega_hat_s`` in IN1).
Vectors in the head frame E, rad/s; functions broadcast over leading axes.
"""
import numpy as np


def canal_coefficients(tau_d_s, tau_a_s):
    """``(c1, c0) = ((tau_d + tau_a)/(tau_d tau_a), 1/(tau_d tau_a))`` of the canal denominator."""
    return (tau_d_s + tau_a_s) / (tau_d_s * tau_a_s), 1.0 / (tau_d_s * tau_a_s)


def canal_rate(omega, xi1, xi2, tau_d_s, tau_a_s):
    """Canal afferent ``omega_s`` (rad/s) from the head rate and the canal states (Eq. 5)."""
    c1, c0 = canal_coefficients(tau_d_s, tau_a_s)
    return omega - c1 * xi2 - c0 * xi1


def internal_canal_rate(omega, omega_s, z, K_omega, K_omegac):
    """Internal rate estimate ``omega_hat`` (rad/s) of the internal canal model (Eq. 6)."""
    return (K_omega * omega + K_omegac * (omega_s + z)) / (1.0 + K_omegac)


def adapted_canal_states(omega, tau_d_s, tau_a_s, K_omega):
    """Canal states ``(xi1, xi2, z)`` adapted to a constant rate ``omega`` (..., 3).

    At rest in the canal filter ``omega_s = 0`` needs ``xi1 = tau_d tau_a omega``, ``xi2 = 0``;
    the internal model then settles at ``omega_hat = z = K_omega omega`` (``omega_hat_s = 0``).
    """
    omega = np.asarray(omega, dtype=float)
    return tau_d_s * tau_a_s * omega, np.zeros_like(omega), K_omega * omega
