"""One command from the human-data seed to a fine-mesh gait (paper §III; DESIGN §6 ``optimize``):
mesh continuation. The seed is solved on the coarsest mesh, each solution is resampled onto the
next finer mesh (``gait_optimization.guess_from_gait``) and solved again.

Why: from the seed, IPOPT converges on 2 intervals per domain (both reference subjects) but can
wander off on finer meshes (subject 2 on 4 intervals: the restoration phase diverged); from a
coarse solution the finer problem starts feasible to ~1e-1 and converges. The finer mesh is what
makes the gait reproducible: on the exact hybrid model, 8 intervals reproduce the single-support
domains of subject 1's gait to |Δq̇| < 0.1 at the next guard, 4 intervals to ~1.

The stages after the first solve in variables scaled to the previous gait's sizes
(``gait_optimization.variable_scales``): on the last stage that cut IPOPT's iterations 2–3 × (subject
2: 410 → 149 from the same start; docs/findings.md §3). The seed's stage is not scaled: its sizes are
not the solution's, and scaled by them it wandered.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

from hzd_drake.collocation import GaitOptions, GaitProgram
from hzd_drake.gait import Gait
from hzd_drake.gait_optimization import SolveReport, guess_from_gait, guess_from_orbit, solve, variable_scales

COARSEST_INTERVALS = 2
DEFAULT_INTERVALS = 8
"""The command line's mesh and the benchmark's cold solve: 8 intervals are what a cold solve reaches
in minutes, and their gaits are stable (fixed-point error ~5·10⁻⁴). The shipped gaits are refined
to 16 (``orbit_start``), where the certificate's fixed-point error falls below 10⁻⁴ (docs/findings.md §3)."""
COARSE_IPOPT_OPTIONS = {"limited_memory_max_history": 100}
"""IPOPT on the stages before the last: a longer L-BFGS memory. Measured from the seed
(docs/findings.md §3): subject 1, 2 intervals 496 → 120 iterations, 4 intervals 479 → 107. On
the 8-interval stage it slows IPOPT instead (each iteration's low-rank solves grow with the
mesh), so that stage keeps IPOPT's default of 6."""
COARSE_MAX_ITERATIONS = 400
"""How long a coarse IPOPT stage runs on the long memory before it is solved again from the same
start with IPOPT's default memory. The reference subjects' first stage needs 120–132 iterations on
100 pairs; issue 4's 1.65 m, 60 kg subject cycled there past 1840 and converges on the default 6
in 691 (docs/findings.md §3)."""
SNOPT_SEED_OPTIONS = {"Major step limit": 0.2}
"""SNOPT on the seed's stage: steps of at most 0.2 (SNOPT's default is 2). From the seed its first
steps were too long: with the default, subject 1's 2 intervals were declared infeasible after 10 s
(15f919c) or had not ended after 5 min (session 15); with 0.2 both subjects' 2 intervals solve in
24–40 s. Later stages keep the default: on subject 1's 4 intervals 0.2 took 397 s where the
default stopped infeasible in 12 s, and neither got the 8 intervals through (docs/findings.md §3)."""
LAST_IPOPT_OPTIONS = {"mu_strategy": "monotone"}
"""IPOPT on the last stage (and a warm-started solve): Fiacco–McCormick μ. Drake's adaptive μ
rose and fell again for hundreds of iterations there: subject 1's 8 intervals took 1416
iterations (930 s) adaptive, 552 (351 s) monotone, from the same 4-interval gait, to a gait as
close to the human data (findings §3)."""
ORBIT_IPOPT_OPTIONS = LAST_IPOPT_OPTIONS | {"mu_init": 1e-5, "warm_start_init_point": "yes",
                                            "warm_start_bound_push": 1e-9, "warm_start_mult_bound_push": 1e-9}
"""IPOPT from the closed loop's cycle (``orbit_start``): a small barrier, and the start kept as it is
instead of pushed into the bounds' interior. From that start IPOPT's defaults (μ from 0.1) wandered
(cost 35 → 81 in 110 iterations, subject 1 on 16 intervals); these reached the shipped gaits in 406
and 568 iterations (docs/findings.md §3)."""


def _start_name(gait, orbit_start: bool, subject) -> str:
    if gait is None:
        return "the human-data seed"
    if gait.subject != subject:
        return f"{gait.subject.name}'s gait scaled to {subject.name}"
    return "the closed loop's cycle of the previous gait" if orbit_start else "the previous gait"


