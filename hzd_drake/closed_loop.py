"""Closed-loop walking in simulation (DESIGN §1, right branch): the simulated station (plant on
compliant ground, sensors, domain trackers) + the prosthesis controller of §IV (mode "sensor",
"no-sensor" or "pd", or the "impedance" law that is not the paper's) on the station's prosthesis
ports + the human controller
(``controllers.human``) on the truth ports, optionally drawn in Meshcat; logs of the state,
both torques, both domain estimates and the controller statuses; fall detection; a result with
steps, fall, realtime factor and the prosthesis's tracking RMSE (paper Table I).

The pace (v^d_hip). The paper sets v^d_hip,rts = 0 on the device "to allow the human to dictate
the velocity of their stance progression" (§V). Here the same: the prosthesis controller gets a
copy of the gait whose v^d_hip,rts is ``prosthesis_v_hip`` (default 0, the paper's setting;
``None`` keeps the gait's value). The pace is then set by the human side only. The impedance
human (``controllers.impedance_human``, the default on an optimized gait) runs the gait's node
trajectory on a clock that waits for the hip; the inverse-dynamics human (``controllers.human``,
the default on a human-data gait) runs each domain's outputs on the domain's clock.

Initial state: the gait's state at the start of rhs. A gait that carries collocation node states
(``gait.states[domain]["q"][k]``, ``["v"][k]``, the layout of ``gait_optimization.seed``) is
started on its first rhs node; otherwise (the human-data gait) :func:`gait_state` builds one from
the Bézier at τ = 0: joint angles from the curves, torso upright, the shoe springs loaded by the weight, contacts
put on the ground,
joint rates at the nominal τ̇ = 1/T, and the hip velocity that best keeps the contacts still,
then projected onto J_h q̇ = 0.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from hzd_drake import ports
from hzd_drake.bezier import Bezier
from hzd_drake.contact_plant import FALL_HEIGHT_FRACTION
from hzd_drake.controllers.gait import Gait, controller_outputs, has_nodes
from hzd_drake.controllers.human import HumanController, HumanControllerConfig, HumanStatus
from hzd_drake.controllers.impedance_human import GAIT_TIME, ImpedanceHuman, ImpedanceHumanConfig, WearerDomain
from hzd_drake.controllers.prosthesis_controller import GROUND_FORCE_X, PHASE_DOMAIN, PHASE_ENTRY, ProsthesisController
from hzd_drake.controllers.safety import Status
from hzd_drake.domain_dynamics import constrained_velocity, constraint_jacobian, place_on_ground
from hzd_drake.domain_tracker import TRUE_DOMAIN
from hzd_drake.faults import Wiring, insert_faults
from hzd_drake.hardware import make_device_emulator, make_hardware_station
from hzd_drake.hybrid import six_domain_walk
from hzd_drake.model import Model, ground_springs
from hzd_drake.outputs import output_names
from hzd_drake.render import standing_positions
from hzd_drake.station import make_station
from hzd_drake.support import BaseSupport, SupportConfig
from hzd_drake.thigh_phase import THIGH_PHASE, ThighPhaseTracker

TRANSLATION = ("q_x", "q_z")
PROSTHESIS_JOINTS = ("theta_pk", "theta_pa")


@dataclass(frozen=True)
class FallCriteria:
    """A run is a fall when the hip-joint centre drops below ``hip_height_fraction`` of its
    standing height, |torso pitch| exceeds ``max_abs_torso_pitch``, the state is not finite, or
    the true domain tracker stays in one domain longer than ``stuck_s`` (no gait domain lasts
    more than ~0.25 s)."""

    hip_height_fraction: float = FALL_HEIGHT_FRACTION
    max_abs_torso_pitch: float = 0.8  # rad, ~46°
    stuck_s: float = 1.0


def with_hip_velocity(gait, v_hip: float | None):
    """``gait`` with v^d_hip,rts = ``v_hip`` (``None``: ``gait`` itself). An optimized gait stays
    one, nodes and all: the prosthesis controller's fallback reads the gait's torques from them."""
    if v_hip is None:
        return gait
    if has_nodes(gait):
        return replace(gait, domains={**gait.domains, "rts": replace(gait.domains["rts"], v_hip=float(v_hip))})
    return Gait(dict(gait.alpha), dict(gait.phase_range), dict(gait.tau_range), {**gait.v_hip, "rts": float(v_hip)},
                dict(gait.duration))


def gait_state(model: Model, gait, domain: str = "rhs", tau: float = 0.0, at_rest: bool = False):
    """A consistent full-model state (q, v) of ``domain`` at phase τ of the gait (module
    docstring); ``at_rest`` gives v = 0. Uses the gait's node states when it has them (τ = 0)."""
    if has_nodes(gait) and domain in gait.states and tau == 0.0:
        q, v = (np.asarray(gait.states[domain][key][0], float) for key in ("q", "v"))
        return q, np.zeros_like(v) if at_rest else v
    contacts = six_domain_walk().domain(domain).contacts
    names = output_names(domain)[1]
    s0, s1 = gait.tau_range[domain]
    curve = Bezier(np.asarray(gait.alpha[domain]))
    s = s0 + (s1 - s0) * tau
    q = standing_positions(model)
    joints = [model.index(n) for n in names]
    q[joints] = curve.value(s)
    if "theta_pa" not in names:  # rts: the prosthesis foot flat (foot pitch = socket pitch − θ_pk + θ_pa)
        q[model.index("theta_pa")] = q[model.index("theta_pk")] - q[model.index("q_pitch")] - q[model.index("theta_rh")]
    _load_springs(model, contacts, q)
    q[model.index("q_z")] -= model.contact_positions(q, contacts)[:, 1].min()
    q = place_on_ground(model, contacts, q, held=("q_rs", "q_ls"))  # the springs carry the weight
    v = np.zeros(model.num_positions)
    if at_rest:
        return q, v
    v[joints] = curve.dtau(s) * (s1 - s0) / float(gait.duration[domain])
    J = constraint_jacobian(model, q, contacts)
    base = [model.index(n) for n in TRANSLATION]  # the torso keeps its (upright) pitch
    v[base] = np.linalg.lstsq(J[:, base], -J @ v, rcond=None)[0]
    return q, constrained_velocity(model, contacts, q, v)


