"""What the prosthesis would sense and command along an optimized gait (paper §II eqs. (2)–(3),
§IV): at every collocation node, the subsystem state (q̄, q̄̇) of the socket frame and the
prosthesis joints, the socket wrench F_f, the insole reading and the prosthesis torques.

F_f comes from the base rows of eq. (2), D̄_B q̄̈ + H̄_B = J̄_f,Bᵀ F_f + J̄_h,Bᵀ λ̄ (the torques act
on the joint rows only), with the gait's own accelerations and ground forces: it is the wrench
that makes the prosthesis below the load cell move as the full-model gait moves it. The joint
rows are then a check, not an input: their residual measures how far the subsystem model (shoe
spring and sole folded into the foot) is from the full model.

Use: exact sensor signals for tests and benchmarks on the gait's own states (on the zero
dynamics the ID-CLF-QP's torques are the gait's), and the gait's torque against the phase, the
feedforward of the controllers' fallback (:class:`TorqueByPhase`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable

from hzd_drake.controllers.gait import prosthesis_contacts
from hzd_drake.controllers.subsystem import ContactSet
from hzd_drake.model import PROSTHESIS_ACTUATORS, SOCKET_JOINT, Model


def sensor_vectors(model, q, v):
    """(encoders, IMU) of ``ports`` for a subsystem state."""
    i = {n: model.index(n) for n in ("qbar_x", "qbar_z", "qbar_pitch", "theta_pk", "theta_pa")}
    encoders = np.array([q[i["theta_pk"]], q[i["theta_pa"]], v[i["theta_pk"]], v[i["theta_pa"]]])
    imu = np.array([q[i["qbar_pitch"]], v[i["qbar_pitch"]], v[i["qbar_x"]], v[i["qbar_z"]]])
    return encoders, imu


@dataclass(frozen=True)
class NodeSignals:
    """One domain's nodes (rows), as the prosthesis sees them."""

    domain: str
    t: np.ndarray  # (N,) time since the domain's entry
    q: np.ndarray  # (N, 5) subsystem coordinates
    v: np.ndarray
    load_cell: np.ndarray  # (N, 3) F_f
    insole: np.ndarray  # (N, 2) (F_gz, M_gy)
    torque: np.ndarray  # (N, 2) the gait's prosthesis torques
    joint_residual: np.ndarray  # (N, 2) joint rows of eq. (2) with these F_f, N·m

    def sensors(self, k: int, sub: Model):
        """(encoders, imu, load_cell, insole) of node k, in ``ports`` layout."""
        encoders, imu = sensor_vectors(sub, self.q[k], self.v[k])
        return encoders, imu, self.load_cell[k], self.insole[k]


class SocketKinematics:
    """(q̄, q̄̇, q̄̈) of the subsystem from the full model's (q, q̇, q̈): the socket frame's planar
    pose, velocity and acceleration (world x, z; pitch about −y) and the two prosthesis joints."""

    def __init__(self, full: Model, sub: Model):
        self.full, self.sub = full, sub
        self.context = full.plant.CreateDefaultContext()
        self.frame = full.plant.GetJointByName(SOCKET_JOINT).frame_on_child()
        self.joints = [full.index(n) for n in ("theta_pk", "theta_pa")]
        self.order = [sub.index(n) for n in ("qbar_x", "qbar_z", "qbar_pitch", "theta_pk", "theta_pa")]

    def __call__(self, q, v, a):
        plant, context, world = self.full.plant, self.context, self.full.plant.world_frame()
        plant.SetPositionsAndVelocities(context, np.concatenate([q, v]))
        pose = self.frame.CalcPoseInWorld(context)
        R = pose.rotation().matrix()
        J = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, self.frame, [0, 0, 0], world, world)
        bias = plant.CalcBiasSpatialAcceleration(context, JacobianWrtVariable.kV, self.frame, [0, 0, 0],
                                                 world, world).get_coeffs()
        V, A = J @ v, J @ a + bias
        planar = [(pose.translation()[0], pose.translation()[2], np.arctan2(R[2, 0], R[0, 0])),
                  (V[3], V[5], -V[1]), (A[3], A[5], -A[1])]
        out = []
        for (x, z, pitch), joints in zip(planar, (q, v, a)):
            s = np.zeros(self.sub.num_positions)
            s[self.order] = [x, z, pitch, joints[self.joints[0]], joints[self.joints[1]]]
            out.append(s)
        return tuple(out)


def node_signals(full: Model, sub: Model, gait, domain: str) -> NodeSignals:
    """The prosthesis's view of ``gait``'s nodes in ``domain`` (module docstring)."""
    trajectory = gait.domains[domain]
    kinematics = SocketKinematics(full, sub)
    contacts = ContactSet(sub, prosthesis_contacts(domain))
    rows = [i for i, (point, _) in enumerate(trajectory.lambda_rows) if point in contacts.contacts]
    actuators = [list(gait.actuators).index(a) for a in PROSTHESIS_ACTUATORS]
    B = sub.actuation_matrix()
    columns = {name: [] for name in ("q", "v", "load_cell", "insole", "residual")}
    for k in range(len(trajectory.t)):
        q, v, a = kinematics(trajectory.q[k], trajectory.v[k], trajectory.a[k])
        terms = contacts.terms(sub, q, v)
        lam = trajectory.lam[k][rows]
        generalized = terms.D @ a + terms.H - B @ trajectory.u[k, actuators] - terms.Jh.T @ lam
        F_f = np.linalg.solve(terms.Jf[:, :3].T, generalized[:3])
        values = (q, v, F_f, contacts.insole(lam[contacts.z_rows]), generalized[3:])
        for name, value in zip(columns, values):
            columns[name].append(value)
    c = {name: np.array(value) for name, value in columns.items()}
    return NodeSignals(domain, np.asarray(trajectory.t), c["q"], c["v"], c["load_cell"], c["insole"],
                       trajectory.u[:, actuators], c["residual"])


class TorqueByPhase:
    """The gait's prosthesis torques of one domain as a function of the controller's phase τ:
    linear between the gait's nodes, held at the first and last node outside them. τ of a node is
    the domain's phase variable (``outputs.DomainOutputs``) at the node's subsystem state and time,
    so the table is read with the τ a controller tick computes from its sensors."""

    def __init__(self, tau, torque):
        order = np.argsort(tau)
        self.tau, self.torque = np.asarray(tau, float)[order], np.asarray(torque, float)[order]

    @classmethod
    def of(cls, nodes: NodeSignals, outputs) -> TorqueByPhase:
        """The table of ``nodes`` (:func:`node_signals`) on ``outputs`` (the domain's controller
        outputs, ``controllers.gait.controller_outputs``)."""
        return cls([outputs.phase.tau(q, t) for q, t in zip(nodes.q, nodes.t)], nodes.torque)

    def __call__(self, tau: float) -> np.ndarray:
        return np.array([np.interp(tau, self.tau, column) for column in self.torque.T])
