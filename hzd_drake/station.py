"""The simulated AMPRO3 station (DESIGN §1, §2): the human–prosthesis plant with ground contact,
the prosthesis's sensors (paper §V), its own domain tracker, and the truth a simulation can add
(state, per-point contact forces, noise-free readings, a contact-based domain for the human
controller). ``hzd_drake.hardware`` builds a station with the same prosthesis ports on LCM.

Plant: discrete MultibodyPlant, point contact, SAP, 1 ms (``contact_plant.TIME_STEP_S``). SAP
is Drake's convex, unconditionally stable discrete solver: it takes the stiff sole spheres and
the 60 000 N/m shoe springs (paper §II) at 1 ms, where a continuous plant's regularized
friction collapses the step size; it supports ``Joint.Lock`` (the standing stand), and at 1 ms
its static forces match the analytic values to < 0.1 % (notes/drake-1.51.md §2–3). 1 ms is 9×
faster than the 111 Hz controller and resolves the ~10 ms heel-strike transients.

Ports (``hzd_drake.ports`` layouts). Inputs: ``prosthesis_torque`` (2), ``human_torque`` (4).
Prosthesis outputs (``PROSTHESIS_OUTPUTS``): the four sensor readings and the prosthesis
tracker's domain, entry time and anomaly count. Truth outputs: ``state``, ``contact_forces``,
``true_encoders``, ``true_imu``, ``true_load_cell``, ``true_insole``, ``true_domain`` (+ ``_time``,
``_anomalies``). ``state`` is always the full model's [q; v] (``Model``'s layout): a compliant socket
(``sensors.SocketConfig``) adds plant coordinates that it leaves out; ``Station.set_state`` puts
a full-model state into the plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import MatrixGain, Multiplexer

from hzd_drake import ports
from hzd_drake.contact_plant import TIME_STEP_S
from hzd_drake.domain_tracker import (
    CONTACT_FORCES,
    DOMAIN_ANOMALIES,
    DOMAIN_TIME,
    TRUE_DOMAIN,
    ProsthesisDomainTracker,
    TrueDomainTracker,
)
from hzd_drake.model import CONTACT_POINTS, HUMAN_ACTUATORS, PROSTHESIS_ACTUATORS, SOCKET_JOINT, Model
from hzd_drake.render import standing_positions
from hzd_drake.sensors import Encoders, Insole, LoadCell, StationConfig, ThighImu, load_config
from hzd_drake.subject import Subject

PROSTHESIS_INPUTS = (ports.PROSTHESIS_TORQUE,)
PROSTHESIS_OUTPUTS = (ports.ENCODERS, ports.IMU, ports.LOAD_CELL, ports.INSOLE, ports.DOMAIN, DOMAIN_TIME,
                      DOMAIN_ANOMALIES)
"""The ports a prosthesis controller may use: the same on the simulated and hardware stations."""
TRUTH = {ports.ENCODERS: "true_encoders", ports.IMU: "true_imu", ports.LOAD_CELL: "true_load_cell",
         ports.INSOLE: "true_insole"}
"""Each sensor's noise-free, lag-free reading (``truth`` port of the sensor) as exported."""


class ContactForces(LeafSystem):
    """Truth: the force (f_x, f_z) of the ground on each contact point rh, rt, lh, lt (the
    URDF's sole spheres of those names), from the plant's contact results."""

    def __init__(self, model: Model):
        super().__init__()
        inspector = model.scene_graph.model_inspector()
        self._point = {}
        for body in ("right_sole", "left_sole"):
            frame_id = model.plant.GetBodyFrameIdOrThrow(model.plant.GetBodyByName(body).index())
            for gid in inspector.GetGeometries(frame_id):
                name = inspector.GetName(gid).split("::")[-1]
                if name in CONTACT_POINTS:
                    self._point[gid] = CONTACT_POINTS.index(name)
        if sorted(self._point.values()) != list(range(len(CONTACT_POINTS))):
            raise ValueError(f"the soles' collision geometries are not exactly {CONTACT_POINTS}")
        self._results = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        # Only the results as prerequisite: by default the time's advance would drop the cached
        # value, and it was computed twice a step (the logger's and the true tracker's).
        self.DeclareVectorOutputPort(CONTACT_FORCES, 2 * len(CONTACT_POINTS), self._calc,
                                     {self.input_port_ticket(self._results.get_index())})

    def _calc(self, context, output):
        results = self._results.Eval(context)
        forces = np.zeros((len(CONTACT_POINTS), 2))
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            pair = info.point_pair()
            f = info.contact_force()[::2]  # (f_x, f_z) on body B
            row = self._point.get(pair.id_B)
            if row is not None:
                forces[row] += f
            elif (row := self._point.get(pair.id_A)) is not None:
                forces[row] -= f
        output.SetFromVector(forces.ravel())


