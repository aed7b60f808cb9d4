"""Stability certificate of a gait on the exact hybrid model (paper §III, "Hybrid Zero Dynamics
Optimization": the gait is "provably stable"; DESIGN §1 "periodic orbit, Poincaré stability").

The closed loop is the exact multi-domain hybrid model (``hybrid_model``, §II) driven by the
full-order output-zeroing controller (``controllers.output_zeroing``). The step-to-step return
map P sends a state just after the lhl → rhs impact (start of rhs) to the state at the next
entry into rhs, one full cycle of the six domains later. A gait is a periodic orbit if its rhs
start state x* is a fixed point, P(x*) = x*, and is exponentially stable if every eigenvalue of
the Jacobian of P at x* lies inside the unit circle.

Which hybrid model. By default the certificate's model is the gait NLP's own: a sole with no
contact has its ground spring held at rest (``hybrid.six_domain_walk(lock_swing_springs=True)``,
``collocation`` docstring), so an HZD orbit of the NLP is an orbit of this model up to the
collocation error. The free-spring model (``lock_swing_springs=False``) adds each unloaded sole's
spring as a fast mode (a 0.25 kg sole on 60 kN/m, 600 N·s/m: time constants 0.4 and 9.5 ms) whose
sag moves the strike guards: on the 16-interval shipped gaits it leaves a fixed-point error of
7.3·10⁻⁴ / 3.9·10⁻⁴ where the NLP's model gives 2.9·10⁻⁵ / 6.5·10⁻⁵ (docs/findings.md §3). Both
models certify both shipped gaits stable; the free one checks the orbit against that unmodelled
mode.

Coordinates. The dynamics do not depend on the forward position q_x, which advances by a stride
per cycle, so P acts on z = (q without q_x, q̇) ∈ ℝ²¹ (q_x is put back as 0). States of rhs form
a 15-dimensional manifold M of ℝ²¹: the contacts rh, lt on the ground (two height rows) and
J_h q̇ = 0 (four rows). The map is evaluated only on M — a perturbed z is first projected back
onto it by ``domain_dynamics.consistent_state`` (Π) — and its Jacobian is taken in an orthonormal
basis U of the tangent space of M at z* (the range of DΠ, from a cheap finite difference of Π):
A = Uᵀ DP U, 15 × 15, by central differences. The 6 trivial zero eigenvalues of the ambient
21 × 21 Jacobian (the directions Π removes) are thereby left out. Two kinds of small eigenvalues
remain and are expected: one exactly zero, along the rhs flow (M is the whole rhs domain, not a
transversal section: moving x* along its own trajectory does not change the next rhs entry), and
the transversal output directions, contracted by the output-zeroing gains at roughly
(1 + T/ε) e^(−T/ε) per domain. The rest are the (partial) hybrid zero dynamics' eigenvalues.

The fixed-point error is ‖P(z*) − z*‖₂ over the 21 coordinates (m, rad, m/s, rad/s mixed, as
in the gait's own periodicity constraint), at the gait's own rhs start state. Optionally a few
chord-Newton steps on P(z) = z, with the Jacobian above, give a refined fixed point; both
errors are reported, labelled.
"""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import LogVectorOutput

from hzd_drake import domain_dynamics as dd
from hzd_drake.controllers.output_zeroing import OutputZeroingController, OutputZeroingGains
from hzd_drake.hybrid import ACTUATORS, HybridSystem, six_domain_walk
from hzd_drake.hybrid_model import HybridModel, Transition, make_simulator
from hzd_drake.model import Model
from hzd_drake.phase import TIME_PHASE_DOMAINS

SECTION = "rhs"
FORWARD = "q_x"


class CycleError(RuntimeError):
    """The closed loop did not reach the next entry into the section domain as the cycle
    prescribes (a domain that never ends, a numerical failure, a wrong domain order)."""


# -- simulation of the closed loop -------------------------------------------------------------------


