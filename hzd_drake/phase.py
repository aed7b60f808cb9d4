"""Phase variables τ_v of the six domains (paper §III, "Separable Output Construction").

    τ_v(x) = (δ_v(x) − δ⁰_v) / (δᶠ_v − δ⁰_v)      rts, rhl (state-based)
    τ_v(t) = (t − t₀_v) / T_v                      rhs, lhs, lts, lhl (time-based)

Deviation from the paper, which makes rhs and lhs state-based too (δ_rhs = θ̄_By, δ_lhs the hip
progression below). In the two double-support domains both feet are on the ground, so with the
six joints held the walker's only freedom is the rock of its ground springs, and a state-based τ
ties the whole leg motion to it: the socket pitch is nearly stationary at both heel strikes (hip
flexion peaks at the prosthesis's, extension at the other's), so ∂τ/∂δ is large there. Measured
on the exact model under output zeroing (docs/findings.md §3): closed-loop eigenvalues up to
+45 s⁻¹ in rhs and lhs with the paper's phases (and +2300 s⁻¹ at lhs entry with only the human's
outputs on time), against at most +4.5 s⁻¹ with all outputs on time; decoupling-matrix condition
numbers 1e4–1e6. A clock in double support is
what the paper already does in lts and lhl, and the domain's entry is a sensed event (a heel
strike) either way.

Every quantity here is linear in the joint and segment angles, which are themselves linear in
either coordinate set (:class:`AngleMap`): θ̄_By = q_pitch + θ_rh on the full model and
θ̄_By = qbar_pitch on the prosthesis subsystem. So τ is *affine* in (q, t), ∂τ/∂q is a constant
row, and τ̈ = ∂τ/∂q · q̈ with no velocity-product term — which keeps the output Jacobians of
``outputs`` cheap and exact.

Sign decisions (our angles: pitch counter-clockwise with x forward to the right, z up, i.e. a
rotation about −y; knee flexion +, ankle dorsiflexion +):

* δ_v = r̄_B θ̄_By + r_pk θ_pk + r_pa θ_pa (v ∈ rts, rhl) is the *linearized horizontal
  progression of the socket over the point of the insole under the ankle*, read with θ̄_By,
  θ_pk, θ_pa as the absolute (world) angles of the socket, the shank and the foot, forward lean
  positive. Written in our coordinates,

      δ = −[r̄_B φ_B + r_pk φ_s + r_pa φ_f],  φ_B = qbar_pitch, φ_s = φ_B − θ_pk, φ_f = φ_s + θ_pa
        = −(r̄_B + r_pk + r_pa) qbar_pitch + (r_pk + r_pa) θ_pk − r_pa θ_pa.

  Reading the paper's θ_pk, θ_pa as *relative* joint angles instead fails: for none of the eight
  sign mappings of r̄_B θ̄_By ± r_pk θ_pk ± r_pa θ_pa is δ monotone over rts–lhs on either shipped
  human data set (with r_pk ≫ r̄_B the knee's extension in mid-stance dominates and δ turns
  back), whereas the absolute reading increases strictly over 0–62 % of the cycle on both
  (torso upright, so θ̄_By = θ_rh).
  ``tests/test_outputs.py`` checks that δ matches the exact socket-over-sole progression to first
  order (plant forward kinematics) and is monotone on a rigid leg rolling over a flat foot and
  on the human data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hzd_drake.body import body_plan

DOMAINS = ("rhs", "rts", "rhl", "lhs", "lts", "lhl")
STATE_PHASE_DOMAINS = ("rts", "rhl")
TIME_PHASE_DOMAINS = ("rhs", "lhs", "lts", "lhl")

PROSTHESIS_ANGLES = ("qbar_pitch", "theta_pk", "theta_pa")
HUMAN_ANGLES = ("theta_lh", "theta_lk", "theta_la", "theta_rh")


class OutputError(ValueError):
    """A bad domain, parameter or input to a phase variable or output."""


def check_domain(domain: str) -> str:
    if domain not in DOMAINS:
        raise OutputError(f"unknown domain {domain!r}; domains: {', '.join(DOMAINS)}")
    return domain


@dataclass(frozen=True)
class ProsthesisLengths:
    """r̄_B (socket to knee), r_pk (knee to ankle), r_pa (ankle to insole), metres (§III)."""

    r_b: float
    r_pk: float
    r_pa: float

    @classmethod
    def of(cls, subject) -> ProsthesisLengths:
        d = body_plan(subject).dimensions
        return cls(d["prosthesis_r_b_m"], d["prosthesis_r_pk_m"], d["prosthesis_ankle_height_m"])


class AngleMap:
    """The linear map q ↦ angles the outputs use, for one coordinate set (full or subsystem).

    ``matrix`` has one row per name in ``names``: the prosthesis angles (qbar_pitch = θ̄_By,
    θ_pk, θ_pa) and, on the full model only, the human joint angles. ``rows(names)`` is the
    sub-matrix for some of them, so each output is defined once, as angles, for both views.
    """

    def __init__(self, names: tuple[str, ...], matrix: np.ndarray, lengths: ProsthesisLengths, subsystem: bool):
        self.names = names
        self.matrix = matrix
        self.lengths = lengths
        self.subsystem = subsystem
        self.num_positions = matrix.shape[1]

    @classmethod
    def from_model(cls, model) -> AngleMap:
        """From a ``hzd_drake.model.Model`` (either view)."""
        n = model.num_positions
        if model.subsystem:
            names = PROSTHESIS_ANGLES
            rows = {name: [name] for name in names}
        else:
            names = PROSTHESIS_ANGLES + HUMAN_ANGLES
            rows = {name: [name] for name in names}
            rows["qbar_pitch"] = ["q_pitch", "theta_rh"]  # the socket is welded to the thigh unrotated
        matrix = np.zeros((len(names), n))
        for i, name in enumerate(names):
            matrix[i, [model.index(c) for c in rows[name]]] = 1.0
        matrix.flags.writeable = False
        return cls(names, matrix, ProsthesisLengths.of(model.subject), model.subsystem)

    def rows(self, names) -> np.ndarray:
        missing = [n for n in names if n not in self.names]
        if missing:
            view = "subsystem" if self.subsystem else "full"
            raise OutputError(f"the {view} coordinates have no angle(s) {missing}; they have {list(self.names)}")
        return self.matrix[[self.names.index(n) for n in names]]


def delta_coefficients(domain: str, lengths: ProsthesisLengths) -> np.ndarray:
    """δ_v as coefficients over (qbar_pitch, θ_pk, θ_pa) (§III; signs: module docstring)."""
    if check_domain(domain) in STATE_PHASE_DOMAINS:
        r_b, r_pk, r_pa = lengths.r_b, lengths.r_pk, lengths.r_pa
        return np.array([-(r_b + r_pk + r_pa), r_pk + r_pa, -r_pa])
    raise OutputError(f"domain {domain!r} has a time-based phase; no δ: state-based are {STATE_PHASE_DOMAINS}")


def delta_row(angles: AngleMap, domain: str) -> np.ndarray:
    """∂δ_v/∂q, constant: δ_v(q) = delta_row @ q."""
    return delta_coefficients(domain, angles.lengths) @ angles.rows(PROSTHESIS_ANGLES)


@dataclass(frozen=True)
class Phase:
    """τ(q, t) = dtau_dq · q + dtau_dt · t + tau0, affine in both (see the module docstring).

    State-based: dtau_dq = ∂δ/∂q / (δᶠ − δ⁰), dtau_dt = 0. Time-based: dtau_dq = 0,
    dtau_dt = 1/T. τ is not clipped to [0, 1]: the Bézier extrapolates smoothly.
    """

    domain: str
    dtau_dq: np.ndarray
    dtau_dt: float
    tau0: float

    @property
    def state_based(self) -> bool:
        return self.dtau_dt == 0.0

    def tau(self, q, t: float = 0.0) -> float:
        return float(self.dtau_dq @ q + self.dtau_dt * t + self.tau0)

    def tau_dot(self, v) -> float:
        """τ̇ = ∂τ/∂q q̇ + ∂τ/∂t."""
        return float(self.dtau_dq @ v + self.dtau_dt)


def phase(angles: AngleMap, domain: str, start: float, end: float) -> Phase:
    """τ_v of §III on ``angles``' coordinates. ``start``, ``end`` are (δ⁰_v, δᶠ_v) for the
    state-based domains and (t₀, t₀ + T_v) in seconds for the time-based ones."""
    start, end = float(start), float(end)
    if not (np.isfinite(start) and np.isfinite(end)):
        raise OutputError(f"phase range of {domain!r} must be finite, got ({start}, {end})")
    time_based = check_domain(domain) in TIME_PHASE_DOMAINS
    if end <= start:  # §III: δ_v increases from δ⁰ to δᶠ; with our signs a forward gait has δ⁰ < δᶠ
        names = "t0 < t0 + T" if time_based else "δ⁰ < δᶠ"
        raise OutputError(f"phase of {domain!r} needs {names}, got ({start}, {end})")
    if time_based:
        return time_phase(angles, domain, start, end)
    row = delta_row(angles, domain) / (end - start)
    row.flags.writeable = False
    return Phase(domain, row, 0.0, -start / (end - start))


def time_phase(angles: AngleMap, domain: str, start: float, end: float) -> Phase:
    """τ = (t − t₀)/T over (t₀, t₀ + T) = (``start``, ``end``) s, for any domain: the phase of
    the time-based domains, and the clock a controller may run a state-based domain on."""
    check_domain(domain)
    start, end = float(start), float(end)
    if not (np.isfinite(start) and np.isfinite(end) and start < end):
        raise OutputError(f"time phase of {domain!r} needs finite t0 < t0 + T, got ({start}, {end})")
    return Phase(domain, np.zeros(angles.num_positions), 1.0 / (end - start), -start / (end - start))