def _load_springs(model: Model, contacts, q) -> None:
    """Compress the ground springs of the soles in contact so that they carry the weight in equal
    shares (statically), instead of starting unloaded and dropping the body onto them."""
    springs = ground_springs(model.urdf_text)
    soles = {model.plant.GetFrameByName(p).body().name() for p in contacts}
    weight = model.total_mass() * 9.81
    for joint, stiffness in springs.items():
        if model.plant.GetJointByName(joint).child_body().name() in soles:
            q[model.plant.GetJointByName(joint).position_start()] = weight / len(soles) / stiffness


LOGGED = {
    "state": ("station", ports.STATE),
    "human_torque": ("human", ports.HUMAN_TORQUE),
    "prosthesis_torque": ("prosthesis", ports.PROSTHESIS_TORQUE),
    "true_domain": ("station", TRUE_DOMAIN),
    "prosthesis_domain": ("prosthesis", PHASE_DOMAIN),
    "prosthesis_domain_time": ("prosthesis", PHASE_ENTRY),
    "contact_forces": ("station", "contact_forces"),
    "load_cell": ("prosthesis_io", ports.LOAD_CELL),
    "insole": ("prosthesis_io", ports.INSOLE),
    "qp_ground_force_x": ("prosthesis", GROUND_FORCE_X),
    "qp_status": ("prosthesis", "qp_status"),
    "human_status": ("human", "human_status"),
}
"""Log name → (system, output port). ``prosthesis_domain`` and its entry time are the phase the
controller's ticks ran on — whatever fed it (the insole tracker, ``true_domain``,
``wearer_clock``, a latency fault). ``contact_forces`` at sample k are the forces the plant applied
over the step that ended there, [t_{k−1}, t_k] (``test_faults`` balances them against the
momentum to 10⁻² N·s)."""


@dataclass
class ClosedLoop:
    """The built Diagram and its parts."""

    diagram: object
    station: object
    human: HumanController | ImpedanceHuman
    prosthesis: ProsthesisController
    loggers: dict
    model: Model  # the full model (the human controller's own plant, no contact geometry)
    gait: object  # the gait the human follows
    prosthesis_gait: Gait  # the prosthesis's copy (v^d_hip, module docstring)
    meshcat: object = None
    setup: tuple = ()  # what the faults do to a new root context (``faults.Wiring.setup``)