@dataclass(frozen=True)
class Passage:
    """One run of the closed loop from ``start`` to the next entry into ``target``: the state
    just after that entry, when, through which transitions, and the peak |u| per actuator over
    the integration steps. ``failure`` is empty when the target was reached. ``times`` and
    ``states`` ([q; q̇] per column) are the integrator's steps from the start: a step that ends on
    a guard is logged before its reset, and the zero-length advance that applies the reset may
    log the same time again."""

    q: np.ndarray
    v: np.ndarray
    time: float
    transitions: tuple[Transition, ...]
    peak_torque: np.ndarray
    failure: str = ""
    times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    states: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def domains(self) -> list[str]:
        """The domains passed through, in order (the start first)."""
        return [t.source for t in self.transitions] + ([self.transitions[-1].target] if self.transitions else [])


class ClosedLoop:
    """The exact hybrid model (§II) under the output-zeroing controller, with a torque log.

    ``accuracy`` is the error-controlled RK5 integrator's target; ``witness_accuracy`` sets the
    context accuracy that Drake's witness isolation reads (isolation window 0.01·witness_accuracy s;
    ``hybrid_model.make_simulator``); a run stops as diverged beyond ``max_speed`` (no gait joint
    or body moves faster than ~10 rad/s or m/s). With ``clock_strikes`` the strikes that end the
    clock-driven domains (rhs, lhs: the toe) come on the clock, after the gait's duration of the
    domain (``hybrid_model`` docstring: the optimum's toe strike is tangential).
    """

    def __init__(self, model: Model, gait, *, system: HybridSystem | None = None,
                 gains: OutputZeroingGains | None = None, accuracy: float = 1e-8,
                 witness_accuracy: float = 1e-10, max_step: float = 1e-2, max_speed: float = 50.0,
                 clock_strikes: bool = True):
        self.model, self.system = model, six_domain_walk() if system is None else system
        self.accuracy, self.witness_accuracy, self.max_step = accuracy, witness_accuracy, max_step
        self.max_speed = max_speed
        builder = DiagramBuilder()
        timed = {d: float(gait.duration[d]) for d in TIME_PHASE_DOMAINS
                 if clock_strikes and self.system.outgoing(d).guard.kind == "height"}
        self.hybrid = builder.AddSystem(HybridModel(model, self.system, timed))
        self.controller = builder.AddSystem(OutputZeroingController(model, gait, gains, self.system))
        builder.Connect(self.hybrid.GetOutputPort("state"), self.controller.GetInputPort("state"))
        builder.Connect(self.hybrid.GetOutputPort("domain"), self.controller.GetInputPort("domain"))
        builder.Connect(self.controller.GetOutputPort("u"), self.hybrid.GetInputPort("u"))
        self.torque_log = LogVectorOutput(self.controller.GetOutputPort("u"), builder)  # every step
        self.state_log = LogVectorOutput(self.hybrid.GetOutputPort("state"), builder)
        self.diagram = builder.Build()

    def run(self, q, v, start: str, target: str, max_time: float) -> Passage:
        """Simulate from (q, q̇) at the entry into ``start`` (time 0) to the next entry into
        ``target`` (``target == start``: one full cycle), or to the first failure."""
        simulator = make_simulator(self.diagram, accuracy=self.accuracy, witness_accuracy=self.witness_accuracy,
                                   max_step=self.max_step)
        root = simulator.get_mutable_context()
        hybrid = self.hybrid.GetMyMutableContextFromRoot(root)
        self.hybrid.set_state(hybrid, q, v, start)
        self.controller.set_entry(self.controller.GetMyMutableContextFromRoot(root), start, 0.0)
        monitor = _EntryMonitor(self, target, max_time, self.max_speed)
        simulator.set_monitor(monitor)
        failure = ""
        try:
            simulator.Initialize()
            simulator.AdvanceTo(max_time)
            if monitor.reached:
                # The guard fired at the end of the last step; Drake applies the reset at the start
                # of the next one: a zero-length advance applies it without integrating further.
                simulator.AdvanceTo(root.get_time())
        except (RuntimeError, np.linalg.LinAlgError) as error:
            failure = f"simulation failed in {self.hybrid.domain_name(hybrid)} at t = {root.get_time():.4f} s: {error}"
        x = hybrid.get_continuous_state_vector().CopyToVector()
        nq = self.model.num_positions
        log = self.hybrid.transitions(hybrid)
        failure = failure or monitor.failure or self._check_entry(hybrid, target)
        torques = self.torque_log.FindLog(root).data()
        peak = np.abs(torques).max(axis=1) if torques.size else np.zeros(len(ACTUATORS))
        states = self.state_log.FindLog(root)
        return Passage(x[:nq], x[nq:], root.get_time(), log, peak, failure, states.sample_times(), states.data())

    def _check_entry(self, hybrid_context, target: str) -> str:
        domain = self.hybrid.domain_name(hybrid_context)
        if domain != target:
            return (f"{target} was left in zero time on entry (its guard already active): "
                    f"the run ended in {domain}")
        return ""