def mesh_sequence(intervals: int) -> list[int]:
    """2, 4, 8, … up to ``intervals`` (which ends the sequence even if not a power of two)."""
    meshes = [min(COARSEST_INTERVALS, intervals)]
    while meshes[-1] < intervals:
        meshes.append(min(2 * meshes[-1], intervals))
    return meshes


@dataclass
class Stage:
    intervals: int
    report: SolveReport


def optimize(subject, data, options: GaitOptions, solver: str = "ipopt", *, warm_start: Gait | None = None,
             human_data_path=None, progress=print, solver_options: dict | None = None,
             scale_variables: bool = True, orbit_start: bool = False, **solve_options) -> tuple[Gait, list[Stage]]:
    """The gait on ``options.intervals`` intervals from the seed through ``mesh_sequence``, or,
    with ``warm_start``, in one solve from that gait. The returned gait records the final solve,
    with the solve time of all stages. ``solver_options`` go to every stage, over
    ``COARSE_IPOPT_OPTIONS``, ``LAST_IPOPT_OPTIONS`` and ``SNOPT_SEED_OPTIONS``. Every stage that
    starts from a gait solves in variables scaled to that gait's sizes (``scale_variables``;
    ``gait_optimization.variable_scales``); the seed's stage does not. A coarse IPOPT stage that
    has not converged on the long memory within ``COARSE_MAX_ITERATIONS`` is solved again on IPOPT's
    default memory.

    A ``warm_start`` of another subject is scaled to ``subject`` by dynamic similarity
    (``gait_optimization.guess_from_gait``): the library start of a new subject.

    ``orbit_start`` (with ``warm_start``) starts the solve from the exact closed loop's cycle of
    the warm start (``gait_optimization.guess_from_orbit``) on ``ORBIT_IPOPT_OPTIONS``, not from
    its resample: the mesh refinement of the shipped 16-interval gaits."""
    if orbit_start and warm_start is None:
        raise ValueError("orbit_start needs a warm_start gait: its closed loop is the start")
    if orbit_start and warm_start.subject != subject:
        raise ValueError("orbit_start needs a warm_start gait of the same subject: its closed loop is the start")
    meshes = [options.intervals] if warm_start is not None else mesh_sequence(options.intervals)
    gait, stages, start = warm_start, [], time.perf_counter()
    for intervals in meshes:
        if solver == "snopt":
            defaults = SNOPT_SEED_OPTIONS if gait is None else {}
        elif orbit_start:
            defaults = ORBIT_IPOPT_OPTIONS
        else:
            defaults = COARSE_IPOPT_OPTIONS if intervals < meshes[-1] else LAST_IPOPT_OPTIONS
        stage_options = defaults | (solver_options or {})
        program = GaitProgram(subject, data, dataclasses.replace(options, intervals=intervals))
        if gait is None:
            guess = None
        else:
            guess = guess_from_orbit(program, gait) if orbit_start else guess_from_gait(program, gait)
        scales = None if guess is None or not scale_variables else variable_scales(program, guess)
        progress(f"{subject.name}: {intervals} intervals per domain, {program.prog.num_vars()} variables; "
                 f"solving with {solver} from {_start_name(gait, orbit_start, subject)} ...")
        # The long memory under a cap, then the default memory: unless the user chose either.
        retry = (defaults is COARSE_IPOPT_OPTIONS and "max_iterations" not in solve_options
                 and not set(COARSE_IPOPT_OPTIONS) & set(solver_options or {}))
        capped = {"max_iterations": COARSE_MAX_ITERATIONS} if retry else {}
        report = solve(program, solver, initial_guess=guess, solver_options=stage_options, scales=scales,
                       **capped, **solve_options)
        if retry and not report.success:
            progress(f"  {report.status} after {report.iterations} iterations on the long L-BFGS memory; "
                     f"again with IPOPT's default memory ...")
            report = solve(program, solver, initial_guess=guess, solver_options=solver_options or {}, scales=scales,
                           **solve_options)
        stages.append(Stage(intervals, report))
        count = "" if report.iterations is None else f"{report.iterations} iterations, "  # SNOPT's is unknown
        progress(f"  {report.status} in {report.solve_time_s:.1f} s, {count}"
                 f"violation {report.max_constraint_violation:.1e}")
        gait = Gait.from_solution(program, report, human_data_path=human_data_path)
        if not report.success:
            break
    gait.solve_time_s = time.perf_counter() - start
    return gait, stages
