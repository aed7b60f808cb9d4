"""Seed, solve and check the six-domain HZD gait optimization (paper §III).

The seed is the human data itself: joint angles from the per-domain Bézier fits α^H at the
human gait percentages, the floating base placed by a small least-squares inverse kinematics
that keeps the domain's contacts on the ground without slipping, rates by differencing, and
inputs and contact forces by least squares on eq. (1).
"""

from __future__ import annotations

import re
import tempfile
import time
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import IpoptSolver, SnoptSolver, SolverOptions

from hzd_drake.collocation import F_SCALE, IMPULSE_SCALE, U_SCALE, GaitProgram
from hzd_drake.domain_dynamics import constraint_jacobian
from hzd_drake.human_data import DOMAIN_PERCENT, JOINTS
from hzd_drake.model import Model
from hzd_drake.phase import delta_row
from hzd_drake.scaled_program import scaled_program

SOLVERS = {"ipopt": IpoptSolver, "snopt": SnoptSolver}


def _monotone_phase_lean(program: GaitProgram, dv, q: np.ndarray):
    """Torso pitches that make the domain's phase variable δ rise steadily, if it does not rise
    with the torso upright (it need not on every subject's data); None if it already does. δ is
    linear in q_pitch."""
    if dv.segment not in program.segment_phase:
        return None
    c = delta_row(program.angles, dv.name)
    delta = q @ c
    if np.all(np.diff(delta) > 0):
        return None
    share = len(program._segment_domains(dv.segment))
    rise = max(delta[-1] - delta[0], program.min_phase_span(dv.segment) / share)
    target = delta[0] + dv.node_fraction * rise
    i = program.model.index("q_pitch")
    return q[:, i] + (target - delta) / c[i]


