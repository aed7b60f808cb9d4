"""MultibodyPlants of the human–prosthesis model and its prosthesis subsystem, loaded from the
subject's URDF, with the paper's names for coordinates and the dynamics quantities of eq. (1).

Coordinates (paper §II): q = (q_l, q_f, q_s) ∈ ℝ¹² — q_l the human (floating base x, z, pitch,
and the hips, left knee and left ankle), q_f the 3-DOF socket joint (a weld in Drake: no
coordinates, its reaction force is F_f) and q_s the prosthesis knee and ankle — plus the two
ground springs q_rs, q_ls: 14 in the paper's count, 11 in Drake's.

``socket=`` (a ``sensors.SocketConfig`` with stiffness) replaces the weld by a planar joint held
by a linear bushing, the wearer–device interface of the contact station: three more Drake
coordinates, which the paper-named ``index`` skips (``SOCKET_JOINT``).
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import AddContactMaterial, CollisionFilterDeclaration, HalfSpace, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import JacobianWrtVariable, LinearBushingRollPitchYaw, PrismaticSpring
from pydrake.systems.framework import DiagramBuilder

from hzd_drake import urdf
from hzd_drake.subject import Subject


@dataclass(frozen=True)
class Coordinate:
    """One generalized coordinate: the paper's symbol, the Drake joint, and its meaning."""

    paper: str
    joint: str
    offset: int  # within the joint's positions
    meaning: str


COORDINATES = (
    Coordinate("q_x", urdf.BASE_JOINT, 0, "hip-joint centre forward position (m)"),
    Coordinate("q_z", urdf.BASE_JOINT, 1, "hip-joint centre height (m)"),
    Coordinate("q_pitch", urdf.BASE_JOINT, 2, "torso pitch, + = leaning back (rad)"),
    Coordinate("theta_lh", "left_hip", 0, "left hip, + = flexion (rad)"),
    Coordinate("theta_lk", "left_knee", 0, "left knee, + = flexion (rad)"),
    Coordinate("theta_la", "left_ankle", 0, "left ankle, + = dorsiflexion (rad)"),
    Coordinate("theta_rh", "right_hip", 0, "right hip, + = flexion (rad)"),
    Coordinate("theta_pk", "prosthesis_knee", 0, "prosthesis knee, + = flexion (rad)"),
    Coordinate("theta_pa", "prosthesis_ankle", 0, "prosthesis ankle, + = dorsiflexion (rad)"),
    Coordinate("q_rs", "right_ground_spring", 0, "right ground spring, + = compression (m)"),
    Coordinate("q_ls", "left_ground_spring", 0, "left ground spring, + = compression (m)"),
)
"""Drake's coordinates in the paper's names. Every joint axis is chosen so that the Drake
coordinate has the anatomical sign (hip flexion, knee flexion, ankle dorsiflexion +): the
knees turn about +y, every other angle about −y."""

SOCKET_COORDINATES = ("q_f_x", "q_f_z", "q_f_pitch")
"""The weld's three fixed coordinates: counted by the paper, absent in Drake."""
SUBSYSTEM_COORDINATES = (
    Coordinate("qbar_x", urdf.SUBSYSTEM_BASE_JOINT, 0, "socket forward position (m)"),
    Coordinate("qbar_z", urdf.SUBSYSTEM_BASE_JOINT, 1, "socket height (m)"),
    Coordinate("qbar_pitch", urdf.SUBSYSTEM_BASE_JOINT, 2, "socket pitch, + = counter-clockwise (rad)"),
    Coordinate("theta_pk", "prosthesis_knee", 0, "prosthesis knee, + = flexion (rad)"),
    Coordinate("theta_pa", "prosthesis_ankle", 0, "prosthesis ankle, + = dorsiflexion (rad)"),
)
HUMAN_ACTUATORS = ("left_hip", "left_knee", "left_ankle", "right_hip")
PROSTHESIS_ACTUATORS = ("prosthesis_knee", "prosthesis_ankle")
CONTACT_POINTS = ("rh", "rt", "lh", "lt")
GROUND_NAME = "ground"
SOCKET_JOINT = "socket"
GROUND_STIFFNESS_N_PER_M = 1.0e10
"""Large but finite: Drake 1.51 computes no contact against an infinitely stiff ground."""


def ground_springs(urdf_text: str) -> dict[str, float]:
    """Joint name → stiffness from the URDF's ``<hzd:ground_spring>`` elements."""
    root = ET.fromstring(urdf_text)
    return {el.get("joint"): float(el.get("stiffness")) for el in root.iter(f"{{{urdf.HZD_NAMESPACE}}}ground_spring")}


def _not_the_half_space_notice(record: logging.LogRecord) -> bool:
    """Drake 1.51 warns at the first contact query that a rigid half space has no representation
    for deformable contact (drake#21124). This model has no deformable bodies: the warning only
    alarmed every walk's output."""
    return not record.getMessage().startswith("Rigid (non-deformable) half spaces are not currently supported")


