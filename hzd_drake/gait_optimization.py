"""Seed, solve and check the six-domain HZD gait optimization (paper §III).

The seed is the human data itself: joint angles from the per-domain Bézier fits α^H at the
human gait percentages, the floating base placed by a small least-squares inverse kinematics
that keeps the domain's contacts on the ground without slipping, rates by differencing, and
inputs and contact forces by least squares on eq. (1).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import IpoptSolver, SnoptSolver, SolverOptions

from hzd_drake.collocation import F_SCALE, U_SCALE, GaitProgram
from hzd_drake.domain_dynamics import constraint_jacobian, constraint_jdot_v
from hzd_drake.human_data import DOMAIN_PERCENT, JOINTS
from hzd_drake.phase import delta_row

SOLVERS = {"ipopt": IpoptSolver, "snopt": SnoptSolver}


def _pose(program: GaitProgram, q: np.ndarray, angles: np.ndarray, contacts, anchors: dict) -> np.ndarray:
    """The configuration nearest to the human joint ``angles`` with an upright torso, unloaded
    springs and the domain's ``contacts`` on the ground (at their anchored x: no slip).

    Gauss–Newton on weighted residuals; the contacts weigh most, so double support is met by
    small changes of the joint angles rather than by tilting the torso."""
    model = program.model
    joints = [model.index(n) for n in JOINTS]
    upright = [model.index(n) for n in ("q_pitch", "q_rs", "q_ls")]
    for _ in range(50):
        p, J = model.contact_positions(q, contacts), model.contact_jacobian(q, contacts)
        residual, rows = [], []
        for i, name in enumerate(contacts):
            residual.append(100.0 * p[i, 1])
            rows.append(100.0 * J[2 * i + 1])
            if name in anchors:
                residual.append(100.0 * (p[i, 0] - anchors[name]))
                rows.append(100.0 * J[2 * i])
        eye = np.eye(model.num_positions)
        residual = np.concatenate([residual, q[joints] - angles, 3.0 * q[upright]])
        rows = np.vstack(rows + [eye[joints], 3.0 * eye[upright]])
        step = np.linalg.lstsq(rows, residual, rcond=None)[0]
        q = q - step
        if np.max(np.abs(step)) < 1e-12:
            break
    return q


def seed(program: GaitProgram) -> dict:
    """Initial values of every decision variable from the human data."""
    model, o = program.model, program.options
    anchors: dict[str, float] = {}
    guess = {}
    for dv in program.domains:
        fit = program.fits[dv.segment]
        start, end = DOMAIN_PERCENT[dv.name]
        T = program.nominal_duration(dv.name)
        qs = []
        for k in range(o.nodes):
            q = qs[-1].copy() if qs else np.zeros(model.num_positions)
            if not anchors:
                q[model.index("q_z")] = 0.9  # roughly standing, for the first solve
            angles = fit.at_percent(start + dv.node_fraction[k] * (end - start))
            q = _pose(program, q, angles, dv.contacts, {c: anchors[c] for c in dv.contacts if c in anchors})
            if not anchors:
                q[model.index("q_x")] = 0.0  # the cycle starts at q_x = 0
            anchors = dict(zip(dv.contacts, model.contact_positions(q, dv.contacts)[:, 0]))
            qs.append(q)
        q = np.array(qs)
        q[:, dv.locks] = 0.0  # a swing sole's spring is at rest
        t = dv.node_fraction * T
        v = np.gradient(q, t, axis=0)
        a = np.gradient(v, t, axis=0)
        u, lam = _inputs_and_forces(program, dv, q, v, a)
        guess[dv.name] = dict(q=q, v=v, a=a, u=u, lam=lam, T=T)
        if dv.v_hip.size:
            guess[dv.name]["v_hip"] = np.array([delta_row(program.angles, dv.name) @ v[0]])
    guess["segment_phase"] = {}
    for segment in program.segment_phase:
        domains = program._segment_domains(segment)
        first, last = guess[domains[0].name]["q"][0], guess[domains[-1].name]["q"][-1]
        d0, d1 = delta_row(program.angles, domains[0].name) @ first, delta_row(program.angles, domains[-1].name) @ last
        guess["segment_phase"][segment] = np.array([d0, max(d1, d0 + 0.01)])
    return guess


def _inputs_and_forces(program: GaitProgram, dv, q, v, a):
    """Least-squares (û, λ̂) of eq. (1) at each node of the seed."""
    model = program.model
    B = model.actuation_matrix()
    u, lam = [], []
    for qk, vk, ak in zip(q, v, a):
        rhs = model.mass_matrix(qk) @ ak + model.bias(qk, vk)
        J = np.vstack([constraint_jacobian(model, qk, dv.contacts), np.eye(len(qk))[dv.locks]])
        x = np.linalg.lstsq(np.hstack([U_SCALE * B, F_SCALE * J.T]), rhs, rcond=None)[0]
        u.append(np.clip(x[:6], -1.0, 1.0))
        lam.append(x[6:])
    return np.array(u), np.array(lam).reshape(len(q), len(dv.rows))


def set_initial_guess(program: GaitProgram, guess: dict) -> None:
    prog = program.prog
    for dv in program.domains:
        g = guess[dv.name]
        for name in ("q", "v", "a", "u", "lam"):
            prog.SetInitialGuess(getattr(dv, name), g[name])
        prog.SetInitialGuess(dv.T, g["T"])
        if dv.v_hip.size:
            prog.SetInitialGuess(dv.v_hip, g["v_hip"])
    for name, alpha in program.alpha.items():
        prog.SetInitialGuess(alpha, program.fits[name].alpha)
    for name, phase in program.segment_phase.items():
        prog.SetInitialGuess(phase, guess["segment_phase"][name])
    for impulse in program.impulses.values():
        prog.SetInitialGuess(impulse, np.zeros(impulse.size))


@dataclass(frozen=True)
class SolveReport:
    solver: str
    success: bool
    status: str
    iterations: int | None
    solve_time_s: float
    cost: float
    max_constraint_violation: float
    x: np.ndarray


def max_violation(program: GaitProgram, x: np.ndarray) -> float:
    """Largest violation of any constraint at ``x``, re-evaluated binding by binding."""
    prog = program.prog
    worst = 0.0
    for binding in prog.GetAllConstraints():
        value = np.atleast_1d(binding.evaluator().Eval(prog.GetBindingVariableValues(binding, x)))
        lower, upper = binding.evaluator().lower_bound(), binding.evaluator().upper_bound()
        worst = max(worst, float(np.max(np.maximum(lower - value, value - upper), initial=0.0)))
    return worst


def solve(program: GaitProgram, solver: str = "ipopt", *, max_iterations: int = 3000, tolerance: float = 1e-6,
          verbose: bool = False, initial_guess: dict | None = None) -> SolveReport:
    """Solve from ``initial_guess`` (default: the human-data seed) with IPOPT or SNOPT."""
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {sorted(SOLVERS)}, got {solver!r}")
    set_initial_guess(program, initial_guess or seed(program))
    engine = SOLVERS[solver]()
    if not engine.available():
        raise RuntimeError(f"{solver} is not available in this Drake build")
    options = SolverOptions()
    sid = engine.solver_id()
    if solver == "ipopt":
        options.SetOption(sid, "tol", tolerance)
        options.SetOption(sid, "constr_viol_tol", tolerance)
        options.SetOption(sid, "max_iter", max_iterations)
        options.SetOption(sid, "print_level", 5 if verbose else 0)
        options.SetOption(sid, "print_frequency_iter", 10)
        # SPRAL's default (matching-based) scaling costs 4x the factorization itself here; the
        # variables are already scaled to order one (collocation module docstring).
        options.SetOption(sid, "spral_scaling", "none")
    else:
        options.SetOption(sid, "Major iterations limit", max_iterations)
        options.SetOption(sid, "Major optimality tolerance", tolerance)
        options.SetOption(sid, "Major feasibility tolerance", tolerance)
        options.SetOption(sid, "Iterations limit", 10**7)
        if verbose:
            options.SetOption(sid, "Print file", "/dev/stdout")
    start = time.perf_counter()
    result = engine.Solve(program.prog, program.prog.GetInitialGuess(program.prog.decision_variables()), options)
    elapsed = time.perf_counter() - start
    details = result.get_solver_details()
    if solver == "ipopt":
        status, iterations = str(details.ConvertStatusToString()), None
    else:
        status, iterations = f"info {details.info}", None
    x = result.GetSolution()
    return SolveReport(solver, result.is_success(), status, iterations, elapsed, result.get_optimal_cost(),
                       max_violation(program, x), x)