def build_closed_loop(subject, gait, controller: str = "sensor", *, prosthesis_v_hip: float | None = 0.0,
                      human_config: HumanControllerConfig | ImpedanceHumanConfig | None = None, station_config=None,
                      prosthesis_config=None, meshcat=None, limp_human: bool = False,
                      hardware_stub: bool = False, faults=(), human: str | None = None,
                      true_domain: bool = False, wearer_clock: bool = False, thigh_phase: bool = False,
                      support: SupportConfig | None = None) -> ClosedLoop:
    """Station + prosthesis controller (``controller`` mode) + human controller (module docstring).
    ``limp_human`` feeds zero human torque to the plant (the controller still runs and is logged):
    a walker that must fall, for checking the fall detector. ``hardware_stub`` puts the AMPRO3
    hardware station between the controller and the simulated station, which then runs as the
    device emulator behind in-process LCM (``hardware``): the controller sees only LCM. ``faults``
    (``faults.Fault``s) are spliced between the station and the prosthesis controller, in order.
    ``human`` is "impedance" (``controllers.impedance_human``, the default for a gait with node
    trajectories: an optimized gait file) or "inverse-dynamics" (``controllers.human``, the default
    otherwise); ``human_config`` is that controller's config. ``true_domain`` (a diagnostic, not
    a device) feeds the prosthesis controller the station's contact-force domain instead of its
    insole tracker's; ``wearer_clock`` (a diagnostic too: an oracle no device has) feeds it the
    gait's domain at the impedance human's gait clock, so that its phase is the wearer's.
    ``thigh_phase`` (a device option, not the paper's phase) feeds it the gait's domain at the
    phase ``thigh_phase.ThighPhaseTracker`` reads from the thigh IMU the controller sees, faults
    included, logged as ``thigh_phase``. ``support`` (a diagnostic of the wearer model) adds the
    handrail of ``hzd_drake.support`` on the impedance human's clock, logged as ``support_force``."""
    if sum((true_domain, wearer_clock, thigh_phase)) > 1:
        raise ValueError("true_domain, wearer_clock and thigh_phase are different phases for the prosthesis: pick one")
    if support is not None and hardware_stub:
        raise ValueError("the support acts on the simulated plant; the hardware stub's emulator does not take it")
    builder = DiagramBuilder()
    station = make_station(subject, station_config, initial_domain="rhs", meshcat=meshcat, support=support is not None)
    if hardware_stub:
        lcm = DrakeLcm("memq://")
        s = builder.AddNamedSystem("device", make_device_emulator(station, lcm))
        io = builder.AddNamedSystem("hardware_station", make_hardware_station(subject, lcm, station.config))
    else:
        s = io = builder.AddNamedSystem("station", station.diagram)
    prosthesis_gait = with_hip_velocity(gait, prosthesis_v_hip)
    sub = Model(subject, subsystem=True)
    prosthesis = builder.AddNamedSystem("prosthesis", ProsthesisController(sub, prosthesis_gait, controller,
                                                                           prosthesis_config))
    model = Model(subject)
    human = builder.AddNamedSystem("human", _human_controller(model, gait, human, human_config))
    wiring = Wiring(builder, station, prosthesis.period, {name: io.GetOutputPort(name) for name in (
        ports.ENCODERS, ports.IMU, ports.LOAD_CELL, ports.INSOLE, ports.DOMAIN)},
        prosthesis.GetOutputPort(ports.PROSTHESIS_TORQUE))
    thigh = (ThighPhaseTracker(model, sub, gait, station.config.thigh_phase, prosthesis.period,  # from rhs, τ = 0
                               station.config.imu.period_s, 0.0) if thigh_phase else None)
    tracker = _phase_and_faults(builder, wiring, s, human, gait, faults, true_domain, wearer_clock, thigh)
    for name, port in wiring.sensors.items():
        builder.Connect(port, prosthesis.GetInputPort(name))
    for name in (ports.STATE, TRUE_DOMAIN, f"{TRUE_DOMAIN}_time"):
        if human.HasInputPort(name):
            builder.Connect(s.GetOutputPort(name), human.GetInputPort(name))
    builder.Connect(wiring.torque, io.GetInputPort(ports.PROSTHESIS_TORQUE))
    if human.HasInputPort(ports.PROSTHESIS_TORQUE):
        builder.Connect(wiring.torque, human.GetInputPort(ports.PROSTHESIS_TORQUE))
    handrail = None if support is None else _add_support(builder, s, human, model, gait, support)
    applied = (builder.AddSystem(ConstantVectorSource(np.zeros(ports.HUMAN_TORQUE_SIZE))).get_output_port()
               if limp_human else human.GetOutputPort(ports.HUMAN_TORQUE))
    builder.Connect(applied, s.GetInputPort(ports.HUMAN_TORQUE))
    systems = {"station": s, "prosthesis_io": io, "human": human, "prosthesis": prosthesis, "support": handrail,
               "thigh_phase": tracker}
    loggers = _add_loggers(builder, systems, station.model.plant.time_step())
    diagram = builder.Build()
    diagram.set_name("closed_loop")
    return ClosedLoop(diagram, station, human, prosthesis, loggers, model, gait, prosthesis_gait, meshcat,
                      tuple(wiring.setup))


