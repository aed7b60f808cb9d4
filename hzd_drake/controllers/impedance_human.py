"""A joint-impedance human for the simulated walker (DESIGN §5, "Human side, for simulation"),
and the ideal prosthesis it is measured with.

Why not only the full-model feedback linearization of ``controllers.human``: that controller
needs the walker's contact set, and on the compliant station the contact set of a rigid-contact
gait flickers (a struck heel unloads to 0–4 N mid-rhs and lifts); on the wrong contact set it
commands its torque bounds and the walker falls within the first stride (docs/findings.md §6).
A human does not invert its contact dynamics. This one holds the gait's joint trajectory with
stiff joints and the gait's own torques, and adds the three reflexes a walker needs to keep a
planar gait alive on compliant ground (each measured, findings §6):

* **Rhythm that waits for the body.** The references run on a gait clock τ whose rate is
  1 + k_x (x − x_d(τ)) (clipped to ``rate_bounds``): when the hip lags its place on the gait the
  clock slows, and the desired rates are scaled by the same factor. On a fixed clock the walker
  drifts behind the gait by ~0.1 m per stride and falls in the second stride.
* **Torso balance.** The stance hip (the right hip from rhs to rhl, the prosthesis carrying the
  step; the left hip from lhs to lhl) holds the torso pitch instead of its joint angle, toward
  the gait's pitch leaned forward by ``lean`` · (ẋ_d − ẋ) when the walker is slow — as the
  feedback-linearizing human does, and as HZD controllers of bipeds do.
* **Push-off on demand.** In lts and lhl the left ankle's gait torque is scaled by
  1 + ``push_off`` · (ẋ_d − ẋ).

The prosthesis torque is not this controller's: it is whatever the prosthesis does.
``GaitPlayback`` is the ideal prosthesis — the gait's own torque plus PD toward the gait's
trajectory on the human's clock (port ``gait_time``) — the device that knows the gait and the
wearer's timing exactly, against which the paper's controllers can be measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import DiagramBuilder, EventStatus, LeafSystem

from hzd_drake import ports
from hzd_drake.controllers.gait import has_nodes
from hzd_drake.controllers.human import HumanStatus, declare_state_outputs, set_state_outputs
from hzd_drake.controllers.safety import clamp
from hzd_drake.domain_tracker import TRUE_DOMAIN
from hzd_drake.model import HUMAN_ACTUATORS, PROSTHESIS_ACTUATORS, Model
from hzd_drake.station import make_station

GAIT_TIME = "gait_time"
RIGHT_STANCE = ("rhs", "rts", "rhl")


@dataclass(frozen=True)
class ImpedanceHumanConfig:
    """Gains (SI units, per joint of ``HUMAN_ACTUATORS``); the same for every subject."""

    rate_hz: float = 1000.0
    k_p: float = 300.0  # N·m/rad, joint stiffness
    k_d: float = 10.0  # N·m·s/rad
    torso_k_p: float = 600.0  # N·m/rad on the torso pitch, at the stance hip
    torso_k_d: float = 60.0
    clock_gain: float = 5.0  # k_x, 1/m: clock-rate change per metre of lag behind the gait
    rate_bounds: tuple[float, float] = (0.5, 1.5)
    lean: float = 0.3  # rad per m/s of speed deficit
    push_off: float = 1.0  # relative push-off increase per m/s of speed deficit
    max_abs_velocity: float = 50.0  # state plausibility, rad/s or m/s


class GaitReference:
    """The gait's node trajectory (``Gait.sample``) repeated cycle after cycle on the gait clock
    τ: the state, torque and domain at τ, and the hip's forward position x_d(τ) advanced by one
    stride per cycle."""

    def __init__(self, model: Model, gait):
        if not has_nodes(gait):
            raise ValueError("the impedance human needs a gait with node trajectories (an optimized gait file)")
        self.gait = gait
        self.x = model.index("q_x")

    def at(self, tau: float):
        cycle, phase = divmod(tau, self.gait.period)
        q, v, u, domain = self.gait.sample(phase)
        return q, v, u, domain, q[self.x] + cycle * self.gait.stride_length


class JointTracking:
    """u = u_d − k_p (θ − θ_d) − k_d (θ̇ − θ̇_d) on the named actuators' joints, u_d from the gait's
    torque columns, and their effort limits. q and v share indices on this model (planar base,
    1-DOF joints), so the joint indices index both."""

    def __init__(self, model: Model, gait, actuators: tuple[str, ...]):
        names = model.actuator_names()
        self.u_max = model.effort_limits()[[names.index(a) for a in actuators]]
        self.u_columns = np.array([gait.actuators.index(a) for a in actuators])
        self.joints = np.array([model.plant.GetJointByName(a).position_start() for a in actuators])

    def torque(self, q, v, q_d, v_d, u_d, k_p: float, k_d: float) -> np.ndarray:
        j = self.joints
        return u_d[self.u_columns] - k_p * (q[j] - q_d[j]) - k_d * (v[j] - v_d[j])


class ImpedanceHumanControl:
    """The tick as a plain function: (torque, status, next τ) from the state and τ. Never raises
    on its inputs; the torque is always finite and within the human actuators' effort limits."""

    def __init__(self, model: Model, gait, config: ImpedanceHumanConfig | None = None):
        if model.subsystem:
            raise ValueError("the impedance human needs the full model, not the prosthesis subsystem")
        self.config = ImpedanceHumanConfig() if config is None else config
        self.reference = GaitReference(model, gait)
        self.tracking = JointTracking(model, gait, HUMAN_ACTUATORS)
        self.u_max = self.tracking.u_max
        self.x, self.pitch = model.index("q_x"), model.index("q_pitch")
        self.stance_hip = {side: HUMAN_ACTUATORS.index(hip) for side, hip in (("right", "right_hip"), ("left", "left_hip"))}
        self.ankle = HUMAN_ACTUATORS.index("left_ankle")
        self.nq = model.num_positions
        self.period = 1.0 / self.config.rate_hz

    def tick(self, x, tau: float):
        c = self.config
        x = np.asarray(x, float).reshape(-1)
        if not (x.size == 2 * self.nq and np.isfinite(x).all() and math.isfinite(tau)
                and (np.abs(x[self.nq:]) <= c.max_abs_velocity).all()):
            return np.zeros(len(HUMAN_ACTUATORS)), HumanStatus.BAD_INPUT, tau + self.period if np.isfinite(tau) else 0.0
        q, v = x[:self.nq], x[self.nq:]
        q_d, v_d, u_d, domain, x_d = self.reference.at(tau)
        rate = float(min(max(1.0 + c.clock_gain * (q[self.x] - x_d), c.rate_bounds[0]), c.rate_bounds[1]))
        v_d = rate * v_d
        u_ff = u_d[self.tracking.u_columns]
        u = self.tracking.torque(q, v, q_d, v_d, u_d, c.k_p, c.k_d)
        deficit = v_d[self.x] - v[self.x]
        hip = self.stance_hip["right" if domain in RIGHT_STANCE else "left"]
        pitch_d = q_d[self.pitch] - c.lean * deficit
        u[hip] = u_ff[hip] + c.torso_k_p * (q[self.pitch] - pitch_d) + c.torso_k_d * (v[self.pitch] - v_d[self.pitch])
        if domain in ("lts", "lhl"):
            u[self.ankle] += c.push_off * deficit * u_ff[self.ankle]
        clipped = clamp(u, self.u_max)
        status = HumanStatus.EXACT if (clipped == u).all() else HumanStatus.CONSTRAINED
        return clipped, status, tau + rate * self.period


