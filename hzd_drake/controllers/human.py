"""The human side of the simulated walker (DESIGN §5, "Human side, for simulation"): a full-model
feedback-linearizing controller on eq. (1) that drives the human outputs of the gait (§III) with
the four human torques, taking the prosthesis torques as given — the real human does not control
the prosthesis, and the prosthesis does not tell the human what it will do.

Per tick, in the true domain v with contact set h_v, it solves eq. (1) for the unknowns
(q̈, λ_h,v, u_h) with u_s (prosthesis) fixed:

    D q̈ + H = B_h u_h + B_s u_s + J_hᵀ λ,   J_h q̈ + J̇_h q̇ = 0     (eq. (1))
    ÿ = J_y q̈ + J̇_y q̇ = ν := −K_p y − K_d ẏ                           (output dynamics)

Eliminating (q̈, λ) through the KKT system of eq. (1) makes q̈ and λ affine in u_h, so the output
condition is a 4 × 4 linear system A u_h = b. Its solution is used when it respects the torque
bounds, λ_z ≥ 0 at every contact and the friction cone of every sole; otherwise a small QP
(Drake ``MathematicalProgram``, one per domain, bindings updated in place) minimizes
‖A u_h − b‖² with hard torque bounds and the contact conditions as soft constraints (slacks).

Outputs. The human data has no torso angle, and 4 torques cannot hold the 4 human joint outputs
*and* the torso pitch q_pitch, which nothing else actuates. As HZD controllers for bipeds do,
the stance leg's hip output is replaced by the absolute torso pitch: the right hip in rhs, rts,
rhl (the prosthesis struck last and carries the step), the left hip in lhs, lts, lhl. The stance
hip angle is then whatever the torso pitch and the stance leg's progression make it.

The pace. The paper's device has v^d_hip = 0, "to allow the human to dictate the velocity of
their stance progression" (§V), so here the human keeps the rhythm: the task runs on the clock
of each domain (time since its entry), never on the state-based phase of rts and rhl, whose
variable the prosthesis moves. On a gait with node states the references are the gait's own
task coordinates — a cubic Hermite spline through the node values and rates over the node
times, so on the gait the task is exactly zero (torso pitch included) — and on a gait without
them (the human-data gait) the §III Béziers on τ = t/T with the torso upright (``torso_pitch``).
A state-based human stalled in rts: no human output there moves the body over the flat foot.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram
from pydrake.systems.framework import EventStatus, LeafSystem
from scipy.interpolate import CubicHermiteSpline

from hzd_drake import ports
from hzd_drake.controllers.gait import controller_outputs, has_nodes
from hzd_drake.controllers.safety import clamp
from hzd_drake.domain_dynamics import FRICTION_COEFFICIENT, constraint_jacobian, constraint_jdot_v, constraint_rows
from hzd_drake.hybrid import six_domain_walk
from hzd_drake.model import HUMAN_ACTUATORS, PROSTHESIS_ACTUATORS, Model
from hzd_drake.outputs import output_names

TORSO = "q_pitch"
STANCE_HIP = {"rhs": "theta_rh", "rts": "theta_rh", "rhl": "theta_rh",
              "lhs": "theta_lh", "lts": "theta_lh", "lhl": "theta_lh"}
"""The hip whose output the torso pitch replaces (module docstring)."""


def human_task(domain: str) -> tuple[str, ...]:
    """The four outputs the human controller drives in ``domain``: the human joint outputs of
    §III with the stance hip replaced by the torso pitch (module docstring)."""
    human = output_names(domain)[1][:len(HUMAN_ACTUATORS)]
    return tuple(TORSO if name == STANCE_HIP[domain] else name for name in human)


@dataclass(frozen=True)
class HumanControllerConfig:
    """Gains and weights; the same for every subject (like the prosthesis's, §V)."""

    rate_hz: float = 1000.0
    k_p: float = 400.0  # ÿ = −k_p y − k_d ẏ: critically damped at 20 rad/s
    k_d: float = 40.0
    torso_pitch: float = 0.0  # desired q_pitch on a gait without node states, rad (upright)
    contact_weight: float = 1.0e4  # soft λ_z ≥ 0 and friction, per N² of violation
    regularization: float = 1.0e-8  # on u_h in the QP, keeps it strictly convex
    friction: float = FRICTION_COEFFICIENT
    damping: float = 5.0  # N·m·s/rad, the fallback torque −d θ̇
    max_abs_velocity: float = 50.0  # state plausibility, rad/s or m/s


class HumanStatus(IntEnum):
    """``human_status`` output."""

    EXACT = 0  # ÿ = ν exactly, bounds and contact conditions satisfied
    CONSTRAINED = 1  # QP: a bound or contact condition active, ÿ ≈ ν in least squares
    FALLBACK = 2  # dynamics singular or QP failed → joint damping
    BAD_INPUT = 3  # non-finite / implausible state or unknown domain → joint damping


@dataclass(frozen=True)
class TaskState:
    """The task outputs at one state: y, ẏ and ÿ = J q̈ + drift."""

    y: np.ndarray
    ydot: np.ndarray
    J: np.ndarray
    drift: np.ndarray


@dataclass(frozen=True)
class HumanCommand:
    torque: np.ndarray
    status: HumanStatus
    task: TaskState | None = None
    lam: np.ndarray | None = None  # the λ_h,v the torque implies (J_h rows)


class _ContactLimits:
    """The contact conditions of one contact set as rows C λ ≥ 0: λ_z ≥ 0 per point (so the
    centre of pressure stays on the sole) and μ Σλ_z ∓ Σλ_x ≥ 0 per sole."""

    def __init__(self, model: Model, contacts, mu: float):
        rows = constraint_rows(model, contacts)
        sole = [model.plant.GetFrameByName(p).body().name() for p, _ in rows]
        z = np.array([axis == "z" for _, axis in rows], float)
        C = list(np.eye(len(rows))[z == 1.0])
        for body in dict.fromkeys(sole):
            on = np.array([s == body for s in sole], float)
            C += [on * (mu * z - (1.0 - z)), on * (mu * z + (1.0 - z))]
        self.C = np.array(C)


class _DomainQp:
    """min ‖A u − b‖² + r‖u‖² + w‖s‖²  s.t. |u| ≤ u_max, C(L u + l) + s ≥ 0, s ≥ 0, with the
    bindings built once and their coefficients replaced each call."""

    def __init__(self, n_u: int, n_soft: int, u_max: np.ndarray, config: HumanControllerConfig):
        self.prog = MathematicalProgram()
        self.u = self.prog.NewContinuousVariables(n_u, "u")
        self.s = self.prog.NewContinuousVariables(n_soft, "s")
        self.x = np.concatenate([self.u, self.s])
        self.weights = np.concatenate([np.full(n_u, config.regularization), np.full(n_soft, config.contact_weight)])
        n = n_u + n_soft
        self.cost = self.prog.AddQuadraticCost(np.eye(n), np.zeros(n), self.x, is_convex=True)
        self.prog.AddBoundingBoxConstraint(np.concatenate([-u_max, np.zeros(n_soft)]),
                                           np.concatenate([u_max, np.full(n_soft, np.inf)]), self.x)
        self.soft = self.prog.AddLinearConstraint(np.zeros((n_soft, n)), np.zeros(n_soft), np.full(n_soft, np.inf),
                                                  self.x)
        self.n_u = n_u
        self.solver = ClarabelSolver()

    def solve(self, A, b, G, g) -> np.ndarray | None:
        """Torques, or None if the solver fails; G u + g are the contact margins."""
        n_u = self.n_u
        Q = np.diag(2.0 * self.weights)
        Q[:n_u, :n_u] += 2.0 * A.T @ A
        linear = np.zeros(self.x.size)
        linear[:n_u] = -2.0 * A.T @ b
        self.cost.evaluator().UpdateCoefficients(Q, linear, 0.0, is_convex=True)
        self.soft.evaluator().UpdateCoefficients(np.hstack([G, np.eye(len(g))]), -g, np.full(len(g), np.inf))
        result = self.solver.Solve(self.prog)
        return result.GetSolution(self.u) if result.is_success() else None


class _Domain:
    """What one domain's tick needs and does not change between ticks."""

    def __init__(self, model: Model, gait, name: str, contacts, config: HumanControllerConfig, u_max):
        self.name, self.contacts = name, tuple(contacts)
        trajectory = gait.domains.get(name) if has_nodes(gait) else None
        self.reference = (_NodeReference(model, trajectory, human_task(name)) if trajectory is not None
                          else _BezierReference(model, gait, name, config.torso_pitch))
        self.limits = _ContactLimits(model, contacts, config.friction)
        self.qp = _DomainQp(len(HUMAN_ACTUATORS), self.limits.C.shape[0], u_max, config)

    def task(self, q, v, t_in_domain: float) -> TaskState:
        return self.reference.task(q, v, t_in_domain)


class _NodeReference:
    """The task coordinates (``human_task``) on the gait's own node trajectory, on the clock of
    the domain: values and rates from the cubic Hermite spline through the node values and rates,
    accelerations interpolated linearly between the node accelerations (so at a node the
    reference is exactly the gait's state and q̈), held (rate and acceleration zero) beyond the
    domain's duration."""

    def __init__(self, model: Model, trajectory, task: tuple[str, ...]):
        columns = [model.index(name) for name in task]
        self.S = np.eye(model.num_positions)[columns]
        self.t = np.asarray(trajectory.t, float)
        self.spline = CubicHermiteSpline(self.t, trajectory.q[:, columns], trajectory.v[:, columns])
        self.a = np.asarray(trajectory.a, float)[:, columns]

    def task(self, q, v, t: float) -> TaskState:
        t = min(max(t, 0.0), self.t[-1])
        held = 0.0 if t >= self.t[-1] else 1.0
        acceleration = np.array([np.interp(t, self.t, column) for column in self.a.T])
        y = self.S @ q - self.spline(t)
        ydot = self.S @ v - held * self.spline(t, 1)
        return TaskState(y, ydot, self.S, -held * acceleration)


class _BezierReference:
    """For a gait without node states (the human-data gait): the §III outputs on the clock
    (``controller_outputs(clock=True)``), the stance hip replaced by the torso pitch, upright."""

    def __init__(self, model: Model, gait, name: str, torso_pitch: float):
        self.outputs = controller_outputs(model, gait, name, clock=True)
        task = human_task(name)
        names = self.outputs.names[1]
        self.rows = [names.index(n) for n in task if n != TORSO]  # y₂ rows kept, in task order
        self.torso_at = task.index(TORSO)
        self.torso = model.index(TORSO)
        self.torso_pitch = torso_pitch

    def task(self, q, v, t: float) -> TaskState:
        s = self.outputs.evaluate(q, v, t)
        e = np.zeros(q.size)
        e[self.torso] = 1.0
        y, ydot = list(s.y2[self.rows]), list(s.y2_dot[self.rows])
        J, drift = list(s.J2[self.rows]), list(s.drift2[self.rows])
        y.insert(self.torso_at, q[self.torso] - self.torso_pitch)
        ydot.insert(self.torso_at, v[self.torso])
        J.insert(self.torso_at, e)
        drift.insert(self.torso_at, 0.0)
        return TaskState(np.array(y), np.array(ydot), np.array(J), np.array(drift))


def affine_dynamics(model: Model, contacts, q, v, B_free, u_fixed, locks=()):
    """Eq. (1) with the inputs split into free ones u_f (columns ``B_free``) and a fixed part
    ``u_fixed`` (generalized forces): (q̈, λ) = (X_q, X_λ) u_f + (x_q, x_λ), from one KKT solve
    [[D, −J_hᵀ], [J_h, 0]] [q̈; λ] = [B_f u_f + u_fixed − H; −J̇_h q̇] with several right-hand sides."""
    D, H = model.mass_matrix(q), model.bias(q, v)
    J = constraint_jacobian(model, q, contacts, locks)
    n, k = D.shape[0], J.shape[0]
    kkt = np.block([[D, -J.T], [J, np.zeros((k, k))]])
    rhs = np.zeros((n + k, B_free.shape[1] + 1))
    rhs[:n, :-1] = B_free
    rhs[:n, -1] = u_fixed - H
    rhs[n:, -1] = -constraint_jdot_v(model, q, v, contacts, locks)
    X = np.linalg.solve(kkt, rhs)
    return X[:n, :-1], X[:n, -1], X[n:, :-1], X[n:, -1]


class HumanControl:
    """The tick as a plain function (tests, benchmarks); never raises on its inputs and always
    returns finite torques within the human actuators' effort limits."""

    def __init__(self, model: Model, gait, config: HumanControllerConfig | None = None):
        if model.subsystem:
            raise ValueError("the human controller needs the full model, not the prosthesis subsystem")
        self.model = model
        self.config = HumanControllerConfig() if config is None else config
        names = model.actuator_names()
        B = model.actuation_matrix()
        self.B_human = B[:, [names.index(a) for a in HUMAN_ACTUATORS]]
        self.B_prosthesis = B[:, [names.index(a) for a in PROSTHESIS_ACTUATORS]]
        limits = model.effort_limits()
        self.u_max = limits[[names.index(a) for a in HUMAN_ACTUATORS]]
        self.joints = [model.plant.GetJointByName(a).velocity_start() for a in HUMAN_ACTUATORS]
        system = six_domain_walk()
        self.domains = [_Domain(model, gait, d, system.domain(d).contacts, self.config, self.u_max)
                        for d in ports.DOMAIN_NAMES]
        self.nq = model.plant.num_positions()

    def tick(self, x, domain, t_in_domain: float, u_prosthesis) -> HumanCommand:
        x = np.asarray(x, float).reshape(-1)
        index = ports.domain_index(domain, len(self.domains))
        u_p = np.asarray(u_prosthesis, float).reshape(-1)
        ok = (x.size == 2 * self.nq and np.all(np.isfinite(x)) and np.all(np.isfinite(u_p)) and u_p.size == 2
              and np.all(np.abs(x[self.nq:]) <= self.config.max_abs_velocity) and np.isfinite(t_in_domain))
        if index < 0 or not ok:
            return HumanCommand(self._damping(x), HumanStatus.BAD_INPUT)
        q, v = x[:self.nq], x[self.nq:]
        d = self.domains[index]
        try:
            task = d.task(q, v, float(t_in_domain))
            Xq, xq, Xl, xl = affine_dynamics(self.model, d.contacts, q, v, self.B_human, self.B_prosthesis @ u_p)
        except (np.linalg.LinAlgError, ValueError):
            return HumanCommand(self._damping(x), HumanStatus.FALLBACK)
        nu = -self.config.k_p * task.y - self.config.k_d * task.ydot
        A, b = task.J @ Xq, nu - task.drift - task.J @ xq
        G, g = d.limits.C @ Xl, d.limits.C @ xl
        u, status = self._exact(A, b, G, g)
        if u is None:
            u, status = d.qp.solve(A, b, G, g), HumanStatus.CONSTRAINED
        if u is None or not np.all(np.isfinite(u)):
            return HumanCommand(self._damping(x), HumanStatus.FALLBACK, task)
        u = clamp(u, self.u_max)
        return HumanCommand(u, status, task, Xl @ u + xl)

    def _exact(self, A, b, G, g):
        """The solution of A u = b if it is feasible (bounds and contact conditions), else None."""
        try:
            u = np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            return None, None
        feasible = np.all(np.abs(u) <= self.u_max) and np.all(G @ u + g >= 0.0)
        return (u, HumanStatus.EXACT) if feasible else (None, None)

    def _damping(self, x) -> np.ndarray:
        rates = x[self.nq:][self.joints] if x.size == 2 * self.nq else np.zeros(len(self.joints))
        return clamp(-self.config.damping * rates, self.u_max)


def declare_state_outputs(system: LeafSystem, sizes: dict[str, int]) -> list:
    """Declare on ``system`` one discrete state group per name, holding the last tick's result,
    and an output port of that name on it (a state output port: read in C++, with no Python call
    per read). Returns the groups' indices."""
    groups = []
    for name, size in sizes.items():
        groups.append(system.DeclareDiscreteState(size))
        system.DeclareStateOutputPort(name, groups[-1])
    return groups


def set_state_outputs(discrete_state, groups: list, values) -> None:
    """Write one tick's result into the groups of :func:`declare_state_outputs`, in order."""
    for group, value in zip(groups, values):
        discrete_state.get_mutable_vector(group).SetFromVector(np.atleast_1d(value))


class HumanController(LeafSystem):
    """Drake system of the human controller (module docstring), a periodic discrete update at
    ``config.rate_hz`` (1 kHz: every 1 ms station step) holding the torque between ticks.

    Inputs: ``state`` (the plant's [q; v]), ``true_domain``, ``true_domain_time`` (entry time of
    the domain, for the domain's clock) and ``prosthesis_torque`` (taken as given).
    Outputs: ``human_torque`` (4, ``ports.HUMAN_TORQUE`` order), ``human_status`` (1).
    """

    def __init__(self, model: Model, gait, config: HumanControllerConfig | None = None):
        super().__init__()
        self.control = HumanControl(model, gait, config)
        self.period = 1.0 / self.control.config.rate_hz
        nx = 2 * model.plant.num_positions()
        self._inputs = [self.DeclareVectorInputPort(name, size) for name, size in (
            (ports.STATE, nx), ("true_domain", 1), ("true_domain_time", 1),
            (ports.PROSTHESIS_TORQUE, ports.PROSTHESIS_TORQUE_SIZE))]
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self._groups = declare_state_outputs(self, {ports.HUMAN_TORQUE: ports.HUMAN_TORQUE_SIZE, "human_status": 1})

    def _update(self, context, discrete_state):
        x, domain, entry, u_p = (port.Eval(context) for port in self._inputs)
        command = self.control.tick(x, domain, context.get_time() - float(entry[0]), u_p)
        set_state_outputs(discrete_state, self._groups, (command.torque, float(command.status)))
        return EventStatus.Succeeded()
