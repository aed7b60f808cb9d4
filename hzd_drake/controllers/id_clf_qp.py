"""The ID-CLF-QP of paper §IV, eq. (ID-CLF-QP+Ff+Fg), and its "no sensor" variant (§V).

Decision variables Υ = (q̈̄ ∈ ℝ⁵, u_s ∈ ℝ², λ̄_free, ζ):

    min  ‖J̇_c q̄̇ + J_c q̈̄ − μ‖² + σ W(Υ) + ρ ζ,     μ = (ν_pd, 0),  J_c = [J_y; w_h J̄_h]
    s.t. D̄ q̈̄ + H̄ = B̄ u_s + J̄_h,freeᵀ λ̄_free + J̄_h,measᵀ λ̄_meas + J̄_fᵀ F_f
         L_F V + L_G V (J̇_y q̄̇ + J_y q̈̄) ≤ −(γ/ε) V + ζ,    ζ ≥ 0
         −u_max ≤ u_s ≤ u_max

* "sensor": λ̄_free = the x rows of the domain's prosthesis contacts; λ̄_meas = their z forces from
  the insole (``subsystem.ContactSet.z_forces``); F_f from the load cell.
* "no-sensor": λ̄_free = every row of J̄_h ("all of the GRFs were calculated through the holonomic
  constraints", §V), which the soft holonomic rows of J_c determine. F_f is not measured, and it
  cannot be a decision variable: J̄_fᵀ spans the three base rows of eq. (2), so a free F_f would
  absorb them, leave λ̄ undetermined (only σW would pick it) and reduce the model to the joint
  rows. We set F_f = 0: the controller's model is the prosthesis alone on the ground — the
  model-based controller that does not know the human's load, which is what §V compares against.
* The paper's constraint reads "≤ −(γ/ε) V + ρ"; we read ρ as the weight of the relaxation ζ in
  the cost (ζ ≥ 0, "a relaxation term to allow the torque bounds to be met").
* W(Υ) = Σ w_i Υ_i² (Tikhonov per block: q̈̄, u, λ̄, ζ) makes the Hessian positive definite.

One persistent ``MathematicalProgram`` per domain and mode; each tick rewrites the coefficients
of its three bindings in place (``UpdateCoefficients``), never rebuilding it; ``persistent=False``
rebuilds it every tick (the benchmark's comparison). Solver: OSQP (warm-started from the last
solution, polished) with Clarabel as its backup when it fails, or Clarabel alone, through Drake.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolverOptions

MODES = ("sensor", "no-sensor")


@dataclass(frozen=True)
class QpData:
    """The QP of one tick in the solver's form: ½ xᵀ Hx + gᵀx, A_eq x = b_eq, A_in x ≤ b_in,
    lower ≤ x ≤ upper (for tests: KKT residuals, an independent solve)."""

    hessian: np.ndarray
    gradient: np.ndarray
    A_eq: np.ndarray
    b_eq: np.ndarray
    A_in: np.ndarray
    b_in: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


@dataclass(frozen=True)
class QpSolution:
    success: bool
    x: np.ndarray
    qdd: np.ndarray
    u: np.ndarray
    lam: np.ndarray  # λ̄_free
    zeta: float
    force_x: float  # λ̄_g,x: the x rows of λ̄_free summed, the horizontal ground force on the foot (N)
    data: QpData
    result: object  # the MathematicalProgramResult
    bindings: tuple  # (dynamics, CLF row, bounds)

    def duals(self) -> tuple[np.ndarray, ...]:
        """Multipliers of (dynamics, CLF row, bounds) in Drake's sign convention (∇cost = Σ dual·∇g)."""
        return tuple(self.result.GetDualSolution(b) for b in self.bindings)


def make_solver(name: str):
    """(solver, options) for ``name`` ∈ {"osqp", "clarabel"}."""
    options = SolverOptions()
    if name == "osqp":
        solver = OsqpSolver()
        for key, value in (("eps_abs", 1e-7), ("eps_rel", 1e-7), ("max_iter", 4000)):
            options.SetOption(solver.id(), key, value)
        return solver, options
    if name == "clarabel":
        # Clarabel's Ruiz equilibration does not converge on these Hessians (condition numbers to
        # 10¹⁰ from the small Tikhonov weights σW): on a perturbed state of subject 1's lhs it ran
        # into its 200-iteration limit (at 2000 too), and without it solved in 6 iterations.
        solver = ClarabelSolver()
        options.SetOption(solver.id(), "equilibrate_enable", False)
        return solver, options
    raise ValueError(f"unknown QP solver {name!r}; use 'osqp' or 'clarabel'")


