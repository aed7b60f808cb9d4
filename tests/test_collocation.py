"""The gait optimization's constraints and costs, checked against finite differences, and a
coarse-mesh solve."""

import unittest
from pathlib import Path

import numpy as np
from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

from hzd_drake.bezier import bernstein_basis
from hzd_drake.collocation import GaitOptions, GaitProgram, bernstein
from hzd_drake.gait_optimization import seed, set_initial_guess
from hzd_drake.human_data import subject_data
from hzd_drake.subject import REFERENCE_SUBJECTS

EXAMPLE_GAITS = Path(__file__).parents[1] / "examples" / "gaits"


class BernsteinTest(unittest.TestCase):
    def test_derivatives_agree_with_finite_differences_and_batching(self):
        alpha = np.random.default_rng(1).normal(size=(3, 6))
        s, h = 0.37, 1e-6
        for order in (1, 2):
            fd = (bernstein(alpha, s + h, order - 1) - bernstein(alpha, s - h, order - 1)) / (2 * h)
            np.testing.assert_allclose(bernstein(alpha, s, order), fd, atol=1e-6)
        batch = np.array([0.1, 0.5, 0.9])
        stacked = np.repeat(alpha[:, :, None], 3, axis=2)
        np.testing.assert_allclose(bernstein(stacked, batch), bernstein(alpha, batch), atol=1e-14)

    def test_it_is_the_bezier_modules_polynomial(self):
        """The NLP's own batched evaluation and ``bezier.bernstein_basis`` (the controller's and
        the fits') are the same polynomial and derivatives, extrapolation included."""
        alpha = np.random.default_rng(2).normal(size=(2, 6))
        for s in (-0.1, 0.0, 0.37, 1.0, 1.2):
            for order in (0, 1, 2):
                np.testing.assert_allclose(bernstein(alpha, s, order), alpha @ bernstein_basis(5, s, order),
                                           rtol=1e-12, atol=1e-12)


class GradientTest(unittest.TestCase):
    """Every binding's derivative (as the solver gets it) against central differences, at a
    perturbed seed (so that no constraint sits at a special point)."""

    @classmethod
    def setUpClass(cls):
        cls.program = GaitProgram(REFERENCE_SUBJECTS[1], subject_data(1), GaitOptions(intervals=1))
        set_initial_guess(cls.program, seed(cls.program))
        prog = cls.program.prog
        x = prog.GetInitialGuess(prog.decision_variables())
        cls.x = x + np.random.default_rng(0).normal(scale=1e-3, size=x.size)

    def check(self, bindings):
        prog, checked = self.program.prog, 0
        for binding in bindings:
            e = binding.evaluator()
            z = prog.GetBindingVariableValues(binding, self.x)
            gradient = ExtractGradient(np.atleast_1d(e.Eval(InitializeAutoDiff(z))))
            h = 1e-6 * np.maximum(1.0, np.abs(z))
            fd = np.column_stack([(np.atleast_1d(e.Eval(z + h[j] * np.eye(len(z))[j]))
                                   - np.atleast_1d(e.Eval(z - h[j] * np.eye(len(z))[j]))) / (2 * h[j])
                                  for j in range(len(z))])
            scale = max(1.0, np.abs(fd).max())
            with self.subTest(binding=e.get_description() or type(e).__name__):
                np.testing.assert_allclose(gradient, fd, atol=1e-5 * scale)
            checked += 1
        return checked

    def test_constraint_gradients(self):
        self.assertGreater(self.check(self.program.prog.GetAllConstraints()), 200)

    def test_cost_gradients(self):
        # one per node (6 domains × 3 nodes) and one Bézier regularization per segment
        self.assertEqual(self.check(self.program.prog.GetAllCosts()), 6 * 3 + 4)

    def test_a_non_finite_point_evaluates_to_nan_without_raising(self):
        """IPOPT may try a trial point with NaN; the plant would refuse it with an exception
        that ends the solve, a NaN lets IPOPT shorten the step instead. (The Python bindings:
        Drake's linear ones take any number.)"""
        prog, bad = self.program.prog, self.x.copy()
        bad[::7] = np.nan
        for binding in prog.generic_constraints() + prog.generic_costs():
            z = prog.GetBindingVariableValues(binding, bad)
            if np.all(np.isfinite(z)):
                continue
            e = binding.evaluator()
            with self.subTest(binding=e.get_description() or type(e).__name__):
                self.assertFalse(np.all(np.isfinite(np.atleast_1d(e.Eval(z)))))
                derivative = ExtractGradient(np.atleast_1d(e.Eval(InitializeAutoDiff(z))))
                self.assertFalse(np.all(np.isfinite(derivative)))


