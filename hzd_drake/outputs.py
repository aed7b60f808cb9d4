"""Virtual-constraint outputs y_v = y^a_v − y^d_v(τ_v, α_v) of the six domains (paper §III,
"Separable Output Construction") and the terms the controllers of §IV need.

Outputs of a domain, in this row order (``output_names``):

* relative degree 1, rts only: y₁ = v_rhip − v^d_hip, with v^d_hip the gait's constant;
* relative degree 2: the human joints θ_lh, θ_lk, θ_la, θ_rh (full view only, driven by the
  human controller), then the separable prosthesis outputs θ_pk, θ_pa (θ_pk alone in rts).

Every actual output is linear in the angles of ``phase.AngleMap`` (θ̄_By, θ_pk, θ_pa and the
human joints), hence in q (or q̇), on either coordinate set: the *full* view (q ∈ ℝ¹¹, gait
optimization and human controller) and the *subsystem* view (q̄ ∈ ℝ⁵, what the device controller
measures, §II eqs. (2)–(3)) come from one definition through the angle map. With τ affine in
(q, t) (``phase``) the derivatives are, with b = y^d and ' = ∂/∂τ,

    ẏ₂ = J₂ q̇ − b'(τ) ∂τ/∂t,      J₂ = A₂ − b'(τ) ∂τ/∂q
    ÿ₂ = J₂ q̈ − b''(τ) τ̇²          (τ̈ = ∂τ/∂q q̈: no velocity-product term)
    ẏ₁ = J₁ q̈,                     J₁ = ∂v_rhip/∂q̇ (constant)

so (ẏ₁, ÿ₂) = J_y q̈ + J̇_y q̇, the form of eq. (ID-CLF-QP+Ff+Fg), with "J̇_y q̇" = (0, −b'' τ̇²);
for a time-based τ (rhs, lhs, lts, lhl) it also carries the explicit time derivative.

v_rhip decision: the paper writes v_rhip = (r̄_B + r_pk) θ̇_pk + (r̄_B + r_pa) θ̇_pa, which is
not the rate of its own rts phase variable δ (``phase``), so holding v_rhip = v^d_hip would not
make τ advance at a steady rate — the purpose of a velocity output. We take v_rhip = δ̇_rts, the
rate of the linearized hip progression (−r̄_B θ̇_pk + (r̄_B + r_pk) θ̇_pa over a flat foot, in our
angles): same lengths, same role, consistent with δ; positive when the hip moves forward.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np
from numpy.polynomial import polynomial as P

from hzd_drake.bezier import Bezier
from hzd_drake.phase import (
    HUMAN_ANGLES,
    PROSTHESIS_ANGLES,
    AngleMap,
    OutputError,
    Phase,
    check_domain,
    delta_coefficients,
    phase,
    time_phase,
)

VELOCITY_DOMAIN = "rts"
SATURATION_MARGIN = 0.05  # of the Bézier parameter, beyond which ``saturate`` holds y^d
HIP_VELOCITY = "v_rhip"


def output_names(domain: str, subsystem: bool = False) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(relative-degree-1 names, relative-degree-2 names) of ``domain`` (§III)."""
    velocity = check_domain(domain) == VELOCITY_DOMAIN
    prosthesis = ("theta_pk",) if velocity else ("theta_pk", "theta_pa")
    human = () if subsystem else HUMAN_ANGLES
    return ((HIP_VELOCITY,) if velocity else ()), human + prosthesis


def hip_velocity_coefficients(lengths) -> np.ndarray:
    """v_rhip = δ̇_rts over (q̄̇_pitch, θ̇_pk, θ̇_pa) (§III; the decision: module docstring)."""
    return delta_coefficients(VELOCITY_DOMAIN, lengths)


@dataclass(frozen=True)
class OutputZeroingGains:
    """Gains of the stabilized output dynamics ẏ₁ + k y₁ = 0, ÿ₂ + k_d ẏ₂ + k_p y₂ = 0 with
    k = 1/ε, k_p = 1/ε², k_d = 2/ε (critically damped), shared by the gait optimization
    (``collocation._add_outputs`` holds them at the nodes) and the output-zeroing controller.
    ε = 0.05 s: 20 rad/s, a time constant 2.6 times shorter than the shortest domain (rhs,
    ~0.13 s), so the outputs settle within a domain."""

    epsilon: float = 0.05

    @property
    def k(self) -> float:
        return 1.0 / self.epsilon

    @property
    def k_p(self) -> float:
        return 1.0 / self.epsilon**2

    @property
    def k_d(self) -> float:
        return 2.0 / self.epsilon


