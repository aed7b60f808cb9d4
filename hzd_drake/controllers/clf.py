"""The subsystem RES-CLF of paper §IV ("Subsystem RES-CLF", after Ames et al. 2014).

Coordinates ξ = (y₁, y₂, ẏ₂) of the mixed relative-degree outputs (n₁ of degree 1, n₂ of
degree 2), linear output dynamics ξ̇ = F ξ + G ν with ν = (ẏ₁, ÿ₂), the CARE
Fᵀ P + P F − P G Gᵀ P + Q = 0 (R = I), P_ε = I_ε P I_ε with I_ε = diag(I, I/ε, I), and

    V = ξᵀ P_ε ξ,  L_F V = ξᵀ (Fᵀ P_ε + P_ε F) ξ,  L_G V = 2 ξᵀ P_ε G,
    V̇ = L_F V + L_G V ν ≤ −(γ/ε) V,  γ = λmin(Q)/λmax(P),

which ν = −(1/ε) Gᵀ P I_ε ξ achieves (:meth:`ResClf.lqr_nu`): with η = I_ε ξ,
η̇ = (1/ε)(F η + G ν̃) for ν = ν̃/ε, so V̇ = (1/ε) ηᵀ(−Q − P G Gᵀ P) η ≤ −(γ/ε) V.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import ContinuousAlgebraicRiccatiEquation


def output_dynamics(n1: int, n2: int) -> tuple[np.ndarray, np.ndarray]:
    """F, G of §IV for ξ = (y₁, y₂, ẏ₂), ν = (ẏ₁, ÿ₂)."""
    n = n1 + 2 * n2
    F = np.zeros((n, n))
    F[n1 : n1 + n2, n1 + n2 :] = np.eye(n2)
    G = np.zeros((n, n1 + n2))
    G[:n1, :n1] = np.eye(n1)
    G[n1 + n2 :, n1:] = np.eye(n2)
    return F, G


class ResClf:
    """V, L_F V, L_G V and the rate γ/ε for one domain's output dimensions (n₁, n₂)."""

    def __init__(self, n1: int, n2: int, epsilon: float, q: float = 1.0):
        if epsilon <= 0 or q <= 0:
            raise ValueError(f"RES-CLF needs ε > 0 and Q > 0, got ε={epsilon}, q={q}")
        self.n1, self.n2, self.epsilon = n1, n2, float(epsilon)
        self.F, self.G = output_dynamics(n1, n2)
        self.Q = q * np.eye(self.F.shape[0])
        self.P = ContinuousAlgebraicRiccatiEquation(self.F, self.G, self.Q, np.eye(n1 + n2))
        self.I_eps = np.diag(np.concatenate([np.ones(n1), np.full(n2, 1.0 / epsilon), np.ones(n2)]))
        self.P_eps = self.I_eps @ self.P @ self.I_eps
        self.gamma = np.linalg.eigvalsh(self.Q).min() / np.linalg.eigvalsh(self.P).max()
        self.rate = self.gamma / self.epsilon
        self._lf = self.F.T @ self.P_eps + self.P_eps @ self.F  # L_F V = ξᵀ _lf ξ
        self._lg = 2.0 * self.P_eps @ self.G  # L_G V = ξᵀ _lg

    @staticmethod
    def xi(y1, y2, y2_dot) -> np.ndarray:
        return np.concatenate([y1, y2, y2_dot])

    def care_residual(self) -> float:
        """max |Fᵀ P + P F − P G Gᵀ P + Q|."""
        P, F, G = self.P, self.F, self.G
        return float(np.abs(F.T @ P + P @ F - P @ G @ G.T @ P + self.Q).max())

    def V(self, xi) -> float:
        return float(xi @ self.P_eps @ xi)

    def LfV(self, xi) -> float:
        return float(xi @ self._lf @ xi)

    def LgV(self, xi) -> np.ndarray:
        return xi @ self._lg

    def lqr_nu(self, xi) -> np.ndarray:
        """ν = −(1/ε) Gᵀ P I_ε ξ, which meets V̇ ≤ −(γ/ε) V (module docstring)."""
        return -(self.G.T @ self.P @ (self.I_eps @ xi)) / self.epsilon
