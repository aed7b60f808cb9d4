"""The prosthesis I/O contract: port names and vector layouts shared by the simulated station,
the hardware station (LCM) and the prosthesis controllers (paper §V: encoders through the motor
drives, thigh IMU on the iWalk, socket load cell, Tactilus insole, 111 Hz loop).

Signs follow the model (``hzd_drake.model``): angles as the paper-named coordinates (knee
flexion +, ankle dorsiflexion +), pitch counter-clockwise seen with x forward to the right and
z up, moments about −y. A controller built against these names runs unchanged on either station.
"""

from __future__ import annotations

import numpy as np

ENCODERS = "prosthesis_encoders"
"""[θ_pk, θ_pa, θ̇_pk, θ̇_pa]: joint angles (rad) and the drive-reported rates (rad/s)."""
ENCODERS_SIZE = 4

IMU = "thigh_imu"
"""[pitch, pitch rate, v_x, v_z] of the socket frame q̄_B: rad, rad/s, m/s in the world frame."""
IMU_SIZE = 4

LOAD_CELL = "load_cell"
"""F_f = [f_x, f_z, m]: force and moment the human exerts on the prosthesis at the socket,
in the load-cell (socket) frame; N, N·m (see ``Model.socket_reaction``)."""
LOAD_CELL_SIZE = 3

INSOLE = "insole"
"""[F_gz, M_gy]: vertical ground force on the prosthesis foot (N, + pushing up) and its pitch
moment (N·m, about −y) about the insole point under the ankle axis."""
INSOLE_SIZE = 2

DOMAIN = "prosthesis_domain"
"""[index] of the domain the prosthesis-side tracker believes in, in ``DOMAIN_NAMES`` order."""
DOMAIN_NAMES = ("rhs", "rts", "rhl", "lhs", "lts", "lhl")

PROSTHESIS_TORQUE = "prosthesis_torque"
"""Input: [τ_pk, τ_pa] commanded joint torques, N·m."""
PROSTHESIS_TORQUE_SIZE = 2

HUMAN_TORQUE = "human_torque"
"""Input (simulation only): [τ_lh, τ_lk, τ_la, τ_rh], N·m."""
HUMAN_TORQUE_SIZE = 4

STATE = "state"
"""Truth (simulation only): the plant's [q; v] in Drake's order."""

SUPPORT_FORCE = "support_force"
"""Input (simulation only, ``make_station(support=True)``): [f_x N, f_z N, m_pitch N·m], the
generalized forces of a handrail (``hzd_drake.support``) on ``SUPPORT_COORDINATES``."""
SUPPORT_COORDINATES = ("q_x", "q_z", "q_pitch")


def domain_index(domain, n: int = len(DOMAIN_NAMES)) -> int:
    """A ``prosthesis_domain`` / ``true_domain`` input value as an index < ``n``, or −1 when it
    names none (not one finite integer in range): what controllers check before using it."""
    values = np.asarray(domain, dtype=float).reshape(-1)
    if values.size != 1:
        return -1
    value = float(values[0])
    return int(value) if value.is_integer() and 0 <= value < n else -1

