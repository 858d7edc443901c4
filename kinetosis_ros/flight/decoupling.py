"""Falb-Wolovich input-output decoupling of the hover plant for the outputs (w, phi, theta, psi).

Paper Fig. 5 / SPEC §5: with outputs ``y_i = c_i x`` of relative degree ``d_i`` (the smallest d
with ``c_i A^(d-1) B != 0``),

    B* = [c_i A^(d_i - 1) B]_i,    A* = [c_i A^(d_i)]_i,
    u = M_d v + K_d x,   M_d = B*^-1,   K_d = -B*^-1 (A* + Lambda),

where ``Lambda_i = sum_k alpha_ik c_i A^k`` places the poles of each channel: the decoupled plant
obeys ``y_i^(d_i) + alpha_i,d-1 y_i^(d_i-1) + ... + alpha_i0 y_i = v_i`` (Falb & Wolovich 1967,
IEEE TAC 12(6)).  With ``Lambda = 0`` (the textbook M_d, K_d) every channel is a chain of
integrators; the pole placement makes the decoupled loops stable as SPEC §5 asks.

The remaining ``n - sum d_i`` modes of ``A + B K_d`` are unobservable from y: the zero dynamics.
They equal the invariant zeros of (A, B, C), and they must be stable for the decoupling to be
usable (:func:`invariant_zeros` is the independent check used by the tests).

Channel poles (a design choice; the paper does not publish its matrices)
-------------------------------------------------------------------------
=========  ===============================  ==========================================================
channel    poles (rad/s)                    why
=========  ===============================  ==========================================================
heave w    -(-Z_w) = -0.29                  d = 1; keeps the bare-airframe heave damping of the source
phi        -0.1, -max(-L_p, 5) = -11.57     d = 2; an attitude pole at 0.1 rad/s, well below every
theta      -0.1, -max(-M_q, 5) = -5         target DRB (the lowest is 0.5 rad/s), makes the channel
psi        -0.1, -max(-N_r, 5) = -5         strictly stable while it stays the rate-damped integrator
                                            of a quasi-static rotor across the design band; the rate
                                            pole keeps the bare-airframe damping (L_p, M_q, N_r of the
                                            source) and raises it to at least 5 rad/s: never reduce
                                            natural damping, and 5 rad/s is the smallest round rate
                                            pole for which PI designs at PM 60 deg reach the paper's
                                            new pitch DRB (1.58 rad/s; with M_q = 2 rad/s they stop
                                            near 1.2 rad/s).  Beyond ~3 rad/s a PI cannot keep PM 60
                                            deg on a 5 rad/s channel, which is why the paper's
                                            aggressive design needs a D part (as here).
=========  ===============================  ==========================================================
"""
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from kinetosis_ros.errors import InputError
from kinetosis_ros.flight.plant import STATE_NAMES

OUTPUT_NAMES = ("w", "phi", "theta", "psi")
"""Decoupled outputs, in the order of the decoupled inputs (paper: r = [w, phi, theta, psi]_cmd)."""
CHANNEL_OF_AXIS = {"heave": "w", "roll": "phi", "pitch": "theta", "yaw": "psi"}
"""Output of each control loop (contract.AXES: the loops in output order)."""

ATTITUDE_POLE_RAD_S = 0.1
"""Slow pole of the attitude channels, rad/s (module docstring)."""
MIN_RATE_POLE_RAD_S = 5.0
"""Smallest rate pole of the attitude channels, rad/s (module docstring)."""
_RATE_STATE_OF = {"phi": "p", "theta": "q", "psi": "r"}


def default_channel_poles(A):
    """Poles per decoupled channel from the plant's own damping (module docstring), rad/s."""
    A = np.asarray(A, float)

    def damping(state):
        i = STATE_NAMES.index(state)
        return -A[i, i]

    poles = {"w": (-damping("w"),)}
    for channel, rate in _RATE_STATE_OF.items():
        poles[channel] = (-ATTITUDE_POLE_RAD_S, -max(damping(rate), MIN_RATE_POLE_RAD_S))
    return poles