class Model:
    """A finalized plant of one subject's full model (or its prosthesis subsystem) and the
    quantities of eqs. (1)–(3) at given states.

    ``time_step = 0`` gives a continuous plant, > 0 a discrete one; ``builder`` adds the plant
    (with a SceneGraph and, if ``ground``, a ground half-space) to a Diagram under construction;
    ``damped=False`` drops the joint (ground-spring) damping, for energy-balance checks.
    """

    def __init__(
        self,
        subject: Subject,
        *,
        subsystem: bool = False,
        time_step: float = 0.0,
        builder: DiagramBuilder | None = None,
        ground: bool = False,
        discrete_contact_approximation: str = "sap",
        damped: bool = True,
        socket=None,
    ):
        self.subject = subject
        self.subsystem = subsystem
        files = urdf.model_files(subject)
        self.urdf_text = files[f"{subject.name}_prosthesis.urdf" if subsystem else f"{subject.name}.urdf"]
        compliant = socket is not None and socket.compliant
        if compliant:
            if subsystem:
                raise ValueError("the prosthesis subsystem has no socket joint to make compliant")
            self.urdf_text = urdf.compliant_socket(self.urdf_text)
        if builder is None:
            self.plant = MultibodyPlant(time_step)
            self.scene_graph = None
        else:
            config = MultibodyPlantConfig(
                time_step=time_step, contact_model="point",
                discrete_contact_approximation=discrete_contact_approximation,
            )
            self.plant, self.scene_graph = AddMultibodyPlant(config, builder)
        self.instance = Parser(self.plant).AddModelsFromString(self.urdf_text, "urdf")[0]
        self._stiffness = ground_springs(self.urdf_text)
        for joint_name, stiffness in self._stiffness.items():
            self.plant.AddForceElement(PrismaticSpring(self.plant.GetJointByName(joint_name), 0.0, stiffness))
        if not damped:  # for energy-balance checks
            for i in self.plant.GetJointIndices():
                joint = self.plant.get_joint(i)
                if joint.num_velocities() == 1:
                    joint.set_default_damping(0.0)
        self.socket_bushing = self._add_socket_bushing(socket) if compliant else None
        if ground:
            self._add_ground()
        self.plant.Finalize()
        if self.scene_graph is not None:
            self._only_ground_contact()
        self.coordinates = SUBSYSTEM_COORDINATES if subsystem else COORDINATES
        self._index = {
            c.paper: self.plant.GetJointByName(c.joint).position_start() + c.offset for c in self.coordinates
        }
        self.context = self.plant.CreateDefaultContext()
        if self.plant.num_actuators():
            self.plant.get_actuation_input_port().FixValue(self.context, np.zeros(self.plant.num_actuators()))

    def _add_socket_bushing(self, socket) -> LinearBushingRollPitchYaw:
        """The interface's stiffness and damping between the socket joint's two frames (they
        coincide when it is unloaded); the same constants about and along every axis, so the
        planar joint's orientation does not matter."""
        joint = self.plant.GetJointByName(SOCKET_JOINT)
        return self.plant.AddForceElement(LinearBushingRollPitchYaw(
            joint.frame_on_parent(), joint.frame_on_child(),
            [socket.stiffness_nm_per_rad] * 3, [socket.damping_nm_s_per_rad] * 3,
            [socket.stiffness_n_per_m] * 3, [socket.damping_n_s_per_m] * 3))

    def _add_ground(self) -> None:
        drake_log = logging.getLogger("drake")
        if _not_the_half_space_notice not in drake_log.filters:
            drake_log.addFilter(_not_the_half_space_notice)
        props = ProximityProperties()
        AddContactMaterial(
            dissipation=0.0, point_stiffness=GROUND_STIFFNESS_N_PER_M,
            friction=CoulombFriction(*urdf.FRICTION), properties=props,
        )
        props.AddProperty("material", "relaxation_time", 0.0)
        self.plant.RegisterCollisionGeometry(
            self.plant.world_body(), RigidTransform(), HalfSpace(), GROUND_NAME, props
        )

    def _only_ground_contact(self) -> None:
        """A planar model's two feet share one plane: its own geometries must not collide."""
        bodies = self.plant.GetBodyIndices(self.instance)
        own = self.plant.CollectRegisteredGeometries([self.plant.get_body(i) for i in bodies])
        self.scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(own))

    # -- names ---------------------------------------------------------------------------------
    def index(self, paper_name: str) -> int:
        """Drake position (and velocity) index of a coordinate named as in the paper."""
        return self._index[paper_name]

    @property
    def num_positions(self) -> int:
        return self.plant.num_positions()

    def actuator_names(self) -> list[str]:
        return [self.plant.get_joint_actuator(i).name() for i in self.plant.GetJointActuatorIndices()]

    def actuation_matrix(self) -> np.ndarray:
        """B in eq. (1): generalized forces per unit actuator input (nv × nu)."""
        return self.plant.MakeActuationMatrix()

    def effort_limits(self) -> np.ndarray:
        return np.array([self.plant.get_joint_actuator(i).effort_limit() for i in self.plant.GetJointActuatorIndices()])

    def positions(self, **named: float) -> np.ndarray:
        """A position vector from paper-named values; unnamed coordinates are zero."""
        q = np.zeros(self.num_positions)
        for name, value in named.items():
            q[self.index(name)] = value
        return q

    # -- state ---------------------------------------------------------------------------------
    def set_state(self, q: np.ndarray, v: np.ndarray | None = None, context=None):
        context = self.context if context is None else context
        self.plant.SetPositions(context, q)
        self.plant.SetVelocities(context, np.zeros(self.plant.num_velocities()) if v is None else v)
        return context

    # -- dynamics of eq. (1): D(q) q̈ + H(q, q̇) = B u + J_hᵀ λ -------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """D(q)."""
        return self.plant.CalcMassMatrix(self.set_state(q))

    def bias(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """H(q, q̇) = C(q, q̇) q̇ − τ_g(q) − τ_springs(q, q̇): everything but B u and J_hᵀ λ."""
        context = self.set_state(q, v)
        forces = self.plant.CalcBiasTerm(context) - self.plant.CalcGravityGeneralizedForces(context)
        return forces - self.passive_forces(context)

    def passive_forces(self, context) -> np.ndarray:
        """Ground-spring (−k q) and joint-damping (−d q̇) generalized forces at ``context``."""
        q, v = self.plant.GetPositions(context), self.plant.GetVelocities(context)
        tau = np.zeros(self.plant.num_velocities())
        for joint in (self.plant.get_joint(i) for i in self.plant.GetJointIndices()):
            if joint.num_velocities() == 1:
                k = joint.velocity_start()
                tau[k] = -self._stiffness.get(joint.name(), 0.0) * q[joint.position_start()]
                tau[k] -= joint.default_damping() * v[k]
        return tau

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """τ_g(q), generalized gravity forces."""
        return self.plant.CalcGravityGeneralizedForces(self.set_state(q))

    def potential_energy(self, q: np.ndarray) -> float:
        """Gravity plus ground-spring potential energy."""
        return self.plant.CalcPotentialEnergy(self.set_state(q))

    # -- contact points --------------------------------------------------------------------------
    def _frames(self, names):
        return [self.plant.GetFrameByName(n) for n in names]

    def contact_positions(self, q: np.ndarray, names=CONTACT_POINTS) -> np.ndarray:
        """Positions (x, z) of the named contact points, shape (len(names), 2)."""
        context = self.set_state(q)
        return np.array([f.CalcPoseInWorld(context).translation()[[0, 2]] for f in self._frames(names)])

    def contact_jacobian(self, q: np.ndarray, names=CONTACT_POINTS) -> np.ndarray:
        """J_h: rows (ẋ, ż) per named point, shape (2·len(names), nv)."""
        context = self.set_state(q)
        return np.vstack([self._point_jacobian(context, f) for f in self._frames(names)])

    def contact_jdot_v(self, q: np.ndarray, v: np.ndarray, names=CONTACT_POINTS) -> np.ndarray:
        """J̇_h v: the velocity-product acceleration (ẍ, z̈) of each named point, length 2·len(names)."""
        context = self.set_state(q, v)
        world = self.plant.world_frame()
        rows = [
            self.plant.CalcBiasTranslationalAcceleration(
                context, JacobianWrtVariable.kV, f, np.zeros(3), world, world
            )[[0, 2], 0]
            for f in self._frames(names)
        ]
        return np.concatenate(rows)

    def _point_jacobian(self, context, frame) -> np.ndarray:
        world = self.plant.world_frame()
        return self.plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, frame, np.zeros(3), world, world
        )[[0, 2], :]

    # -- socket ----------------------------------------------------------------------------------
    def socket_reaction(self, context) -> np.ndarray:
        """F_f = (f_x, f_z, m): the force and moment the human exerts on the prosthesis through
        the socket weld, in the load-cell (socket) frame; m is about −y, the sign of the planar
        pitch coordinates. Reads the plant's reaction-force port, so it includes whatever the
        plant context's inputs and contacts apply."""
        socket = self.plant.GetJointByName("socket")
        force = self.plant.get_reaction_forces_output_port().Eval(context)[int(socket.index())]
        f, tau = force.translational(), force.rotational()
        return np.array([f[0], f[2], -tau[1]])

    def total_mass(self) -> float:
        return self.plant.CalcTotalMass(self.context)
