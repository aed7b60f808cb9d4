"""What the prosthesis controllers need of a gait, a gait made from the human-data fits, and
states exactly on its zero-dynamics surface (y = 0, ẏ = 0) for tests.

The gait optimization (paper §III, c*_v) is written elsewhere; any object with the attributes of
:class:`GaitLike` will do. ``alpha[d]`` has rows in ``outputs.output_names(d)`` full-view order,
``phase_range[d]`` is (δ⁰, δᶠ) or, for the time-based rhs, lhs, lts and lhl, (t₀, t₀ + T).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Protocol

import numpy as np

from hzd_drake import human_data as hd
from hzd_drake.bezier import Bezier
from hzd_drake.outputs import DomainOutputs, domain_outputs, hip_velocity_coefficients, output_names
from hzd_drake.hybrid import six_domain_walk
from hzd_drake.phase import DOMAINS, TIME_PHASE_DOMAINS, ProsthesisLengths, delta_coefficients

NOMINAL_STRIDE_S = 1.1
"""Stride time of the human-data gait, a round figure: the shipped data's strides are 1.14 s
(Winter's average, ~105 steps/min) and 1.23 s (OpenSim subject01)."""


class GaitLike(Protocol):
    alpha: Mapping[str, np.ndarray]
    phase_range: Mapping[str, tuple[float, float]]
    tau_range: Mapping[str, tuple[float, float]]
    v_hip: Mapping[str, float]
    duration: Mapping[str, float]


@dataclass(frozen=True)
class Gait:
    """A plain :class:`GaitLike`."""

    alpha: dict
    phase_range: dict
    tau_range: dict
    v_hip: dict
    duration: dict


def has_nodes(gait) -> bool:
    """Whether ``gait`` carries node trajectories (an optimized ``hzd_drake.gait.Gait``: ``domains``,
    ``states``, ``sample``), not only the Bézier outputs of a :class:`GaitLike`. The one test every
    consumer that needs the nodes uses."""
    return hasattr(gait, "domains") and hasattr(gait, "sample")


PROSTHESIS_POINTS = ("rh", "rt")


def prosthesis_contacts(domain: str) -> tuple[str, ...]:
    """The domain's contacts on the prosthesis foot (§II, Fig. 2), in the hybrid system's order:
    rhs (rh), rts (rh, rt), rhl (rt), lhs (rt); none in lts and lhl (prosthesis swing)."""
    return _PROSTHESIS_CONTACTS[domain]


_PROSTHESIS_CONTACTS = {
    d.name: tuple(c for c in d.contacts if c in PROSTHESIS_POINTS) for d in six_domain_walk().domains
}


def controller_outputs(model, gait: GaitLike, domain: str, saturate: bool = True,
                       clock: bool = False) -> DomainOutputs:
    """The outputs of ``domain`` as a controller evaluates them: a time-based τ is measured
    from the domain's entry, (0, T) instead of (t₀, t₀ + T); the Bézier held at its ends
    outside its range (``saturate``, ``outputs.DomainOutputs``) unless the ideal certificate
    controller asks otherwise. ``clock`` runs every domain on τ = t/T from its entry, T the
    gait's duration (the human's own rhythm, ``controllers.human``)."""
    start, end = gait.phase_range[domain]
    if domain in TIME_PHASE_DOMAINS or clock:
        start, end = 0.0, float(gait.duration[domain])
    v_hip = gait.v_hip.get(domain) if domain == "rts" else None
    return domain_outputs(model, domain, gait.alpha[domain], start, end, v_hip=v_hip,
                          tau_range=tuple(gait.tau_range[domain]), saturate=saturate, clock=clock)


def _segment_bezier(fit, names) -> Bezier:
    return Bezier(fit.alpha[[hd.JOINTS.index(n) for n in names]])


def human_data_gait(subject, data: hd.HumanData, stride_s: float = NOMINAL_STRIDE_S) -> Gait:
    """A gait whose Bézier coefficients are the human-data fits α^H (§III) and whose phase
    ranges come from the kinematic sequence socket pitch = θ_rh (torso upright), θ_pk, θ_pa on
    the fit: δ⁰ = δ(τ = 0), δᶠ = δ(τ = 1). v^d_hip (rts) is the mean v_rhip of that sequence."""
    fits, lengths = hd.fit_domains(data), ProsthesisLengths.of(subject)
    gait = Gait({}, {}, {}, {}, {})
    t0 = 0.0
    for domain in DOMAINS:
        fit, (s0, s1) = hd.domain_fit(fits, domain)
        low, high = hd.DOMAIN_PERCENT[domain]
        duration = stride_s * (high - low) / 100.0
        gait.alpha[domain] = fit.alpha[[hd.JOINTS.index(n) for n in output_names(domain)[1]]]
        gait.tau_range[domain] = (s0, s1)
        gait.duration[domain] = duration
        angles = _segment_bezier(fit, ("theta_rh", "theta_pk", "theta_pa"))
        if domain in TIME_PHASE_DOMAINS:
            gait.phase_range[domain] = (t0, t0 + duration)
        else:
            delta = delta_coefficients(domain, lengths) @ angles.value(np.array([s0, s1]))
            gait.phase_range[domain] = (float(delta[0]), float(delta[1]))
        if domain == "rts":
            s = np.linspace(s0, s1, 51)
            rates = angles.dtau(s) * (s1 - s0) / duration
            gait.v_hip[domain] = float(np.mean(hip_velocity_coefficients(lengths) @ rates))
        t0 += duration
    return gait


def surface_state(model, gait: GaitLike, domain: str, tau: float, tau_dot: float | None = None):
    """(q̄, q̄̇, t) of the subsystem with y = 0 and ẏ = 0 exactly at phase τ (and τ̇, default 1/T).

    The output angles and their rates follow the Bézier. The socket pitch is the Bézier's θ_rh
    (torso upright), then shifted so that τ(q̄) = τ, and its rate so that τ̇(q̄̇) = τ̇. In rts
    (flat foot, θ_pa not an output) θ_pa keeps the foot flat, and (pitch rate, θ̇_pa, τ̇) solve
    τ̇ = ∂τ/∂q q̄̇, v_rhip = v^d_hip and a still foot — so there ``tau_dot`` is ignored. x = z = 0
    (the dynamics are translation invariant); the base velocity keeps the first prosthesis
    contact of the domain still (swing: zero). ``t`` is the time since the domain's entry, as
    :func:`controller_outputs` expects.
    """
    out = controller_outputs(model, gait, domain)
    duration = float(gait.duration[domain])
    tau_dot = 1.0 / duration if tau_dot is None else float(tau_dot)
    s0, s1 = gait.tau_range[domain]
    names = output_names(domain)[1]
    bezier = Bezier(np.asarray(gait.alpha[domain]))
    s = s0 + (s1 - s0) * tau
    value, slope = dict(zip(names, bezier.value(s))), dict(zip(names, bezier.dtau(s) * (s1 - s0)))
    pitch, knee, ankle = (model.index(n) for n in ("qbar_pitch", "theta_pk", "theta_pa"))
    q, v = np.zeros(model.num_positions), np.zeros(model.num_positions)
    q[pitch], q[knee] = value["theta_rh"], value["theta_pk"]
    q[ankle] = value.get("theta_pa", q[knee] - q[pitch])
    v[pitch], v[knee], v[ankle] = (slope.get(n, 0.0) * tau_dot for n in ("theta_rh", "theta_pk", "theta_pa"))
    p = out.phase
    t = 0.0 if p.state_based else tau * duration
    if domain == "rts":
        flat = np.zeros(model.num_positions)
        flat[[pitch, knee, ankle]] = (1.0, -1.0, 1.0)  # foot angle φ_f = pitch − θ_pk + θ_pa
        # τ(q) = τ with the foot kept flat: move the pitch and the ankle together.
        direction = np.zeros(model.num_positions)
        direction[[pitch, ankle]] = (1.0, -1.0)
        q += direction * (tau - p.tau(q)) / (p.dtau_dq @ direction)
        j1 = out.evaluate(q, v, t).J1[0]
        # Unknowns (pitch rate, θ̇_pa, τ̇); θ̇_pk = slope_pk τ̇.
        a = np.array([
            [p.dtau_dq[pitch], p.dtau_dq[ankle], p.dtau_dq[knee] * slope["theta_pk"] - 1.0],
            [j1[pitch], j1[ankle], j1[knee] * slope["theta_pk"]],
            [flat[pitch], flat[ankle], flat[knee] * slope["theta_pk"]],
        ])
        rate_pitch, rate_ankle, tau_dot = np.linalg.solve(a, [0.0, gait.v_hip[domain], 0.0])
        v[[pitch, ankle, knee]] = rate_pitch, rate_ankle, slope["theta_pk"] * tau_dot
    elif p.state_based:
        q[pitch] += (tau - p.tau(q)) / p.dtau_dq[pitch]
        v[pitch] += (tau_dot - p.tau_dot(v)) / p.dtau_dq[pitch]
    contacts = prosthesis_contacts(domain)
    if contacts:
        v[:2] -= model.contact_jacobian(q, contacts[:1]) @ v
    return q, v, t
