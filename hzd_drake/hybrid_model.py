"""The exact hybrid model of paper §II as a Drake ``LeafSystem``: the constrained dynamics of
eq. (1) in the current domain, one witness function per guard S_e leaving it, and the reset
Δ_e as an unrestricted update that also switches the domain.

A strike may be put on the domain's clock (``clock_strikes``: domain → duration): the domain then
ends when it has lasted its duration, and the reset puts the striking point on the ground. Why:
the optimum lands the toe tangentially at the end of the clock-driven double-support domains rhs
and lhs (ż = 0 at the strike, docs/findings.md §3; with an impulse the released trailing toe
would be driven into the ground) — a touch, not a crossing. On the closed loop the toe then dipped
3 µm below the ground within one integration step and rose again, the witness saw no sign
change, and the domain ran on past its Bézier; a strike 20 µm above the ground came 7 ms early
with velocity jumps of 1.3 rad/s. On the clock, the strike comes where the gait put it, and the
map stays smooth. A lift never goes on the clock: a contact cannot pull.

State: continuous (q, q̇); discrete [domain index], [entry time of the domain]; abstract: the
tuple of ``Transition``s so far.
Ports: input "u" (the six actuator torques), outputs "state" (q, q̇), "domain" (index into
``system.domains``) and "contact_forces" (λ_x, λ_z per point of CONTACT_POINTS, zero when free).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig
from pydrake.systems.framework import LeafSystem, UnrestrictedUpdateEvent, WitnessFunctionDirection

from hzd_drake import domain_dynamics as dd
from hzd_drake.hybrid import ACTUATORS, Edge, HybridSystem
from hzd_drake.model import CONTACT_POINTS, Model


@dataclass(frozen=True)
class Transition:
    """One discrete transition: when, along which edge, and the guard value where the witness
    isolated it (its localization error)."""

    time: float
    source: str
    target: str
    guard_value: float


class HybridModel(LeafSystem):
    """Exact multi-domain hybrid model of ``model`` on the cycle ``system`` (paper §II)."""

    def __init__(self, model: Model, system: HybridSystem, clock_strikes: dict[str, float] | None = None):
        super().__init__()
        self.model, self.system = model, system
        self.clock_strikes = dict(clock_strikes or {})
        for name in self.clock_strikes:
            if system.outgoing(name).guard.kind != "height":
                raise ValueError(f"only a strike can go on the clock; {name} ends on {system.outgoing(name).guard.describe()}")
        self.nq, self.nv = model.plant.num_positions(), model.plant.num_velocities()
        self.DeclareContinuousState(self.nq, self.nv, 0)
        self.DeclareDiscreteState(1)
        self.DeclareDiscreteState(1)  # entry time
        self.DeclareAbstractState(AbstractValue.Make(()))
        self.DeclareVectorInputPort("u", len(ACTUATORS))
        self.DeclareVectorOutputPort("state", self.nq + self.nv, self._calc_state, {self.xc_ticket()})
        self.DeclareVectorOutputPort("domain", 1, self._calc_domain, {self.xd_ticket()})
        self.DeclareVectorOutputPort("contact_forces", 2 * len(CONTACT_POINTS), self._calc_forces)
        self._witnesses = {
            e.source: [
                self.MakeWitnessFunction(
                    f"{e.source}->{e.target}: {e.guard.describe()}",
                    WitnessFunctionDirection.kPositiveThenNonPositive,
                    partial(self.guard_value, e),
                    UnrestrictedUpdateEvent(partial(self._on_guard, e)),
                )
            ]
            for e in system.edges
        }

    # -- state access ---------------------------------------------------------------------------
    def set_state(self, context, q, v, domain: str, entry_time: float = 0.0) -> None:
        """Initial (q, q̇) in ``domain``, entered at ``entry_time``; the caller makes it consistent
        (see ``domain_dynamics``)."""
        context.SetContinuousState(np.concatenate([q, v]))
        context.SetDiscreteState(0, np.array([self.system.index(domain)], float))
        context.SetDiscreteState(1, np.array([entry_time], float))

    def domain_name(self, context) -> str:
        return self.system.domains[int(context.get_discrete_state(0).get_value()[0])].name

    def transitions(self, context) -> tuple[Transition, ...]:
        return context.get_abstract_state(0).get_value()

    def _qvu(self, context):
        x = context.get_continuous_state_vector().CopyToVector()
        return x[: self.nq], x[self.nq :], self.get_input_port(0).Eval(context)

    # -- continuous dynamics, eq. (1) -------------------------------------------------------------
    def DoCalcTimeDerivatives(self, context, derivatives):
        q, v, u = self._qvu(context)
        vdot = dd.solve_dynamics(self.model, self.system.domain(self.domain_name(context)), q, v, u).vdot
        derivatives.get_mutable_vector().SetFromVector(np.concatenate([v, vdot]))  # q̇ = v for every joint

    # -- guards and resets ------------------------------------------------------------------------
    def DoGetWitnessFunctions(self, context):
        return self._witnesses[self.domain_name(context)]

    def guard_value(self, edge: Edge, context) -> float:
        """S_e at ``context``: positive inside the source domain, zero on the guard."""
        q, v, u = self._qvu(context)
        return self._guard_at(edge, q, v, u, context.get_time() - context.get_discrete_state(1).get_value()[0])

    def _guard_at(self, edge: Edge, q, v, u, elapsed: float) -> float:
        """S_e at (q, q̇, u), ``elapsed`` s after the source domain was entered."""
        if edge.source in self.clock_strikes:
            return self.clock_strikes[edge.source] - elapsed
        return dd.guard_value(self.model, edge, self.system.domain(edge.source), q, v, u)

    def _on_guard(self, edge: Edge, context, event, state) -> None:
        q, v, u = self._qvu(context)
        log = list(self.transitions(context))
        log.append(Transition(context.get_time(), edge.source, edge.target, self.guard_value(edge, context)))
        q, v, name = self._switch(edge, q, v, u, log, context.get_time())
        state.get_mutable_continuous_state().get_mutable_vector().SetFromVector(np.concatenate([q, v]))
        state.get_mutable_discrete_state().get_mutable_vector(0).SetAtIndex(0, self.system.index(name))
        state.get_mutable_discrete_state().get_mutable_vector(1).SetAtIndex(0, context.get_time())
        state.get_mutable_abstract_state(0).set_value(tuple(log))

    def _switch(self, edge: Edge, q, v, u, log: list, time: float):
        """Apply Δ_e, then put the new contacts exactly on the ground (the nudge: it removes the
        localization error, so the struck point does not start below z = 0). If the next guard is
        then already non-positive — a heel that would pull, a toe already down — that domain lasts
        zero time: take its edge too, so every domain is entered with its guard strictly positive."""
        for _ in range(len(self.system.domains)):
            target = self.system.domain(edge.target)
            q, v = dd.reset(self.model, edge, target, q, v)
            q, v = dd.consistent_state(self.model, target, q, v)
            edge = self.system.outgoing(target.name)
            value = self._guard_at(edge, q, v, u, 0.0)
            if value > 0.0:
                return q, v, target.name
            log.append(Transition(time, edge.source, edge.target, value))
        raise RuntimeError(f"no domain of the cycle can be entered at t = {time}: every guard is active")

    # -- outputs ------------------------------------------------------------------------------------
    def _calc_state(self, context, output):
        output.SetFromVector(context.get_continuous_state_vector().CopyToVector())

    def _calc_domain(self, context, output):
        output.SetFromVector(context.get_discrete_state(0).get_value())

    def _calc_forces(self, context, output):
        q, v, u = self._qvu(context)
        dyn = dd.solve_dynamics(self.model, self.system.domain(self.domain_name(context)), q, v, u)
        output.SetFromVector(dyn.contact.forces.ravel())


def make_simulator(diagram, *, accuracy: float = 1e-6, witness_accuracy: float = 1e-9, max_step: float = 1e-2) -> Simulator:
    """A simulator with an error-controlled RK5 integrator of target ``accuracy``: through two
    domains of the closed-loop walk, RK5 at 1e-8 ends within 1e-7 of RK3 at 1e-8 in a quarter of
    the time (7.7 s against 34 s) — the dynamics are smooth within a domain, where high order pays.

    ``context.SetAccuracy(witness_accuracy)`` is required: Drake's witness isolation reads the
    context accuracy (not the integrator's) and refuses to run without it; it isolates a guard
    crossing to a time window of 0.01·witness_accuracy s, so 1e-9 puts the guard functions
    within ~1e-7 (m or N) of zero without tightening the integration itself."""
    simulator = Simulator(diagram)
    config = SimulatorConfig(
        integration_scheme="runge_kutta5", accuracy=accuracy, max_step_size=max_step, use_error_control=True
    )
    ApplySimulatorConfig(config, simulator)
    simulator.get_mutable_context().SetAccuracy(witness_accuracy)
    return simulator