class _EntryMonitor:
    """Simulator monitor: stops at the end of the step on which the guard into ``target``
    fired, i.e. when the domain is that edge's source and its guard is non-positive (within a
    domain every step ends with the guard positive, else the witness would have fired), or on a
    time-out or a state that is not finite or moves faster than ``max_speed`` (m/s, rad/s) — a
    diverging closed loop, stopped before the integrator grinds down to its minimum step."""

    def __init__(self, loop: ClosedLoop, target: str, max_time: float, max_speed: float):
        self.loop, self.max_time, self.max_speed = loop, max_time, max_speed
        self.edge = next(e for e in loop.system.edges if e.target == target)
        self.source = loop.system.domain(self.edge.source)
        self.reached, self.failure = False, ""

    def __call__(self, root) -> EventStatus:
        loop = self.loop
        if self.reached:  # the zero-length advance that applies the reset
            return EventStatus.Succeeded()
        context = loop.hybrid.GetMyContextFromRoot(root)
        x = context.get_continuous_state_vector().CopyToVector()
        domain = loop.hybrid.domain_name(context)
        nq = loop.model.num_positions
        if not np.all(np.isfinite(x)):
            self.failure = f"non-finite state in {domain} at t = {root.get_time():.4f} s"
        elif np.max(np.abs(x[nq:])) > self.max_speed:
            self.failure = (f"diverging in {domain} at t = {root.get_time():.4f} s: "
                            f"max |q̇| = {np.max(np.abs(x[nq:])):.1f} > {self.max_speed:g}")
        elif domain == self.source.name:
            self.reached = loop.hybrid.guard_value(self.edge, context) <= 0.0
        if not (self.reached or self.failure) and root.get_time() >= self.max_time:
            self.failure = f"no entry into {self.edge.target} within {self.max_time:.2f} s: still in {domain}"
        if self.reached or self.failure:
            return EventStatus.ReachedTermination(loop.diagram, self.failure or f"entered {self.edge.target}")
        return EventStatus.Succeeded()


# -- the return map on the section's coordinates -----------------------------------------------------