class ImpedanceHuman(LeafSystem):
    """Drake system of :class:`ImpedanceHumanControl`, a periodic discrete update at
    ``config.rate_hz`` (1 kHz) holding its torque between ticks.

    Input: ``state`` (the plant's [q; v]). Outputs: ``human_torque`` (4, ``ports.HUMAN_TORQUE``
    order), ``human_status`` (1, ``HumanStatus``), ``gait_time`` (1, the clock τ, s)."""

    def __init__(self, model: Model, gait, config: ImpedanceHumanConfig | None = None):
        super().__init__()
        self.control = ImpedanceHumanControl(model, gait, config)
        self._state_input = self.DeclareVectorInputPort(ports.STATE, 2 * model.num_positions)
        self.DeclarePeriodicDiscreteUpdateEvent(self.control.period, 0.0, self._update)
        self._groups = declare_state_outputs(self, {ports.HUMAN_TORQUE: ports.HUMAN_TORQUE_SIZE, "human_status": 1,
                                                    GAIT_TIME: 1})

    def _update(self, context, discrete_state):
        tau = context.get_discrete_state(self._groups[-1]).get_value()[0]
        torque, status, tau_next = self.control.tick(self._state_input.Eval(context), float(tau))
        set_state_outputs(discrete_state, self._groups, (torque, float(status), tau_next))
        return EventStatus.Succeeded()


def domain_clock(gait, domain: int, since_entry: float) -> float:
    """A device's own phase from its sensed domain: the gait time of ``domain`` (an index in
    ``ports.DOMAIN_NAMES``) ``since_entry`` seconds after the domain's entry, held just short of
    its end until the next domain is sensed; NaN while no domain is known (< 0). This is the
    time-based τ of ``phase.py`` (the paper's in lts and lhl, ours also in rhs and lhs), here in
    every domain: the ideal device needs no state-based phase."""
    if domain < 0:
        return float("nan")
    name = ports.DOMAIN_NAMES[domain]
    return gait.domains[name].start + min(max(since_entry, 0.0), (1.0 - 1e-6) * gait.duration[name])


