"""The prosthesis controller of paper §IV–§V as a Drake system: one class, the paper's three modes —
"sensor" (ID-CLF-QP with the load cell and insole, eq. (ID-CLF-QP+Ff+Fg)), "no-sensor" (the same
QP, GRFs from the holonomic constraints) and "pd" (PD on the same outputs) — and a fourth that is
not the paper's: "impedance", the gait's own torque at the tick's phase plus a stiffer PD on the
same outputs (``impedance_*`` gains). It needs the gait's nodes and uses no force sensor. It is
here because it is the device law that walks the simulated wearer: with the thigh IMU's phase
both subjects walk without a handrail where the paper's three fall (docs/findings.md §6,
session 18).

:class:`ProsthesisControl` is the tick as a plain function of the sensor vectors (fast to call
directly: tests, fuzzing, benchmarks); :class:`ProsthesisController` is the ``LeafSystem``
running it as a periodic discrete update (111 Hz by default, §V), holding the torque in
discrete state so the command is piecewise constant like the hardware's.

Subsystem state from the sensors (§II): q̄ = (0, 0, pitch, θ_pk, θ_pa) — the base position is
not measured and the dynamics are translation invariant — and q̄̇ = (v_x, v_z, pitch rate, θ̇_pk,
θ̇_pa). The time-based τ of rhs, lhs, lts and lhl runs from the domain's entry, which the controller keeps
in its state (the time the ``prosthesis_domain`` input last changed). The gait is a constructor
argument (``gait.GaitLike``).

A stuck-encoder watchdog runs before everything else (``ProsthesisControl._watch``): an encoder
whose count holds while the thigh turns is stale, and the tick falls back to damping.

When the QP modes cannot run their QP (forces unusable, or the QP failed) they fall back to the
gait's own torque at the tick's phase plus PD (``safety``'s ladder). The feedforward needs the
gait's nodes (an optimized gait file); on a Bézier-only gait the fallback is the PD alone. Why
the feedforward: the stance knee of these gaits carries 110–140 N·m, which PD alone (the paper's
baseline) gives only after the knee has flexed by ~1 rad, so a 1 s sensor dropout felled the
walker that the QP carried (docs/findings.md §6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from hzd_drake import ports
from hzd_drake.controllers.clf import ResClf
from hzd_drake.controllers.config import load_config
from hzd_drake.controllers.gait import controller_outputs, has_nodes, prosthesis_contacts
from hzd_drake.controllers.gait_signals import TorqueByPhase, node_signals
from hzd_drake.controllers.id_clf_qp import IdClfQp
from hzd_drake.controllers.pd import actual_output_rows, output_pd
from hzd_drake.controllers.safety import SensorLimits, Status, clamp, damping_torque
from hzd_drake.controllers.subsystem import ContactSet
from hzd_drake.model import Model
from hzd_drake.outputs import output_names

CONTROLLER_MODES = ("sensor", "no-sensor", "pd", "impedance")
QP_MODES = ("sensor", "no-sensor")
STOP_MARGIN_RAD = 0.01
"""A joint this close to a URDF position limit is on its stop (the stuck-encoder watchdog)."""


@dataclass(frozen=True)
class Memory:
    """What a tick carries to the next: the domain seen last, when it was entered, faults so far,
    and the stuck-encoder watchdog's (last encoder angles, ticks each has held its count)."""

    domain: int = -1
    entry_time: float = 0.0
    faults: int = 0
    angles: tuple[float, float] = (float("nan"), float("nan"))
    still: tuple[int, int] = (0, 0)


@dataclass(frozen=True)
class Command:
    torque: np.ndarray
    status: Status
    clf_value: float  # V(ξ) of the domain (NaN when the outputs could not be computed)
    memory: Memory
    ground_force_x: float  # the QP's λ̄_g,x (N; paper Fig. 6a), NaN when no QP was solved


class DomainController:
    """Everything of one domain that does not change between ticks."""

    def __init__(self, model, gait, domain: str, mode: str, config, u_max, persistent: bool, solver):
        self.name = domain
        self.outputs = controller_outputs(model, gait, domain)
        n1, n2 = (len(names) for names in output_names(domain, subsystem=True))
        self.clf = ResClf(n1, n2, config.clf_epsilon, config.clf_q)
        self.joints = [model.index(n) for n in ("theta_pk", "theta_pa")]
        self.A_joints = actual_output_rows(self.outputs)[:, self.joints]
        self.contacts = ContactSet(model, prosthesis_contacts(domain))
        self.qp = None if mode not in QP_MODES else IdClfQp(
            model.num_positions, model.actuation_matrix(), u_max, self.contacts, mode, config,
            persistent=persistent, solver=solver)
        self.feedforward = None  # TorqueByPhase of the gait, when it has nodes (ProsthesisControl)

    def nu_pd(self, s, config) -> np.ndarray:
        """ν_pd of §IV with magnitudes as gains: −(k_v y₁ ; k_p y₂ + k_d ẏ₂ + k_ya ẏ₂ᵃ)."""
        return -np.concatenate([config.k_v * s.y1, config.k_p * s.y2 + config.k_d * s.y2_dot + config.k_ya * s.y2a_dot])


