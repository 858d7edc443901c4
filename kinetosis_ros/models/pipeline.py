"""Convenience wrappers: rigid-body states or IMU samples in, FMSS out.

They only chain :mod:`frames` (the two input paths) and the models, so every node, command and
study scores motion the same way.
"""
from kinetosis_ros.errors import InputError
from kinetosis_ros.models.frames import head_inputs_from_body_states, head_inputs_from_imu
from kinetosis_ros.models.svc_in1 import IN1SVC
from kinetosis_ros.models.svc_linear import LinearSVC
from kinetosis_ros.models.svc_nonlinear import NonlinearSVC

MODELS = {"nonlinear": NonlinearSVC, "linear": LinearSVC, "in1": IN1SVC}
"""Models by name: the paper's nonlinear and linear SVC models (FMSS 0-20) and the published
IN1 model (MSI %)."""


def make_model(name, params=None):
    """A model by name: 'nonlinear', 'linear' or 'in1'."""
    try:
        return MODELS[name](params)
    except KeyError:
        raise InputError(f"unknown model {name!r}; choose from {sorted(MODELS)}") from None


def score_keys(model):
    """(final, max) summary keys of a model's score: ``fmss_final``/``fmss_max`` for FMSS,
    ``msi_final_pct``/``msi_max_pct`` for IN1's MSI (%), by the model's ``score_name``."""
    if model.score_name == "msi_pct":
        return "msi_final_pct", "msi_max_pct"
    return "fmss_final", "fmss_max"


def fmss_from_body_states(states, state_derivatives, dt_s, model="nonlinear", params=None, state=None):
    """SVCResult for rigid-body states (..., T, 9) u v w p q r phi theta psi (FRD, SI)."""
    inputs = head_inputs_from_body_states(states, state_derivatives)
    return make_model(model, params).simulate(inputs, dt_s, state)


def fmss_from_imu(specific_force_flu, angular_velocity_flu, orientation_xyzw, dt_s, model="nonlinear",
                  params=None, state=None):
    """SVCResult for IMU samples (REP-145, base_link FLU; orientation FLU in ENU)."""
    inputs = head_inputs_from_imu(specific_force_flu, angular_velocity_flu, orientation_xyzw)
    return make_model(model, params).simulate(inputs, dt_s, state)
