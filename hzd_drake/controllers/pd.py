"""PD control on the prosthesis outputs (paper §V's "PD controller" baseline, and the safety
fallback): the same outputs and phase variable as the ID-CLF-QP, no model.

    u = −Aᵀ (k_v y₁ ; k_p y₂ + k_d ẏ₂),   saturated to ±u_max,

with A the joint columns of the *actual* outputs' Jacobian ∂yᵃ/∂θ. For θ_pk, θ_pa (every domain
but rts) A = I and this is u = −K_p y − K_d ẏ joint by joint; in rts the hip-velocity output
y₁ = v_rhip − v^d_hip acts through its joint coefficients.
"""

from __future__ import annotations

import numpy as np

from hzd_drake.controllers.safety import clamp
from hzd_drake.outputs import hip_velocity_coefficients
from hzd_drake.phase import PROSTHESIS_ANGLES


def actual_output_rows(out) -> np.ndarray:
    """∂yᵃ/∂q̄ of a ``DomainOutputs`` (rows: y₁ then y₂), constant."""
    rows = [out.angles.rows(out.names[1])]
    if out.names[0]:
        rows.insert(0, hip_velocity_coefficients(out.angles.lengths) @ out.angles.rows(PROSTHESIS_ANGLES))
    return np.vstack(rows)


def output_pd(state, A_joints: np.ndarray, gains: tuple[float, float, float], u_max: np.ndarray) -> np.ndarray:
    """u of the module docstring; ``state`` an ``outputs.OutputState``, ``A_joints`` (n_y × 2),
    ``gains`` (k_v, k_p, k_d) (``ControllerConfig.pd_gains``, ``.impedance_gains``)."""
    k_v, k_p, k_d = gains
    w = np.concatenate([k_v * state.y1, k_p * state.y2 + k_d * state.y2_dot])
    return clamp(-A_joints.T @ w, u_max)