class ProsthesisControl:
    """The controller tick (module docstring). ``tick`` never raises on sensor values and always
    returns a finite torque within ±u_max (the model's effort limits)."""

    def __init__(self, model, gait, mode: str = "sensor", config=None, *, persistent: bool = True,
                 solver: str | None = None):
        if mode not in CONTROLLER_MODES:
            raise ValueError(f"unknown controller mode {mode!r}; modes: {CONTROLLER_MODES}")
        if mode == "impedance" and not has_nodes(gait):
            raise ValueError("the impedance mode needs a gait with node trajectories (an optimized gait file)")
        self.model, self.mode = model, mode
        self.config = load_config() if config is None else config
        self.u_max = model.effort_limits()
        self.limits = SensorLimits(self.config)
        self.domains = [DomainController(model, gait, d, mode, self.config, self.u_max, persistent, solver)
                        for d in ports.DOMAIN_NAMES]
        if mode != "pd" and has_nodes(gait):  # node trajectories: the feedforward
            full = Model(model.subject)
            for d in self.domains:
                d.feedforward = TorqueByPhase.of(node_signals(full, model, gait, d.name), d.outputs)
        self.last = None  # (OutputState, QpSolution, terms) of this tick's QP, None if it ran none: λ̄_g,x, tests
        self._q_rows = [model.index(n) for n in ("qbar_pitch", "theta_pk", "theta_pa")]
        self._v_rows = [model.index(n) for n in ("qbar_x", "qbar_z", "qbar_pitch", "theta_pk", "theta_pa")]
        joints = [model.index(n) for n in ("theta_pk", "theta_pa")]
        self._stops = (model.plant.GetPositionLowerLimits()[joints] + STOP_MARGIN_RAD,
                       model.plant.GetPositionUpperLimits()[joints] - STOP_MARGIN_RAD)

    def state(self, encoders, imu) -> tuple[np.ndarray, np.ndarray]:
        """(q̄, q̄̇) from the encoders and the IMU (module docstring)."""
        n = self.model.num_positions
        q, v = np.zeros(n), np.zeros(n)
        q[self._q_rows] = imu[0], encoders[0], encoders[1]
        v[self._v_rows] = imu[2], imu[3], imu[1], encoders[2], encoders[3]
        return q, v

    def tick(self, t: float, encoders, imu, load_cell, insole, domain, memory: Memory = Memory()) -> Command:
        index = ports.domain_index(domain)
        entry = memory.entry_time if index == memory.domain else float(t)
        angles, still = self._watch(encoders, imu, memory)
        self.last = None
        if 0 < self.config.stuck_encoder_ticks <= max(still):
            status, torque, value = Status.STUCK_ENCODER, damping_torque(self.config, encoders, self.u_max), np.nan
        else:
            status, torque, value = self._compute(float(t) - entry, encoders, imu, load_cell, insole, index)
        faults = memory.faults + (status != Status.OK)
        force_x = self.last[1].force_x if self.last is not None else float("nan")  # NaN if the QP failed
        return Command(clamp(torque, self.u_max), status, value, Memory(index, entry, faults, angles, still), force_x)

    def _watch(self, encoders, imu, memory: Memory):
        """The stuck-encoder watchdog (``controller.yaml``): per joint, the ticks its angle has held
        its count while the thigh turned faster than ``stuck_thigh_rate`` — and, once stuck, for
        as long as it holds it, whatever the thigh does. Any change of count resets it, and so does
        a joint on its stop (within ``STOP_MARGIN_RAD`` of a URDF limit), which holds its count
        for real: the prosthesis ankle rests on its −30° stop at push-off."""
        if not self.limits.state_ok(encoders, imu):
            return (float("nan"), float("nan")), (0, 0)
        angles = np.asarray(encoders, float).reshape(-1)[:2]
        free = (angles > self._stops[0]) & (angles < self._stops[1])
        turning = abs(float(np.asarray(imu, float).reshape(-1)[1])) > self.config.stuck_thigh_rate
        stuck = self.config.stuck_encoder_ticks

        def held(angle, before, ticks, movable):
            if angle != before or not movable:
                return 0
            return ticks + 1 if turning or 0 < stuck <= ticks else ticks

        return tuple(float(a) for a in angles), tuple(map(held, angles, memory.angles, memory.still, free))

    def _compute(self, t_in_domain, encoders, imu, load_cell, insole, index):
        """(status, torque, V) down the fallback ladder of ``safety``."""
        if not self.limits.state_ok(encoders, imu):
            return Status.BAD_STATE, damping_torque(self.config, encoders, self.u_max), np.nan
        if index < 0:
            return Status.BAD_DOMAIN, damping_torque(self.config, encoders, self.u_max), np.nan
        d = self.domains[index]
        q, v = self.state(encoders, imu)
        s = d.outputs.evaluate(q, v, t_in_domain)
        xi = d.clf.xi(s.y1, s.y2, s.y2_dot)
        if not (np.all(np.isfinite(xi)) and np.all(np.isfinite(s.J)) and np.all(np.isfinite(s.Jdot_v))):
            return Status.BAD_OUTPUT, damping_torque(self.config, encoders, self.u_max), np.nan
        value = d.clf.V(xi)

        def pd(gains=self.config.pd_gains):  # the PD law (only computed when used)
            return output_pd(s, d.A_joints, gains, self.u_max)

        def feedforward_pd(gains=self.config.pd_gains):  # the gait's torque at the phase plus PD
            return pd(gains) if d.feedforward is None else clamp(d.feedforward(s.tau) + pd(gains), self.u_max)

        if self.mode == "impedance":
            return Status.OK, feedforward_pd(self.config.impedance_gains), value
        if d.qp is None:
            return Status.OK, pd(), value
        if self.mode == "sensor" and not self.limits.forces_ok(load_cell, insole):
            return Status.BAD_FORCE, feedforward_pd(), value
        terms = d.contacts.terms(self.model, q, v)
        solution = d.qp.solve(terms, s, d.clf, d.nu_pd(s, self.config), np.asarray(load_cell, float),
                              np.asarray(insole, float))
        self.last = (s, solution, terms)
        if not solution.success:
            return Status.QP_FAILED, feedforward_pd(), value
        return Status.OK, solution.u, value