def _phase_and_faults(builder, wiring: Wiring, station, human, gait, faults, true_domain: bool, wearer_clock: bool,
                      thigh: ThighPhaseTracker | None) -> ThighPhaseTracker | None:
    """The prosthesis's phase (``build_closed_loop``; the insole tracker's unless one of the three
    options replaces it) and the faults between the station and the controller, in this order: the
    true domain and the wearer's clock are wired before the faults, so a latency fault delays them
    as it delays the insole tracker's domain; the ``thigh`` tracker after them, so it reads the IMU
    the controller sees, faults included. Returns that tracker once added, or None."""
    if true_domain:
        wiring.sensors[ports.DOMAIN] = station.GetOutputPort(TRUE_DOMAIN)
    if wearer_clock:
        if not human.HasOutputPort(GAIT_TIME):
            raise ValueError("wearer_clock needs a human with a gait clock (the impedance human)")
        wearer = builder.AddNamedSystem("wearer_domain", WearerDomain(gait))
        builder.Connect(human.GetOutputPort(GAIT_TIME), wearer.get_input_port())
        wiring.sensors[ports.DOMAIN] = wearer.get_output_port()
    insert_faults(faults, wiring)
    if thigh is None:
        return None
    tracker = builder.AddNamedSystem("thigh_phase", thigh)
    builder.Connect(wiring.sensors[ports.IMU], tracker.get_input_port())
    wiring.sensors[ports.DOMAIN] = tracker.GetOutputPort(ports.DOMAIN)
    return tracker


def _add_loggers(builder, systems: dict, step: float) -> dict:
    """A logger at the plant's step on every ``LOGGED`` output, and on those of the optional
    systems present (``systems`` maps "support" and "thigh_phase" to None when absent)."""
    logged = dict(LOGGED)
    if systems["support"] is not None:
        logged[ports.SUPPORT_FORCE] = ("support", ports.SUPPORT_FORCE)
    if systems["thigh_phase"] is not None:
        logged[THIGH_PHASE] = ("thigh_phase", THIGH_PHASE)
        if systems["human"].HasOutputPort(GAIT_TIME):  # the simulated wearer's clock, to measure the estimate by
            logged[GAIT_TIME] = ("human", GAIT_TIME)
    return {log: LogVectorOutput(systems[system].GetOutputPort(port), builder, publish_period=step)
            for log, (system, port) in logged.items()}


def condition_label(wearer_clock: bool = False, support=None, thigh_phase: bool = False) -> str:
    """What the diagnostics and options of ``build_closed_loop`` change from the paper's
    experiment, in words; "" when nothing."""
    parts = ["the wearer's clock as the prosthesis's phase"] if wearer_clock else []
    parts += ["the prosthesis's phase from its thigh IMU"] if thigh_phase else []
    if support is not None:
        parts += [f"{axis} support ≤ {bound:g} {unit}" for axis, bound, unit in
                  zip(("fore-aft", "vertical", "pitch"), support.bound, ("N", "N", "N·m")) if bound > 0]
    return ", ".join(parts)


def _add_support(builder, station, human, model: Model, gait, config: SupportConfig) -> BaseSupport:
    """The handrail on the station's state and the wearer's clock (``build_closed_loop``)."""
    if not human.HasOutputPort(GAIT_TIME):
        raise ValueError("the support needs a human with a gait clock (the impedance human)")
    support = builder.AddNamedSystem("support", BaseSupport(model, gait, config))
    builder.Connect(station.GetOutputPort(ports.STATE), support.GetInputPort(ports.STATE))
    builder.Connect(human.GetOutputPort(GAIT_TIME), support.GetInputPort(GAIT_TIME))
    builder.Connect(support.get_output_port(), station.GetInputPort(ports.SUPPORT_FORCE))
    return support