@dataclass(frozen=True, slots=True)
class OutputState:
    """The outputs of one domain at (q, q̇, t) and their derivative terms (§III, §IV).

    ``J1``, ``J2``, ``drift1``, ``drift2`` give ẏ₁ = J1 q̈ + drift1 and ÿ₂ = J2 q̈ + drift2;
    ``y2a_dot`` is ẏ₂ᵃ, for the K_yᵃ term of ν_pd.
    """

    tau: float
    tau_dot: float
    y1: np.ndarray
    y2: np.ndarray
    y2_dot: np.ndarray
    y2a_dot: np.ndarray
    J1: np.ndarray
    J2: np.ndarray
    drift1: np.ndarray
    drift2: np.ndarray

    @property
    def y(self) -> np.ndarray:
        return np.concatenate([self.y1, self.y2])

    @property
    def J(self) -> np.ndarray:
        """J_y of eq. (ID-CLF-QP+Ff+Fg): (ẏ₁, ÿ₂) = J q̈ + Jdot_v."""
        return np.vstack([self.J1, self.J2])

    @property
    def Jdot_v(self) -> np.ndarray:
        return np.concatenate([self.drift1, self.drift2])


class DomainOutputs:
    """y_v of one domain on one coordinate view (``angles``), eq. "outputs" of §III.

    ``alpha`` has one row per relative-degree-2 output, either of the full view (also accepted
    by the subsystem view, which keeps the prosthesis rows) or of this view; ``tau_range``
    maps the domain's τ ∈ [0, 1] onto a sub-range of a Bézier shared by two domains (rts+rhl,
    lts+lhl; ``human_data.domain_segment``). ``v_hip`` is v^d_hip, required in rts only.

    ``saturate`` holds the Bézier outside [−m, 1 + m] of its parameter (m = ``SATURATION_MARGIN``;
    y^d constant there, its τ-derivatives zero), as HZD controllers on hardware clamp τ: a domain
    that lasts longer than planned (a late guard, a misread contact) then holds a pose instead of
    extrapolating a degree-M polynomial, which leaves the joint range within a fraction of the
    domain's duration. The margin keeps the clamp away from the domain boundaries, where τ is 0
    or 1 up to rounding and a clamp would zero ∂y^d/∂τ there.
    """

    def __init__(self, angles: AngleMap, phase: Phase, alpha, *, v_hip: float | None = None,
                 tau_range: tuple[float, float] = (0.0, 1.0), saturate: bool = False):
        self.domain = phase.domain
        self.angles = angles
        self.phase = phase
        if phase.dtau_dq.shape != (angles.num_positions,):
            raise OutputError(f"phase has {phase.dtau_dq.size} coordinates, the angle map {angles.num_positions}")
        self.names = output_names(self.domain, angles.subsystem)
        self.bezier = Bezier(_view_rows(self.domain, self.names[1], alpha))
        self._a2 = angles.rows(self.names[1])
        self._j1, self._v_hip = self._velocity_output(v_hip)
        start, end = (float(x) for x in tau_range)
        if not (np.isfinite(start) and np.isfinite(end) and start < end):
            raise OutputError(f"tau_range must be finite and increasing, got {tau_range}")
        self._tau_start, self._tau_scale = start, end - start
        self.saturate = saturate
        self._zeros1 = np.zeros(len(self.names[0]))
        for shared in (self._a2, self._j1, self._zeros1):  # handed out in every OutputState
            shared.flags.writeable = False
        self._powers, self._derivative_rows = _power_form(self.bezier.alpha, self._tau_scale)

    def _velocity_output(self, v_hip):
        if not self.names[0]:
            if v_hip is not None:
                raise OutputError(f"domain {self.domain!r} has no velocity output; v_hip is for {VELOCITY_DOMAIN!r}")
            return np.zeros((0, self.angles.num_positions)), np.zeros(0)
        if v_hip is None or not np.isfinite(v_hip):
            raise OutputError(f"domain {VELOCITY_DOMAIN!r} needs a finite desired hip velocity v_hip, got {v_hip}")
        row = hip_velocity_coefficients(self.angles.lengths) @ self.angles.rows(PROSTHESIS_ANGLES)
        return row[None, :], np.array([float(v_hip)])

    def desired(self, tau) -> np.ndarray:
        """y^d₂(τ, α) (shape (n₂,) or (n₂, len(τ)))."""
        return self.bezier.value(self._tau_start + self._tau_scale * np.asarray(tau, dtype=float))

    def evaluate(self, q, v, t: float = 0.0) -> OutputState:
        """Outputs and derivative terms at configuration ``q``, velocity ``v``, time ``t``."""
        q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        if q.shape != self.phase.dtau_dq.shape or v.shape != q.shape:
            raise OutputError(f"q and v must have shape {self.phase.dtau_dq.shape}, got {q.shape} and {v.shape}")
        p = self.phase
        tau = p.tau(q, t)
        tau_dot = p.tau_dot(v)
        s = self._tau_start + self._tau_scale * tau  # the Bézier's own parameter
        m = SATURATION_MARGIN
        held = self.saturate and not -m <= s <= 1.0 + m
        s = min(max(s, -m), 1.0 + m) if held else s
        b, db, ddb = np.split(self._derivative_rows @ s**self._powers, 3)  # y^d, ∂y^d/∂τ, ∂²y^d/∂τ²
        if held:
            db, ddb = 0.0 * db, 0.0 * ddb
        a2 = self._a2
        y2a_dot = a2 @ v
        return OutputState(
            tau=tau,
            tau_dot=tau_dot,
            y1=self._j1 @ v - self._v_hip,
            y2=a2 @ q - b,
            y2_dot=y2a_dot - db * tau_dot,
            y2a_dot=y2a_dot,
            J1=self._j1,
            J2=a2 - np.outer(db, p.dtau_dq),
            drift1=self._zeros1,
            drift2=-ddb * tau_dot**2,
        )