class GuardMarginTest(unittest.TestCase):
    """The guard margins (``GaitOptions.strike_speed_mps``, ``lift_force_fraction``,
    ``min_normal_force_fraction``) land on the variables they name, with the bounds they say."""

    def test_margins(self):
        options = GaitOptions(intervals=1, strike_speed_mps=0.05, lift_force_fraction=0.1,
                              min_normal_force_fraction=0.05)
        program = GaitProgram(REFERENCE_SUBJECTS[1], subject_data(1), options)
        prog = program.prog
        strikes = [b for b in prog.GetAllConstraints() if b.evaluator().get_description().startswith("strike_speed_")]
        self.assertEqual(sorted(b.evaluator().get_description()[13:] for b in strikes), ["lhl", "rhl"])  # heel strikes only
        for b in strikes:
            np.testing.assert_array_equal(b.evaluator().upper_bound(), [-0.05])
        weight = program.model.total_mass() * 9.81 / 1000.0  # F_SCALE
        domains = {dv.name: dv for dv in program.domains}

        boxes = [(b.evaluator().lower_bound(), [x.get_id() for x in b.variables()])
                 for b in prog.bounding_box_constraints()]

        def lower(variable):  # the tightest lower bound on ``variable``
            return max(low[ids.index(variable.get_id())] for low, ids in boxes if variable.get_id() in ids)

        rts = domains["rts"]
        heel, toe = (rts.lam[:, rts.rows.index((p, "z"))] for p in ("rh", "rt"))
        np.testing.assert_allclose([lower(v) for v in heel[:-1]], 0.1 * weight * (1 - rts.node_fraction[:-1]))
        np.testing.assert_allclose([lower(v) for v in toe], 0.05 * weight)
        rhs = domains["rhs"]  # the trailing toe, released by the toe strike, unloads like a lift …
        released = rhs.lam[:-1, rhs.rows.index(("lt", "z"))]
        np.testing.assert_allclose([lower(v) for v in released], 0.1 * weight * (1 - rhs.node_fraction[:-1]))
        uppers = [(b.evaluator().upper_bound(), [x.get_id() for x in b.variables()]) for b in prog.bounding_box_constraints()]
        lifted = rts.lam[-1, rts.rows.index(("rh", "z"))].get_id()
        self.assertEqual(min(up[ids.index(lifted)] for up, ids in uppers if lifted in ids), 0.0)  # the guard
        # … and the struck heel carries the floor
        np.testing.assert_allclose([lower(v) for v in rhs.lam[:, rhs.rows.index(("rh", "z"))]], 0.05 * weight)


class PeriodTest(unittest.TestCase):
    def test_the_stride_lasts_period_bounds_times_the_stride_time(self):
        program = GaitProgram(REFERENCE_SUBJECTS[1], subject_data(1), GaitOptions(intervals=1, period_bounds=(0.8, 1.2)))
        durations = {dv.T.get_id() for dv in program.domains}
        (period,) = [b for b in program.prog.linear_constraints() if {v.get_id() for v in b.variables()} == durations]
        np.testing.assert_array_equal(period.evaluator().GetDenseA(), np.ones((1, 6)))
        np.testing.assert_allclose([period.evaluator().lower_bound()[0], period.evaluator().upper_bound()[0]],
                                   [0.8 * program.stride_time(), 1.2 * program.stride_time()])