class ReturnMap:
    """P on z = (q without q_x, q̇) at the start of ``section`` (module docstring).

    ``cycle(z)`` is the full ``Passage``; ``__call__(z)`` its end state in the same coordinates,
    raising ``CycleError`` if the cycle failed or passed the domains out of order. z must be on
    the section domain's manifold (``project``).
    """

    def __init__(self, loop: ClosedLoop, section: str = SECTION, max_time: float = 3.0):
        self.loop, self.section, self.max_time = loop, section, max_time
        self.domain = loop.system.domain(section)
        self.order = loop.system.cycle(section) + [section]
        self.forward = loop.model.index(FORWARD)
        self.nq = loop.model.num_positions

    def to_section(self, q, v) -> np.ndarray:
        return np.concatenate([np.delete(q, self.forward), v])

    def section_names(self) -> list[str]:
        """The paper's name of each entry of z: the coordinates but q_x, then "v_" + every one."""
        model = self.loop.model
        names = sorted((c.paper for c in model.coordinates), key=model.index)
        return [n for n in names if n != FORWARD] + [f"v_{n}" for n in names]

    def from_section(self, z) -> tuple[np.ndarray, np.ndarray]:
        n = self.nq - 1
        return np.insert(z[:n], self.forward, 0.0), np.array(z[n:], float)

    def project(self, z) -> np.ndarray:
        """Π: the nearest state of the section domain (contacts on the ground, J_h q̇ = 0)."""
        return self.to_section(*dd.consistent_state(self.loop.model, self.domain, *self.from_section(z)))

    def cycle(self, z) -> Passage:
        q, v = self.from_section(z)
        return self.loop.run(q, v, self.section, self.section, self.max_time)

    def __call__(self, z) -> np.ndarray:
        return self.end_state(self.cycle(z))

    def projected(self, z) -> np.ndarray:
        """P(Π(z)): the map of any z near the section, the one whose Jacobian ``certify`` takes."""
        return self(self.project(z))

    def end_state(self, passage: Passage) -> np.ndarray:
        """The cycle's end state in section coordinates, or ``CycleError``."""
        if passage.failure:
            raise CycleError(f"no cycle from {self.section}: {passage.failure}; domains {' → '.join(passage.domains)}")
        if passage.domains != self.order:
            raise CycleError(f"domains out of order: {' → '.join(passage.domains)}, expected {' → '.join(self.order)}")
        return self.to_section(passage.q, passage.v)


# -- finite-difference Jacobian and eigenvalues ------------------------------------------------------


def tangent_basis(project, z, step: float = 1e-6) -> np.ndarray:
    """Orthonormal basis (columns) of the tangent space at ``z`` of the manifold onto which
    ``project`` maps: the range of DΠ(z), a projector (singular values ≥ 1 on the tangent space,
    0 across it), by central differences."""
    n = len(z)
    D = np.column_stack([(project(z + step * e) - project(z - step * e)) / (2 * step) for e in np.eye(n)])
    U, s, _ = np.linalg.svd(D)
    return U[:, s > 0.5]


def central_jacobian(f, z, basis, step: float, mapper=map) -> np.ndarray:
    """Df(z) B by central differences along the columns of ``basis`` B. For f mapping a
    manifold into itself and B an orthonormal tangent basis, Bᵀ Df(z) B is f's Jacobian in the
    tangent coordinates. ``mapper(f, points)`` evaluates f at the 2k points (a process pool's
    ``map`` spreads them)."""
    points = [z + sign * step * b for b in basis.T for sign in (1.0, -1.0)]
    values = list(mapper(f, points))
    return np.column_stack([(values[i] - values[i + 1]) / (2 * step) for i in range(0, len(values), 2)])


def eigenvalues_by_magnitude(A) -> np.ndarray:
    """Eigenvalues of A, largest |λ| first."""
    lam = np.linalg.eigvals(A)
    return lam[np.argsort(-np.abs(lam), kind="stable")]


# -- the certificate -----------------------------------------------------------------------------------