def output_matrix(names=OUTPUT_NAMES):
    """Rows of the identity selecting ``names`` from the 9 states."""
    C = np.zeros((len(names), len(STATE_NAMES)))
    for i, name in enumerate(names):
        C[i, STATE_NAMES.index(name)] = 1.0
    return C


def relative_degrees(A, B, C, rtol=1e-9):
    """Relative degree of each output row of C: smallest d with ``c A^(d-1) B != 0``.

    ``rtol`` is relative to the norm of B (so that round-off does not count as a path).
    """
    A, B, C = (np.asarray(m, float) for m in (A, B, C))
    n = A.shape[0]
    tol = rtol * max(np.linalg.norm(B), 1.0)
    degrees = []
    for c in C:
        row = c.copy()
        for d in range(1, n + 1):
            if np.linalg.norm(row @ B) > tol:
                degrees.append(d)
                break
            row = row @ A
        else:
            raise InputError("an output is not reachable from the inputs (infinite relative degree)")
    return tuple(degrees)


@dataclass(frozen=True, eq=False)
class Decoupling:
    """Result of the Falb-Wolovich design.

    Attributes
    ----------
    relative_degrees : tuple of int
    B_star, A_star : ndarray (4, 4), (4, 9)
    M_d, K_d : ndarray (4, 4), (4, 9)
        Plant input ``u = M_d v + K_d x`` (controls in %).
    channel_poles : dict
        Placed poles per output (rad/s).
    A_dec, B_dec : ndarray (9, 9), (9, 4)
        Decoupled plant ``x' = A_dec x + B_dec v``.
    C : ndarray (4, 9)
        Outputs (w, phi, theta, psi).
    """

    relative_degrees: tuple
    B_star: np.ndarray
    A_star: np.ndarray
    M_d: np.ndarray
    K_d: np.ndarray
    channel_poles: dict
    A_dec: np.ndarray
    B_dec: np.ndarray
    C: np.ndarray
    output_names: tuple = field(default=OUTPUT_NAMES)

    def channel_denominator(self, index):
        """Coefficients (highest power first) of the characteristic polynomial of channel i."""
        return np.real(np.poly(self.channel_poles[self.output_names[index]]))

    def channel_tf(self, index):
        """The decoupled channel ``y_i / v_i = 1 / den_i(s)`` as python-control TransferFunction."""
        import control

        return control.tf([1.0], self.channel_denominator(index))

    def zero_dynamics(self):
        """Eigenvalues of A_dec that are not channel poles: the zero dynamics (rad/s)."""
        placed = np.concatenate([np.asarray(self.channel_poles[n], complex) for n in self.output_names])
        remaining = list(np.linalg.eigvals(self.A_dec))
        for pole in placed:
            k = int(np.argmin([abs(e - pole) for e in remaining]))
            remaining.pop(k)
        return np.sort_complex(np.array(remaining))

    def frequency_response(self, omega_rad_s):
        """Decoupled plant response ``C (jw - A_dec)^-1 B_dec``, array (len(omega), 4, 4)."""
        omega = np.atleast_1d(np.asarray(omega_rad_s, float))
        n = self.A_dec.shape[0]
        out = np.empty((omega.size, self.C.shape[0], self.B_dec.shape[1]), complex)
        for k, w in enumerate(omega):  # a few hundred frequencies, each an n x n solve
            out[k] = self.C @ np.linalg.solve(1j * w * np.eye(n) - self.A_dec, self.B_dec)
        return out

    def residual_coupling(self, omega_rad_s):
        """Largest off-diagonal over diagonal magnitude of the decoupled plant per frequency."""
        G = self.frequency_response(omega_rad_s)
        diag = np.abs(np.einsum("kii->ki", G))
        off = np.abs(G).copy()
        idx = np.arange(G.shape[1])
        off[:, idx, idx] = 0.0
        return off.max(axis=2).max(axis=1) / diag.min(axis=1)