class TorqueJumpTest(unittest.TestCase):
    """``max_torque_jump_nm`` bounds every actuator's torque jump at each of the six domain
    switches, in the NLP's scaled torques; None adds nothing."""

    def test_each_switch_bounds_each_torque_jump(self):
        from hzd_drake.collocation import U_SCALE

        options = GaitOptions(intervals=1, max_torque_jump_nm=20.0)
        program, free = (GaitProgram(REFERENCE_SUBJECTS[1], subject_data(1), o)
                         for o in (options, GaitOptions(intervals=1)))
        self.assertEqual(len(program.prog.linear_constraints()), len(free.prog.linear_constraints()) + 6)
        last = options.nodes - 1
        for i, dv in enumerate(program.domains):
            nxt = program.domains[(i + 1) % 6]
            ids = {v.get_id() for v in np.concatenate([nxt.u[0], dv.u[last]])}
            (binding,) = [b for b in program.prog.linear_constraints() if {v.get_id() for v in b.variables()} == ids]
            position = {v.get_id(): k for k, v in enumerate(binding.variables())}
            order = [position[v.get_id()] for v in np.concatenate([nxt.u[0], dv.u[last]])]
            for jump, allowed in ((19.0, True), (21.0, False)):
                before = np.linspace(-1.0, 1.0, 6)  # scaled torques
                after = before.copy()
                after[i] += jump / U_SCALE
                values = np.empty(12)
                values[order] = np.concatenate([after, before])
                e = binding.evaluator()
                with self.subTest(switch=f"{dv.name}->{nxt.name}", jump=jump):
                    inside = np.all(e.lower_bound() - 1e-12 <= e.Eval(values)) and np.all(e.Eval(values) <= e.upper_bound() + 1e-12)
                    self.assertEqual(bool(inside), allowed)

    def test_the_shipped_gaits_jump_by_more(self):
        """Why the option exists: the shipped gaits (solved without it) jump by up to 158 N·m."""
        from hzd_drake.gait import load_shipped_gait

        for number in (1, 2):
            gait = load_shipped_gait(number)
            self.assertIsNone(gait.options.max_torque_jump_nm)
            names = list(gait.domains)
            jumps = [np.abs(gait.domains[names[(i + 1) % 6]].u[0] - gait.domains[d].u[-1]).max()
                     for i, d in enumerate(names)]
            self.assertGreater(max(jumps), 100.0)


class CostTest(unittest.TestCase):
    """The §III cost is a quadrature over each domain's normalized time, weighted by the human
    data's durations: stretching every domain's duration leaves it unchanged (a ∫ dt would grow
    by the stretch — and did reward short domains, ``GaitProgram._add_cost``)."""

    def test_cost_does_not_reward_short_domains(self):
        from hzd_drake.gait_optimization import seed, set_initial_guess

        program = GaitProgram(REFERENCE_SUBJECTS[1], subject_data(1), GaitOptions(intervals=1))
        prog = program.prog
        set_initial_guess(program, seed(program))
        x = prog.GetInitialGuess(prog.decision_variables())
        stretched = x.copy()
        durations = prog.FindDecisionVariableIndices([dv.T for dv in program.domains])
        stretched[durations] *= 1.3

        def cost(z):
            return sum(float(b.evaluator().Eval(prog.GetBindingVariableValues(b, z))[0]) for b in prog.GetAllCosts()
                       if b.evaluator().get_description().startswith("cost_"))

        self.assertGreater(cost(x), 1.0)
        self.assertAlmostEqual(cost(stretched), cost(x), delta=1e-9 * cost(x))