def _pose(program: GaitProgram, q: np.ndarray, angles: np.ndarray, contacts, anchors: dict,
          pitch: float = 0.0) -> np.ndarray:
    """The configuration nearest to the human joint ``angles`` with the torso at ``pitch``,
    unloaded springs and the domain's ``contacts`` on the ground (at their anchored x: no slip).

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
        residual = np.concatenate([residual, q[joints] - angles, 3.0 * (q[upright] - [pitch, 0.0, 0.0])])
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
        pitch = np.zeros(o.nodes)
        for attempt in range(2):
            qs, start_anchors = [], anchors
            for k in range(o.nodes):
                q = qs[-1].copy() if qs else np.zeros(model.num_positions)
                if not anchors:
                    q[model.index("q_z")] = 0.9  # roughly standing, for the first solve
                angles = fit.at_percent(start + dv.node_fraction[k] * (end - start))
                q = _pose(program, q, angles, dv.contacts, {c: anchors[c] for c in dv.contacts if c in anchors},
                          pitch[k])
                if not anchors:
                    q[model.index("q_x")] = 0.0  # the cycle starts at q_x = 0
                anchors = dict(zip(dv.contacts, model.contact_positions(q, dv.contacts)[:, 0]))
                qs.append(q)
            lean = _monotone_phase_lean(program, dv, np.array(qs))
            if lean is None:
                break
            pitch, anchors = lean, start_anchors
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
        guess["segment_phase"][segment] = np.array([d0, max(d1, d0 + program.min_phase_span(segment))])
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
          optimality_tolerance: float = 1e-3, verbose: bool = False, initial_guess=None,
          solver_options: dict | None = None, scales: np.ndarray | None = None) -> SolveReport:
    """Solve from ``initial_guess`` (a seed dict, or a decision vector; default: the human-data
    seed) with IPOPT or SNOPT. ``tolerance`` bounds the constraint violation, which is what
    makes the result a gait; ``optimality_tolerance`` the (scaled) KKT error — loose, because
    with the limited-memory Hessian Drake gives IPOPT the last digits of optimality cost far
    more iterations than they are worth. ``solver_options`` (name → value) are set last, so they
    override these defaults (IPOPT's and SNOPT's own option names). With ``scales`` (one factor
    per decision variable, e.g. :func:`variable_scales`) the solver works on x̂ = x / scales
    (``scaled_program``); the report is in the program's own variables."""
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {sorted(SOLVERS)}, got {solver!r}")
    if isinstance(initial_guess, np.ndarray):
        program.prog.SetInitialGuessForAllVariables(initial_guess)
    else:
        set_initial_guess(program, initial_guess or seed(program))
    engine = SOLVERS[solver]()
    if not engine.available():
        raise RuntimeError(f"{solver} is not available in this Drake build")
    options = SolverOptions()
    sid = engine.solver_id()
    log = tempfile.NamedTemporaryFile("r", suffix=".ipopt.log")  # the iteration count (details lack it)
    if solver == "ipopt":
        options.SetOption(sid, "output_file", log.name)
        options.SetOption(sid, "file_print_level", 3)
        options.SetOption(sid, "tol", optimality_tolerance)
        options.SetOption(sid, "constr_viol_tol", 0.1 * tolerance)
        options.SetOption(sid, "max_iter", max_iterations)
        options.SetOption(sid, "print_level", 5 if verbose else 0)
        options.SetOption(sid, "print_frequency_iter", 10)
        # SPRAL's default (matching-based) scaling costs 4x the factorization itself here; the
        # variables are already scaled to order one (collocation module docstring).
        options.SetOption(sid, "spral_scaling", "none")
        # Smaller supernodes and blocks: the KKT factorization (~90 MFLOP, 6e5 entries on 4
        # intervals) took 290 ms with SPRAL's defaults (nemin 32, block 256), 150 ms with these.
        options.SetOption(sid, "spral_nemin", 8)
        options.SetOption(sid, "spral_cpu_block_size", 64)
    else:
        options.SetOption(sid, "Major iterations limit", max_iterations)
        options.SetOption(sid, "Major optimality tolerance", optimality_tolerance)
        options.SetOption(sid, "Major feasibility tolerance", 0.1 * tolerance)
        options.SetOption(sid, "Iterations limit", 10**7)
        # SNOPT's own workspace estimate fell short on the 8-interval mesh (exit 83, "not enough
        # integer storage", drake#23032); Drake ≥ 1.42 honours these.
        options.SetOption(sid, "Total integer workspace", 10**7)
        options.SetOption(sid, "Total real workspace", 10**7)
        # No "Print file" for ``verbose``: Drake 1.51's SNOPT writes only its banner there, and on
        # /dev/stdout, a terminal or a pipe, its Fortran open seeks and the process died
        # ("Fortran runtime error: Illegal seek"). The stages' own lines are the progress.
    for name, value in (solver_options or {}).items():
        options.SetOption(sid, name, value)
    start = time.perf_counter()
    try:
        x0 = program.prog.GetInitialGuess(program.prog.decision_variables())
        if scales is None:
            result = engine.Solve(program.prog, x0, options)
        else:
            result = engine.Solve(scaled_program(program.prog, scales, program.differentiable), x0 / scales, options)
    except RuntimeError as error:  # Drake reports a refused option name or value only here
        if "option" not in str(error):
            raise
        raise ValueError(f"{solver} refused a solver option: {error}") from None
    elapsed = time.perf_counter() - start
    details = result.get_solver_details()
    status = str(details.ConvertStatusToString()) if solver == "ipopt" else _snopt_status(details.info)
    iterations = _ipopt_iterations(log.read()) if solver == "ipopt" else None  # SNOPT flushes its file late
    log.close()
    x = result.GetSolution() if scales is None else scales * result.GetSolution()
    return SolveReport(solver, result.is_success(), status, iterations, elapsed, result.get_optimal_cost(),
                       max_violation(program, x), x)


