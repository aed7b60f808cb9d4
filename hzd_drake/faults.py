"""Fault injection (issue 8): sensor, actuation and model faults as Drake Systems spliced into a
closed loop (``closed_loop.build_closed_loop(..., faults=...)``) — between the station's prosthesis
sensor ports and the prosthesis controller, or between the controller's torque and the station —
plus model mismatch and a push, which act on the station's plant in a new root context.

A fault is a name of :data:`FAULTS` and a level, written ``NAME[=VALUE[,VALUE]]`` on the command
line (:func:`parse_fault`; missing values take the documented defaults). Faults with an onset start
at ``Fault.onset_s`` (default :data:`ONSET_S`); the others act over the whole run. Several faults
are inserted in the order given, each on the output of the previous one. Everything is
deterministic: noise is a function of (seed, sample index), as in ``sensors``.

Choices:

* dropout → NaN, not zeros: a lost channel is reported invalid by its driver, and NaN is what the
  controller's safety layer is built to catch (``safety.SensorLimits``: its fallback law); zeros are a
  plausible reading (an unloaded foot) that no check can flag, so they would test nothing but luck.
* missed tick → every n-th controller tick is missed: the drive keeps the previous command for
  one more period (a real-time loop that overruns periodically).
* The insole faults reach the controller only: the prosthesis domain tracker runs inside the
  station on the insole before these systems (``sensor_latency`` does delay its domain output).
* The logged ``prosthesis_torque`` is the controller's command; the torque faults only ever
  apply a held or saturated copy of it, so |applied| ≤ |commanded| ≤ the controller's bound.
* The station does not export the plant's ``applied_spatial_force`` input, so the push fixes it in
  the root context and its System rewrites the fixed value every plant step (:class:`Push`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import Saturation

from hzd_drake import ports
from hzd_drake.contact_plant import TIME_STEP_S
from hzd_drake.sensors import gaussian

ONSET_S = 0.5
"""Default onset: inside the first step, so that even a short (or falling) run meets the fault."""
SEED = 8
"""Default seed of the fault noise (the sensors use 11–13)."""
JOINTS = ("knee", "ankle")
"""The prosthesis joints in ``ports`` order (encoders, torque)."""
HUMAN_LINKS = ("torso", "left_thigh", "left_shank", "left_foot", "right_thigh")
PROSTHESIS_LINKS = ("prosthesis_socket", "prosthesis_shank", "prosthesis_foot")
PUSHED_BODY = "torso"


# -- the Systems ------------------------------------------------------------------------------
class _Alteration(LeafSystem):
    """A stateless pass-through of one vector signal changed by ``alter(t, u)``."""

    def __init__(self, size: int):
        super().__init__()
        self._u = self.DeclareVectorInputPort("u", size)
        self.DeclareVectorOutputPort("y", size, self._calc)

    def _calc(self, context, output):
        output.SetFromVector(self.alter(context.get_time(), self._u.Eval(context)))

    def alter(self, t: float, u: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class Dropout(_Alteration):
    """NaN on every entry over [start, start + duration] (module docstring: why NaN)."""

    def __init__(self, size: int, start: float, duration: float):
        super().__init__(size)
        self.start, self.end = start, start + duration

    def alter(self, t, u):
        return np.full_like(u, np.nan) if self.start <= t <= self.end else u


class Offset(_Alteration):
    """From ``start`` on, u + step + rate·(t − start): a bias jump (``step``) or a drift (``rate``)."""

    def __init__(self, start: float, step, rate):
        self.step, self.rate = np.asarray(step, float), np.asarray(rate, float)
        super().__init__(self.step.size)
        self.start = start

    def alter(self, t, u):
        return u + self.step + self.rate * (t - self.start) if t >= self.start else u


class ExtraNoise(_Alteration):
    """From ``start`` on, u + zero-mean Gaussian noise of standard deviations ``std``, one draw per
    ``period`` held in between (the sensor's own sample clock), from (``seed``, sample index)."""

    def __init__(self, std, period: float, seed: int, start: float):
        self.std = np.asarray(std, float)
        super().__init__(self.std.size)
        self.period, self.seed, self.start = period, seed, start

    def alter(self, t, u):
        return u + gaussian(self.seed, math.floor(t / self.period + 1e-9), self.std) if t >= self.start else u


class Latency(LeafSystem):
    """Delays a signal held on the grid k·``period`` (every station sensor is) by ``steps`` periods.

    An update at k·period sees its input before the simultaneous updates of its source, i.e. the
    value held over the period before; it stores that in a ring of the last ``steps`` values, and
    the output is the oldest: the value held over [(k − steps)·period, (k − steps + 1)·period).
    Until ``steps`` values are stored the oldest one is output (the first reading held), and the
    input itself before the first update. State: [values stored, ring oldest first]."""

    def __init__(self, size: int, steps: int, period: float):
        super().__init__()
        self.size, self.steps = size, steps
        self._u = self.DeclareVectorInputPort("u", size)
        self.DeclareDiscreteState(1 + steps * size)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("y", size, self._calc)

    def _update(self, context, discrete_state):
        x = context.get_discrete_state_vector().get_value()
        ring = np.concatenate([x[1 + self.size:], self._u.Eval(context)])
        discrete_state.set_value(np.concatenate([[min(x[0] + 1, self.steps)], ring]))

    def _calc(self, context, output):
        x = context.get_discrete_state_vector().get_value()
        stored = int(x[0])
        output.SetFromVector(x[1:].reshape(self.steps, self.size)[self.steps - stored] if stored
                             else self._u.Eval(context))


class StuckEncoder(LeafSystem):
    """From ``start`` on, the angle of encoder ``joint`` (0 knee, 1 ankle, ``ports.ENCODERS``)
    holds its last reading before ``start`` and its drive-reported rate — a difference of that
    frozen count — is 0; the other joint passes. Samples at the encoder ``period``."""

    def __init__(self, joint: int, start: float, period: float):
        super().__init__()
        self.joint, self.start = joint, start
        self._u = self.DeclareVectorInputPort("u", ports.ENCODERS_SIZE)
        self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("y", ports.ENCODERS_SIZE, self._calc)

    def _update(self, context, discrete_state):
        if context.get_time() <= self.start:
            discrete_state.set_value([self._u.Eval(context)[self.joint]])

    def _calc(self, context, output):
        y = self._u.Eval(context).copy()
        if context.get_time() >= self.start:
            y[self.joint], y[2 + self.joint] = context.get_discrete_state_vector()[0], 0.0
        output.SetFromVector(y)


class MissedTicks(LeafSystem):
    """The drive misses every ``every``-th controller tick (ticks every ``period`` from t = 0,
    the first counted 1): over a missed tick it keeps applying the previous command. An update at
    a tick sees the command of the tick before (its source updates at the same time), so the
    state [ticks seen, previous command] holds exactly what a missed tick repeats."""

    def __init__(self, every: int, period: float, size: int = ports.PROSTHESIS_TORQUE_SIZE):
        super().__init__()
        self.every = every
        self._u = self.DeclareVectorInputPort("u", size)
        self.DeclareDiscreteState(1 + size)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("y", size, self._calc)

    def _update(self, context, discrete_state):
        ticks = context.get_discrete_state_vector()[0] + 1
        discrete_state.set_value(np.concatenate([[ticks], self._u.Eval(context)]))

    def _calc(self, context, output):
        x = context.get_discrete_state_vector().get_value()
        missed = x[0] > 0 and int(x[0]) % self.every == 0
        output.SetFromVector(x[1:] if missed else self._u.Eval(context))


class Push(LeafSystem):
    """A horizontal force ``force`` (N, + forward along world x) on ``body`` at its centre of mass
    over the plant steps k·h ∈ [start, start + duration): round(duration/h) steps, impulse
    force·duration.

    The plant's ``applied_spatial_force`` input is not exported by the station, so :meth:`attach`
    fixes it in a new root context and keeps the handle in this System's abstract state; a
    publish event every plant step h — at time k·h it runs before the plant's update from k·h —
    writes the force for that step into the fixed value."""

    def __init__(self, plant, body, force: float, start: float, duration: float):
        super().__init__()
        self.plant, self.h = plant, plant.time_step()
        self.steps = range(round(start / self.h), round((start + duration) / self.h))
        self.force = ExternallyAppliedSpatialForce()
        self.force.body_index, self.force.p_BoBq_B = body.index(), body.default_com()
        self.force.F_Bq_W = SpatialForce(np.zeros(3), np.array([force, 0.0, 0.0]))
        self.DeclareAbstractState(AbstractValue.Make(None))
        self.DeclarePeriodicPublishEvent(self.h, 0.0, self._publish)

    def attach(self, root_context) -> None:
        """Fix the plant's applied-force input in ``root_context`` (no force yet) and keep its handle."""
        handle = self.plant.get_applied_spatial_force_input_port().FixValue(
            self.plant.GetMyMutableContextFromRoot(root_context), [])
        self.GetMyMutableContextFromRoot(root_context).get_mutable_abstract_state(0).set_value(handle)

    def _publish(self, context):
        handle = context.get_abstract_state(0).get_value()
        if handle is not None:
            handle.GetMutableData().set_value([self.force] if round(context.get_time() / self.h) in self.steps else [])


def scale_masses(plant, context, bodies, factor: float) -> None:
    """Mass and rotational inertia of ``bodies`` × ``factor`` in the plant ``context`` (centre of
    mass kept): a model mismatch that the controllers, keeping the nominal model, do not know."""
    for name in bodies:
        body = plant.GetBodyByName(name)
        M = body.CalcSpatialInertiaInBodyFrame(context)
        body.SetSpatialInertiaInBodyFrame(context, SpatialInertia(factor * M.get_mass(), M.get_com(), M.get_unit_inertia()))


# -- insertion into a closed loop ---------------------------------------------------------------
@dataclass
class Wiring:
    """Where faults splice in while a closed loop is built: ``sensors`` (prosthesis port name →
    the output the controller will read) and ``torque`` (the output the station and the human
    controller will receive) move downstream as systems are inserted; ``setup`` collects what must
    be done to each new root context (model mismatch, push) before the simulation starts."""

    builder: object
    station: object  # station.Station: the plant, its time step, the sensor configuration
    controller_period: float
    sensors: dict
    torque: object
    setup: list = field(default_factory=list)

    def _insert(self, source, system):
        system = self.builder.AddSystem(system)
        self.builder.Connect(source, system.get_input_port())
        return system.get_output_port()

    def splice_sensor(self, name: str, system) -> None:
        self.sensors[name] = self._insert(self.sensors[name], system)

    def splice_torque(self, system) -> None:
        self.torque = self._insert(self.torque, system)


def insert_faults(faults, wiring: Wiring) -> None:
    """Insert each of ``faults`` (:class:`Fault`), in order, into ``wiring``."""
    for fault in faults:
        FAULTS[fault.name].insert(wiring, fault)


def _dropout(port: str):
    def insert(w: Wiring, f: Fault):
        w.splice_sensor(port, Dropout(w.sensors[port].size(), f.onset_s, f.level[0]))
    return insert


def _load_cell_drift(w: Wiring, f: Fault):
    w.splice_sensor(ports.LOAD_CELL, Offset(f.onset_s, np.zeros(3), [0.0, *f.level]))


def _imu_pitch_bias(w: Wiring, f: Fault):
    w.splice_sensor(ports.IMU, Offset(f.onset_s, [f.level[0], 0.0, 0.0, 0.0], np.zeros(4)))


def _insole_noise(w: Wiring, f: Fault):
    """Total std of the reading = level × its configured std (per-scan noise over √(scans averaged)),
    the extra part drawn once per scan."""
    c = w.station.config.insole
    configured = np.array([c.force_noise_n, c.moment_noise_nm]) / math.sqrt(c.average_scans)
    w.splice_sensor(ports.INSOLE, ExtraNoise(configured * math.sqrt(f.level[0] ** 2 - 1), c.scan_period_s,
                                             f.seed, f.onset_s))


def _sensor_latency(w: Wiring, f: Fault):
    h = w.station.model.plant.time_step()
    steps = round(f.level[0] / h)
    if steps:
        for name, port in list(w.sensors.items()):
            w.splice_sensor(name, Latency(port.size(), steps, h))


def _stuck_encoder(w: Wiring, f: Fault):
    w.splice_sensor(ports.ENCODERS, StuckEncoder(JOINTS.index(f.level[0]), f.onset_s, w.station.config.encoders.period_s))


def _missed_tick(w: Wiring, f: Fault):
    w.splice_torque(MissedTicks(int(f.level[0]), w.controller_period))


def _torque_limit(w: Wiring, f: Fault):
    limit = np.full(ports.PROSTHESIS_TORQUE_SIZE, f.level[0])
    w.splice_torque(Saturation(-limit, limit))


def _mass(bodies):
    def insert(w: Wiring, f: Fault):
        plant = w.station.model.plant
        w.setup.append(lambda root: scale_masses(plant, plant.GetMyMutableContextFromRoot(root), bodies, f.level[0]))
    return insert


def _push(w: Wiring, f: Fault):
    plant = w.station.model.plant
    push = w.builder.AddSystem(Push(plant, plant.GetBodyByName(PUSHED_BODY), f.level[0], f.onset_s, f.level[1]))
    w.setup.append(push.attach)


# -- names, levels, parsing -----------------------------------------------------------------------
def _finite(level) -> bool:
    return all(math.isfinite(x) for x in level)


def _positive(level) -> bool:
    return _finite(level) and all(x > 0 for x in level)


def _latency(level) -> bool:
    """In [0, 1] s and a whole number of plant steps (the Latency system's sample grid)."""
    steps = level[0] / TIME_STEP_S
    return _finite(level) and 0.0 <= level[0] <= 1.0 and math.isclose(steps, round(steps), abs_tol=1e-6)


@dataclass(frozen=True)
class Kind:
    """One kind of fault: its documented default level (one value per unit), the rule a level
    must meet (``valid``, explained by ``requirement``), what it does, and its insertion."""

    defaults: tuple
    units: tuple[str, ...]
    valid: Callable[[tuple], bool]
    requirement: str
    effect: str
    insert: Callable[[Wiring, Fault], None]


FAULTS = {
    "load_cell_dropout": Kind((1.0,), ("s",), _positive, "a duration > 0 s",
                              "load cell reads NaN over [onset, onset + duration] (connector or ADC loss)",
                              _dropout(ports.LOAD_CELL)),
    "load_cell_drift": Kind((2.0, 0.2), ("N/s", "N·m/s"), _finite, "finite rates: f_z N/s[,moment N·m/s]",
                            "load-cell f_z and moment drift linearly from the onset (thermal zero drift; "
                            "18 N, ~2 % of body weight, over 8 cycles)", _load_cell_drift),
    "imu_pitch_bias": Kind((math.radians(2.0),), ("rad",), _finite, "a finite angle in rad",
                           "IMU pitch jumps by the bias at the onset (a 2° mount slip)", _imu_pitch_bias),
    "insole_noise": Kind((3.0,), ("×",), lambda v: _finite(v) and v[0] >= 1.0,
                         "a factor ≥ 1 (added noise cannot lower the configured noise)",
                         "insole noise std × factor from the onset (a worn or badly seated insole)", _insole_noise),
    "insole_dropout": Kind((1.0,), ("s",), _positive, "a duration > 0 s",
                           "insole reads NaN over [onset, onset + duration]", _dropout(ports.INSOLE)),
    "sensor_latency": Kind((0.020,), ("s",), _latency,
                           f"a delay in [0, 1] s, a whole number of {TIME_STEP_S:g} s plant steps",
                           "every prosthesis sensor signal and the domain estimate delayed (a congested "
                           "sensor bus), the whole run", _sensor_latency),
    "stuck_encoder": Kind(("knee",), ("",), lambda v: v[0] in JOINTS, f"one of {', '.join(JOINTS)}",
                          "that joint's encoder freezes from the onset (angle held, rate 0)", _stuck_encoder),
    "missed_tick": Kind((10.0,), ("",), lambda v: _finite(v) and v[0] >= 2 and v[0] == int(v[0]),
                        "an integer n ≥ 2 (every n-th tick missed)",
                        "every n-th controller tick is missed, the previous torque held (an overrunning "
                        "real-time loop), the whole run", _missed_tick),
    "torque_limit": Kind((70.0,), ("N·m",), _positive, "a limit > 0 N·m",
                         "the drives saturate at ±limit on both joints (derated to half the knee rating), "
                         "the whole run", _torque_limit),
    "human_mass": Kind((1.1,), ("×",), _positive, "a factor > 0",
                       "mass and inertia of the human links × factor in the plant (+10 %); the controllers keep "
                       "the nominal model", _mass(HUMAN_LINKS)),
    "prosthesis_mass": Kind((1.1,), ("×",), _positive, "a factor > 0",
                            "mass and inertia of the prosthesis links × factor in the plant (+10 %); the "
                            "controllers keep the nominal model", _mass(PROSTHESIS_LINKS)),
    "push": Kind((50.0, 0.2), ("N", "s"), lambda v: _finite(v) and v[1] > 0, "force N (+ forward)[,duration > 0 s]",
                 "horizontal force on the torso from the onset (10 N·s, ~6 % of body weight for 0.2 s)", _push),
}
"""Fault name → kind, with the documented default levels."""


def _text(value, exact: bool = False) -> str:
    """A level value as text: shortest round-trip (``exact``) or 6 significant digits."""
    if isinstance(value, str):
        return value
    return repr(float(value)).removesuffix(".0") if exact else f"{value:g}"


@dataclass(frozen=True)
class Fault:
    """One fault to inject: a name of :data:`FAULTS`, its level (a tuple, one value per unit of
    the kind), the onset (for the kinds that have one) and the noise seed. Checked on creation."""

    name: str
    level: tuple
    onset_s: float = ONSET_S
    seed: int = SEED

    def __post_init__(self):
        if self.name not in FAULTS:
            raise ValueError(f"unknown fault {self.name!r}; faults: {', '.join(FAULTS)}")
        kind = FAULTS[self.name]
        if len(self.level) != len(kind.defaults) or not kind.valid(self.level):
            raise ValueError(f"fault {self.name}: level {','.join(map(_text, self.level))} is invalid; "
                             f"it needs {kind.requirement}")
        if not (math.isfinite(self.onset_s) and self.onset_s >= 0):
            raise ValueError(f"fault {self.name}: onset must be a finite time ≥ 0 s, got {self.onset_s}")

    def __str__(self) -> str:
        """``NAME=VALUE,...``, as :func:`parse_fault` reads it."""
        return f"{self.name}=" + ",".join(_text(x, exact=True) for x in self.level)

    @property
    def level_text(self) -> str:
        """The level with its units, e.g. "2 N/s, 0.2 N·m/s"."""
        return ", ".join(f"{_text(x)} {unit}".strip() for x, unit in zip(self.level, FAULTS[self.name].units))


def parse_fault(text: str) -> Fault:
    """``NAME[=VALUE[,VALUE]]`` → a :class:`Fault`; missing values take the documented defaults.
    ValueError naming the fault for an unknown name or a value that is not a valid level."""
    name, equals, value = (part.strip() for part in text.partition("="))
    if name not in FAULTS:
        raise ValueError(f"unknown fault {name!r}; faults: {', '.join(FAULTS)}")
    defaults = FAULTS[name].defaults
    parts = [p.strip() for p in value.split(",")] if equals else []
    if len(parts) > len(defaults) or "" in parts:
        raise ValueError(f"fault {name}: {value!r}: expected {FAULTS[name].requirement}")
    try:
        given = tuple(p if isinstance(d, str) else float(p) for p, d in zip(parts, defaults))
    except ValueError:
        raise ValueError(f"fault {name}: {value!r} is not a number; expected {FAULTS[name].requirement}") from None
    return Fault(name, given + defaults[len(given):])


def default_faults() -> tuple[Fault, ...]:
    """Every fault at its documented level."""
    return tuple(Fault(name, kind.defaults) for name, kind in FAULTS.items())