class CoarseSolveTest(unittest.TestCase):
    """The whole pipeline on a coarse mesh, from the human-data seed, as CI can afford it:
    IPOPT converges, the re-evaluated constraint violation is ≤ 1e-6, and the gait file
    written from it reproduces its own decision vector."""

    def test_subject_1_two_intervals(self):
        import tempfile

        from hzd_drake.gait import Gait
        from hzd_drake.gait_optimization import guess_from_gait, max_violation, solve, variable_scales
        from hzd_drake.optimize import COARSE_IPOPT_OPTIONS

        program = GaitProgram(REFERENCE_SUBJECTS[1], subject_data(1), GaitOptions(intervals=2))
        report = solve(program, "ipopt", solver_options=COARSE_IPOPT_OPTIONS)  # optimize's first stage
        self.assertTrue(report.success, report.status)
        gait = Gait.from_solution(program, report)
        self.assertLessEqual(gait.max_constraint_violation, 1e-6)
        with tempfile.TemporaryDirectory() as tmp:
            loaded = Gait.load(gait.save(Path(tmp) / "g.json"), REFERENCE_SUBJECTS[1])
        x = guess_from_gait(program, loaded)  # same mesh: the nodes come back exactly
        np.testing.assert_allclose(x, report.x, atol=1e-9)
        self.assertLessEqual(max_violation(program, x), 1e-6)
        self.assertGreater(gait.stride_length, 0.3)  # it walks forward
        self.assertTrue(0.5 < gait.period < 2.0)
        # Re-solved from its own file in variables scaled to it (as optimize's later stages are):
        # the same optimum, the report back in the program's own variables.
        again = solve(program, "ipopt", initial_guess=x, scales=variable_scales(program, x))
        self.assertTrue(again.success, again.status)
        self.assertLessEqual(max_violation(program, again.x), 1e-6)
        self.assertAlmostEqual(again.cost, report.cost, delta=1e-3 * report.cost)


class MeshRefinementGuessTest(unittest.TestCase):
    def test_simpson_quadratic_is_exact_on_piecewise_quadratics(self):
        from hzd_drake.gait_optimization import _simpson_quadratic

        t_nodes = np.array([0.0, 0.1, 0.2, 0.35, 0.5])  # two intervals, midpoints at 0.1 and 0.35
        # continuous at the shared node 0.2, as an interpolated trajectory is
        f = lambda t: np.column_stack([np.where(t < 0.2, 3 * t**2 - t, -2 * t**2 + 5 * t - 1.0), np.ones_like(t)])
        t = np.linspace(0.0, 0.5, 23)
        np.testing.assert_allclose(_simpson_quadratic(t_nodes, f(t_nodes), t), f(t), atol=1e-12)

    @staticmethod
    def refinement(number: int):
        """The 8-interval example gait of subject ``number`` and its program on 16 intervals."""
        import dataclasses

        from hzd_drake.gait import Gait

        gait = Gait.load(EXAMPLE_GAITS / f"subject{number}_8_intervals.json", REFERENCE_SUBJECTS[number])
        return gait, GaitProgram(REFERENCE_SUBJECTS[number], subject_data(number),
                                 dataclasses.replace(gait.options, intervals=16))

    @staticmethod
    def worst_row(program, x, prefix: str) -> float:
        """The largest |row| of the equality constraints named ``prefix``…"""
        prog = program.prog
        return max(np.abs(b.evaluator().Eval(prog.GetBindingVariableValues(b, x))).max()
                   for b in prog.GetAllConstraints() if b.evaluator().get_description().startswith(prefix))

    def worst_dynamics_row(self, program, x) -> float:
        return self.worst_row(program, x, "dynamics_")

    def test_a_gait_on_a_twice_finer_mesh_starts_near_its_dynamics(self):
        """8 → 16 intervals: every node's dynamics residual (N·m or N) stays below 10; with linear
        accelerations and forces it reached 26."""
        from hzd_drake.gait_optimization import guess_from_gait

        gait, program = self.refinement(2)
        self.assertLess(self.worst_dynamics_row(program, guess_from_gait(program, gait)), 10.0)

    def test_the_closed_loop_s_cycle_starts_a_finer_mesh_on_its_dynamics(self):
        """``guess_from_orbit``, 8 → 16 intervals of subject 1: eq. (1) holds at every node (q̈ and
        λ solve it), where the resample leaves up to 5.4; the nodes follow one trajectory (every
        Hermite–Simpson defect within 0.1); and the domains last what the coarse gait's do to
        within a millisecond in all (their guards move with the mesh)."""
        from hzd_drake.gait_optimization import guess_from_gait, guess_from_orbit

        gait, program = self.refinement(1)
        x = guess_from_orbit(program, gait)
        self.assertLess(self.worst_dynamics_row(program, x), 1e-8)
        self.assertGreater(self.worst_dynamics_row(program, guess_from_gait(program, gait)), 1.0)
        self.assertLess(self.worst_row(program, x, "hermite_simpson_"), 0.1)
        durations = x[program.prog.FindDecisionVariableIndices([dv.T for dv in program.domains])]
        self.assertAlmostEqual(durations.sum(), gait.period, delta=1e-3)

    def test_another_subjects_gait_is_scaled_to_the_subject(self):
        """Issue 4's 1.65 m, 60 kg subject from subject 1's gait: scaled by dynamic similarity, the
        largest dynamics residual is 13 (N or N·m); copied as it is, 104. The stride lasts √r of
        subject 1's (r the stature ratio)."""
        import dataclasses

        from hzd_drake.gait import Gait
        from hzd_drake.gait_optimization import guess_from_gait
        from hzd_drake.subject import Subject

        new = Subject(1.65, 60.0, "female")
        gait = Gait.load(EXAMPLE_GAITS / "subject1_8_intervals.json", REFERENCE_SUBJECTS[1])
        program = GaitProgram(new, subject_data(1), dataclasses.replace(gait.options, intervals=2))
        scaled = guess_from_gait(program, gait)
        copied = guess_from_gait(program, dataclasses.replace(gait, subject=new))
        self.assertLess(self.worst_dynamics_row(program, scaled), 20.0)
        self.assertGreater(self.worst_dynamics_row(program, copied), 5 * self.worst_dynamics_row(program, scaled))
        durations = program.prog.FindDecisionVariableIndices([dv.T for dv in program.domains])
        self.assertAlmostEqual(scaled[durations].sum(), gait.period * np.sqrt(1.65 / 1.7), places=9)


