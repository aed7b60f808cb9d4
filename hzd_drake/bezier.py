"""Bézier virtual-constraint polynomials y^d(τ, α) (paper §III, "Separable Output Construction").

A vector of ``m`` outputs of degree ``n`` is described by a coefficient array ``alpha`` of shape
``(m, n + 1)``; row ``i`` holds the control points of output ``i``:

    y^d_i(τ, α) = Σ_k α[i, k] · b_{k,n}(τ),    b_{k,n}(τ) = C(n, k) τ^k (1 − τ)^(n − k).

The desired output is linear in α: ``y^d = α @ b(τ)`` with the basis rows ``b(τ)``, ``b'(τ)``,
``b''(τ)`` (``bernstein_basis``). Two consumers evaluate the same polynomials their own way, for
speed: the gait NLP batches complex-step directions through ``collocation.bernstein``, and the
controller's outputs use the monomial form (``outputs._power_form``). τ outside [0, 1] is *not*
clipped: the polynomial is extrapolated, because a state-based phase variable can overshoot its
nominal range slightly and the controller must then see a smooth continuation, not a kink.
(Drake's ``BezierCurve`` clamps outside its time interval instead; see :meth:`Bezier.to_drake`.)
"""

from __future__ import annotations

from functools import lru_cache
from math import comb, perm

import numpy as np
from pydrake.trajectories import BezierCurve


@lru_cache(maxsize=None)
def _binomials(degree: int) -> np.ndarray:
    coefficients = np.array([comb(degree, k) for k in range(degree + 1)], dtype=float)
    coefficients.flags.writeable = False  # shared by every caller through the cache
    return coefficients


@lru_cache(maxsize=None)
def _difference_matrix(degree: int, order: int) -> np.ndarray:
    """Matrix D with b^(order)_n(τ) = b_{n−order}(τ) @ D, shape (n − order + 1, n + 1).

    Uses d/dτ b_{k,n} = n (b_{k−1,n−1} − b_{k,n−1}), i.e. the derivative's control points are
    n·(α_{k+1} − α_k); applying it ``order`` times gives n!/(n − order)! times the forward
    difference of that order.
    """
    d = np.eye(degree + 1)
    for _ in range(order):
        d = np.diff(d, axis=0)
    d = perm(degree, order) * d
    d.flags.writeable = False  # shared by every caller through the cache
    return d


def bernstein_basis(degree: int, tau, order: int = 0) -> np.ndarray:
    """Bernstein basis row(s) of the given derivative ``order`` at τ.

    Returns shape ``(degree + 1,)`` for scalar τ and ``(len(tau), degree + 1)`` for an array,
    so that ``alpha @ row`` (scalar) or ``row @ alpha.T`` (array) is the output or its
    derivative. τ outside [0, 1] extrapolates the polynomial.
    """
    if order < 0:
        raise ValueError(f"derivative order must be >= 0, got {order}")
    tau = np.asarray(tau, dtype=float)
    reduced = degree - order
    if reduced < 0:
        return np.zeros(tau.shape + (degree + 1,))
    k = np.arange(reduced + 1)
    t = tau[..., None]
    basis = _binomials(reduced) * t**k * (1.0 - t) ** (reduced - k)
    return basis @ _difference_matrix(degree, order) if order else basis


class Bezier:
    """Vector Bézier polynomial y^d(τ, α) with α of shape (num_outputs, degree + 1).

    Evaluation methods return shape ``(num_outputs,)`` for scalar τ and
    ``(num_outputs, len(tau))`` for an array of τ.
    """

    def __init__(self, alpha):
        alpha = np.array(alpha, dtype=float, ndmin=2)
        if alpha.ndim != 2 or alpha.shape[1] < 1:
            raise ValueError(f"alpha must have shape (num_outputs, degree + 1), got {alpha.shape}")
        alpha.flags.writeable = False  # the derivative coefficients below must not go stale
        self.alpha = alpha
        # Derivative control points, precomputed so each evaluation is one basis and one matmul.
        self._derivative_alpha = [alpha @ _difference_matrix(self.degree, r).T for r in (0, 1, 2)]

    @property
    def degree(self) -> int:
        return self.alpha.shape[1] - 1

    @property
    def num_outputs(self) -> int:
        return self.alpha.shape[0]

    def basis(self, tau, order: int = 0) -> np.ndarray:
        """Basis row(s) b^(order)(τ) such that the output derivative is ``alpha @ b``."""
        return bernstein_basis(self.degree, tau, order)

    def _evaluate(self, tau, order: int) -> np.ndarray:
        reduced = self.degree - order
        tau = np.asarray(tau, dtype=float)
        if reduced < 0:
            return np.zeros((self.num_outputs,) + tau.shape)
        return np.moveaxis(bernstein_basis(reduced, tau) @ self._derivative_alpha[order].T, -1, 0)

    def value(self, tau) -> np.ndarray:
        """y^d(τ, α)."""
        return self._evaluate(tau, 0)

    def dtau(self, tau) -> np.ndarray:
        """∂y^d/∂τ."""
        return self._evaluate(tau, 1)

    def ddtau(self, tau) -> np.ndarray:
        """∂²y^d/∂τ²."""
        return self._evaluate(tau, 2)

    def to_drake(self) -> BezierCurve:
        """The same polynomial as a Drake ``BezierCurve`` on time = τ ∈ [0, 1], one row per output.

        Drake holds the end values outside [0, 1] (its value is clamped), whereas this class
        extrapolates; inside [0, 1] the two agree.
        """
        return BezierCurve(0.0, 1.0, self.alpha)


def fit(tau, values, degree: int, *, value_at_0=None, value_at_1=None) -> np.ndarray:
    """Least-squares Bézier coefficients α, shape (num_outputs, degree + 1), for samples.

    ``tau`` has shape (N,), ``values`` shape (num_outputs, N) (a 1-D ``values`` is one output).
    ``value_at_0`` / ``value_at_1`` (shape (num_outputs,)) pin the curve's end values; because
    B(0) = α[:, 0] and B(1) = α[:, −1], this fixes those coefficients and the constrained least
    squares reduces to an ordinary one in the remaining coefficients. The paper (§III, "Human
    Walking Data") fits each domain's data without such constraints.
    """
    tau = np.asarray(tau, dtype=float)
    values = np.array(values, dtype=float, ndmin=2)
    if tau.ndim != 1 or values.shape[1] != tau.size:
        raise ValueError(f"tau shape {tau.shape} does not match values shape {values.shape}")
    basis = bernstein_basis(degree, tau)
    alpha = np.zeros((values.shape[0], degree + 1))
    free = np.ones(degree + 1, dtype=bool)
    for index, pinned in ((0, value_at_0), (degree, value_at_1)):
        if pinned is not None:
            alpha[:, index] = pinned
            free[index] = False
    # Move the pinned coefficients' contribution to the right-hand side.
    residual = values.T - basis[:, ~free] @ alpha[:, ~free].T
    free_basis = basis[:, free]
    if np.linalg.matrix_rank(free_basis) < free.sum():
        raise ValueError(
            f"cannot fit degree {degree}: {np.unique(tau).size} distinct τ samples are too few "
            f"for {free.sum()} free coefficients"
        )
    alpha[:, free] = np.linalg.lstsq(free_basis, residual, rcond=None)[0].T
    return alpha