@dataclass
class StabilityReport:
    """What ``certify`` measured. Errors are 2-norms over z (module docstring): the fixed-point
    error at the gait's own rhs start state, and the smallest reached by the chord-Newton
    refinement; eigenvalues are those of P's Jacobian on the 15-dimensional section (largest
    |λ| first). ``checks``: the start state's distance to the rhs manifold, P(z*) − z* by
    coordinate (``ReturnMap.section_names``), the stride, the integration-error estimate and,
    if asked for, the FD-step check. ``failure`` is non-empty when no cycle was completed (from
    the gait's state, or from a perturbed one)."""

    fixed_point_error: float | None
    refined_fixed_point_error: float | None
    eigenvalues: np.ndarray
    cycle_time_s: float | None
    peak_torque_nm: dict
    domains: list
    wall_time_s: float
    settings: dict
    failure: str = ""
    checks: dict = field(default_factory=dict)

    @property
    def poincare_eigenvalues_abs(self) -> list[float]:
        return sorted((float(abs(x)) for x in self.eigenvalues), reverse=True)

    @property
    def stable(self) -> bool:
        return not self.failure and bool(len(self.eigenvalues)) and max(self.poincare_eigenvalues_abs) < 1.0

    def to_json(self) -> dict:
        """DESIGN §6 keys (``fixed_point_error``, ``poincare_eigenvalues_abs``, ``stable``) and the rest."""
        return {
            "fixed_point_error": self.fixed_point_error,
            "refined_fixed_point_error": self.refined_fixed_point_error,
            "poincare_eigenvalues_abs": self.poincare_eigenvalues_abs,
            "poincare_eigenvalues": [[float(x.real), float(x.imag)] for x in self.eigenvalues],
            "stable": self.stable,
            "cycle_time_s": self.cycle_time_s,
            "peak_torque_nm": self.peak_torque_nm,
            "domains": self.domains,
            "wall_time_s": self.wall_time_s,
            "settings": self.settings,
            "failure": self.failure,
            "checks": self.checks,
        }