PHASE_DOMAIN, PHASE_ENTRY = "phase_domain", "phase_entry_time"
GROUND_FORCE_X = "qp_ground_force_x"

# Discrete state layout.
_TORQUE, _STATUS, _CLF, _FAULTS, _DOMAIN, _ENTRY, _ANGLES, _STILL = slice(0, 2), 2, 3, 4, 5, 6, slice(7, 9), slice(9, 11)
_FORCE_X = 11
_STATE_SIZE = 12


class ProsthesisController(LeafSystem):
    """Drake system of the prosthesis controller (module docstring).

    Inputs (``ports``): prosthesis_encoders, thigh_imu, load_cell, insole, prosthesis_domain.
    Outputs: prosthesis_torque (2), qp_status (1, a ``safety.Status``), clf_value (1),
    fault_count (1), and the phase the last tick ran on: ``phase_domain`` (1, the domain index,
    −1 before the first tick or while unknown) and ``phase_entry_time`` (1, s, when that domain
    was entered: the time-based τ runs from it); ``qp_ground_force_x`` (1, N, the QP's λ̄_g,x,
    NaN when the tick solved no QP). ``period`` defaults to 1 / config.rate_hz.
    """

    def __init__(self, model, gait, mode: str = "sensor", config=None, period: float | None = None, **kw):
        super().__init__()
        self.control = ProsthesisControl(model, gait, mode, config, **kw)
        period = 1.0 / self.control.config.rate_hz if period is None else float(period)
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"controller period must be > 0, got {period}")
        self.period = period
        self._inputs = [self.DeclareVectorInputPort(name, size) for name, size in (
            (ports.ENCODERS, ports.ENCODERS_SIZE), (ports.IMU, ports.IMU_SIZE),
            (ports.LOAD_CELL, ports.LOAD_CELL_SIZE), (ports.INSOLE, ports.INSOLE_SIZE), (ports.DOMAIN, 1))]
        initial = np.zeros(_STATE_SIZE)
        initial[_DOMAIN], initial[_ANGLES], initial[_FORCE_X] = -1.0, np.nan, np.nan
        self._state = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        for name, size, rows in ((ports.PROSTHESIS_TORQUE, ports.PROSTHESIS_TORQUE_SIZE, _TORQUE),
                                 ("qp_status", 1, _STATUS), ("clf_value", 1, _CLF), ("fault_count", 1, _FAULTS),
                                 (PHASE_DOMAIN, 1, _DOMAIN), (PHASE_ENTRY, 1, _ENTRY), (GROUND_FORCE_X, 1, _FORCE_X)):
            self.DeclareVectorOutputPort(name, size, self._reader(rows), {self.xd_ticket()})

    def _reader(self, rows):
        def output(context, out: BasicVector):
            out.SetFromVector(np.atleast_1d(context.get_discrete_state(self._state).get_value()[rows]))
        return output

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value()
        memory = Memory(int(x[_DOMAIN]), float(x[_ENTRY]), int(x[_FAULTS]), tuple(x[_ANGLES]),
                        tuple(int(n) for n in x[_STILL]))
        values = [port.Eval(context) for port in self._inputs]
        command = self.control.tick(context.get_time(), *values, memory=memory)
        new = np.empty(_STATE_SIZE)
        new[_TORQUE] = command.torque
        new[_STATUS], new[_CLF] = float(command.status), command.clf_value
        new[_FAULTS], new[_DOMAIN], new[_ENTRY] = command.memory.faults, command.memory.domain, command.memory.entry_time
        new[_ANGLES], new[_STILL] = command.memory.angles, command.memory.still
        new[_FORCE_X] = command.ground_force_x
        discrete_state.get_mutable_vector(self._state).SetFromVector(new)
        return EventStatus.Succeeded()