class MeshContinuationOptionsTest(unittest.TestCase):
    """``optimize`` gives IPOPT's coarse stages the longer L-BFGS memory and the last one the
    monotone μ, SNOPT's seed stage a step limit, and the user's solver options override these on
    every stage."""

    def solve_calls(self, solver, **kwargs):
        from unittest import mock

        from hzd_drake import optimize as opt

        report = mock.Mock(success=True, status="ok", solve_time_s=0.0, iterations=1, max_constraint_violation=0.0)
        with mock.patch.object(opt, "solve", return_value=report) as solve, \
                mock.patch.object(opt, "GaitProgram"), mock.patch.object(opt, "guess_from_gait"), \
                mock.patch.object(opt, "variable_scales", return_value="scales"), \
                mock.patch.object(opt.Gait, "from_solution"):
            stages = opt.optimize(REFERENCE_SUBJECTS[1], None, GaitOptions(intervals=8), solver,
                                  progress=lambda line: None, **kwargs)[1]
        self.assertEqual([st.intervals for st in stages], [2, 4, 8])
        return solve.call_args_list

    def stage_options(self, solver, **kwargs):
        return [call.kwargs["solver_options"] for call in self.solve_calls(solver, **kwargs)]

    def test_stages_from_a_gait_solve_in_scaled_variables_the_seed_stage_does_not(self):
        self.assertEqual([call.kwargs["scales"] for call in self.solve_calls("ipopt")], [None, "scales", "scales"])
        unscaled = self.solve_calls("snopt", scale_variables=False)
        self.assertEqual([call.kwargs["scales"] for call in unscaled], [None, None, None])

    def test_a_coarse_stage_that_fails_on_the_long_memory_is_solved_again_on_the_default(self):
        from unittest import mock

        from hzd_drake import optimize as opt

        failed = mock.Mock(success=False, status="Maximum_Iterations_Exceeded", solve_time_s=0.0, iterations=400,
                           max_constraint_violation=1.0)
        solved = mock.Mock(success=True, status="ok", solve_time_s=0.0, iterations=1, max_constraint_violation=0.0)
        with mock.patch.object(opt, "solve", side_effect=[failed, solved, solved]) as solve, \
                mock.patch.object(opt, "GaitProgram"), mock.patch.object(opt, "guess_from_gait"), \
                mock.patch.object(opt, "variable_scales", return_value=None), \
                mock.patch.object(opt.Gait, "from_solution"):
            stages = opt.optimize(REFERENCE_SUBJECTS[1], None, GaitOptions(intervals=4), "ipopt",
                                  progress=lambda line: None)[1]
        calls = solve.call_args_list
        self.assertEqual([st.report for st in stages], [solved, solved])
        self.assertEqual((calls[0].kwargs["solver_options"], calls[0].kwargs["max_iterations"]),
                         (opt.COARSE_IPOPT_OPTIONS, opt.COARSE_MAX_ITERATIONS))
        self.assertEqual(calls[1].kwargs["solver_options"], {})  # IPOPT's defaults, no cap
        self.assertNotIn("max_iterations", calls[1].kwargs)
        self.assertEqual(calls[2].kwargs["solver_options"], opt.LAST_IPOPT_OPTIONS)

    def test_coarse_ipopt_stages_get_the_longer_memory_the_last_the_monotone_barrier(self):
        from hzd_drake.optimize import COARSE_IPOPT_OPTIONS, LAST_IPOPT_OPTIONS

        self.assertEqual(self.stage_options("ipopt"), [COARSE_IPOPT_OPTIONS, COARSE_IPOPT_OPTIONS, LAST_IPOPT_OPTIONS])

    def test_snopt_takes_short_steps_from_the_seed_only(self):
        from hzd_drake.optimize import SNOPT_SEED_OPTIONS

        self.assertEqual(self.stage_options("snopt"), [SNOPT_SEED_OPTIONS, {}, {}])

    def test_a_start_from_the_closed_loop_s_cycle_gets_its_own_ipopt_options(self):
        from unittest import mock

        from hzd_drake import optimize as opt

        report = mock.Mock(success=True, status="ok", solve_time_s=0.0, iterations=1, max_constraint_violation=0.0)
        with mock.patch.object(opt, "solve", return_value=report) as solve, \
                mock.patch.object(opt, "GaitProgram"), mock.patch.object(opt, "guess_from_orbit") as orbit, \
                mock.patch.object(opt, "variable_scales", return_value="scales"), \
                mock.patch.object(opt.Gait, "from_solution"):
            opt.optimize(REFERENCE_SUBJECTS[1], None, GaitOptions(intervals=16), "ipopt",
                         warm_start=mock.Mock(subject=REFERENCE_SUBJECTS[1]), orbit_start=True, progress=lambda line: None)
        orbit.assert_called_once()
        self.assertEqual(solve.call_args.kwargs["solver_options"], opt.ORBIT_IPOPT_OPTIONS)
        self.assertEqual(opt.ORBIT_IPOPT_OPTIONS["mu_init"], 1e-5)
        with self.assertRaisesRegex(ValueError, "orbit_start needs a warm_start"):
            opt.optimize(REFERENCE_SUBJECTS[1], None, GaitOptions(intervals=16), orbit_start=True)
        with self.assertRaisesRegex(ValueError, "orbit_start needs a warm_start gait of the same subject"):
            opt.optimize(REFERENCE_SUBJECTS[1], None, GaitOptions(intervals=16), orbit_start=True,
                         warm_start=mock.Mock(subject=REFERENCE_SUBJECTS[2]))
        override = self.stage_options("snopt", solver_options={"Major step limit": 1.0})
        self.assertEqual(override, [{"Major step limit": 1.0}] * 3)

    def test_user_options_override_on_every_stage(self):
        options = self.stage_options("ipopt", solver_options={"limited_memory_max_history": 12, "mu_strategy": "adaptive"})
        self.assertEqual(options[0], {"limited_memory_max_history": 12, "mu_strategy": "adaptive"})
        self.assertEqual(options, [options[0]] * 3)