HUMANS = ("impedance", "inverse-dynamics")


def _human_controller(model: Model, gait, kind: str | None, config):
    """The human side (``build_closed_loop``'s ``human``)."""
    kind = kind or ("impedance" if has_nodes(gait) else "inverse-dynamics")
    if kind == "impedance":
        return ImpedanceHuman(model, gait, config)
    if kind == "inverse-dynamics":
        return HumanController(model, gait, config)
    raise ValueError(f"unknown human controller {kind!r}; choices: {HUMANS}")


@dataclass
class WalkResult:
    """What a run produced. ``logs[name]`` = (times, data with one column per sample)."""

    logs: dict
    sim_time: float
    wall_time: float
    fell: bool
    fall_reason: str
    steps_completed: int
    domains_entered: int
    knee_rmse_rad: float
    ankle_rmse_rad: float
    qp_failures: int
    human_fallbacks: int
    extra: dict = field(default_factory=dict)

    @property
    def realtime_factor(self) -> float:
        return self.sim_time / self.wall_time if self.wall_time > 0 else float("inf")

    def summary(self) -> dict:
        keys = ("sim_time", "wall_time", "fell", "fall_reason", "steps_completed", "domains_entered",
                "knee_rmse_rad", "ankle_rmse_rad", "qp_failures", "human_fallbacks")
        return {**{k: getattr(self, k) for k in keys}, "realtime_factor": self.realtime_factor}


class _FallMonitor:
    """Simulator monitor: stops the run on a fall (``FallCriteria``) and remembers why."""

    def __init__(self, loop: ClosedLoop, criteria: FallCriteria, root):
        self.loop, self.criteria = loop, criteria
        model = loop.station.model
        self.z, self.pitch = model.index("q_z"), model.index("q_pitch")
        self.min_height = criteria.hip_height_fraction * standing_positions(model)[self.z]
        self.entry = loop.station.diagram.GetOutputPort(f"{TRUE_DOMAIN}_time")
        # The run's subcontexts, looked up once: the monitor runs every 1 ms step.
        self._plant_context = loop.station.plant_context(root)
        self._station_context = loop.station.diagram.GetMyContextFromRoot(root)
        self.reason = ""

    def __call__(self, root) -> EventStatus:
        x = self.loop.station.model.plant.GetPositionsAndVelocities(self._plant_context)
        stuck = root.get_time() - self.entry.Eval(self._station_context)[0]
        if not np.all(np.isfinite(x)):
            self.reason = "non-finite state"
        elif x[self.z] < self.min_height:
            # The monitor runs every step, so the height is just below the bound: say the bound.
            self.reason = (f"hip below {self.min_height:.3f} m, "
                           f"{self.criteria.hip_height_fraction:.0%} of its standing height")
        elif abs(x[self.pitch]) > self.criteria.max_abs_torso_pitch:
            self.reason = f"torso pitch {x[self.pitch]:.2f} rad beyond ±{self.criteria.max_abs_torso_pitch} rad"
        elif stuck > self.criteria.stuck_s:
            self.reason = f"true domain unchanged for {stuck:.2f} s"
        if not self.reason:
            return EventStatus.Succeeded()
        return EventStatus.ReachedTermination(self.loop.diagram, f"fall at t = {root.get_time():.3f} s: {self.reason}")


def simulate(loop: ClosedLoop, duration: float, *, initial_state=None, criteria: FallCriteria = FallCriteria()) -> WalkResult:
    """Run ``loop`` for ``duration`` s from ``initial_state`` (q, v) (default: :func:`gait_state`
    at the start of rhs), stopping early on a fall; the faults' setup (``ClosedLoop.setup``) is
    applied to the new context first."""
    q, v = gait_state(loop.model, loop.gait) if initial_state is None else initial_state
    simulator = Simulator(loop.diagram)
    root = simulator.get_mutable_context()
    loop.station.set_state(root, q, v)
    for setup in loop.setup:
        setup(root)
    monitor = _FallMonitor(loop, criteria, root)
    simulator.set_monitor(monitor)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(float(duration))
    wall = time.perf_counter() - start
    logs = {name: (log.FindLog(root).sample_times().copy(), log.FindLog(root).data().copy())
            for name, log in loop.loggers.items()}
    domains = logs["true_domain"][1][0]
    entries = np.flatnonzero(np.diff(domains) != 0) + 1
    knee, ankle = prosthesis_rmse(loop, logs)
    return WalkResult(
        logs=logs, sim_time=root.get_time(), wall_time=wall, fell=bool(monitor.reason), fall_reason=monitor.reason,
        steps_completed=int(np.sum(domains[entries] == ports.DOMAIN_NAMES.index("rhs"))),
        domains_entered=int(entries.size), knee_rmse_rad=knee, ankle_rmse_rad=ankle,
        qp_failures=int(np.sum(logs["qp_status"][1][0] != Status.OK)),
        human_fallbacks=int(np.sum(logs["human_status"][1][0] >= HumanStatus.FALLBACK)),
        extra=support_summary(logs) | phase_summary(logs, loop.gait),
    )


