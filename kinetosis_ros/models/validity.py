"""Which input samples the models may see, and the guard that keeps their output finite.

One home for the value checks of an IMU sample, used by both the offline scorer
(``kinetosis score``, vectorised over a chunk: :func:`classify`) and the live estimator (one
sample at a time: :func:`classify_sample`), and for the guard on the models' output
(:func:`simulate_finite`).  The behaviour table is in docs/faults.md.

Why value limits: the models integrate rates and forces; a finite but impossible value (a
corrupted message, a unit error, a flipped bit: gyro 1e6 rad/s) drives the nonlinear SVC's
internal states to overflow and its FMSS to NaN for ever after.  No flight IMU can report such
a value, so a sample beyond the full-scale range of the sensors flown is rejected (counted as
``out_of_range``) like a NaN sample, and the stream holds the last good sample across the hole.
Inside the limits the models stay bounded (tested: rates at full scale, sustained, 10 Hz to
1 kHz).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kinetosis_ros.contract import STANDARD_GRAVITY_MPS2

# Sample status codes (uint8), in order of precedence: the first problem found names a sample.
OK, NON_FINITE, OUT_OF_RANGE, BAD_ORIENTATION, WRONG_FRAME = 0, 1, 2, 3, 4
STATUS_NAMES = {OK: "ok", NON_FINITE: "non_finite", OUT_OF_RANGE: "out_of_range",
                BAD_ORIENTATION: "bad_orientation", WRONG_FRAME: "wrong_frame"}


@dataclass(frozen=True)
class SensorRange:
    """Full-scale ranges of the IMUs flown on rotorcraft and UAS autopilots.

    A reading beyond them cannot come from the sensor: it is corrupt.  The limits are the
    largest full-scale range each axis can be configured to:

    * ``angular_velocity_radps``: 2000 deg/s = 34.9 rad/s per axis -- Bosch Sensortec BMI088
      datasheet (gyroscope ranges +-125 ... +-2000 deg/s), TDK InvenSense ICM-42688-P
      (+-15.6 ... +-2000 dps), Analog Devices ADIS16495-3 (+-2000 deg/s);
    * ``specific_force_mps2``: 24 g = 235 m/s^2 per axis -- BMI088 accelerometer ranges
      +-3 ... +-24 g (ICM-42688-P: +-16 g, ADIS16495: +-8 g), also applied to the kinematic
      acceleration of an Odometry + Accel source;
    * ``quaternion_norm_sq_tolerance``: |q|^2 may differ from 1 by 2e-3 (float32 rounding and
      the drift of an integrating filter stay far below; tf2 already warns at 1e-2).
      Orientation further off (a zero quaternion, unnormalised or corrupt data) is rejected.
    """

    angular_velocity_radps: float = math.radians(2000.0)
    specific_force_mps2: float = 24.0 * STANDARD_GRAVITY_MPS2
    quaternion_norm_sq_tolerance: float = 2e-3

    def describe(self, status):
        """Why a sample of this status was rejected (for messages)."""
        return {
            NON_FINITE: "NaN or Inf in a used field",
            OUT_OF_RANGE: (f"beyond the IMU full-scale range (|rate| > "
                           f"{self.angular_velocity_radps:.1f} rad/s = 2000 deg/s or "
                           f"|force| > {self.specific_force_mps2:.0f} m/s^2 = 24 g on an axis)"),
            BAD_ORIENTATION: (f"orientation quaternion not unit (| |q|^2 - 1 | > "
                              f"{self.quaternion_norm_sq_tolerance:g})"),
            WRONG_FRAME: ("header.frame_id differs from the stream's first message (samples "
                          "of two frames cannot be mixed without a transform)"),
        }.get(status, "ok")


SENSOR_RANGE = SensorRange()


def classify(orientation_xyzw=None, angular_velocity=None, specific_force=None,
             limits: SensorRange = SENSOR_RANGE):
    """Status code (N,) uint8 of each sample; fields that a source lacks are None.

    ``specific_force`` is checked against ``specific_force_mps2`` (also for kinematic
    accelerations).
    """
    fields = [f for f in (orientation_xyzw, angular_velocity, specific_force) if f is not None]
    n = len(np.asarray(fields[0])) if fields else 0
    status = np.zeros(n, np.uint8)
    finite = np.ones(n, bool)
    for f in fields:
        finite &= np.isfinite(np.asarray(f, float)).all(axis=-1)
    with np.errstate(invalid="ignore", over="ignore"):
        in_range = np.ones(n, bool)
        if angular_velocity is not None:
            in_range &= (np.abs(angular_velocity) <= limits.angular_velocity_radps).all(axis=-1)
        if specific_force is not None:
            in_range &= (np.abs(specific_force) <= limits.specific_force_mps2).all(axis=-1)
        unit = np.ones(n, bool)
        if orientation_xyzw is not None:
            q = np.asarray(orientation_xyzw, float)
            # |q|^2 summed left to right, as classify_sample and the compiled decoder do
            norm_sq = q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1] + q[:, 2] * q[:, 2] + q[:, 3] * q[:, 3]
            unit = np.abs(norm_sq - 1.0) <= limits.quaternion_norm_sq_tolerance
    status[~unit] = BAD_ORIENTATION
    status[~in_range] = OUT_OF_RANGE
    status[~finite] = NON_FINITE
    return status


def classify_sample(values, limits: SensorRange = SENSOR_RANGE):
    """Status of one IMU sample ``(sx, sy, sz, wx, wy, wz, qx, qy, qz, qw)`` as a tuple of
    floats (the live path: plain Python beats numpy ~5x for 10 values).  Same rules as
    :func:`classify`."""
    if not all(map(math.isfinite, values)):
        return NON_FINITE
    force, rate = limits.specific_force_mps2, limits.angular_velocity_radps
    if (abs(values[0]) > force or abs(values[1]) > force or abs(values[2]) > force
            or abs(values[3]) > rate or abs(values[4]) > rate or abs(values[5]) > rate):
        return OUT_OF_RANGE
    qx, qy, qz, qw = values[6:10]
    if abs(qx * qx + qy * qy + qz * qz + qw * qw - 1.0) > limits.quaternion_norm_sq_tolerance:
        return BAD_ORIENTATION
    return OK


# --------------------------------------------------------------------------------------------
# the output guard
# --------------------------------------------------------------------------------------------
def first_nonfinite(conflict, fmss):
    """Index of the first sample whose conflict or FMSS is not finite, else None."""
    if np.isfinite(fmss).all() and np.isfinite(conflict).all():   # no per-sample reduction
        return None
    bad = ~(np.isfinite(fmss) & np.isfinite(conflict).all(axis=-1))
    return int(np.argmax(bad)) if bad.any() else None


@dataclass
class GuardReport:
    """What :func:`simulate_finite` had to do: ``restarts`` (sample indices where the model
    was restarted from a fresh state after a non-finite output) and ``held`` (samples whose
    output repeats the last finite one because even a fresh model could not produce one)."""

    restarts: list
    held: int = 0

    def __bool__(self):
        return bool(self.restarts or self.held)


def simulate_finite(model, inputs, dt, state=None, max_restarts=3):
    """``model.simulate`` whose output is never NaN/Inf silently.

    On the first non-finite output sample the model restarts from a fresh state at that
    sample (what the live estimator does after a time jump) and the rest of the chunk runs
    again; after ``max_restarts`` in one chunk, or when a fresh model fails on its very first
    sample, the remaining outputs hold the last finite value and the next chunk starts fresh.
    Returns ``(SVCResult, GuardReport)``; the caller counts and reports the report.
    """
    from kinetosis_ros.models.svc_nonlinear import SVCResult

    result = model.simulate(inputs, dt, state)
    if not hasattr(result, "fmss"):
        return result, GuardReport([])  # IN1 (MSI, no FMSS): not guarded yet
    bad = first_nonfinite(result.conflict_head, result.fmss)
    if bad is None:
        return result, GuardReport([])
    conflict = np.array(result.conflict_head, float)
    fmss = np.array(result.fmss, float)
    report = GuardReport([])
    offset, n = 0, len(fmss)
    new_state = None
    while bad is not None:
        at = offset + bad
        if bad == 0 and report.restarts and report.restarts[-1] == at or \
                len(report.restarts) >= max_restarts:
            _hold(conflict, fmss, at)
            report.held += n - at
            return SVCResult(conflict_head=conflict, fmss=fmss, state=None), report
        report.restarts.append(at)
        rerun = model.simulate(inputs.take(slice(at, None)), dt, None)
        conflict[at:], fmss[at:] = rerun.conflict_head, rerun.fmss
        new_state = rerun.state
        offset = at
        bad = first_nonfinite(rerun.conflict_head, rerun.fmss)
    return SVCResult(conflict_head=conflict, fmss=fmss, state=new_state), report


def _hold(conflict, fmss, at):
    if at == 0:
        conflict[:], fmss[:] = 0.0, 0.0
    else:
        conflict[at:], fmss[at:] = conflict[at - 1], fmss[at - 1]
