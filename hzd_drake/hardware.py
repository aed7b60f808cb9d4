"""The AMPRO3 hardware station (paper §V) and a device emulator, both on LCM through Drake.

``make_hardware_station`` is a Diagram with exactly the prosthesis ports of the simulated
station (``station.PROSTHESIS_INPUTS``/``PROSTHESIS_OUTPUTS``) plus a ``safety_status`` port:
sensor messages come in through ``LcmSubscriberSystem``s and are decoded to the port layouts
of ``hzd_drake.ports``; the prosthesis's own domain tracker runs on the received insole; the
controller's ``prosthesis_torque`` passes a safety filter — watchdog, torque clamp, slew limit
— and leaves as a command message through an ``LcmPublisherSystem``. This is the pattern of
Drake's former ManipulationStationHardwareInterface (notes §7). ``DrakeLcm("memq://")`` in
tests, ``udpm://`` on a device.

``make_device_emulator`` serves a simulated station over the same channels (subscribes to the
command, publishes the sensor readings at the sensors' rates), so a controller can run end to
end against it.

Timing: emulator messages leave ``LCM_OFFSET_S`` after each sensor sample, and the safety
filter runs ``2·LCM_OFFSET_S`` before each plant step, so that a message is seen by the same
plant step and controller tick as a direct connection would — the test that a controller gives
the same torques through this station as on the simulated one relies on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.lcm import DrakeLcm
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import Multiplexer

from hzd_drake import ports
from hzd_drake.domain_tracker import DOMAIN_ANOMALIES, DOMAIN_TIME, ProsthesisDomainTracker
from hzd_drake.lcm_messages import (
    insole_t,
    lcmt_force_torque,
    prosthesis_command_t,
    prosthesis_encoders_t,
    thigh_imu_t,
)
from hzd_drake.controllers.safety import clamp, within
from hzd_drake.model import PROSTHESIS_ACTUATORS, Model
from hzd_drake.sensors import SafetyConfig, StationConfig, load_config
from hzd_drake.station import PROSTHESIS_OUTPUTS, Station
from hzd_drake.subject import Subject

LCM_OFFSET_S = 1e-6
SAFETY_STATUS = "safety_status"
WAITING, ARMED, FAULT = 0.0, 1.0, 2.0
"""Safety status: waiting for the first message of every stream (zero torque), armed (the
controller's torque, clamped and slew-limited), fault (latched: a stream went stale or the
request was not finite; damping on fresh encoders, otherwise zero torque)."""


@dataclass(frozen=True)
class Stream:
    """One LCM stream: its port (``hzd_drake.ports``), channel, message type and converters
    between (time s, port vector) and a message."""

    port: str
    size: int
    channel: str
    lcm_type: type
    to_message: Callable[[float, np.ndarray], object]
    from_message: Callable[[object], tuple[float, np.ndarray]]


def _fixed(port: str, size: int, channel: str, lcm_type) -> Stream:
    return Stream(port, size, channel, lcm_type,
                  lambda t, x: lcm_type(round(t * 1e6), x),
                  lambda m: (m.utime * 1e-6, np.array(m.values)))


def _force_torque(t: float, x: np.ndarray) -> lcmt_force_torque:
    """F_f = (f_x, f_z, m about −y) as a 6-axis reading: ty is about +y, so ty = −m."""
    m = lcmt_force_torque()
    m.timestamp = round(t * 1e3)
    m.fx, m.fz, m.ty = float(x[0]), float(x[1]), -float(x[2])
    return m


SENSOR_STREAMS = (
    _fixed(ports.ENCODERS, ports.ENCODERS_SIZE, "AMPRO3_ENCODERS", prosthesis_encoders_t),
    _fixed(ports.IMU, ports.IMU_SIZE, "AMPRO3_IMU", thigh_imu_t),
    Stream(ports.LOAD_CELL, ports.LOAD_CELL_SIZE, "AMPRO3_LOAD_CELL", lcmt_force_torque, _force_torque,
           lambda m: (m.timestamp * 1e-3, np.array([m.fx, m.fz, -m.ty]))),
    _fixed(ports.INSOLE, ports.INSOLE_SIZE, "AMPRO3_INSOLE", insole_t),
)
COMMAND_STREAM = _fixed(ports.PROSTHESIS_TORQUE, ports.PROSTHESIS_TORQUE_SIZE, "AMPRO3_COMMAND",
                        prosthesis_command_t)


def stream_periods(config: StationConfig) -> dict[str, float]:
    """How often each sensor stream publishes: its sensor's sampling period."""
    return {ports.ENCODERS: config.encoders.period_s, ports.IMU: config.imu.period_s,
            ports.LOAD_CELL: config.load_cell.period_s, ports.INSOLE: config.insole.scan_period_s}


