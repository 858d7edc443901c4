"""Parameters of the kinetosis models, with their sources.

The paper uses the parameters of its Ref. 6, which are not printed.  SPEC §4: start from the
published 6-DOF subjective-vertical-conflict (SVC) defaults of Kamiji et al. (2007) and infer the
axis-specific values from the paper's own numbers.  :mod:`kinetosis_ros.models.calibration` does
that inference; its results are the defaults of :class:`SVCParams` ("paper-calibrated helicopter
set").  ``SVCParams.published()`` gives the uncalibrated literature set.

References
----------
Kamiji N., Kurata Y., Wada T., Doi S. (2007). Modeling and validation of carsickness mechanism.
    SICE Annual Conference, 1138-1143.  (K_a, K_omega, K_ac, K_vc, K_omegac, tau, tau_d, tau_a,
    b, n, tau_I of the 6-DOF SVC model.)
Bos J.E., Bles W. (1998). Modelling motion sickness and subjective vertical mismatch detailed for
    vertical motions. Brain Research Bulletin 47(5), 537-542.  (Hill/lag severity, tau_I = 720 s.)
Paper: "Definition of disturbance rejection requirements for improved vibrational ride comfort",
    Table 1 (new DRBs 1.0 / 1.58 rad/s) and Fig. 3 (linear FMSS peak 0.18 Hz).
"""
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from kinetosis_ros.contract import STANDARD_GRAVITY_MPS2
from kinetosis_ros.models import calibration

@dataclass(frozen=True)
class SeverityParams:
    """Hill function and second-order lag that turn the conflict norm into a sickness score.

    ``h = (|dv|/b)^n / (1 + (|dv|/b)^n)``; ``score = P * h / (tau_I s + 1)^2`` (paper Fig. 1/2).
    """

    b_mps2: float = 0.5
    """Hill half-saturation conflict, m/s^2 (Kamiji et al. 2007)."""
    n: float = 2.0
    """Hill exponent (Kamiji et al. 2007; Bos & Bles 1998)."""
    tau_I_s: float = 720.0
    """Time constant of the second-order lag, s (Bos & Bles 1998: 12 min)."""
    P: float = 20.0
    """Output scale: 20 for FMSS 0-20 (paper, Ref. 6); 80 for MSI % in the 1-D model (paper)."""

    def to_dict(self):
        return asdict(self)


@dataclass(frozen=True)
class SVCParams:
    """6-DOF subjective-vertical-conflict model (SPEC §2, paper Eq. 3-6, 13).

    Defaults are the paper-calibrated helicopter set of SPEC §4.  Time constants in s, gains
    dimensionless (``K_vc`` in 1/s because it multiplies an integrated conflict).
    """

    K_a: float = 0.1
    """Internal-model accuracy of the translational acceleration (Kamiji et al. 2007)."""
    K_omega: float = 0.8
    """Internal-model accuracy of the angular velocity (Kamiji et al. 2007)."""
    K_ac: float = calibration.K_AC_CALIBRATED
    """Feedback gain of the integrated acceleration deviation, 1/s: calibrated so that the
    linear model's Fig. 3 FMSS peaks at 0.18 Hz (SPEC §4; published value 0.5)."""
    K_vc: float = 5.0
    """Feedback gain of the integrated vertical conflict, 1/s (Kamiji et al. 2007)."""
    K_omegac: float = 10.0
    """Feedback gain of the angular-velocity deviation (Kamiji et al. 2007)."""
    tau_x_s: float = calibration.TAU_X_CALIBRATED
    """Otolith low-pass time constant, head x axis, s: K_vc / 1.58^2 so that the peak of
    dv_x/theta is the paper's new pitch DRB 1.58 rad/s (Table 1)."""
    tau_y_s: float = calibration.TAU_Y_CALIBRATED
    """Head y axis, s: K_vc / 1.0^2 so that the peak of dv_y/phi is the new roll DRB 1.0 rad/s."""
    tau_z_s: float = 2.0
    """Head z axis, s: no paper number fixes it; the published tau = 2 s is kept (SPEC §4)."""
    tau_d_s: float = 7.0
    """Dominant time constant of the semicircular canals, s (Kamiji et al. 2007)."""
    tau_a_s: float = 190.0
    """Adaptation time constant of the semicircular canals, s (Kamiji et al. 2007)."""
    severity: SeverityParams = field(default_factory=SeverityParams)
    g_mps2: float = STANDARD_GRAVITY_MPS2

    @classmethod
    def published(cls):
        """The uncalibrated literature set: one tau = 2 s for all axes, K_ac = 0.5 (Kamiji 2007)."""
        return cls(K_ac=0.5, tau_x_s=2.0, tau_y_s=2.0, tau_z_s=2.0)

    @property
    def tau_s(self):
        """Per-axis otolith time constants (tau_x, tau_y, tau_z) in the head frame, s."""
        return np.array([self.tau_x_s, self.tau_y_s, self.tau_z_s])

    def replace(self, **changes):
        return replace(self, **changes)

    def to_dict(self):
        return asdict(self)

    def as_kernel_array(self):
        """Flat float64 array in the order the compiled kernel reads it."""
        s = self.severity
        return np.array(
            [self.K_a, self.K_omega, self.K_ac, self.K_vc, self.K_omegac,
             self.tau_x_s, self.tau_y_s, self.tau_z_s, self.tau_d_s, self.tau_a_s,
             s.b_mps2, s.n, s.tau_I_s, s.P],
            dtype=np.float64,
        )