def support_summary(logs: dict) -> dict:
    """{"support": {"rms": [x, z, pitch], "peak": [...]}} of a run with a support (N, N, N·m);
    {} without one."""
    if ports.SUPPORT_FORCE not in logs:
        return {}
    force = logs[ports.SUPPORT_FORCE][1]
    return {"support": {"rms": np.sqrt(np.mean(force ** 2, axis=1)).tolist(), "peak": np.abs(force).max(axis=1).tolist()}}


def phase_summary(logs: dict, gait) -> dict:
    """{"thigh_phase": {"median_ms", "p95_abs_ms", "lock_s"}}: the thigh phase's t̂ against the
    wearer's clock (+: the device ahead of its wearer) over the run after its first second, and
    when it locked (NaN: never); {} without the thigh phase or a wearer's clock."""
    if THIGH_PHASE not in logs or GAIT_TIME not in logs:
        return {}
    t, phase, period = *logs[THIGH_PHASE], gait.period
    error = (phase[0] - logs[GAIT_TIME][1][0] % period + period / 2) % period - period / 2
    error = 1e3 * error[t >= min(1.0, t[-1])]
    locked = np.flatnonzero(phase[2] > 0)
    return {"thigh_phase": {"median_ms": float(np.median(error)), "p95_abs_ms": float(np.percentile(np.abs(error), 95)),
                            "lock_s": float(t[locked[0]]) if locked.size else math.nan}}


def prosthesis_rmse(loop: ClosedLoop, logs: dict, window: tuple[float, float] = (-np.inf, np.inf)) -> tuple[float, float]:
    """RMSE (rad) of θ_pk and θ_pa against their desired y^d (:func:`prosthesis_errors`) over the
    logged samples with ``window[0] ≤ t < window[1]`` (default: the whole run) — the metric of
    paper Table I."""
    t, error, _ = prosthesis_errors(loop, logs)
    knee, ankle = windowed_rmse(t, error, window)
    return knee, ankle


def prosthesis_errors(loop: ClosedLoop, logs: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (n,), y (2, n), ẏ (2, n)): θ_pk, θ_pa minus their desired y^d, and the rates, at every
    logged sample, in the domain the *prosthesis* believes in (its tracker, with its entry time
    for the time-based τ); NaN where the joint is not an output (θ_pa in rts, §III) or the
    domain is unknown."""
    model = loop.model
    outputs = [controller_outputs(model, loop.prosthesis_gait, d) for d in ports.DOMAIN_NAMES]
    t, x = logs["state"]
    domain = logs["prosthesis_domain"][1][0]
    entry = logs["prosthesis_domain_time"][1][0]
    error, rate = np.full((2, t.size), np.nan), np.full((2, t.size), np.nan)
    nq = model.num_positions
    for k in range(t.size):
        d = int(domain[k])
        if not 0 <= d < len(outputs):
            continue
        out = outputs[d]
        state = out.evaluate(x[:nq, k], x[nq:, k], t[k] - entry[k])
        for i, name in enumerate(PROSTHESIS_JOINTS):
            if name in out.names[1]:
                row = out.names[1].index(name)
                error[i, k], rate[i, k] = state.y2[row], state.y2_dot[row]
    return t, error, rate


def windowed_rmse(t: np.ndarray, error: np.ndarray, window: tuple[float, float]) -> tuple[float, ...]:
    """Per row of ``error`` (one column per time in ``t``): the RMS of its finite values with
    ``window[0] ≤ t < window[1]``; NaN when there are none."""
    inside = (t >= window[0]) & (t < window[1])
    rows = [e[inside][np.isfinite(e[inside])] for e in np.atleast_2d(error)]
    return tuple(float(np.sqrt(np.mean(np.square(e)))) if e.size else float("nan") for e in rows)