SNOPT_INFO = {1: "optimality conditions satisfied", 3: "requested accuracy could not be achieved",
              13: "nonlinear infeasibilities minimized", 31: "iteration limit reached",
              32: "major iteration limit reached", 41: "current point cannot be improved",
              44: "ill-conditioned null-space basis",
              83: "not enough integer storage", 84: "not enough real storage"}
"""The SNOPT 7 exit codes seen on this problem (SNOPT user's guide, §8.6)."""


def _snopt_status(info: int) -> str:
    return f"{SNOPT_INFO.get(info, 'exit')} (info {info})"


def _ipopt_iterations(text: str) -> int | None:
    """IPOPT's iteration count from the summary line of its output file."""
    found = re.findall(r"Number of Iterations\.*:\s*(\d+)", text)
    return int(found[-1]) if found else None


def guess_from_gait(program: GaitProgram, gait) -> np.ndarray:
    """A decision vector for ``program`` from an optimized ``gait`` on any mesh: nodes resampled
    within each domain (Hermite on (q, q̇) and (q̇, q̈); q̈, u and the forces quadratic through each
    Hermite–Simpson interval's node, midpoint and node, the profile the scheme itself assumes),
    the §III parameters and impulses copied. Mesh refinement: solve coarse, then warm-start
    fine. (Linear interpolation of q̈ and the forces left dynamics and output residuals of up to
    27 on a 16-interval mesh from the 8-interval gait; quadratic: see the test.)"""
    prog = program.prog
    x = prog.GetInitialGuess(prog.decision_variables())

    def put(variables, values):
        x[prog.FindDecisionVariableIndices(list(np.ravel(variables)))] = np.ravel(values)

    for dv in program.domains:
        d = gait.domains[dv.name]
        t = dv.node_fraction * d.duration
        linear = lambda nodes: np.array([np.interp(t, d.t, column) for column in np.asarray(nodes).T]).T
        quadratic = lambda nodes: _simpson_quadratic(d.t, np.asarray(nodes), t)
        q = np.array([gait.sample(d.start + min(ti, d.duration * (1 - 1e-12)))[0] for ti in t])
        q[:, gait.coordinates.index("q_x")] = linear(d.q)[:, gait.coordinates.index("q_x")]
        put(dv.q, q)
        put(dv.v, np.array([_hermite_rate(d, ti) for ti in t]))
        put(dv.a, quadratic(d.a))
        put(dv.u, quadratic(d.u) / U_SCALE)
        if d.lam.size:
            put(dv.lam, quadratic(d.lam) / F_SCALE)
    gait.put_parameters(program, put)
    if gait.subject != program.subject:
        _scale_to_subject(program, x, gait.subject)
    return x


def _scale_to_subject(program: GaitProgram, x: np.ndarray, source) -> None:
    """Carry a decision vector resampled from ``source``'s gait over to ``program``'s subject by
    dynamic similarity (in place): lengths scale with the stature ratio r, times with √r (equal
    Froude number), forces with the ratio m of the models' total masses (the prosthesis is the
    same device for everyone), so the base's position by r, its rates by √r, the joint rates by
    1/√r and accelerations by 1/r, torques by m r, contact forces by m, impulses by m √r; the
    ground springs are the same 60 kN/m for everyone, so their deflections scale by m. Joint
    angles, α and δ are kept.

    Why: issue 4's 1.65 m, 60 kg subject from subject 1's 8-interval gait starts at a largest
    dynamics residual of 124 copied as it is, 13 scaled; IPOPT then needs 217 iterations (82 s)
    instead of 254 (97 s), and 353 s from the seed (docs/findings.md §3)."""
    prog, model = program.prog, program.model
    r, m = program.subject.height_m / source.height_m, model.total_mass() / Model(source).total_mass()
    root = np.sqrt(r)

    def scale(variables, factor):
        x[prog.FindDecisionVariableIndices(list(np.ravel(variables)))] *= factor

    base = [model.index("q_x"), model.index("q_z")]
    springs = [model.index("q_rs"), model.index("q_ls")]
    angles = np.setdiff1d(np.arange(model.num_positions), base + springs)
    for dv in program.domains:
        for columns, length in ((base, r), (springs, m), (angles, 1.0)):
            scale(dv.q[:, columns], length)
            scale(dv.v[:, columns], length / root)
            scale(dv.a[:, columns], length / r)
        scale(dv.u, m * r)
        scale(dv.lam, m)
        scale([dv.T], root)
        scale(dv.v_hip, root)
    for impulse in program.impulses.values():
        scale(impulse, m * root)


