"""Numbers of the hybrid system of paper §II on a ``Model``: the constrained dynamics FG of each
domain (eq. (1)), the guard functions S_e and the reset maps Δ_e.

Ground: the plane z = 0. Holonomic constraints h_v(q): each contact point of the domain stays
where it is. Two points on one rigid sole (heel and toe of a flat foot) give four velocity rows
of rank three — their distance is fixed — so the first-listed point of a body gets its (x, z)
rows and the second only its z row; J_h then has full row rank, as eq. (1) needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hzd_drake import urdf
from hzd_drake.hybrid import ACTUATORS, Domain, Edge
from hzd_drake.model import CONTACT_POINTS, Model

FRICTION_COEFFICIENT = urdf.FRICTION[1]  # μ = 0.8, the sole's dynamic friction


def constraint_rows(model: Model, contacts) -> list[tuple[str, str]]:
    """(point, axis) of each row of J_h for the contact set (module docstring)."""
    rows, bodies = [], {}
    for p in contacts:
        body = model.plant.GetFrameByName(p).body().name()
        bodies.setdefault(body, []).append(p)
        if len(bodies[body]) > 2:
            raise ValueError(f"more than two contact points on {body}: {bodies[body]}")
        rows += [(p, "x"), (p, "z")] if len(bodies[body]) == 1 else [(p, "z")]
    return rows


def row_selection(model: Model, contacts) -> np.ndarray:
    """Indices of the J_h rows in ``Model.contact_jacobian``'s (x, z)-per-point layout."""
    order = list(contacts)
    return np.array([2 * order.index(p) + (axis == "z") for p, axis in constraint_rows(model, contacts)], int)


def locked_indices(model: Model, domain: Domain) -> list[int]:
    """The coordinates of the domain's ground springs held at rest (``Domain.locked``)."""
    return [model.index(name) for name in domain.locked]


def constraint_jacobian(model: Model, q, contacts, locks=()) -> np.ndarray:
    """J_h,v(q) of eq. (1): the contact rows, then one unit row per locked coordinate."""
    n = model.plant.num_velocities()
    rows = model.contact_jacobian(q, contacts)[row_selection(model, contacts)] if contacts else np.zeros((0, n))
    return np.vstack([rows, np.eye(n)[list(locks)]])


def constraint_jdot_v(model: Model, q, v, contacts, locks=()) -> np.ndarray:
    """J̇_h,v(q, q̇) q̇ of eq. (1) (zero on the locked rows)."""
    rows = model.contact_jdot_v(q, v, contacts)[row_selection(model, contacts)] if contacts else np.zeros(0)
    return np.concatenate([rows, np.zeros(len(locks))])


def input_matrix(model: Model, domain: Domain) -> np.ndarray:
    """B_v: the columns of B of the domain's actuated inputs; the others are zeroed (u has all six)."""
    mask = np.array([name in domain.actuated for name in ACTUATORS], float)
    return model.actuation_matrix() * mask


@dataclass(frozen=True)
class ContactForces:
    """λ_h,v laid out per contact point: ``forces[i] = (λ_x, λ_z)`` of CONTACT_POINTS[i] (zero if
    not in contact; for a flat foot the whole tangential force sits on the first-listed point)."""

    forces: np.ndarray
    contacts: tuple[str, ...]
    bodies: dict[str, tuple[str, ...]]

    def normal(self, point: str) -> float:
        return float(self.forces[CONTACT_POINTS.index(point), 1])

    def unilateral_margins(self) -> dict[str, float]:
        """λ_z ≥ 0 per contact point: the margin is λ_z itself."""
        return {p: self.normal(p) for p in self.contacts}

    def friction_margins(self, mu: float = FRICTION_COEFFICIENT) -> dict[str, float]:
        """μ Σλ_z − |Σλ_x| per sole (≥ 0 inside the cone). Per sole, not per point, because how a
        flat foot's tangential force splits between heel and toe is statically indeterminate."""
        margins = {}
        for body, points in self.bodies.items():
            f = self.forces[[CONTACT_POINTS.index(p) for p in points]].sum(axis=0)
            margins[body] = float(mu * f[1] - abs(f[0]))
        return margins


def _forces(model: Model, contacts, lam: np.ndarray) -> ContactForces:
    forces = np.zeros((len(CONTACT_POINTS), 2))
    bodies: dict[str, tuple[str, ...]] = {}
    for (p, axis), value in zip(constraint_rows(model, contacts), lam):
        forces[CONTACT_POINTS.index(p), int(axis == "z")] = value
    for p in contacts:
        body = model.plant.GetFrameByName(p).body().name()
        bodies[body] = bodies.get(body, ()) + (p,)
    return ContactForces(forces, tuple(contacts), bodies)


@dataclass(frozen=True)
class ConstrainedDynamics:
    """Solution of eq. (1) in one domain at one state."""

    vdot: np.ndarray
    lam: np.ndarray  # λ_h,v, one entry per J_h row (the locked springs' last)
    contact: ContactForces


