"""The scaled copy of a MathematicalProgram (``hzd_drake.scaled_program``): every binding of the
copy at x̂ = x / s is the original's at x, derivatives by the chain rule, both through the
wrapped evaluators and through the gait NLP's own ``Differentiable`` callables; a solve in x̂
finds the original's optimum; and the gait optimization's scale factors."""

import unittest

import numpy as np
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.solvers import IpoptSolver, MathematicalProgram

from hzd_drake.collocation import GaitOptions, GaitProgram
from hzd_drake.gait_optimization import SCALE_FLOOR, seed, set_initial_guess, variable_scales
from hzd_drake.human_data import subject_data
from hzd_drake.scaled_program import scaled_program
from hzd_drake.subject import REFERENCE_SUBJECTS

BOX = "BoundingBoxConstraint"


def evaluate(evaluator, x, autodiff: bool):
    """(value, Jacobian or None) of an evaluator at x."""
    if not autodiff:
        return np.atleast_1d(evaluator.Eval(x)), None
    out = np.atleast_1d(evaluator.Eval(InitializeAutoDiff(x).ravel()))
    return ExtractValue(out).ravel(), ExtractGradient(out)


class GaitProgramCopyTest(unittest.TestCase):
    """On the 1-interval gait NLP, at the seed perturbed, with random factors over four decades."""

    @classmethod
    def setUpClass(cls):
        program = GaitProgram(REFERENCE_SUBJECTS[1], subject_data(1), GaitOptions(intervals=1))
        set_initial_guess(program, seed(program))
        cls.prog = program.prog
        rng = np.random.default_rng(3)
        x = cls.prog.GetInitialGuess(cls.prog.decision_variables())
        cls.x = np.where(np.isfinite(x), x, 0.0) + 0.01 * rng.standard_normal(x.size)
        cls.s = 10.0 ** rng.uniform(-2, 2, x.size)
        cls.differentiable = program.differentiable
        cls.copies = {"wrapped evaluators": scaled_program(cls.prog, cls.s),
                      "Differentiable callables": scaled_program(cls.prog, cls.s, program.differentiable)}

    def pairs(self, constraints: bool):
        get = (lambda p: p.GetAllConstraints()) if constraints else (lambda p: p.GetAllCosts())
        for name, copy in self.copies.items():
            original, scaled = get(self.prog), get(copy)
            self.assertEqual(len(original), len(scaled))
            for a, b in zip(original, scaled):
                index = self.prog.FindDecisionVariableIndices(a.variables())
                self.assertEqual(list(copy.FindDecisionVariableIndices(b.variables())), list(index))
                with self.subTest(copy=name, binding=a.evaluator().get_description()):
                    yield a.evaluator(), b.evaluator(), index

    def test_every_python_binding_has_its_callable(self):
        """So the gait NLP's scaled copy evaluates none of them through a second evaluator."""
        bindings = [*self.prog.GetAllConstraints(), *self.prog.GetAllCosts()]
        python = [b.evaluator() for b in bindings if type(b.evaluator()).__name__.startswith("PyFunction")]
        self.assertGreater(len(python), 100)
        self.assertTrue(all(e in self.differentiable for e in python))

    def test_every_constraint_and_its_derivatives_agree(self):
        kinds = set()
        for a, b, i in self.pairs(constraints=True):
            kind = type(a).__name__
            kinds.add(kind)
            self.assertEqual(b.get_description(), a.get_description())
            s = self.s[i]
            value, jacobian = evaluate(a, self.x[i], autodiff=kind != BOX)
            value_hat, jacobian_hat = evaluate(b, self.x[i] / s, autodiff=kind != BOX)
            if kind == BOX:  # x̂ itself, bounded by the bounds over s
                np.testing.assert_allclose(value_hat * s, value, rtol=1e-12)
                np.testing.assert_allclose(b.lower_bound() * s, a.lower_bound(), rtol=1e-12)
                np.testing.assert_allclose(b.upper_bound() * s, a.upper_bound(), rtol=1e-12)
                continue
            np.testing.assert_allclose(value_hat, value, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(jacobian_hat, jacobian * s, rtol=1e-9, atol=1e-9)
            np.testing.assert_array_equal(b.lower_bound(), a.lower_bound())
            np.testing.assert_array_equal(b.upper_bound(), a.upper_bound())
        self.assertTrue({BOX, "LinearConstraint", "LinearEqualityConstraint", "PyFunctionConstraint"} <= kinds, kinds)

    def test_every_cost_and_its_gradient_agree(self):
        for a, b, i in self.pairs(constraints=False):
            value, gradient = evaluate(a, self.x[i], autodiff=True)
            value_hat, gradient_hat = evaluate(b, self.x[i] / self.s[i], autodiff=True)
            np.testing.assert_allclose(value_hat, value, rtol=1e-9)
            np.testing.assert_allclose(gradient_hat, gradient * self.s[i], rtol=1e-9, atol=1e-12)

    def test_bad_factors_are_refused(self):
        for bad in (np.ones(3), np.r_[0.0, np.ones(self.prog.num_vars() - 1)], np.full(self.prog.num_vars(), np.nan)):
            with self.assertRaises(ValueError):
                scaled_program(self.prog, bad)


class ScaledSolveTest(unittest.TestCase):
    def test_ipopt_finds_the_same_optimum_in_scaled_variables(self):
        """A badly scaled NLP (x₀ of order 10³, x₁ of order 10⁻³): box, linear and nonlinear
        constraints and a quadratic and a nonlinear cost, solved in x and in x̂."""
        prog = MathematicalProgram()
        x = prog.NewContinuousVariables(3)
        prog.AddBoundingBoxConstraint([0.0, -1.0, -5.0], [2000.0, 1.0, 5.0], x)
        prog.AddLinearConstraint(1e-3 * x[0] + 1e3 * x[1] <= 2.5)
        prog.AddLinearEqualityConstraint(x[2] - 1e-3 * x[0] == 0.2)
        prog.AddConstraint(lambda z: [(1e-3 * z[0]) ** 2 + (1e3 * z[1]) ** 2], [0.0], [4.0], x[:2])
        prog.AddQuadraticCost((1e-3 * x[0] - 3.0) ** 2 + (x[2] - 1.0) ** 2)
        prog.AddCost(lambda z: (1e3 * z[0] - 0.5) ** 2, x[1:2])
        solver = IpoptSolver()
        plain = solver.Solve(prog, np.zeros(3))
        s = np.array([1e3, 1e-3, 1.0])
        scaled = solver.Solve(scaled_program(prog, s), np.zeros(3))
        self.assertTrue(plain.is_success() and scaled.is_success())
        np.testing.assert_allclose(s * scaled.GetSolution(), plain.GetSolution(), rtol=1e-5, atol=1e-8)
        self.assertAlmostEqual(scaled.get_optimal_cost(), plain.get_optimal_cost(), places=6)


class VariableScalesTest(unittest.TestCase):
    def test_rms_per_domain_and_coordinate_for_states_and_one_elsewhere(self):
        program = GaitProgram(REFERENCE_SUBJECTS[2], subject_data(2), GaitOptions(intervals=1))
        prog = program.prog
        rng = np.random.default_rng(5)
        x = rng.standard_normal(prog.num_vars()) * 10.0 ** rng.uniform(-5, 2, prog.num_vars())
        scales = variable_scales(program, x)
        checked = np.zeros(prog.num_vars(), bool)
        for dv in program.domains:
            for block in (dv.q, dv.v, dv.a):
                for column in block.T:
                    index = prog.FindDecisionVariableIndices(list(column))
                    expected = max(np.linalg.norm(x[index]) / np.sqrt(len(index)), SCALE_FLOOR)
                    np.testing.assert_allclose(scales[index], expected, rtol=1e-12)
                    checked[index] = True
        self.assertTrue(np.any(scales[checked] == SCALE_FLOOR))  # the floor was met and applied
        np.testing.assert_array_equal(scales[~checked], 1.0)
        self.assertGreater(np.count_nonzero(~checked), 0)


if __name__ == "__main__":
    unittest.main()
