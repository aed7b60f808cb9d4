"""The model in a Diagram with compliant ground contact, for passive simulation (paper §II ground
model). The shoe compliance is the URDF's ground-spring joints; the ground itself is a stiff
half-space and the contact points are the URDF's sole spheres.

Contact solver: discrete SAP at 1 ms. SAP is Drake's convex, unconditionally stable contact
solver: it handles the stiff sole spheres (1e7 N/m) and the 60 000 N/m springs on 0.25 kg soles
without the step-size collapse a continuous plant suffers from its regularized friction (see
notes/drake-1.51.md §2), and it is the only family that supports joint locking.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from hzd_drake.model import GROUND_NAME, Model
from hzd_drake.render import standing_positions
from hzd_drake.subject import Subject

TIME_STEP_S = 1e-3
FALL_HEIGHT_FRACTION = 0.7
"""A fall: the hip-joint centre below this fraction of its standing height."""


@dataclass
class ContactDiagram:
    diagram: object
    model: Model

    def plant_context(self, diagram_context):
        return self.model.plant.GetMyContextFromRoot(diagram_context)


def build_contact_diagram(subject: Subject, time_step: float = TIME_STEP_S, meshcat=None) -> ContactDiagram:
    """Plant + SceneGraph + ground, zero actuation (optionally a Meshcat visualizer)."""
    builder = DiagramBuilder()
    model = Model(subject, time_step=time_step, builder=builder, ground=True)
    plant = model.plant
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(plant.num_actuators())))
    builder.Connect(zero.get_output_port(), plant.get_actuation_input_port())
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer

        MeshcatVisualizer.AddToBuilder(builder, model.scene_graph, meshcat)
    return ContactDiagram(builder.Build(), model)


def ground_force(plant, plant_context, bodies: tuple[str, ...] | None = None) -> np.ndarray:
    """Sum of the contact forces (x, z) the ground exerts on the named bodies (all if None), N."""
    results = plant.get_contact_results_output_port().Eval(plant_context)
    inspector = plant.get_geometry_query_input_port().Eval(plant_context).inspector()
    total = np.zeros(2)
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        pair = info.point_pair()
        ground_is_b = inspector.GetName(pair.id_B) == GROUND_NAME
        body = plant.GetBodyFromFrameId(inspector.GetFrameId(pair.id_A if ground_is_b else pair.id_B))
        if bodies is None or body.name() in bodies:
            force = info.contact_force()[[0, 2]]  # on body B
            total += -force if ground_is_b else force
    return total


@dataclass(frozen=True)
class PassiveRun:
    """What a passive simulation did."""

    times: np.ndarray
    hip_height: np.ndarray
    ground_force: np.ndarray
    weight: float
    fell: bool


def simulate_passive(subject: Subject, duration: float = 1.0, locked: bool = False, meshcat=None) -> PassiveRun:
    """Release the model standing (springs unloaded) and let it go for ``duration`` s.

    ``locked`` locks every actuated joint in the standing pose (a rigid statue on its shoe
    springs); otherwise the joints are free and unactuated."""
    cd = build_contact_diagram(subject, meshcat=meshcat)
    plant = cd.model.plant
    simulator = Simulator(cd.diagram)
    context = cd.plant_context(simulator.get_mutable_context())
    q0 = standing_positions(cd.model)
    plant.SetPositions(context, q0)
    if locked:
        for name in cd.model.actuator_names():
            plant.GetJointByName(name).Lock(context)
    simulator.Initialize()
    times, heights, forces = [], [], []
    for t in np.arange(0.0, duration + 1e-12, 0.01):
        simulator.AdvanceTo(t)
        times.append(t)
        heights.append(plant.GetPositions(context)[cd.model.index("q_z")])
        forces.append(ground_force(plant, context)[1])
    heights = np.array(heights)
    weight = cd.model.total_mass() * -plant.gravity_field().gravity_vector()[2]
    fell = bool(heights.min() < FALL_HEIGHT_FRACTION * q0[cd.model.index("q_z")])
    return PassiveRun(np.array(times), heights, np.array(forces), weight, fell)