def solve_dynamics(model: Model, domain: Domain, q, v, u) -> ConstrainedDynamics:
    """Eq. (1) as the KKT system [[D, −J_hᵀ], [J_h, 0]] [q̈; λ] = [B_v u − H; −J̇_h q̇]."""
    D, H = model.mass_matrix(q), model.bias(q, v)
    locks = locked_indices(model, domain)
    J = constraint_jacobian(model, q, domain.contacts, locks)
    Jdv = constraint_jdot_v(model, q, v, domain.contacts, locks)
    n, k = D.shape[0], J.shape[0]
    kkt = np.block([[D, -J.T], [J, np.zeros((k, k))]])
    rhs = np.concatenate([input_matrix(model, domain) @ np.asarray(u, float) - H, -Jdv])
    sol = np.linalg.solve(kkt, rhs)
    return ConstrainedDynamics(sol[:n], sol[n:], _forces(model, domain.contacts, sol[n:]))


def guard_value(model: Model, edge: Edge, source: Domain, q, v, u) -> float:
    """S_e as a function that is positive inside the domain and crosses zero on the guard:
    the struck point's height (``height``) or the released contact's λ_z (``normal_force``)."""
    point = edge.guard.point
    if edge.guard.kind == "height":
        return float(model.contact_positions(q, (point,))[0, 1])
    return solve_dynamics(model, source, q, v, u).contact.normal(point)


@dataclass(frozen=True)
class Impact:
    """Δ_e of a strike: post-impact velocity and the impulses Λ (one per J_h row of the target
    domain, laid out per point in ``contact``)."""

    v_plus: np.ndarray
    impulses: np.ndarray
    contact: ContactForces


def impact(model: Model, contacts, q, v_minus, locks=()) -> Impact:
    """Plastic impact onto ``contacts`` (and the ``locks``): D(q)(q̇⁺ − q̇⁻) = J_hᵀ Λ, J_h q̇⁺ = 0,
    solved as one augmented KKT system [[D, −J_hᵀ], [J_h, 0]] [q̇⁺; Λ] = [D q̇⁻; 0]."""
    D, J = model.mass_matrix(q), constraint_jacobian(model, q, contacts, locks)
    n, k = D.shape[0], J.shape[0]
    kkt = np.block([[D, -J.T], [J, np.zeros((k, k))]])
    sol = np.linalg.solve(kkt, np.concatenate([D @ v_minus, np.zeros(k)]))
    return Impact(sol[:n], sol[n:], _forces(model, contacts, sol[n:]))


def impact_by_projection(model: Model, contacts, q, v_minus) -> Impact:
    """The same impact by the Schur complement: Λ = −(J D⁻¹ Jᵀ)⁻¹ J q̇⁻,
    q̇⁺ = (I − D⁻¹Jᵀ(J D⁻¹ Jᵀ)⁻¹J) q̇⁻ — an independent check of ``impact``."""
    D, J = model.mass_matrix(q), constraint_jacobian(model, q, contacts)
    DinvJt = np.linalg.solve(D, J.T)
    impulses = -np.linalg.solve(J @ DinvJt, J @ v_minus)
    return Impact(v_minus + DinvJt @ impulses, impulses, _forces(model, contacts, impulses))


def reset(model: Model, edge: Edge, target: Domain, q, v) -> tuple[np.ndarray, np.ndarray]:
    """Δ_e: (q, q̇) ↦ (q, q̇⁺); ``impact`` onto the target's contact set, else identity."""
    if edge.reset == "impact":
        return np.array(q, float), impact(model, target.contacts, q, v, locked_indices(model, target)).v_plus
    return np.array(q, float), np.array(v, float)


def place_on_ground(model: Model, contacts, q, iterations: int = 20, tol: float = 1e-13, held=()) -> np.ndarray:
    """q moved least (Gauss–Newton, min-norm steps) so the constrained points' z rows are 0:
    puts a start pose on the ground, and after a reset removes the guard-localization error.
    The coordinates named in ``held`` keep their values (e.g. loaded ground springs)."""
    q = np.array(q, float)
    rows = constraint_rows(model, contacts)
    z_rows = [i for i, (_, axis) in enumerate(rows) if axis == "z"]
    names = [p for p, axis in rows if axis == "z"]
    free = np.setdiff1d(np.arange(model.num_positions), [model.index(n) for n in held])
    for _ in range(iterations):
        z = model.contact_positions(q, names)[:, 1]
        if np.max(np.abs(z), initial=0.0) < tol:
            break
        Jz = constraint_jacobian(model, q, contacts)[z_rows][:, free]
        q[free] -= np.linalg.lstsq(Jz, z, rcond=None)[0]
    return q


def constrained_velocity(model: Model, contacts, q, v, locks=()) -> np.ndarray:
    """The velocity nearest to ``v`` in kinetic-energy metric with J_h q̇ = 0 (the impact map)."""
    return impact(model, contacts, q, v, locks).v_plus


def consistent_state(model: Model, domain: Domain, q, v) -> tuple[np.ndarray, np.ndarray]:
    """A state of the domain near (q, v): its contacts on the ground, J_h q̇ = 0."""
    q = place_on_ground(model, domain.contacts, q)
    return q, constrained_velocity(model, domain.contacts, q, v, locked_indices(model, domain))
