"""The subsystem RES-CLF of paper §IV: the CARE, the rate γ/ε, and L_F V, L_G V as the exact
derivative of V along the linear output dynamics, for every domain's output dimensions."""

import unittest

import numpy as np

from hzd_drake.controllers.clf import ResClf, output_dynamics
from hzd_drake.outputs import output_names
from hzd_drake.phase import DOMAINS

EPSILON = 0.1


def dimensions():
    """(domain, n₁, n₂) of the subsystem outputs: rts has one relative-degree-1 output."""
    for domain in DOMAINS:
        n1, n2 = (len(names) for names in output_names(domain, subsystem=True))
        yield domain, n1, n2


class ResClfTest(unittest.TestCase):
    def test_F_G_are_the_chains_of_integrators(self):
        F, G = output_dynamics(1, 1)  # ξ = (y₁, y₂, ẏ₂), ν = (ẏ₁, ÿ₂)
        np.testing.assert_array_equal(F, [[0, 0, 0], [0, 0, 1], [0, 0, 0]])
        np.testing.assert_array_equal(G, [[1, 0], [0, 0], [0, 1]])

    def test_P_solves_the_care_and_is_positive_definite(self):
        for domain, n1, n2 in dimensions():
            clf = ResClf(n1, n2, EPSILON)
            with self.subTest(domain=domain):
                self.assertEqual(clf.P.shape, (n1 + 2 * n2,) * 2)
                self.assertLess(clf.care_residual(), 1e-10)
                np.testing.assert_allclose(clf.P, clf.P.T, atol=1e-12)
                self.assertGreater(np.linalg.eigvalsh(clf.P).min(), 0.0)
                self.assertAlmostEqual(clf.gamma, 1.0 / np.linalg.eigvalsh(clf.P).max(), places=12)

    def test_V_decreases_at_the_rate_gamma_over_epsilon_under_the_lqr_law(self):
        rng = np.random.default_rng(0)
        for domain, n1, n2 in dimensions():
            clf = ResClf(n1, n2, EPSILON, q=2.0)
            for xi in rng.normal(size=(200, n1 + 2 * n2)):
                v_dot = clf.LfV(xi) + clf.LgV(xi) @ clf.lqr_nu(xi)
                with self.subTest(domain=domain):
                    self.assertLessEqual(v_dot, -clf.rate * clf.V(xi) + 1e-9 * clf.V(xi))

    def test_lie_derivatives_are_the_derivative_of_V_along_the_output_dynamics(self):
        rng = np.random.default_rng(1)
        for domain, n1, n2 in dimensions():
            clf = ResClf(n1, n2, EPSILON)
            xi, nu = rng.normal(size=n1 + 2 * n2), rng.normal(size=n1 + n2)
            h = 1e-6
            step = clf.F @ xi + clf.G @ nu
            numeric = (clf.V(xi + h * step) - clf.V(xi - h * step)) / (2 * h)
            with self.subTest(domain=domain):
                self.assertAlmostEqual(clf.LfV(xi) + clf.LgV(xi) @ nu, numeric, delta=1e-5 * abs(numeric) + 1e-7)

    def test_P_eps_scales_the_relative_degree_2_positions_by_1_over_epsilon(self):
        clf = ResClf(1, 1, EPSILON)
        np.testing.assert_allclose(np.diag(clf.I_eps), [1.0, 1.0 / EPSILON, 1.0])
        np.testing.assert_allclose(clf.P_eps, clf.I_eps @ clf.P @ clf.I_eps)

    def test_bad_parameters_are_rejected(self):
        for eps, q in ((0.0, 1.0), (0.1, -1.0)):
            with self.assertRaises(ValueError):
                ResClf(0, 2, eps, q)


if __name__ == "__main__":
    unittest.main()