def default_svc_params():
    """The paper-calibrated helicopter set (SPEC §4)."""
    return SVCParams()


def _in1_severity():
    return SeverityParams(b_mps2=0.5, n=2.0, tau_I_s=720.0, P=85.0)


@dataclass(frozen=True)
class IN1Params:
    """The published 6-DOF SVC model "IN1" (Inoue, Liu & Wada 2023; Wada & Bos 2025).

    Defaults are the IN1 set of Inoue, Liu & Wada (2023), as in ``setSVCIN1Param.m`` of the
    authors' MATLAB reference (GitHub wachan459/6DoF-SVC_model-IN1_Vestibular, MIT, 2025).
    Time constants in s, gains dimensionless (``K_vc`` in 1/s).  The severity stage gives the
    motion sickness incidence MSI in % (``P = 85``).

    References
    ----------
    Inoue S., Liu H., Wada T. (2023). Revisiting motion sickness models based on SVC theory
        considering motion perception. SAE Technical Paper 2023-01-0176.
    Wada T., Bos J.E. (2025). Theoretical considerations on models of vestibular self-motion
        perception as inherent in computational frameworks of motion sickness. Biological
        Cybernetics 119, 22.
    """

    K_a: float = 0.1
    """Internal-model gain of the inertial acceleration (IN1, SAE 2023)."""
    K_omega: float = 0.1
    """Internal-model gain of the angular velocity (IN1, SAE 2023; the paper's model: 0.8)."""
    K_omegac: float = 10.0
    """Feedback gain of the canal-rate deviation (IN1, SAE 2023)."""
    K_vc: float = 5.0
    """Feedback gain of the integrated vertical conflict, 1/s (IN1, SAE 2023)."""
    K_ac: float = 0.5
    """Feedback gain of the sensed acceleration ``(f - v) + v_hat`` (proportional in IN1)."""
    tau_d_s: float = 7.0
    """Dominant time constant of the semicircular canals, s."""
    tau_a_s: float = 190.0
    """Adaptation time constant of the semicircular canals, s."""
    tau_s: float = 2.0
    """Otolith low-pass time constant, s, one value for every axis (IN1, SAE 2023)."""
    severity: SeverityParams = field(default_factory=_in1_severity)
    """Hill b = 0.5 m/s^2, n = 2; lag tau_I = 720 s; P = 85 % (IN1, SAE 2023)."""
    g_mps2: float = STANDARD_GRAVITY_MPS2
    """Magnitude the gravity estimate is held at, m/s^2 (reference: 9.81)."""

    def replace(self, **changes):
        return replace(self, **changes)

    def to_dict(self):
        return asdict(self)

    def as_kernel_array(self):
        """Flat float64 array in the order the compiled kernel reads it."""
        return np.array(
            [self.K_a, self.K_omega, self.K_omegac, self.K_vc, self.K_ac,
             self.tau_d_s, self.tau_a_s, self.tau_s, self.g_mps2],
            dtype=np.float64,
        )
