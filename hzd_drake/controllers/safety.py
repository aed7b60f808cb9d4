"""Safety layer of the prosthesis controllers (DESIGN §5: never a non-finite or out-of-bound
torque): input plausibility checks, fallback commands and the final clamp.

Fallback ladder (each rung needs less than the one above): the QP → the gait's torque at the
tick's phase plus saturated PD on the outputs (the outputs computable, the QP not; PD alone on a
gait without nodes, ``prosthesis_controller``) → joint damping −d θ̇ (the encoder rates usable;
also when an encoder is stuck) → zero.
Commercial practice and ISO 22523 drop to a passive or damped mode on faults.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Status(IntEnum):
    """The ``qp_status`` output (also used by the PD mode, whose normal status is OK)."""

    OK = 0
    QP_FAILED = 1  # QP infeasible / not solved / non-finite → gait torque + PD
    BAD_FORCE = 2  # load cell or insole unusable in the "sensor" mode → gait torque + PD
    BAD_STATE = 3  # encoders or IMU unusable → damping (or zero)
    BAD_DOMAIN = 4  # domain index not one the controller handles → damping
    BAD_OUTPUT = 5  # outputs non-finite (e.g. τ far outside the gait) → damping
    STUCK_ENCODER = 6  # an encoder's count held while the thigh turns (``prosthesis_controller``) → damping


def clamp(u, u_max: np.ndarray) -> np.ndarray:
    """The last step of every tick: non-finite entries → 0, then |u| ≤ u_max."""
    u = np.asarray(u, dtype=float)
    # minimum(maximum()) is np.clip for these finite values, at two-thirds of its cost (1 kHz ticks)
    return np.minimum(np.maximum(np.where(np.isfinite(u), u, 0.0), -u_max), u_max)


def within(values, bound) -> bool:
    """All finite and |values| ≤ bound (elementwise bound allowed)."""
    return bool((np.abs(np.asarray(values, dtype=float)) <= bound).all())  # NaN compares False


class SensorLimits:
    """Plausibility bounds of the sensor vectors (``ports`` layouts) from the config."""

    def __init__(self, config):
        c = config
        self.state = np.array([c.max_abs_angle, c.max_abs_angle, c.max_abs_rate, c.max_abs_rate,  # encoders
                               c.max_abs_angle, c.max_abs_rate, c.max_abs_velocity, c.max_abs_velocity])  # IMU
        self.forces = np.array([c.max_abs_force, c.max_abs_force, c.max_abs_moment,  # load cell
                                c.max_abs_force, c.max_abs_moment])  # insole

    def state_ok(self, encoders, imu) -> bool:
        """Encoders [θ, θ̇] and IMU [pitch, pitch rate, v_x, v_z] finite and plausible."""
        return _fits(self.state, encoders, imu)

    def forces_ok(self, load_cell, insole) -> bool:
        """Load cell [f_x, f_z, m] and insole [F_gz, M_gy] finite and plausible."""
        return _fits(self.forces, load_cell, insole)


def _fits(bounds, *vectors) -> bool:
    try:
        values = np.concatenate([np.asarray(v, dtype=float).reshape(-1) for v in vectors])
    except (TypeError, ValueError):
        return False
    return values.shape == bounds.shape and within(values, bounds)


def damping_torque(config, encoders, u_max: np.ndarray) -> np.ndarray:
    """−d θ̇ if the encoder rates are usable, else zero."""
    rates = np.asarray(encoders, float).reshape(-1)[2:4]
    if rates.shape != (2,) or not within(rates, config.max_abs_rate):
        return np.zeros_like(u_max)
    return clamp(-config.damping * rates, u_max)
