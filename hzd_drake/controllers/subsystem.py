"""The prosthesis-subsystem terms of eqs. (2)–(3) one controller tick needs, and the maps from
the sensors' forces (ports.LOAD_CELL, ports.INSOLE) to the forces of eq. (2).

J̄_f (socket wrench → generalized forces). The base coordinates (qbar_x, qbar_z, qbar_pitch)
are the socket frame's origin in the world and its pitch (a rotation about −y); F_f = (f_x, f_z,
m) acts at that origin, its force in the socket frame. With R(θ) the socket frame's rotation in
the x–z plane (its x axis is (cos θ, sin θ) in world (x, z)), the generalized force is
(R (f_x, f_z), m, 0, 0), i.e. J̄_f = [Rᵀ 0 0; 0 0 1 0 0] acting on q̄̇ (constant in the joints:
the load cell sits proximal to the knee). ``tests/test_prosthesis_controller`` checks it against
Drake's spatial Jacobian of the socket frame.

Ground forces λ̄ (world x, z per J̄_h row, rows as ``domain_dynamics.constraint_rows``: a flat
foot's heel gets (x, z), its toe z only). The insole reports the vertical resultant F_gz and the
pitch moment M_gy about the insole point under the ankle. Its pressure acts normal to the sole,
so the moment arms are the contact points' offsets d_i along the sole (foot-frame x) from that
point — exact with the foot flat, the insole's own approximation otherwise:

* two contacts (heel, toe; rts): f_h + f_t = F_gz and d_h f_h + d_t f_t = M_gy fix both z forces;
* one contact: its z force is F_gz (M_gy = d F_gz is then redundant and not used);
* none (lts, lhl): the insole is ignored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable

from hzd_drake.domain_dynamics import constraint_rows, row_selection

FOOT_FRAME = "prosthesis_foot"


@dataclass(frozen=True)
class SubsystemTerms:
    """D̄, H̄, J̄_h, J̇̄_h q̄̇, J̄_f of eq. (2) at one state."""

    D: np.ndarray
    H: np.ndarray
    Jh: np.ndarray
    Jh_dot_v: np.ndarray
    Jf: np.ndarray


def socket_jacobian(pitch: float, num_velocities: int) -> np.ndarray:
    """J̄_f (module docstring), rows (f_x, f_z, m) in the socket frame."""
    c, s = np.cos(pitch), np.sin(pitch)
    jf = np.zeros((3, num_velocities))
    jf[:2, :2] = [[c, s], [-s, c]]  # Rᵀ
    jf[2, 2] = 1.0
    return jf


class ContactSet:
    """A domain's prosthesis contacts: J̄_h rows and the insole's z-force map."""

    def __init__(self, model, contacts: tuple[str, ...]):
        self.contacts = contacts
        self.rows = constraint_rows(model, contacts) if contacts else []
        self.x_rows = np.array([i for i, (_, axis) in enumerate(self.rows) if axis == "x"], int)
        self.z_rows = np.array([i for i, (_, axis) in enumerate(self.rows) if axis == "z"], int)
        self._selection = row_selection(model, contacts)
        arms = self._arms = [_sole_offset(model, p) for p in contacts]
        # (F_gz, M_gy) = M (f_z per contact); invert where it is square, else F_gz alone.
        self._foot = model.plant.GetFrameByName(FOOT_FRAME)
        self._points = np.array([model.plant.GetFrameByName(p).GetFixedPoseInBodyFrame().translation()
                                 for p in contacts]).T.reshape(3, -1)
        self._context = model.plant.CreateDefaultContext()
        self._pitch = model.index("qbar_pitch")
        self._passive = _linear_passive_forces(model, self._context)
        self._insole_map = np.linalg.inv(np.array([np.ones(2), arms])) if len(arms) == 2 else np.ones((len(arms), 1))

    @property
    def size(self) -> int:
        return len(self.rows)

    def z_forces(self, insole) -> np.ndarray:
        """λ̄_z of the contacts from the insole's (F_gz, M_gy) (module docstring)."""
        if not self.contacts:
            return np.zeros(0)
        measured = np.asarray(insole, float)
        return self._insole_map @ (measured if len(self.contacts) == 2 else measured[:1])

    def insole(self, z_forces) -> np.ndarray:
        """The inverse map: what the insole reads for contact z forces (tests, simulation)."""
        z = np.asarray(z_forces, float)
        if not self.contacts:
            return np.zeros(2)
        if len(self.contacts) == 2:
            return np.linalg.solve(self._insole_map, z)
        return np.array([z[0], self._arms[0] * z[0]])

    def terms(self, model, q, v) -> SubsystemTerms:
        """Eq. (2)'s terms at (q̄, q̄̇): one context update, the contact points' Jacobians in one
        call per foot (``Model.bias``, ``Model.contact_jacobian`` compute the same, slower)."""
        plant, context = model.plant, self._context
        plant.SetPositionsAndVelocities(context, np.concatenate([q, v]))
        D = plant.CalcMassMatrix(context)
        H = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context) - self._passive(q, v)
        if self.contacts:
            world = plant.world_frame()
            jac = plant.CalcJacobianTranslationalVelocity(
                context, JacobianWrtVariable.kV, self._foot, self._points, world, world)
            acc = plant.CalcBiasTranslationalAcceleration(
                context, JacobianWrtVariable.kV, self._foot, self._points, world, world)
            # (x, z) rows per point, then the rows of constraint_rows.
            Jh = jac.reshape(-1, 3, q.size)[:, [0, 2]].reshape(-1, q.size)[self._selection]
            Jh_dot_v = acc[[0, 2]].T.reshape(-1)[self._selection]
        else:
            Jh, Jh_dot_v = np.zeros((0, q.size)), np.zeros(0)
        return SubsystemTerms(D, H, Jh, Jh_dot_v, socket_jacobian(q[self._pitch], q.size))


def _linear_passive_forces(model, context):
    """Model.passive_forces (−k q − d q̇, linear) as (q, v) ↦ P_q q + P_v v, read off unit vectors."""
    n = model.num_positions
    plant = model.plant
    columns = []
    for e in np.eye(2 * n):
        plant.SetPositionsAndVelocities(context, e)
        columns.append(model.passive_forces(context))
    P = np.array(columns).T
    if not np.any(P):
        return lambda q, v: 0.0
    return lambda q, v: P @ np.concatenate([q, v])


def _sole_offset(model, point: str) -> float:
    """The contact point's offset along the sole (foot-frame x) from the point under the ankle."""
    frame = model.plant.GetFrameByName(point)
    if frame.body().name() != FOOT_FRAME:
        raise ValueError(f"contact {point!r} is not on the prosthesis foot")
    return float(frame.GetFixedPoseInBodyFrame().translation()[0])
