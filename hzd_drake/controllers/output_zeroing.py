"""Full-order output-zeroing controller for the exact hybrid model (paper §III, "Hybrid Zero
Dynamics Optimization": "in the continuous dynamics of the domains D_v, we drive our outputs to 0
through the control input u_v").

The model is known, so this is input–output linearization on the full model, all six inputs:
in domain v, with the domain's holonomic constraints, eq. (1) makes q̈ affine in u,

    q̈ = X u + x                     (one KKT solve, ``controllers.human.affine_dynamics``)
    (ẏ₁, ÿ₂) = J_y q̈ + J̇_y q̇       (``outputs.OutputState``)

and u solves the 6 × 6 linear system  J_y X u = ν − J̇_y q̇ − J_y x  with

    ν = −(K y₁ ; K_p y₂ + K_d ẏ₂),   K = 1/ε, K_p = 1/ε², K_d = 2/ε,

so y₁ decays at rate 1/ε and y₂ is critically damped at 1/ε (the ε-scaling of the RES-CLF of
§IV; ε = 0.05: 20 rad/s). Six outputs in every domain (rts: v_rhip + five angles), six inputs:
the system is square. No torque bound, no contact condition: this is the ideal closed loop of the
HZD stability argument, a certificate tool, not a device controller.

Time-based phases (rhs, lhs, lts, lhl) need the time since the domain was entered. The controller keeps
(domain, entry time) as discrete state, refreshed by a per-step discrete update. Drake applies a
step's unrestricted updates (the hybrid model's resets) before its discrete updates, so the
update at a transition time t* already sees the new domain and records t* exactly; a domain that
differs from the recorded one (before the first update) is taken as entered now.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from hzd_drake.controllers.gait import controller_outputs
from hzd_drake.controllers.human import affine_dynamics
from hzd_drake.domain_dynamics import input_matrix, locked_indices
from hzd_drake.hybrid import ACTUATORS, HybridSystem, six_domain_walk
from hzd_drake.model import Model
from hzd_drake.outputs import OutputZeroingGains


@dataclass(frozen=True)
class OutputZeroingCommand:
    """The torques, the outputs y = (y₁, y₂) they act on and the commanded ν."""

    u: np.ndarray
    y: np.ndarray
    commanded: np.ndarray


class OutputZeroingControl:
    """The control law as a plain function of (domain, q, q̇, time in domain)."""

    def __init__(self, model: Model, gait, gains: OutputZeroingGains | None = None,
                 system: HybridSystem | None = None):
        if model.subsystem:
            raise ValueError("output zeroing needs the full model, not the prosthesis subsystem")
        self.model = model
        self.gains = OutputZeroingGains() if gains is None else gains
        self.system = six_domain_walk() if system is None else system
        self.outputs = {d.name: controller_outputs(model, gait, d.name, saturate=False) for d in self.system.domains}
        self.inputs = {d.name: input_matrix(model, d) for d in self.system.domains}

    def command(self, domain: str, q, v, t_in_domain: float) -> OutputZeroingCommand:
        """u with (ẏ₁, ÿ₂) = ν exactly under eq. (1) of ``domain`` (module docstring)."""
        s = self.outputs[domain].evaluate(q, v, t_in_domain)
        g = self.gains
        nu = -np.concatenate([g.k * s.y1, g.k_p * s.y2 + g.k_d * s.y2_dot])
        d = self.system.domain(domain)
        X, x, _, _ = affine_dynamics(self.model, d.contacts, q, v, self.inputs[domain], np.zeros(q.size),
                                     locked_indices(self.model, d))
        J = s.J
        u = np.linalg.solve(J @ X, nu - s.Jdot_v - J @ x)
        return OutputZeroingCommand(u, s.y, nu)


class OutputZeroingController(LeafSystem):
    """Drake system of :class:`OutputZeroingControl`, continuous-time (direct feedthrough).

    Inputs: ``state`` ([q; q̇] of the hybrid model), ``domain`` (index into ``system.domains``).
    Output: ``u`` (all six actuators, ``hybrid.ACTUATORS`` order). Discrete state: (recorded
    domain index, its entry time) for the time-based phases (module docstring).
    """

    def __init__(self, model: Model, gait, gains: OutputZeroingGains | None = None,
                 system: HybridSystem | None = None):
        super().__init__()
        self.control = OutputZeroingControl(model, gait, gains, system)
        self.nq = model.plant.num_positions()
        self._state_port = self.DeclareVectorInputPort("state", 2 * self.nq)
        self._domain_port = self.DeclareVectorInputPort("domain", 1)
        self._entry = self.DeclareDiscreteState(np.array([-1.0, 0.0]))
        self.DeclarePerStepDiscreteUpdateEvent(self._watch_domain)
        self.DeclareVectorOutputPort("u", len(ACTUATORS), self._calc_u)

    def set_entry(self, context, domain: str, entry_time: float) -> None:
        """Start in ``domain``, entered at ``entry_time`` (a mid-domain start of lts or lhl)."""
        index = self.control.system.index(domain)
        context.SetDiscreteState(self._entry, np.array([float(index), float(entry_time)]))

    def entry_time(self, context) -> float:
        """When the current domain of the ``domain`` input was entered."""
        recorded, entry = context.get_discrete_state(self._entry).get_value()
        return float(entry) if recorded == self._domain_port.Eval(context)[0] else context.get_time()

    def _watch_domain(self, context, discrete_state):
        domain = self._domain_port.Eval(context)[0]
        if domain != context.get_discrete_state(self._entry).get_value()[0]:
            discrete_state.get_mutable_vector(self._entry).SetFromVector([domain, context.get_time()])
        return EventStatus.Succeeded()

    def _calc_u(self, context, output: BasicVector):
        x = self._state_port.Eval(context)
        name = self.control.system.domains[int(self._domain_port.Eval(context)[0])].name
        t_in_domain = context.get_time() - self.entry_time(context)
        output.SetFromVector(self.control.command(name, x[: self.nq], x[self.nq :], t_in_domain).u)