class MessageDecoder(LeafSystem):
    """Message (abstract input ``message``) → its vector on ``stream.port`` and its time stamp
    (s) on ``stamp``; no state, so no delay beyond the transport's."""

    def __init__(self, stream: Stream):
        super().__init__()
        self.stream = stream
        self._message = self.DeclareAbstractInputPort("message", AbstractValue.Make(stream.lcm_type()))
        self.DeclareVectorOutputPort(stream.port, stream.size, lambda c, out: out.SetFromVector(self._decode(c)[1]))
        self.DeclareVectorOutputPort("stamp", 1, lambda c, out: out.SetFromVector([self._decode(c)[0]]))

    def _decode(self, context):
        return self.stream.from_message(self._message.Eval(context))


class MessageEncoder(LeafSystem):
    """Vector input ``stream.port`` → message on ``message``, stamped with the context time."""

    def __init__(self, stream: Stream):
        super().__init__()
        self.stream = stream
        self._value = self.DeclareVectorInputPort(stream.port, stream.size)
        self.DeclareAbstractOutputPort(
            "message", lambda: AbstractValue.Make(stream.lcm_type()),
            lambda c, out: out.set_value(stream.to_message(c.get_time(), self._value.Eval(c))),
        )


class SafetyFilter(LeafSystem):
    """The hardware safety layer (notes/anchors.md: watchdog, torque clamp, slew limit), a
    discrete update every ``config.period_s``.

    Inputs: ``request`` (the controller's torque), ``encoders``, ``stamps`` (one per sensor
    stream). Watchdog: a stream is stale when its stamp has not changed for ``missed_messages``
    of its periods (local clock only: the device's clock need not agree). Outputs: ``command``
    and ``safety_status`` (``WAITING``/``ARMED``/``FAULT``). Armed: the request clamped to
    ±``torque_limit_nm`` and moved by at most ``slew_nm_per_s``·period per tick. Fault: at once
    (no slew: reaching the passive state wins over smoothness) −``fault_damping``·θ̇ while the
    encoders are fresh and their rates finite and within ``max_abs_rate_rad_s``, else zero;
    latched until the context is re-initialized."""

    def __init__(self, config: SafetyConfig, periods: list[float], encoder_stream: int = 0, offset_s: float = 0.0):
        super().__init__()
        self.config = config
        self.n = len(periods)
        self.timeouts = config.missed_messages * np.asarray(periods)
        self.encoder_stream = encoder_stream
        self.limit = np.asarray(config.torque_limit_nm, dtype=float)
        self._request = self.DeclareVectorInputPort("request", ports.PROSTHESIS_TORQUE_SIZE)
        self._encoders = self.DeclareVectorInputPort("encoders", ports.ENCODERS_SIZE)
        self._stamps = self.DeclareVectorInputPort("stamps", self.n)
        # state: last stamps (n), local time each changed (n; NaN = never), command (2), status
        self.DeclareDiscreteState(2 * self.n + 3)
        self.DeclarePeriodicDiscreteUpdateEvent(config.period_s, offset_s, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclareVectorOutputPort("command", 2, lambda c, out: out.SetFromVector(self._state(c)[-3:-1]),
                                     {self.xd_ticket()})
        self.DeclareVectorOutputPort(SAFETY_STATUS, 1, lambda c, out: out.SetFromVector(self._state(c)[-1:]),
                                     {self.xd_ticket()})

    @staticmethod
    def _state(context) -> np.ndarray:
        return context.get_discrete_state_vector().CopyToVector()

    def _initialize(self, context, discrete_state):
        x = np.zeros(2 * self.n + 3)
        x[: self.n] = self._stamps.Eval(context)  # whatever is there before the first message
        x[self.n: 2 * self.n] = np.nan
        x[-1] = WAITING
        discrete_state.set_value(x)

    def _update(self, context, discrete_state):
        x, t = self._state(context), context.get_time()
        stamps, seen = x[: self.n], x[self.n: 2 * self.n]
        new = self._stamps.Eval(context)
        changed = new != stamps
        seen[changed], stamps[:] = t, new
        stale = ~(t - seen <= self.timeouts)  # never seen counts as stale
        request = self._request.Eval(context)
        status = x[-1]
        if status == WAITING and not stale.any():
            status = ARMED
        if status == ARMED and (stale.any() or not np.all(np.isfinite(request))):
            status = FAULT
        x[-3:-1] = self._command(status, x[-3:-1], request, stale, context)
        x[-1] = status
        discrete_state.set_value(x)

    def _command(self, status, last, request, stale, context) -> np.ndarray:
        if status == WAITING:
            return np.zeros(2)
        if status == FAULT:
            if stale[self.encoder_stream]:
                return np.zeros(2)
            rates = self._encoders.Eval(context)[2:]
            if not within(rates, self.config.max_abs_rate_rad_s):  # a fresh message can still carry NaN
                return np.zeros(2)
            return clamp(-self.config.fault_damping_nm_s_per_rad * rates, self.limit)
        step = self.config.slew_nm_per_s * self.config.period_s
        return np.clip(last + np.clip(request - last, -step, step), -self.limit, self.limit)


def make_hardware_station(subject: Subject, lcm: DrakeLcm, config: StationConfig | None = None,
                          initial_domain: str = "rhs"):
    """The hardware station Diagram of ``subject`` on ``lcm`` (the subject's model gives the
    tracker its foot geometry)."""
    config = load_config() if config is None else config
    model = Model(subject)
    _check_torque_limit(config.safety, model)
    builder = DiagramBuilder()
    builder.AddSystem(LcmInterfaceSystem(lcm))
    decoders = {}
    for stream in SENSOR_STREAMS:
        subscriber = builder.AddSystem(LcmSubscriberSystem.Make(stream.channel, stream.lcm_type, lcm))
        decoder = builder.AddNamedSystem(f"{stream.port}_decoder", MessageDecoder(stream))
        builder.Connect(subscriber.get_output_port(), decoder.GetInputPort("message"))
        builder.ExportOutput(decoder.GetOutputPort(stream.port), stream.port)
        decoders[stream.port] = decoder

    tracker = builder.AddNamedSystem("prosthesis_domain_tracker",
                                     ProsthesisDomainTracker(model, config.prosthesis_tracker, initial_domain))
    builder.Connect(decoders[ports.INSOLE].GetOutputPort(ports.INSOLE), tracker.GetInputPort(ports.INSOLE))
    for name in (ports.DOMAIN, DOMAIN_TIME, DOMAIN_ANOMALIES):
        builder.ExportOutput(tracker.GetOutputPort(name), name)

    safety = _add_safety_filter(builder, config, decoders)
    builder.ExportInput(safety.GetInputPort("request"), ports.PROSTHESIS_TORQUE)
    builder.ExportOutput(safety.GetOutputPort(SAFETY_STATUS), SAFETY_STATUS)
    encoder = builder.AddSystem(MessageEncoder(COMMAND_STREAM))
    publisher = builder.AddSystem(LcmPublisherSystem.Make(
        COMMAND_STREAM.channel, COMMAND_STREAM.lcm_type, lcm, publish_period=config.safety.period_s,
        publish_offset=config.safety.period_s - LCM_OFFSET_S))
    builder.Connect(safety.GetOutputPort("command"), encoder.get_input_port())
    builder.Connect(encoder.get_output_port(), publisher.get_input_port())
    diagram = builder.Build()
    diagram.set_name("hardware_station")
    return diagram


def _check_torque_limit(safety: SafetyConfig, model: Model) -> None:
    """The filter's clamp may be tighter than the drives' effort limits (the URDF's, which the
    controllers clamp to), never looser: the two live in different files."""
    names = list(model.actuator_names())
    effort = model.effort_limits()[[names.index(n) for n in PROSTHESIS_ACTUATORS]]
    if np.any(np.asarray(safety.torque_limit_nm, dtype=float) > effort):
        raise ValueError(f"safety.torque_limit_nm {list(safety.torque_limit_nm)} exceeds the prosthesis's "
                         f"effort limits {effort.tolist()} N·m (knee, ankle)")


def _add_safety_filter(builder: DiagramBuilder, config: StationConfig, decoders: dict) -> SafetyFilter:
    """The filter, wired to the decoders' stamps (in ``SENSOR_STREAMS`` order) and encoders; it
    runs just before each plant step of a co-simulated station (see the module docstring)."""
    periods = stream_periods(config)
    safety = builder.AddNamedSystem("safety_filter", SafetyFilter(
        config.safety, [periods[s.port] for s in SENSOR_STREAMS],
        encoder_stream=[s.port for s in SENSOR_STREAMS].index(ports.ENCODERS),
        offset_s=config.safety.period_s - 2 * LCM_OFFSET_S))
    stamps = builder.AddSystem(Multiplexer([1] * len(SENSOR_STREAMS)))
    for i, stream in enumerate(SENSOR_STREAMS):
        builder.Connect(decoders[stream.port].GetOutputPort("stamp"), stamps.get_input_port(i))
    builder.Connect(stamps.get_output_port(), safety.GetInputPort("stamps"))
    builder.Connect(decoders[ports.ENCODERS].GetOutputPort(ports.ENCODERS), safety.GetInputPort("encoders"))
    return safety


def make_device_emulator(station: Station, lcm: DrakeLcm):
    """The simulated ``station`` behind LCM: its sensor readings published at their sampling
    periods (``LCM_OFFSET_S`` after each sample), the command received into
    ``prosthesis_torque``. Exports the station's other inputs and outputs (human torque, truth)."""
    builder = DiagramBuilder()
    builder.AddSystem(LcmInterfaceSystem(lcm))
    sim = builder.AddSystem(station.diagram)
    periods = stream_periods(station.config)
    for stream in SENSOR_STREAMS:
        encoder = builder.AddSystem(MessageEncoder(stream))
        publisher = builder.AddSystem(LcmPublisherSystem.Make(
            stream.channel, stream.lcm_type, lcm, publish_period=periods[stream.port], publish_offset=LCM_OFFSET_S))
        builder.Connect(sim.GetOutputPort(stream.port), encoder.get_input_port())
        builder.Connect(encoder.get_output_port(), publisher.get_input_port())
    subscriber = builder.AddSystem(LcmSubscriberSystem.Make(COMMAND_STREAM.channel, COMMAND_STREAM.lcm_type, lcm))
    command = builder.AddSystem(MessageDecoder(COMMAND_STREAM))
    builder.Connect(subscriber.get_output_port(), command.GetInputPort("message"))
    builder.Connect(command.GetOutputPort(COMMAND_STREAM.port), sim.GetInputPort(ports.PROSTHESIS_TORQUE))
    builder.ExportInput(sim.GetInputPort(ports.HUMAN_TORQUE), ports.HUMAN_TORQUE)
    for i in range(sim.num_output_ports()):
        name = sim.get_output_port(i).get_name()
        if name not in PROSTHESIS_OUTPUTS:
            builder.ExportOutput(sim.get_output_port(i), name)
    diagram = builder.Build()
    diagram.set_name("device_emulator")
    return diagram