def falb_wolovich(A, B, C=None, channel_poles=None, output_names=OUTPUT_NAMES):
    """Decouple ``x' = A x + B u, y = C x`` (square: as many inputs as outputs).

    Parameters
    ----------
    A, B : ndarray (9, 9), (9, 4)
        Plant (SI, controls in %).
    C : ndarray (4, 9), optional
        Outputs; defaults to (w, phi, theta, psi).
    channel_poles : dict, optional
        Poles per output name, as many as the output's relative degree; defaults to
        :func:`default_channel_poles` (for the hover plant's outputs).
    output_names : tuple of str
        Names of the rows of C (keys of ``channel_poles``).

    Returns
    -------
    Decoupling
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    C = output_matrix() if C is None else np.asarray(C, float)
    output_names = tuple(output_names)
    if len(output_names) != C.shape[0] or C.shape[0] != B.shape[1]:
        raise InputError(f"decoupling needs a square system with named outputs: C {C.shape}, "
                         f"B {B.shape}, names {output_names}")
    poles = default_channel_poles(A) if output_names == OUTPUT_NAMES else {}
    poles.update(channel_poles or {})
    degrees = relative_degrees(A, B, C)
    n_out = C.shape[0]
    B_star = np.empty((n_out, B.shape[1]))
    A_star = np.empty((n_out, A.shape[0]))
    Lam = np.zeros((n_out, A.shape[0]))
    for i, (c, d) in enumerate(zip(C, degrees)):
        name = output_names[i]
        if name not in poles:
            raise InputError(f"no poles given for output {name!r}")
        p = np.asarray(poles[name], complex)
        if p.size != d:
            raise InputError(f"channel {name} has relative degree {d}, got {p.size} pole(s)")
        if np.any(p.real >= 0):
            raise InputError(f"channel {name}: poles must be stable, got {poles[name]}")
        alpha = np.real(np.poly(p))[::-1]  # alpha[k] multiplies y^(k); alpha[d] = 1
        powers = [c]
        for _ in range(d):
            powers.append(powers[-1] @ A)
        B_star[i] = powers[d - 1] @ B
        A_star[i] = powers[d]
        Lam[i] = sum(alpha[k] * powers[k] for k in range(d))
    if np.linalg.cond(B_star) > 1e12:
        raise InputError("B* is singular: the plant cannot be decoupled for these outputs")
    M_d = np.linalg.inv(B_star)
    K_d = -M_d @ (A_star + Lam)
    return Decoupling(relative_degrees=degrees, B_star=B_star, A_star=A_star, M_d=M_d, K_d=K_d,
                      channel_poles={k: _plain(poles[k]) for k in output_names},
                      A_dec=A + B @ K_d, B_dec=B @ M_d, C=C, output_names=output_names)


def _plain(poles):
    """Poles as a tuple of Python floats (complex where they are complex)."""
    return tuple(float(np.real(p)) if np.imag(p) == 0 else complex(p) for p in poles)


def invariant_zeros(A, B, C, D=None):
    """Finite invariant zeros of a square system from the Rosenbrock pencil (rad/s).

    ``det [[A - sI, B], [C, D]] = 0``: generalized eigenvalues of ([[A, B], [C, D]], diag(I, 0)).
    """
    A, B, C = (np.asarray(m, float) for m in (A, B, C))
    D = np.zeros((C.shape[0], B.shape[1])) if D is None else np.asarray(D, float)
    n = A.shape[0]
    M = np.block([[A, B], [C, D]])
    N = np.zeros_like(M)
    N[:n, :n] = np.eye(n)
    values = scipy.linalg.eigvals(M, N)
    finite = values[np.isfinite(values) & (np.abs(values) < 1e8)]
    return np.sort_complex(finite)