class WearerDomain(LeafSystem):
    """The gait's domain at the wearer's clock: input ``gait_time`` (the impedance human's τ, s),
    output ``prosthesis_domain`` (its index in ``ports.DOMAIN_NAMES``). A diagnostic oracle for
    the paper's controllers (``closed_loop.build_closed_loop(wearer_clock=True)``): their phase
    then follows the wearer exactly, as ``GaitPlayback(clock="human")``'s does."""

    def __init__(self, gait):
        super().__init__()
        self.gait = gait
        self.DeclareVectorInputPort(GAIT_TIME, 1)
        self.DeclareVectorOutputPort(ports.DOMAIN, 1, self._calc)

    def _calc(self, context, output):
        domain = self.gait.domain_at(float(self.get_input_port().Eval(context)[0]))  # periodic
        output.SetFromVector([float(ports.DOMAIN_NAMES.index(domain))])


class GaitPlayback(LeafSystem):
    """The ideal prosthesis (module docstring): u = u_d(τ) − k_p (θ − θ_d(τ)) − k_d (θ̇ − θ̇_d(τ))
    on the prosthesis knee and ankle at ``rate_hz``, saturated at the prosthesis's effort limits
    (zero torque while τ is unknown). ``clock`` picks τ: ``"human"``, the wearer's ``gait_time``
    (input port); ``"domain"``, the device's own phase from the station's contact domain,
    ``domain_clock`` on the inputs ``true_domain`` and ``true_domain_time`` (its entry time).

    Inputs: ``state`` and the clock's. Output: ``prosthesis_torque`` (2)."""

    CLOCK_PORTS = {"human": (GAIT_TIME,), "domain": (TRUE_DOMAIN, f"{TRUE_DOMAIN}_time")}
    CLOCKS = tuple(CLOCK_PORTS)

    def __init__(self, model: Model, gait, k_p: float = 600.0, k_d: float = 20.0, rate_hz: float = 1000.0,
                 clock: str = "human"):
        super().__init__()
        if clock not in self.CLOCKS:
            raise ValueError(f"clock must be one of {self.CLOCKS}, got {clock!r}")
        self.gait, self.clock = gait, clock
        self.reference = GaitReference(model, gait)
        self.tracking = JointTracking(model, gait, PROSTHESIS_ACTUATORS)
        self.u_max = self.tracking.u_max
        self.k_p, self.k_d, self.nq = k_p, k_d, model.num_positions
        self._state_input = self.DeclareVectorInputPort(ports.STATE, 2 * self.nq)
        self._clock_inputs = [self.DeclareVectorInputPort(name, 1) for name in self.CLOCK_PORTS[clock]]
        self._state = self.DeclareDiscreteState(ports.PROSTHESIS_TORQUE_SIZE)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / rate_hz, 0.0, self._update)
        self.DeclareStateOutputPort(ports.PROSTHESIS_TORQUE, self._state)

    def _tau(self, context) -> float:
        values = [float(port.Eval(context)[0]) for port in self._clock_inputs]
        if self.clock == "human":
            return values[0]
        domain, entry = values
        return domain_clock(self.gait, int(domain), context.get_time() - entry)

    def _update(self, context, discrete_state):
        x, tau = self._state_input.Eval(context), self._tau(context)
        u = np.zeros(ports.PROSTHESIS_TORQUE_SIZE)
        if np.isfinite(tau):
            q_d, v_d, u_d, _, _ = self.reference.at(tau)
            u = self.tracking.torque(x[:self.nq], x[self.nq:], q_d, v_d, u_d, self.k_p, self.k_d)
        discrete_state.get_mutable_vector(self._state).SetFromVector(
            clamp(u, self.u_max) if np.all(np.isfinite(u)) else np.zeros(ports.PROSTHESIS_TORQUE_SIZE))
        return EventStatus.Succeeded()


def ideal_walker(subject, gait, config: ImpedanceHumanConfig | None = None, *, clock: str = "human",
                 k_p: float = 600.0, k_d: float = 20.0, rate_hz: float = 1000.0):
    """Station + impedance human + ``GaitPlayback`` prosthesis (``clock``, gains and rate its),
    as (diagram, station): the walker with a perfect device. Its ``state`` and the human's
    ``gait_time`` are exported."""
    builder = DiagramBuilder()
    station = make_station(subject)
    s = builder.AddNamedSystem("station", station.diagram)
    model = Model(subject)
    human = builder.AddNamedSystem("human", ImpedanceHuman(model, gait, config))
    device = builder.AddNamedSystem("prosthesis", GaitPlayback(model, gait, k_p, k_d, rate_hz, clock))
    for system in (human, device):
        builder.Connect(s.GetOutputPort(ports.STATE), system.GetInputPort(ports.STATE))
    for name in GaitPlayback.CLOCK_PORTS[clock]:  # the wearer's clock, or the station's domain
        builder.Connect((human if name == GAIT_TIME else s).GetOutputPort(name), device.GetInputPort(name))
    builder.Connect(human.GetOutputPort(ports.HUMAN_TORQUE), s.GetInputPort(ports.HUMAN_TORQUE))
    builder.Connect(device.GetOutputPort(ports.PROSTHESIS_TORQUE), s.GetInputPort(ports.PROSTHESIS_TORQUE))
    builder.ExportOutput(s.GetOutputPort(ports.STATE), ports.STATE)
    builder.ExportOutput(human.GetOutputPort(GAIT_TIME), GAIT_TIME)
    return builder.Build(), station