def guess_from_orbit(program: GaitProgram, gait, *, max_step: float = 1e-3) -> np.ndarray:
    """A decision vector for ``program`` from the exact closed loop's own cycle of ``gait``: the
    exact hybrid model with its free swing-sole springs under the output-zeroing controller, run
    one domain at a time from the gait's rhs state with steps of at most ``max_step``. Per domain,
    the duration the loop took; q at the nodes by cubic Hermite (with q̇) through the steps, q̇ by
    a cubic spline; u the controller's at the node; q̈ and λ from eq. (1) with the NLP's rows (its
    locked swing springs); the impulses of the loop's impacts onto those rows; α, δ and v^d_hip the
    gait's (``Gait.put_parameters``).

    Why, measured from subject 1's 8-interval gait onto 16 intervals (docs/findings.md §3): from
    this start IPOPT (``optimize.ORBIT_IPOPT_OPTIONS``) converged in 406 iterations to the shipped
    gait; from the resample (``guess_from_gait``) it wandered, with IPOPT's defaults (cost 35 → 80)
    and with those options (primal infeasibility 10⁻³–10⁻¹ past 1200 iterations). The resample
    carries the coarse mesh's error into every node's dynamics (up to 5.4 N·m); here eq. (1)
    holds exactly, and what is left are the output rows after the impacts, where the free spring
    has sagged (up to 7.3). The same cycle on the locked model (every row within 0.08) wandered
    too (10⁻³ past 1100 iterations): nearer feasibility did not make the better start, and we do
    not know why."""
    from scipy.interpolate import CubicHermiteSpline, CubicSpline

    from hzd_drake import domain_dynamics as dd
    from hzd_drake.closed_loop import gait_state
    from hzd_drake.controllers.output_zeroing import OutputZeroingControl, OutputZeroingGains
    from hzd_drake.hybrid import six_domain_walk
    from hzd_drake.stability import ClosedLoop, CycleError

    model, system, walk = program.model, six_domain_walk(lock_swing_springs=True), six_domain_walk()
    gains = OutputZeroingGains(gait.options.output_epsilon)
    loop = ClosedLoop(model, gait, system=walk, gains=gains, max_step=max_step)
    law = OutputZeroingControl(model, gait, gains, walk)
    prog, n = program.prog, model.num_positions
    x = prog.GetInitialGuess(prog.decision_variables())

    def put(variables, values):
        x[prog.FindDecisionVariableIndices(list(np.ravel(variables)))] = np.ravel(values)

    gait.put_parameters(program, put)  # the durations and impulses are the loop's, below
    q, v = dd.consistent_state(model, system.domain("rhs"), *gait_state(model, gait))
    for dv in program.domains:
        domain, edge = system.domain(dv.name), system.outgoing(dv.name)
        passage = loop.run(q, v, dv.name, edge.target, max_time=2.0 * gait.period)
        if passage.failure or passage.domains != [dv.name, edge.target]:
            raise CycleError(f"the closed loop of the gait did not pass {dv.name} → {edge.target}: "
                             f"{passage.failure or ' → '.join(passage.domains)}")
        times, first = np.unique(passage.times, return_index=True)  # the pre-reset state at a guard
        states = passage.states[:, first]
        t = dv.node_fraction * passage.time
        qs = CubicHermiteSpline(times, states[:n].T, states[n:].T)(t)
        vs = CubicSpline(times, states[n:].T)(t)
        u = np.array([law.command(dv.name, qk, vk, tk).u for qk, vk, tk in zip(qs, vs, t)])
        dynamics = [dd.solve_dynamics(model, domain, qk, vk, uk) for qk, vk, uk in zip(qs, vs, u)]
        put(dv.q, qs)
        put(dv.v, vs)
        put(dv.a, np.array([d.vdot for d in dynamics]))
        put(dv.u, u / U_SCALE)
        if dv.lam.size:
            put(dv.lam, np.array([d.lam for d in dynamics]) / F_SCALE)
        put([dv.T], [passage.time])
        if dv.name in program.impulses:
            target = system.domain(edge.target)
            impact = dd.impact(model, target.contacts, qs[-1], vs[-1], dd.locked_indices(model, target))
            put(program.impulses[dv.name], impact.impulses / IMPULSE_SCALE)
        q, v = passage.q, passage.v
    return x