@dataclass
class Station:
    """A built station Diagram and what it was built from."""

    diagram: object
    model: Model
    config: StationConfig
    state_rows: np.ndarray  # plant-state index of each entry of the exported ``state`` (rigid layout)

    def plant_context(self, root_context):
        return self.model.plant.GetMyContextFromRoot(root_context)

    def set_state(self, root_context, q, v) -> None:
        """Put the full model's (q, v) (the exported ``state`` layout) into the plant; a
        compliant socket starts undeflected."""
        x = np.zeros(self.model.plant.num_multibody_states())
        x[self.state_rows] = np.concatenate([q, v])
        self.model.plant.SetPositionsAndVelocities(self.plant_context(root_context), x)

    def lock_joints(self, root_context, names: tuple[str, ...] | None = None) -> None:
        """Lock the named joints (default: every actuated one — the standing stand) where
        they are; SAP supports joint locking."""
        plant = self.model.plant
        for name in self.model.actuator_names() if names is None else names:
            plant.GetJointByName(name).Lock(self.plant_context(root_context))


def standing_simulator(station: Station, locked: tuple[str, ...] | None = None) -> Simulator:
    """A Simulator of ``station`` released standing (``render.standing_positions``: soles
    flat, springs unloaded) with the ``locked`` joints locked (default: all actuated ones)
    and zero torque on any input left unconnected; initialized."""
    simulator = Simulator(station.diagram)
    root = simulator.get_mutable_context()
    for name, size in ((ports.HUMAN_TORQUE, ports.HUMAN_TORQUE_SIZE), (ports.PROSTHESIS_TORQUE, ports.PROSTHESIS_TORQUE_SIZE)):
        station.diagram.GetInputPort(name).FixValue(root, np.zeros(size))
    station.model.plant.SetPositions(station.plant_context(root), standing_positions(station.model))
    station.lock_joints(root, locked)
    simulator.Initialize()
    return simulator


def _add_actuation(builder: DiagramBuilder, model: Model) -> None:
    """Export ``human_torque`` and ``prosthesis_torque`` and route them to the plant's
    actuators by name, whatever order the plant keeps them in."""
    order = HUMAN_ACTUATORS + PROSTHESIS_ACTUATORS
    mux = builder.AddSystem(Multiplexer([ports.HUMAN_TORQUE_SIZE, ports.PROSTHESIS_TORQUE_SIZE]))
    names = model.actuator_names()
    permutation = np.array([[float(a == b) for b in order] for a in names])
    gain = builder.AddSystem(MatrixGain(permutation))
    builder.Connect(mux.get_output_port(), gain.get_input_port())
    builder.Connect(gain.get_output_port(), model.plant.get_actuation_input_port())
    builder.ExportInput(mux.get_input_port(0), ports.HUMAN_TORQUE)
    builder.ExportInput(mux.get_input_port(1), ports.PROSTHESIS_TORQUE)


def _add_sensors(builder: DiagramBuilder, model: Model, config: StationConfig) -> dict:
    plant = model.plant
    sensors = {
        ports.ENCODERS: Encoders(model, config.encoders),
        ports.IMU: ThighImu(model, config.imu),
        ports.LOAD_CELL: LoadCell(model, config.load_cell),
        ports.INSOLE: Insole(model, config.insole),
    }
    for name, sensor in sensors.items():
        builder.AddNamedSystem(name, sensor)
        builder.Connect(plant.get_state_output_port(), sensor.GetInputPort("state"))
        if sensor.HasInputPort("reaction_forces"):
            builder.Connect(plant.get_reaction_forces_output_port(), sensor.GetInputPort("reaction_forces"))
        builder.ExportOutput(sensor.GetOutputPort(name), name)
        builder.ExportOutput(sensor.GetOutputPort("truth"), TRUTH[name])
    return sensors