class IdClfQp:
    """The QP of one domain and mode (module docstring); ``solve`` is one controller tick."""

    def __init__(self, num_velocities: int, B: np.ndarray, u_max: np.ndarray, contacts, mode: str, config,
                 *, persistent: bool = True, solver: str | None = None):
        if mode not in MODES:
            raise ValueError(f"unknown QP mode {mode!r}; modes: {MODES}")
        self.mode, self.contacts, self.config, self.persistent = mode, contacts, config, persistent
        self.B = B
        self.nv, self.nu = num_velocities, B.shape[1]
        self.free_rows = np.arange(contacts.size) if mode == "no-sensor" else contacts.x_rows
        self.nl = self.free_rows.size
        self._x_free = np.isin(self.free_rows, contacts.x_rows)  # the x rows among λ̄_free
        self.n = self.nv + self.nu + self.nl + 1
        self.u_slice = slice(self.nv, self.nv + self.nu)
        self.l_slice = slice(self.nv + self.nu, self.n - 1)
        self.lower = np.concatenate([np.full(self.nv, -np.inf), -u_max, np.full(self.nl, -np.inf), [0.0]])
        self.upper = np.concatenate([np.full(self.nv, np.inf), u_max, np.full(self.nl, np.inf), [np.inf]])
        c = config
        self.regularization = 2.0 * c.sigma * np.concatenate(
            [np.full(self.nv, c.w_qdd), np.full(self.nu, c.w_u), np.full(self.nl, c.w_lambda), [c.w_zeta]])
        # Tried in order. OSQP (first-order) can stop short when a torque bound is active, as on
        # subject 2's gait at the push-off peak (−160 N·m); the interior-point Clarabel then still
        # solves it.
        name = solver or config.solver
        self.solvers = [make_solver(n) for n in ((name, "clarabel") if name == "osqp" else (name,))]
        self.x_prev = np.zeros(self.n)
        if persistent:
            self._build()

    def _build(self) -> None:
        """The program and its bindings, with placeholder coefficients."""
        prog = MathematicalProgram()
        x = prog.NewContinuousVariables(self.n, "upsilon")
        self.cost = prog.AddQuadraticCost(np.eye(self.n), np.zeros(self.n), x, is_convex=True)
        self.dynamics = prog.AddLinearEqualityConstraint(np.zeros((self.nv, self.n)), np.zeros(self.nv), x)
        self.clf = prog.AddLinearConstraint(np.zeros((1, self.n)), [-np.inf], [0.0], x)
        self.bounds = prog.AddBoundingBoxConstraint(self.lower, self.upper, x)
        self.prog = prog

    def qp_data(self, terms, outputs, clf, nu_pd, F_f, insole) -> QpData:
        """Eq. (ID-CLF-QP+Ff+Fg) at one tick as matrices (``outputs``: an ``OutputState``)."""
        nv = self.nv
        w = self.config.holonomic_weight
        J, Jdot_v = outputs.J, outputs.Jdot_v  # stacked on each access: once per tick
        Jc = np.vstack([J, w * terms.Jh])
        target = np.concatenate([nu_pd, np.zeros(terms.Jh.shape[0])]) - np.concatenate([Jdot_v, w * terms.Jh_dot_v])
        hessian = np.diag(self.regularization)
        hessian[:nv, :nv] += 2.0 * Jc.T @ Jc
        gradient = np.zeros(self.n)
        gradient[:nv] = -2.0 * Jc.T @ target
        gradient[-1] = self.config.rho
        A_eq = np.zeros((nv, self.n))
        A_eq[:, :nv] = terms.D
        A_eq[:, self.u_slice] = -self.B
        A_eq[:, self.l_slice] = -terms.Jh[self.free_rows].T
        b_eq = -terms.H
        if self.mode == "sensor":
            b_eq = b_eq + terms.Jf.T @ F_f
            if self.contacts.z_rows.size:
                b_eq = b_eq + terms.Jh[self.contacts.z_rows].T @ self.contacts.z_forces(insole)
        xi = clf.xi(outputs.y1, outputs.y2, outputs.y2_dot)
        lgv = clf.LgV(xi)
        A_in = np.zeros((1, self.n))
        A_in[0, :nv] = lgv @ J
        A_in[0, -1] = -1.0
        b_in = np.array([-clf.rate * clf.V(xi) - clf.LfV(xi) - lgv @ Jdot_v])
        return QpData(hessian, gradient, A_eq, b_eq, A_in, b_in, self.lower, self.upper)

    def solve(self, terms, outputs, clf, nu_pd, F_f=None, insole=None) -> QpSolution:
        data = self.qp_data(terms, outputs, clf, nu_pd, F_f, insole)
        if not self.persistent:
            self._build()
        self.cost.evaluator().UpdateCoefficients(data.hessian, data.gradient, 0.0, is_convex=True)
        self.dynamics.evaluator().UpdateCoefficients(data.A_eq, data.b_eq)
        self.clf.evaluator().UpdateCoefficients(data.A_in, [-np.inf], data.b_in)
        for solver, options in self.solvers:
            result = solver.Solve(self.prog, self.x_prev, options)
            x = np.asarray(result.GetSolution(), dtype=float)
            success = bool(result.is_success()) and x.shape == (self.n,) and bool(np.all(np.isfinite(x)))
            if success:
                break
        if not success:
            x = np.full(self.n, np.nan)
        self.x_prev = x if success else np.zeros(self.n)  # never warm-start from a failure
        lam = x[self.l_slice]
        return QpSolution(success, x, x[: self.nv], x[self.u_slice], lam, float(x[-1]),
                          float(np.sum(lam[self._x_free])), data, result, (self.dynamics, self.clf, self.bounds))