SCALE_FLOOR = 1e-3
"""The smallest factor :func:`variable_scales` gives, in each variable's own unit: a coordinate at
rest in a start, such as a locked sole's spring, keeps a scale the solver can still move it on."""


def variable_scales(program: GaitProgram, x: np.ndarray, floor: float = SCALE_FLOOR) -> np.ndarray:
    """Scale factors for ``solve(scales=...)``: per domain and coordinate, the RMS over the nodes
    of q, q̇ and q̈ in ``x`` (at least ``floor``); 1 for every other variable (û, λ̂ and Λ̂ are
    already scaled by constants, ``collocation``; scaling them by their RMS too changed nothing,
    150 iterations against 149, docs/findings.md §3). ``x`` must be a solved gait's resample
    (``guess_from_gait``): from the human-data seed, whose springs and accelerations are not the
    solution's, the scaled first stage wandered on both subjects (primal infeasibility still 3–31
    over iterations 400–430)."""
    prog, scales = program.prog, np.ones(program.prog.num_vars())
    for dv in program.domains:
        for block in (dv.q, dv.v, dv.a):
            for column in block.T:
                index = prog.FindDecisionVariableIndices(list(column))
                scales[index] = max(float(np.sqrt(np.mean(np.square(x[index])))), floor)
    return scales


def _simpson_quadratic(t_nodes: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Rows of ``values`` (one per node; 2K+1 nodes, the odd ones midpoints) at times ``t``: the
    quadratic through each interval's node, midpoint and node (Lagrange)."""
    intervals = (len(t_nodes) - 1) // 2
    k = np.clip(np.searchsorted(t_nodes[::2], t, side="right") - 1, 0, intervals - 1)
    t0, t1, t2 = (t_nodes[2 * k + i] for i in range(3))
    y0, y1, y2 = (values[2 * k + i] for i in range(3))
    l0 = (t - t1) * (t - t2) / ((t0 - t1) * (t0 - t2))
    l1 = (t - t0) * (t - t2) / ((t1 - t0) * (t1 - t2))
    l2 = (t - t0) * (t - t1) / ((t2 - t0) * (t2 - t1))
    return l0[:, None] * y0 + l1[:, None] * y1 + l2[:, None] * y2


def _hermite_rate(d, t: float) -> np.ndarray:
    """q̇ at time t within domain trajectory d: the cubic Hermite on (q̇, q̈)."""
    k = min(max(int(np.searchsorted(d.t, t, side="right")) - 1, 0), len(d.t) - 2)
    h = d.t[k + 1] - d.t[k]
    s = (t - d.t[k]) / h
    s2, s3 = s * s, s**3
    return ((2 * s3 - 3 * s2 + 1) * d.v[k] + (s3 - 2 * s2 + s) * h * d.a[k]
            + (-2 * s3 + 3 * s2) * d.v[k + 1] + (s3 - s2) * h * d.a[k + 1])