def make_station(subject: Subject, config: StationConfig | None = None, *, time_step: float = TIME_STEP_S,
                 initial_domain: str = "rhs", meshcat=None, support: bool = False) -> Station:
    """The simulated station of ``subject``; ``config`` defaults to ``config/sensors.yaml``;
    ``initial_domain`` seeds both trackers; ``meshcat`` adds a visualizer; ``support`` exports
    the input ``support_force`` (``ports.SUPPORT_FORCE``, to be connected)."""
    config = load_config() if config is None else config
    builder = DiagramBuilder()
    model = Model(subject, time_step=time_step, builder=builder, ground=True, socket=config.socket)
    plant = model.plant
    _add_actuation(builder, model)
    sensors = _add_sensors(builder, model, config)

    contacts = builder.AddNamedSystem("contact_forces", ContactForces(model))
    builder.Connect(plant.get_contact_results_output_port(), contacts.GetInputPort("contact_results"))
    truth = builder.AddNamedSystem("true_domain_tracker", TrueDomainTracker(config.true_tracker, initial_domain))
    builder.Connect(contacts.get_output_port(), truth.GetInputPort(CONTACT_FORCES))
    tracker = builder.AddNamedSystem("prosthesis_domain_tracker",
                                     ProsthesisDomainTracker(model, config.prosthesis_tracker, initial_domain))
    builder.Connect(sensors[ports.INSOLE].GetOutputPort(ports.INSOLE), tracker.GetInputPort(ports.INSOLE))

    for name in (ports.DOMAIN, DOMAIN_TIME, DOMAIN_ANOMALIES):
        builder.ExportOutput(tracker.GetOutputPort(name), name)
    for name in (TRUE_DOMAIN, f"{TRUE_DOMAIN}_time", f"{TRUE_DOMAIN}_anomalies"):
        builder.ExportOutput(truth.GetOutputPort(name), name)
    rows = _state_rows(model)
    if np.array_equal(rows, np.arange(plant.num_multibody_states())):
        builder.ExportOutput(plant.get_state_output_port(), ports.STATE)
    else:  # a compliant socket's coordinates are not the full model's
        select = builder.AddNamedSystem("state_selector", MatrixGain(np.eye(plant.num_multibody_states())[rows]))
        builder.Connect(plant.get_state_output_port(), select.get_input_port())
        builder.ExportOutput(select.get_output_port(), ports.STATE)
    builder.ExportOutput(contacts.get_output_port(), CONTACT_FORCES)
    if support:
        _add_support_input(builder, model)
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer

        MeshcatVisualizer.AddToBuilder(builder, model.scene_graph, meshcat)
    diagram = builder.Build()
    diagram.set_name("station")
    return Station(diagram, model, config, rows)


def _add_support_input(builder: DiagramBuilder, model: Model) -> None:
    """Export ``support_force`` onto the plant's applied generalized force, on the base
    coordinates (velocity index = position index on this planar model)."""
    plant = model.plant
    to_plant = np.zeros((plant.num_velocities(), len(ports.SUPPORT_COORDINATES)))
    for j, name in enumerate(ports.SUPPORT_COORDINATES):
        to_plant[model.index(name), j] = 1.0
    gain = builder.AddNamedSystem("support_input", MatrixGain(to_plant))
    builder.Connect(gain.get_output_port(), plant.get_applied_generalized_force_input_port())
    builder.ExportInput(gain.get_input_port(), ports.SUPPORT_FORCE)


def _state_rows(model: Model) -> np.ndarray:
    """Plant-state rows of the full model's [q; v]: all but a compliant socket's coordinates
    (the planar joint's, positions and velocities alike on this planar model)."""
    plant = model.plant
    keep = np.ones(plant.num_positions(), dtype=bool)
    if model.socket_bushing is not None:
        joint = plant.GetJointByName(SOCKET_JOINT)
        keep[joint.position_start():joint.position_start() + joint.num_positions()] = False
    rows = np.flatnonzero(keep)
    return np.concatenate([rows, plant.num_positions() + rows])
