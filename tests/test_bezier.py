import unittest

import numpy as np
from numpy.polynomial import polynomial as P

from hzd_drake.bezier import Bezier, bernstein_basis, fit

RNG = np.random.default_rng(7)
ALPHA = RNG.normal(size=(3, 6))  # 3 outputs, degree 5
TAUS = np.linspace(-0.2, 1.2, 29)  # includes extrapolation on both sides


class BasisTest(unittest.TestCase):
    def test_partition_of_unity_and_its_derivatives(self):
        for order, expected in ((0, 1.0), (1, 0.0), (2, 0.0)):
            rows = bernstein_basis(5, TAUS, order)
            np.testing.assert_allclose(rows.sum(axis=1), expected, atol=1e-10)

    def test_basis_rows_give_the_output_and_its_derivatives(self):
        b = Bezier(ALPHA)
        for order, method in ((0, b.value), (1, b.dtau), (2, b.ddtau)):
            np.testing.assert_allclose(ALPHA @ b.basis(0.37, order), method(0.37), atol=1e-12)
            np.testing.assert_allclose(b.basis(TAUS, order) @ ALPHA.T, method(TAUS).T, atol=1e-12)

    def test_derivative_beyond_degree_is_zero(self):
        self.assertTrue(np.all(bernstein_basis(1, TAUS, 2) == 0.0))
        np.testing.assert_array_equal(Bezier([[1.0, 3.0]]).ddtau(TAUS), np.zeros((1, TAUS.size)))


class BezierTest(unittest.TestCase):
    def setUp(self):
        self.b = Bezier(ALPHA)

    def test_shapes(self):
        self.assertEqual((self.b.num_outputs, self.b.degree), (3, 5))
        self.assertEqual(self.b.value(0.5).shape, (3,))
        self.assertEqual(self.b.dtau(TAUS).shape, (3, TAUS.size))

    def test_endpoints_are_first_and_last_coefficients(self):
        np.testing.assert_allclose(self.b.value(0.0), ALPHA[:, 0], atol=1e-14)
        np.testing.assert_allclose(self.b.value(1.0), ALPHA[:, -1], atol=1e-14)

    def test_derivatives_match_central_finite_differences(self):
        h = 1e-5
        np.testing.assert_allclose(
            self.b.dtau(TAUS), (self.b.value(TAUS + h) - self.b.value(TAUS - h)) / (2 * h),
            rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(
            self.b.ddtau(TAUS), (self.b.dtau(TAUS + h) - self.b.dtau(TAUS - h)) / (2 * h),
            rtol=1e-6, atol=1e-6)

    def test_vectorized_matches_scalar(self):
        for method in (self.b.value, self.b.dtau, self.b.ddtau):
            scalar = np.column_stack([method(t) for t in TAUS])
            np.testing.assert_allclose(method(TAUS), scalar, atol=1e-13)

    def test_drake_bezier_curve_agrees_inside_unit_interval(self):
        curve = self.b.to_drake()
        self.assertEqual((curve.rows(), curve.start_time(), curve.end_time()), (3, 0.0, 1.0))
        for tau in np.linspace(0.0, 1.0, 11):
            np.testing.assert_allclose(curve.value(tau).ravel(), self.b.value(tau), atol=1e-12)
            np.testing.assert_allclose(curve.EvalDerivative(tau, 1).ravel(), self.b.dtau(tau),
                                       atol=1e-10)
            np.testing.assert_allclose(curve.EvalDerivative(tau, 2).ravel(), self.b.ddtau(tau),
                                       atol=1e-9)

    def test_extrapolates_the_polynomial_outside_unit_interval(self):
        # Independent: the power-basis polynomial through the same curve.
        coefficients = P.polyfit(np.linspace(0, 1, 12), self.b.value(np.linspace(0, 1, 12)).T, 5)
        for tau in (-0.3, 1.4):
            np.testing.assert_allclose(self.b.value(tau), P.polyval(tau, coefficients), atol=1e-9)
        self.assertFalse(np.allclose(self.b.value(1.4), ALPHA[:, -1]))

    def test_rejects_non_matrix_alpha(self):
        with self.assertRaises(ValueError):
            Bezier(np.zeros((2, 3, 4)))


class FitTest(unittest.TestCase):
    def test_recovers_known_polynomial_of_same_degree(self):
        tau = np.sort(RNG.uniform(0, 1, 40))
        alpha = fit(tau, Bezier(ALPHA).value(tau), 5)
        np.testing.assert_allclose(alpha, ALPHA, atol=1e-10)

    def test_recovers_power_basis_polynomial(self):
        tau = np.linspace(0, 1, 30)
        values = 2 - 3 * tau + 0.5 * tau**3
        alpha = fit(tau, values, 3)
        np.testing.assert_allclose(Bezier(alpha).value(tau)[0], values, atol=1e-12)
        np.testing.assert_allclose(alpha[0, [0, -1]], [2.0, -0.5], atol=1e-12)

    def test_pinned_endpoints_are_exact_and_least_squares_optimal(self):
        tau = np.linspace(0, 1, 25)
        values = np.vstack([np.sin(3 * tau), np.cos(2 * tau)]) + 0.05 * RNG.normal(size=(2, 25))
        start, end = np.array([0.1, 1.0]), np.array([0.2, -0.4])
        alpha = fit(tau, values, 4, value_at_0=start, value_at_1=end)
        curve = Bezier(alpha)
        np.testing.assert_allclose(curve.value(0.0), start, atol=1e-14)
        np.testing.assert_allclose(curve.value(1.0), end, atol=1e-14)
        # Optimality (KKT): the residual is orthogonal to every free basis column.
        residual = curve.value(tau) - values
        free_columns = bernstein_basis(4, tau)[:, 1:-1]
        np.testing.assert_allclose(residual @ free_columns, 0.0, atol=1e-11)
        self.assertGreater(np.abs(alpha - fit(tau, values, 4)).max(), 1e-3)

    def test_too_few_samples_is_an_error(self):
        with self.assertRaisesRegex(ValueError, "too few"):
            fit([0.0, 0.5, 0.5, 1.0], np.zeros(4), 3)


if __name__ == "__main__":
    unittest.main()