def certify(subject, gait, *, epsilon: float | None = None, accuracy: float = 1e-8, witness_accuracy: float = 1e-10,
            fd_step: float = 1e-4, newton_steps: int = 2, check_fd_step: bool = False,
            initial_state=None, workers: int = 1, lock_swing_springs: bool = True) -> StabilityReport:
    """Fixed-point error and Poincaré eigenvalues of ``gait`` for ``subject`` (module docstring).

    ``epsilon`` of the output-zeroing gains defaults to the gait's own ``output_epsilon``, the ε
    of the output dynamics its nodes satisfy (``collocation``), else 0.05 s.

    ``initial_state`` (q, q̇) defaults to the gait's rhs start (``closed_loop.gait_state``: its
    first rhs node if it has node states). The nominal cycle is also run at 10× tighter
    accuracy: the difference of the two end states is the integration-error estimate.
    ``check_fd_step`` recomputes the Jacobian with a 10× larger step and reports the largest
    change of an eigenvalue magnitude (doubles the cost).

    ``workers`` > 1 spreads the Jacobian's 2·15 cycles over that many processes, each with its
    own closed loop built from the same arguments (the same numbers as ``workers=1``): they are
    independent, and the Jacobian is ~90 % of the cost (30 of the ~34 cycles).

    ``lock_swing_springs`` (the default) certifies on the hybrid model whose unloaded soles' springs
    are held at rest, as the gait NLP holds them (``hybrid.six_domain_walk``); ``False`` leaves them
    free (module docstring)."""
    if workers < 1:
        raise ValueError(f"workers must be ≥ 1, got {workers}")
    from hzd_drake.closed_loop import gait_state  # heavy (station, sensors): only when certifying

    start = time.perf_counter()
    model = Model(subject)
    if epsilon is None:
        epsilon = getattr(getattr(gait, "options", None), "output_epsilon", OutputZeroingGains.epsilon)
    gains = OutputZeroingGains(epsilon)
    system = six_domain_walk(lock_swing_springs)
    loop = ClosedLoop(model, gait, system=system, gains=gains, accuracy=accuracy, witness_accuracy=witness_accuracy)
    max_time = 2.0 * sum(float(d) for d in gait.duration.values())
    P = ReturnMap(loop, max_time=max_time)
    z_gait = P.to_section(*(gait_state(model, gait) if initial_state is None else initial_state))
    z0 = P.project(z_gait)
    settings = {"epsilon": epsilon, "accuracy": accuracy, "witness_accuracy": witness_accuracy, "fd_step": fd_step,
                "newton_steps": newton_steps, "workers": workers, "lock_swing_springs": lock_swing_springs,
                "section": f"just after the entry into {SECTION}",
                "coordinates": "z = (q without q_x, v); Jacobian in a 15-dim tangent basis of the rhs states"}
    nominal = P.cycle(z0)
    report = StabilityReport(None, None, np.zeros(0), None, _by_actuator(nominal.peak_torque), nominal.domains,
                             0.0, settings, checks={"start_projection_distance": float(np.linalg.norm(z0 - z_gait))})
    try:
        Pz0 = P.end_state(nominal)
        report.fixed_point_error = float(np.linalg.norm(Pz0 - z0))
        report.checks["fixed_point_residual"] = {name: float(x) for name, x in zip(P.section_names(), Pz0 - z0)}
        report.cycle_time_s = nominal.time
        report.checks["stride_length_m"] = float(nominal.q[P.forward])
        tight = ClosedLoop(model, gait, system=system, gains=gains, accuracy=accuracy / 10,
                           witness_accuracy=witness_accuracy)
        report.checks["integration_error_estimate"] = float(np.linalg.norm(
            ReturnMap(tight, max_time=max_time)(z0) - Pz0))
        U = tangent_basis(P.project, z0)
        pool = (nullcontext(None) if workers == 1 else ProcessPoolExecutor(
            workers, multiprocessing.get_context("spawn"), _start_worker,
            (subject, gait, system, gains, accuracy, witness_accuracy, max_time)))
        with pool as executor:
            mapped, evaluate = (P.projected, map) if executor is None else (_projected_return, executor.map)
            A = U.T @ central_jacobian(mapped, z0, U, fd_step, evaluate)
            report.eigenvalues = eigenvalues_by_magnitude(A)
            if check_fd_step:
                coarse = np.abs(eigenvalues_by_magnitude(U.T @ central_jacobian(mapped, z0, U, 10 * fd_step, evaluate)))
                report.checks["fd_step_check"] = {
                    "fd_step": 10 * fd_step, "poincare_eigenvalues_abs": [float(x) for x in coarse],
                    "max_abs_change": float(np.max(np.abs(coarse - np.abs(report.eigenvalues))))}
        report.refined_fixed_point_error = _refine(P, z0, Pz0, U, A, newton_steps)
    except CycleError as error:
        report.failure = str(error)
    report.wall_time_s = time.perf_counter() - start
    return report


_WORKER = {}
"""In a worker process of ``certify``'s pool: its return map, built by ``_start_worker``."""


def _start_worker(subject, gait, system, gains, accuracy, witness_accuracy, max_time) -> None:
    loop = ClosedLoop(Model(subject), gait, system=system, gains=gains, accuracy=accuracy,
                      witness_accuracy=witness_accuracy)
    _WORKER["map"] = ReturnMap(loop, max_time=max_time)


def _projected_return(z) -> np.ndarray:
    """``ReturnMap.projected`` in a pool worker (a module function, so that the pool can pickle it)."""
    return _WORKER["map"].projected(z)


def _refine(P: ReturnMap, z, Pz, U, A, steps: int) -> float | None:
    """Chord-Newton on P(z) = z in the tangent coordinates: (A − I) δ = −Uᵀ(P(z) − z), the
    Jacobian kept from the gait's state. Returns the smallest error reached (None: no steps)."""
    best = None
    for _ in range(steps):
        z = P.project(z - U @ np.linalg.solve(A - np.eye(len(A)), U.T @ (Pz - z)))
        Pz = P(z)
        error = float(np.linalg.norm(Pz - z))
        best = error if best is None else min(best, error)
    return best


def _by_actuator(values) -> dict:
    return {name: float(x) for name, x in zip(ACTUATORS, values)}