def _power_form(alpha: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Exponents k and a matrix M with M @ s**k = (y^d, ∂y^d/∂τ, ∂²y^d/∂τ²) stacked, where
    s = τ₀ + scale·τ is the Bézier parameter: the hot path's one matmul instead of three basis
    evaluations (the degrees used are low, so the monomial form is well conditioned on [0, 1])."""
    degree = alpha.shape[1] - 1
    to_monomial = np.array([comb(degree, k) * P.polymul(np.eye(k + 1)[k], P.polypow([1.0, -1.0], degree - k))
                            for k in range(degree + 1)])
    monomial = alpha @ to_monomial  # row i: coefficients of s⁰ … sⁿ
    rows = np.zeros((3,) + monomial.shape)
    for order in (0, 1, 2):
        derivative = P.polyder(monomial, order, scl=scale, axis=1)
        rows[order, :, : derivative.shape[1]] = derivative
    return np.arange(degree + 1, dtype=float), rows.reshape(-1, degree + 1)


def _view_rows(domain: str, names: tuple[str, ...], alpha) -> np.ndarray:
    """α's rows for ``names``: given for them, or for the full view's outputs (§III order)."""
    alpha = np.asarray(alpha, dtype=float)
    full = output_names(domain)[1]
    if alpha.ndim != 2 or alpha.shape[0] not in (len(names), len(full)) or alpha.shape[1] < 1:
        raise OutputError(
            f"alpha of {domain!r} must have shape ({len(full)}, degree + 1) with rows {list(full)}"
            + (f" or ({len(names)}, degree + 1) with rows {list(names)}" if names != full else "")
            + f"; got {alpha.shape}"
        )
    if not np.all(np.isfinite(alpha)):
        raise OutputError(f"alpha of {domain!r} has NaN or infinite coefficients")
    if alpha.shape[0] == len(names):
        return alpha
    return alpha[[full.index(n) for n in names]]


def domain_outputs(model, domain: str, alpha, start: float, end: float, *, v_hip: float | None = None,
                   tau_range: tuple[float, float] = (0.0, 1.0), saturate: bool = False,
                   clock: bool = False) -> DomainOutputs:
    """The outputs of ``domain`` on ``model``'s coordinates (full or subsystem view); ``start``,
    ``end`` are (δ⁰, δᶠ), or (t₀, t₀ + T) for the time-based domains (``phase.phase``). ``clock``
    puts a state-based domain on a clock too: (start, end) are then (t₀, t₀ + T)."""
    angles = AngleMap.from_model(model)
    p = time_phase(angles, domain, start, end) if clock else phase(angles, domain, start, end)
    return DomainOutputs(angles, p, alpha, v_hip=v_hip, tau_range=tau_range, saturate=saturate)
