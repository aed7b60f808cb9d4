"""The six-domain HZD gait optimization of paper §III as one ``MathematicalProgram``.

Per domain v, nodes with (q, q̇, q̈, u, λ), the duration T_v, and per Bézier segment the
coefficients α (rts+rhl and lts+lhl share one each); per state-based domain δ⁰_v, δᶠ_v; v^d_hip
in rts; impulses Λ at each strike. One NLP concept per method, as in TROPIC.

Collocation: Hermite–Simpson, separated form (2K+1 nodes per domain, K intervals), with the
dynamics imposed implicitly at every node (D q̈ + H = B u + J_hᵀλ with q̈ and λ as variables,
no D⁻¹). Why: it is 4th-order accurate in the states, so a mesh of 8 intervals per domain gives a
gait whose single-support domains the exact hybrid model reproduces (|Δq̇| ≤ 0.074 at the next
guard; docs/findings.md §2), and 16 intervals one that is a fixed point of the exact model's return
map to < 10⁻⁴ (the shipped gaits) — which matters because the gait is then *verified* by
re-simulation — and Simpson's rule is its own consistent quadrature for the cost.

Constraints, and why this set is square per node (so the NLP has no redundant rows):
dynamics (11) and Hermite–Simpson defects (22) at every node; the holonomic constraint of the
domain at acceleration level (J_h q̈ + J̇_h q̇ = 0) at every node; the relative-degree-2 outputs
through their stabilized dynamics (ÿ₂ + 2ẏ₂/ε + y₂/ε² = 0, ẏ₁ + y₁/ε = 0) at every node — the
partial hybrid zero dynamics; position and velocity levels (y = 0, ẏ = 0; contact heights, J_h q̇
= 0) are imposed where they are created: at a domain's first node, by the guard and by the
impact map. The post-impact state of v being the first node of v⁺, on which y = ẏ = 0 holds,
*is* the PHZD invariance condition Δ(S ∩ PZ_v) ⊆ PZ_v⁺.

Swing soles. A sole off the ground is a 0.25 kg body on a 60 000 N/m, 600 N·s/m spring: an
overdamped mode of 0.4 ms that a collocation mesh of tens of milliseconds cannot resolve (it
rings from node to node). An unloaded shoe spring is at rest, so here the spring of a sole with
no contact is locked (q̇_s = 0 by a constraint force, one more λ row; q_s = 0 where the sole
leaves the ground, which asks that it leaves unloaded). The contact simulation keeps the free
spring; the difference is a relaxation of a few milliseconds. The certificate's exact hybrid
model locks it as here (``hybrid.six_domain_walk(lock_swing_springs=True)``, its default), so
that it certifies this program's orbit; freed, the spring's sag moves the strike guards.

Variables are scaled (u = 100 N·m · û, λ = 1000 N · λ̂, Λ = 10 N·s · Λ̂) so that IPOPT sees
numbers of order one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import comb

import numpy as np
from pydrake.solvers import MathematicalProgram

from hzd_drake.domain_dynamics import FRICTION_COEFFICIENT
from hzd_drake.human_data import JOINTS, HumanData, domain_segment, fit_domains
from hzd_drake.hybrid import HybridSystem, six_domain_walk
from hzd_drake.model import CONTACT_POINTS, Model
from hzd_drake.node_dynamics import Differentiable, NodeFunctions, complex_step
from hzd_drake.outputs import OutputZeroingGains, hip_velocity_coefficients, output_names
from hzd_drake.phase import PROSTHESIS_ANGLES, STATE_PHASE_DOMAINS, AngleMap, delta_row
from hzd_drake.subject import Subject

U_SCALE, F_SCALE, IMPULSE_SCALE = 100.0, 1000.0, 10.0
GRAVITY = 9.81  # m/s², the URDF's (Drake's default gravity field)
SOLE_OF_SPRING = {"right_ground_spring": "right_sole", "left_ground_spring": "left_sole"}
SPRING_COORDINATE = {"right_ground_spring": "q_rs", "left_ground_spring": "q_ls"}


@dataclass(frozen=True)
class GaitOptions:
    """Mesh, cost weights and bounds of the gait optimization (paper §III cost:
    Σ wᵢ(θᵢ − B(α^H, τ))² + uᵀu, here ∫ Σ((θᵢ − B_i)/σ_θ)² + |u/u_ref|² over each domain's
    normalized time, weighted by its human-data duration: ``GaitProgram._add_cost``)."""

    intervals: int = 3
    degree: int = 5
    angle_sigma_rad: float = float(np.deg2rad(2.0))
    torque_reference_nm: float = 50.0
    stride_time_s: float | None = None  # None: from the subject's leg length
    duration_bounds: tuple[float, float] = (0.5, 2.0)  # × the human-data durations
    period_bounds: tuple[float, float] = (0.5, 2.0)  # × the stride time (``_add_period``); default: off
    min_phase_increase: float = 1e-3
    min_phase_span_fraction: float = 0.5  # of the human data's span: keeps ∂τ/∂δ bounded …
    min_phase_span: float = 0.03  # … and at least this (rad or m), where the data's is not positive
    alpha_weight: float = 0.01  # on Σ((α − α^H)/σ_θ)²: the nodes leave some α directions free
    strike_speed_mps: float = 0.0  # a striking heel lands at least this fast (``_add_guard``)
    lift_force_fraction: float = 0.03  # × body weight: a leaving contact's load margin (``_add_unloading``)
    min_normal_force_fraction: float = 0.0  # × body weight: every other contact's (``_add_contact_forces``)
    output_epsilon: float = 0.05  # s: output dynamics held at the nodes (``_add_outputs``)
    swing_clearance_m: float = 0.02  # mid-swing height of the swinging sole (``_add_clearance``)
    max_torque_jump_nm: float | None = None  # |Δu| per actuator at a domain switch; None: free (``_add_torque_jumps``)

    @property
    def nodes(self) -> int:
        return 2 * self.intervals + 1


def bernstein(alpha, s, order: int = 0):
    """d^order/ds^order of the Bézier with coefficient rows ``alpha`` at ``s``:
    B(s) = Σⱼ αⱼ C(M,j) sʲ (1−s)^(M−j). ``alpha`` is (rows, M+1), or (rows, M+1, batch) with
    ``s`` of shape (batch,) — the collocation evaluates every complex-step direction at once."""
    alpha = np.asarray(alpha)
    degree, scale = alpha.shape[1] - 1, 1.0
    for _ in range(order):
        alpha = alpha[:, 1:] - alpha[:, :-1]
        scale *= degree
        degree -= 1
    basis = np.array([comb(degree, j) * s**j * (1 - s) ** (degree - j) for j in range(degree + 1)])
    if alpha.ndim == 3:
        return scale * np.einsum("ijb,jb->ib", alpha, basis)
    return scale * (alpha @ basis)


def _hermite_simpson(n: int, intervals: int):
    """Defects of one interval for x with derivative ẋ over (x_i, x_m, x_e, ẋ_i, ẋ_m, ẋ_e, T):
    x_m = (x_i + x_e)/2 + h/8 (ẋ_i − ẋ_e) and x_e − x_i = h/6 (ẋ_i + 4ẋ_m + ẋ_e), h = T/K."""

    def defects(Z):
        xi, xm, xe, di, dm, de = Z[: 6 * n].reshape(6, n, -1)
        h = Z[6 * n] / intervals
        return np.vstack([xm - 0.5 * (xi + xe) - h / 8 * (di - de), xe - xi - h / 6 * (di + 4 * dm + de)])

    return defects


@dataclass
class DomainVariables:
    """The decision variables of one domain."""

    name: str
    contacts: tuple[str, ...]
    rows: list[tuple[str, str]]  # contact rows, then (spring joint, "lock") per locked sole
    locks: list[int]  # coordinates of the locked (swing) ground springs
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    u: np.ndarray
    lam: np.ndarray
    T: object
    segment: str
    v_hip: np.ndarray  # (v^d_hip,) in rts, empty otherwise
    node_fraction: np.ndarray = field(default=None)

    def node(self, k: int) -> np.ndarray:
        """(q, v, a, û, λ̂) of node k, the dynamics constraint's arguments."""
        return np.concatenate([self.q[k], self.v[k], self.a[k], self.u[k], self.lam[k]])


class GaitProgram:
    """Builds the NLP; ``prog`` is the MathematicalProgram, ``domains`` its variables."""

    def __init__(self, subject: Subject, data: HumanData, options: GaitOptions = GaitOptions(),
                 system: HybridSystem | None = None):
        self.subject, self.data, self.options = subject, data, options
        self.system = system or six_domain_walk()
        self.model = Model(subject)
        self.functions = NodeFunctions(self.model)
        self.angles = AngleMap.from_model(self.model)
        self.fits = fit_domains(data, options.degree)
        self.prog = MathematicalProgram()
        self.differentiable = {}  # evaluator → its Differentiable, for ``scaled_program``
        self.order = self.system.cycle()
        self.alpha = {
            name: self.prog.NewContinuousVariables(len(JOINTS), options.degree + 1, f"alpha_{name}")
            for name in self.fits
        }
        self.domains = [self._add_domain(name) for name in self.order]
        self.segment_phase = {
            name: self.prog.NewContinuousVariables(2, f"delta_{name}")
            for name in self.fits if self._segment_domains(name)[0].name in STATE_PHASE_DOMAINS
        }
        for name in self.segment_phase:
            self._add_phase(name)
        self.impulses = {}
        for i, dv in enumerate(self.domains):
            nxt = self.domains[(i + 1) % len(self.domains)]
            self._add_dynamics(dv)
            self._add_collocation(dv)
            self._add_holonomic(dv)
            self._add_outputs(dv, first=self.system.outgoing(self._previous(dv.name)).reset == "impact")
            self._add_contact_forces(dv)
            self._add_clearance(dv)
            self._add_guard(dv)
            self._add_unloading(dv)
            self._add_reset(dv, nxt, periodic=nxt is self.domains[0])
            self._add_torque_jumps(dv, nxt)
            self._add_bounds(dv)
            self._add_cost(dv)
        self.prog.AddBoundingBoxConstraint(0.0, 0.0, self.domains[0].q[0, self.model.index("q_x")])
        self._add_period()
        self._add_bezier_regularization()

    def _constraint(self, f: Differentiable, lower, upper, variables, description: str = ""):
        """A Python constraint whose callable ``scaled_program`` will evaluate directly (``_cost``: a cost)."""
        binding = self.prog.AddConstraint(f, lower, upper, variables, description=description)
        self.differentiable[binding.evaluator()] = f
        return binding

    def _cost(self, f: Differentiable, variables, description: str = ""):
        binding = self.prog.AddCost(f, variables, description=description)
        self.differentiable[binding.evaluator()] = f
        return binding

    # -- variables -------------------------------------------------------------------------------
    def _previous(self, name: str) -> str:
        return self.order[self.order.index(name) - 1]

    def _swing_springs(self, contacts) -> list[str]:
        """Ground-spring joints of the soles with no contact in the domain."""
        loaded = {self.model.plant.GetFrameByName(p).body().name() for p in contacts}
        return [joint for joint, sole in SOLE_OF_SPRING.items() if sole not in loaded]

    def _contact_rows(self, dv: DomainVariables) -> list[tuple[str, str]]:
        return [row for row in dv.rows if row[1] != "lock"]

    def _add_domain(self, name: str) -> DomainVariables:
        prog, n, N = self.prog, self.model.num_positions, self.options.nodes
        contacts = self.system.domain(name).contacts
        springs = self._swing_springs(contacts)
        rows = self.functions.rows(contacts) + [(spring, "lock") for spring in springs]
        new = lambda shape, label: prog.NewContinuousVariables(*shape, f"{label}_{name}")
        return DomainVariables(
            name=name,
            contacts=contacts,
            rows=rows,
            locks=[self.model.index(SPRING_COORDINATE[spring]) for spring in springs],
            q=new((N, n), "q"),
            v=new((N, n), "v"),
            a=new((N, n), "a"),
            u=new((N, 6), "u"),
            lam=new((N, len(rows)), "lam") if rows else np.zeros((N, 0), dtype=object),
            T=prog.NewContinuousVariables(1, f"T_{name}")[0],
            segment=domain_segment(name)[0].name,
            v_hip=prog.NewContinuousVariables(1, f"vhip_{name}") if output_names(name)[0] else np.array([]),
            node_fraction=np.linspace(0.0, 1.0, N),
        )

    # -- eq. (1) ---------------------------------------------------------------------------------
    def _add_dynamics(self, dv: DomainVariables) -> None:
        f = self.functions.dynamics(dv.contacts, U_SCALE, F_SCALE, dv.locks)
        n = self.model.num_positions
        for k in range(self.options.nodes):
            self._constraint(f, np.zeros(n), np.zeros(n), dv.node(k), description=f"dynamics_{dv.name}[{k}]")

    def _add_collocation(self, dv: DomainVariables) -> None:
        """Hermite–Simpson (separated) defects on (q, q̇) and (q̇, q̈), interval by interval."""
        n, K = self.model.num_positions, self.options.intervals
        f = complex_step(_hermite_simpson(n, K))
        # Row j of each block touches component j of the six node vectors and T only.
        pattern = [(b * n + j, c * n + j) for b in (0, 1) for j in range(n) for c in range(6)]
        pattern += [(r, 6 * n) for r in range(2 * n)]
        for j in range(K):
            i, m, e = 2 * j, 2 * j + 1, 2 * j + 2
            for x, xd in ((dv.q, dv.v), (dv.v, dv.a)):
                variables = np.concatenate([x[i], x[m], x[e], xd[i], xd[m], xd[e], [dv.T]])
                binding = self._constraint(f, np.zeros(2 * n), np.zeros(2 * n), variables,
                                           description=f"hermite_simpson_{dv.name}[{j}]")
                binding.evaluator().SetGradientSparsityPattern(pattern)

    def _add_holonomic(self, dv: DomainVariables) -> None:
        """J_h q̈ + J̇_h q̇ = 0 at every node; a swing sole's spring does not move (q̈_s = 0)."""
        for k in range(self.options.nodes):
            self.prog.AddBoundingBoxConstraint(0.0, 0.0, dv.a[k, dv.locks])
        m = len(self._contact_rows(dv))
        if not m:
            return
        f = self.functions.contact_acceleration(dv.contacts)
        for k in range(self.options.nodes):
            self._constraint(f, np.zeros(m), np.zeros(m), np.concatenate([dv.q[k], dv.v[k], dv.a[k]]))

    # -- §III outputs and phase variables ---------------------------------------------------------
    # One phase per Bézier segment: a segment shared by two domains (rts+rhl, lts+lhl) has one
    # τ running over both, so the desired outputs and their rates are continuous across the
    # identity reset between them, wherever its guard falls (the human data's 19 %/19 % split
    # only seeds it). State-based: τ = (δ(q) − δ⁰)/(δᶠ − δ⁰) with (δ⁰, δᶠ) per segment;
    # time-based (rhs, lhs, and lts+lhl): τ = t/T over the segment's domains, t from its start.

    def _segment_domains(self, segment: str) -> list[DomainVariables]:
        return [dv for dv in self.domains if dv.segment == segment]

    def _phase_variables(self, dv: DomainVariables) -> np.ndarray:
        """(δ⁰, δᶠ) of the domain's segment, or the durations of its time-based segment."""
        if dv.segment in self.segment_phase:
            return self.segment_phase[dv.segment]
        return np.array([d.T for d in self._segment_domains(dv.segment)])

    def phase_terms(self, dv: DomainVariables, k: int, q, v, a, params):
        """(s, ṡ, s̈): the segment's Bézier parameter at node k of ``dv`` and its rates, batched
        over the last axis of q, v, a (n, B) and params (``_phase_variables``, each (B,))."""
        if dv.segment in self.segment_phase:
            c = delta_row(self.angles, dv.name)
            d0, d1 = params
            return (c @ q - d0) / (d1 - d0), (c @ v) / (d1 - d0), (c @ a) / (d1 - d0)
        names = [d.name for d in self._segment_domains(dv.segment)]
        i = names.index(dv.name)
        total = sum(params)
        return (sum(params[:i]) + dv.node_fraction[k] * params[i]) / total, 1.0 / total, 0.0 * total

    def domain_phase(self, dv: DomainVariables, value) -> tuple[tuple[float, float], tuple[float, float]]:
        """(phase range, τ range) of a domain at a solution (``value`` maps variables to values):
        the domain's own δ (or time) interval and the part of its segment's τ it covers, the
        per-domain form the controllers use (``controllers.gait``)."""
        params = value(self._phase_variables(dv))
        if dv.segment in self.segment_phase:
            c = delta_row(self.angles, dv.name)
            q = value(dv.q)
            lo, hi = c @ q[0], c @ q[-1]
            return (float(lo), float(hi)), tuple(float((x - params[0]) / (params[1] - params[0])) for x in (lo, hi))
        names = [d.name for d in self._segment_domains(dv.segment)]
        i = names.index(dv.name)
        before, total = sum(params[:i]), sum(params)
        return (float(before), float(before + params[i])), (float(before / total), float((before + params[i]) / total))

    def _output_rows(self, dv: DomainVariables):
        names = output_names(dv.name)[1]
        return names, self.angles.rows(names), [JOINTS.index(n) for n in names]

    def _add_outputs(self, dv: DomainVariables, first: bool) -> None:
        """The outputs on the zero dynamics, as FROST holds them: the stabilized output dynamics
        ÿ₂ + (2/ε) ẏ₂ + y₂/ε² = 0 and ẏ₁ + y₁/ε = 0 at every node, with y = ẏ = 0 at the first
        node for the outputs the domain brings (all after an impact; after an identity reset
        only those the previous domain did not already hold on the same Bézier). ε is the
        output-zeroing controller's (``output_epsilon``), so the nodes are a Hermite–Simpson
        discretization of the very closed loop the stability certificate simulates. Why not
        ÿ₂ = 0 alone: undamped, y drifted between nodes by 0.1 rad on these meshes; why not
        y₂ = 0 at the nodes: the rows are square too, but ẏ₂ is then left to the mesh and reached
        8 rad/s at the nodes, so the gait was not on the zero dynamics it claimed."""
        n, degree = self.model.num_positions, self.options.degree
        names, S, rows = self._output_rows(dv)
        alpha = self.alpha[dv.segment][rows]
        params = self._phase_variables(dv)
        n2, na = len(names), alpha.size

        def unpack(Z):
            q, v, a = Z[:n], Z[n : 2 * n], Z[2 * n : 3 * n]
            return q, v, a, Z[3 * n : 3 * n + na].reshape(n2, degree + 1, -1), Z[3 * n + na :]

        gains = OutputZeroingGains(self.options.output_epsilon)
        kp, kd = gains.k_p, gains.k_d
        for k in range(self.options.nodes):
            def held(Z, k=k):
                q, v, a, al, par = unpack(Z)
                s, sd, sdd = self.phase_terms(dv, k, q, v, a, par)
                slope = bernstein(al, s, 1)
                y, yd = S @ q - bernstein(al, s), S @ v - slope * sd
                ydd = S @ a - bernstein(al, s, 2) * sd**2 - slope * sdd
                return ydd + kd * yd + kp * y

            variables = np.concatenate([dv.q[k], dv.v[k], dv.a[k], alpha.ravel(), params])
            self._constraint(complex_step(held), np.zeros(n2), np.zeros(n2), variables,
                             description=f"outputs_{dv.name}[{k}]")
        previous = set(output_names(self._previous(dv.name))[1])
        fresh = [i for i, name in enumerate(names) if first or name not in previous]
        if fresh:
            def y_and_yd(Z):
                q, v, a, al, par = unpack(Z)
                s, sd, _ = self.phase_terms(dv, 0, q, v, a, par)
                y, yd = S @ q - bernstein(al, s), S @ v - bernstein(al, s, 1) * sd
                return np.vstack([y[fresh], yd[fresh]])

            variables = np.concatenate([dv.q[0], dv.v[0], dv.a[0], alpha.ravel(), params])
            self._constraint(complex_step(y_and_yd), np.zeros(2 * len(fresh)), np.zeros(2 * len(fresh)),
                             variables, description=f"zero_dynamics_entry_{dv.name}")
        if dv.v_hip.size:
            h = hip_velocity_coefficients(self.angles.lengths) @ self.angles.rows(PROSTHESIS_ANGLES)
            self.prog.AddLinearEqualityConstraint(np.append(h, -1.0)[None, :], [0.0], np.append(dv.v[0], dv.v_hip))
            k1 = gains.k
            for k in range(self.options.nodes):
                self.prog.AddLinearEqualityConstraint(np.concatenate([h, k1 * h, [-k1]])[None, :], [0.0],
                                                      np.concatenate([dv.a[k], dv.v[k], dv.v_hip]))

    def human_phase_span(self, segment: str) -> float:
        """δᶠ − δ⁰ of the human data over the segment, torso upright (θ̄_By = θ_rh): the scale
        of the segment's phase; a much smaller span would make τ, and the outputs' derivatives,
        arbitrarily sensitive to the state."""
        fit = self.fits[segment]
        dv = self._segment_domains(segment)[0]
        c = delta_row(self.angles, dv.name)
        q0, q1 = (self._joint_configuration(fit.bezier.value(s)) for s in (0.0, 1.0))
        return float(c @ (q1 - q0))

    def min_phase_span(self, segment: str) -> float:
        o = self.options
        return max(o.min_phase_span_fraction * self.human_phase_span(segment), o.min_phase_span)

    def _joint_configuration(self, angles: np.ndarray) -> np.ndarray:
        q = np.zeros(self.model.num_positions)
        q[[self.model.index(name) for name in JOINTS]] = angles
        return q

    def _add_phase(self, segment: str) -> None:
        """δ(q) spans [δ⁰, δᶠ] over the segment's domains and increases from node to node."""
        domains = self._segment_domains(segment)
        d0, d1 = self.segment_phase[segment]
        last = self.options.nodes - 1
        for dv, k, bound in ((domains[0], 0, d0), (domains[-1], last, d1)):
            c = delta_row(self.angles, dv.name)
            self.prog.AddLinearEqualityConstraint(np.append(c, -1.0)[None, :], [0.0], np.append(dv.q[k], bound))
        span = self.min_phase_span(segment)
        self.prog.AddLinearConstraint(np.array([[-1.0, 1.0]]), [span], [np.inf], np.array([d0, d1]))
        step = self.options.min_phase_increase / (last * len(domains))
        for dv in domains:
            c = delta_row(self.angles, dv.name)
            for k in range(last):
                self.prog.AddLinearConstraint(np.concatenate([-c, c])[None, :], [step], [np.inf],
                                              np.concatenate([dv.q[k], dv.q[k + 1]]))

    # -- contact -----------------------------------------------------------------------------------
    def _friction_rows(self, rows) -> list[tuple[list[int], list[int]]]:
        """Per sole: (indices of its x rows, indices of its z rows)."""
        soles: dict[str, tuple[list[int], list[int]]] = {}
        for i, (point, axis) in enumerate(rows):
            body = self.model.plant.GetFrameByName(point).body().name()
            soles.setdefault(body, ([], []))[axis == "z"].append(i)
        return list(soles.values())

    def _add_cone(self, forces: np.ndarray, rows) -> None:
        """Normal components ≥ 0 and |Σλ_x| ≤ μ Σλ_z per sole (linear)."""
        mu = FRICTION_COEFFICIENT
        for xs, zs in self._friction_rows(rows):
            self.prog.AddBoundingBoxConstraint(0.0, np.inf, forces[zs])
            for sign in (1.0, -1.0):
                coeffs = np.concatenate([sign * np.ones(len(xs)), mu * np.ones(len(zs))])
                self.prog.AddLinearConstraint(coeffs[None, :], [0.0], [np.inf], np.concatenate([forces[xs], forces[zs]]))

    def _add_contact_forces(self, dv: DomainVariables) -> None:
        """Friction cones, and every contact point loaded with at least f·m·g at every node
        (f = ``min_normal_force_fraction``) but those that leave at the domain's end
        (``_add_unloading``).
        Why: the optimum otherwise lets a point's load dip to a few newtons mid-domain (the
        struck heel 60 ms into rhs), and on compliant ground the point then lifts off."""
        rows = self._contact_rows(dv)
        for k in range(self.options.nodes):
            self._add_cone(dv.lam[k, : len(rows)], rows)
        leaving = self._leaving(dv)
        loaded = [i for i, (point, axis) in enumerate(rows) if axis == "z" and point not in leaving]
        floor = self.options.min_normal_force_fraction * self.model.total_mass() * GRAVITY / F_SCALE
        self.prog.AddBoundingBoxConstraint(floor, np.inf, dv.lam[:, loaded])

    def _add_clearance(self, dv: DomainVariables) -> None:
        """Every point not in contact stays above the ground, and the points of a swinging sole
        (no contact in this domain or, for a swing's second domain, the previous one) above the
        envelope c·sin(πs), s ∈ [0, 1] the node's place in the swing's two domains (rts+rhl,
        lts+lhl; by node, not time) and c = ``swing_clearance_m``. Why: with zero clearance the
        optimum scuffs the toe along the ground mid-swing; the exact hybrid model has no guard
        there and does not notice, but a contact simulation trips on it (as a person would)."""
        free = [p for p in CONTACT_POINTS if p not in dv.contacts]
        floor = np.zeros((self.options.nodes, len(free)))
        swing = self._swing_half(dv)
        if swing is not None:
            s = (swing + dv.node_fraction) / 2.0
            sole = self.model.plant.GetFrameByName
            swinging = [all(sole(c).body() != sole(p).body() for c in dv.contacts) for p in free]
            floor[:, swinging] = self.options.swing_clearance_m * np.sin(np.pi * s)[:, None]
        f = self.functions.heights(free)
        # At a height guard's last node the struck point's row repeats the guard's equality
        # (``_add_guard``), a dependent active row. Left out, it cost IPOPT iterations (subject 1's
        # last stage 246 → 475, subject 2's 173 → 245; docs/findings.md §3), so it stays.
        for k in range(self.options.nodes):
            self._constraint(f, floor[k], np.full(len(free), np.inf), dv.q[k],
                             description=f"clearance_{dv.name}[{k}]")

    def _swing_half(self, dv: DomainVariables) -> int | None:
        """0 or 1: which of its swing's two domains ``dv`` is (the first has a sole that the
        previous domain had on the ground); None if no sole swings."""
        soles = {self.model.plant.GetFrameByName(p).body().name() for p in CONTACT_POINTS}
        on = {self.model.plant.GetFrameByName(p).body().name() for p in dv.contacts}
        if soles <= on:
            return None
        before = {self.model.plant.GetFrameByName(p).body().name()
                  for p in self.system.domain(self._previous(dv.name)).contacts}
        return 0 if (soles - on) & before else 1

    def _add_guard(self, dv: DomainVariables) -> None:
        """The domain ends on its guard: the striking point's height is zero at the last node
        (a lifting contact's load is zero there: ``_add_unloading``). A heel strike moves down at
        ``strike_speed_mps`` or faster, so it is a crossing. Not a toe strike: it releases the
        trailing toe, and any impulse at the front foot pushes that toe into the ground — every
        positive speed was locally infeasible, and the optimum lands the toe tangentially
        (``hybrid_model``: on the exact model those strikes come on the clock)."""
        guard = self.system.outgoing(dv.name).guard
        if guard.kind != "height":
            return
        last = self.options.nodes - 1
        self._constraint(self.functions.heights([guard.point]), [0.0], [0.0], dv.q[last],
                         description=f"guard_{dv.name}")
        if not self._leaving(dv):
            self._constraint(self.functions.vertical_velocity(guard.point), [-np.inf],
                             [-self.options.strike_speed_mps], np.concatenate([dv.q[last], dv.v[last]]),
                             description=f"strike_speed_{dv.name}")

    def _add_unloading(self, dv: DomainVariables) -> None:
        """Every contact that leaves at the domain's end — the one a force guard lifts, or the
        one a strike releases (rhs, lhs: the trailing toe) — carries at least the falling margin
        f·m·g·(1 − s) before the last node (f = ``lift_force_fraction``, s the node's place in
        the domain): its load comes down, it does not dip to zero early. A lifted contact
        carries nothing at the last node (its guard). A released toe may: the strike takes its
        load; holding it to zero there too was locally infeasible (docs/findings.md §3)."""
        last = self.options.nodes - 1
        weight = self.model.total_mass() * GRAVITY / F_SCALE
        margin = self.options.lift_force_fraction * weight * (1.0 - dv.node_fraction[:last])
        guard = self.system.outgoing(dv.name).guard
        for point in self._leaving(dv):
            load = dv.lam[:, dv.rows.index((point, "z"))]
            self.prog.AddBoundingBoxConstraint(margin, np.full(last, np.inf), load[:last])
            if guard.kind == "normal_force":
                self.prog.AddBoundingBoxConstraint(0.0, 0.0, load[last])

    def _leaving(self, dv: DomainVariables) -> list[str]:
        """The contacts of ``dv`` not in the next domain (lifted by a force guard or released by
        a strike); for a two-point sole, the point that carries the z row."""
        following = self.system.domain(self.system.outgoing(dv.name).target).contacts
        return [p for p in dv.contacts if p not in following and (p, "z") in dv.rows]

    def _add_reset(self, dv: DomainVariables, nxt: DomainVariables, periodic: bool) -> None:
        """Δ_e between the last node of v and the first of v⁺; the cycle closes up to the
        forward progression q_x."""
        last, n, prog = self.options.nodes - 1, self.model.num_positions, self.prog
        keep = [i for i in range(n) if not (periodic and i == self.model.index("q_x"))]
        self._equal(nxt.q[0, keep], dv.q[last, keep])
        edge = self.system.outgoing(dv.name)
        released = [i for i in nxt.locks if i not in dv.locks]  # a sole leaving the ground is unloaded
        prog.AddBoundingBoxConstraint(0.0, 0.0, dv.q[last, released])
        if edge.reset == "identity":
            self._equal(nxt.v[0], dv.v[last])
            prog.AddBoundingBoxConstraint(0.0, 0.0, dv.v[last, released])
            return
        rows = nxt.rows
        impulse = prog.NewContinuousVariables(len(rows), f"Lambda_{dv.name}_{nxt.name}")
        self.impulses[dv.name] = impulse
        f = self.functions.impact(nxt.contacts, IMPULSE_SCALE, nxt.locks)
        self._constraint(f, np.zeros(n + len(rows)), np.zeros(n + len(rows)),
                         np.concatenate([nxt.q[0], dv.v[last], nxt.v[0], impulse]),
                         description=f"impact_{dv.name}_{nxt.name}")
        self._add_cone(impulse[: len(self._contact_rows(nxt))], self._contact_rows(nxt))
        for point in (p for p in dv.contacts if p not in nxt.contacts):  # released by the impact
            self._constraint(self.functions.vertical_velocity(point), [0.0], [np.inf],
                             np.concatenate([nxt.q[0], nxt.v[0]]))

    def _add_torque_jumps(self, dv: DomainVariables, nxt: DomainVariables) -> None:
        """|u(first node of v⁺) − u(last node of v)| ≤ ``max_torque_jump_nm`` for every actuator.
        Why: a prosthesis switches its law at its own estimate of the domain switch, and where the
        gait's torque jumps there (the 8-interval gaits of ``examples/gaits``: up to 158 N·m at the
        prosthesis knee) a timing error is a torque error of that size for as long as it lasts
        (docs/findings.md §6).
        The paper has no such constraint; None (the default, the shipped gaits) leaves it out."""
        bound = self.options.max_torque_jump_nm
        if bound is None:
            return
        n, eye = dv.u.shape[1], np.eye(dv.u.shape[1])
        self.prog.AddLinearConstraint(np.hstack([eye, -eye]), np.full(n, -bound / U_SCALE), np.full(n, bound / U_SCALE),
                                      np.concatenate([nxt.u[0], dv.u[self.options.nodes - 1]]))

    def _equal(self, a: np.ndarray, b: np.ndarray) -> None:
        eye = np.eye(len(a))
        self.prog.AddLinearEqualityConstraint(np.hstack([eye, -eye]), np.zeros(len(a)), np.concatenate([a, b]))

    # -- bounds and cost -------------------------------------------------------------------------
    def _add_bounds(self, dv: DomainVariables) -> None:
        plant = self.model.plant
        lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
        effort = self.model.effort_limits() / U_SCALE
        for k in range(self.options.nodes):
            self.prog.AddBoundingBoxConstraint(lower, upper, dv.q[k])
            self.prog.AddBoundingBoxConstraint(-effort, effort, dv.u[k])
        low, high = self.options.duration_bounds
        nominal = self.nominal_duration(dv.name)
        self.prog.AddBoundingBoxConstraint(low * nominal, high * nominal, dv.T)

    def _add_period(self) -> None:
        """The stride lasts ``period_bounds`` × ``stride_time``. Why: the cost is a quadrature
        over normalized time (``_add_cost``), so nothing else sets the pace; left free, the
        strides came out 1.5–1.9 s against the data's 1.1 s. The default (0.5, 2) is what the
        duration bounds imply anyway: a tighter pace moved the shipped gaits too far for one
        warm-started SNOPT solve (docs/findings.md §3)."""
        low, high = self.options.period_bounds
        durations = np.array([dv.T for dv in self.domains])
        self.prog.AddLinearConstraint(np.ones((1, len(durations))), [low * self.stride_time()],
                                      [high * self.stride_time()], durations)

    def nominal_duration(self, name: str) -> float:
        """The human data's share of the stride for this domain (§III: 12/19/19/12/19/19 %)."""
        from hzd_drake.human_data import DOMAIN_PERCENT

        start, end = DOMAIN_PERCENT[name]
        return (end - start) / 100.0 * self.stride_time()

    def stride_time(self) -> float:
        """Given, or Froude-scaled from a 1.12 s stride at 0.93 m hip height (Winter's data)."""
        if self.options.stride_time_s is not None:
            return self.options.stride_time_s
        from hzd_drake.body import body_plan

        return 1.12 * np.sqrt(body_plan(self.subject).dimensions["hip_height_m"] / 0.93)

    def _add_bezier_regularization(self) -> None:
        """Each joint's Bézier stays within the joint's range (a Bézier lies in the hull of its
        coefficients) and near the human fit: between the collocation nodes nothing else holds
        the coefficients, and a wild α would make the outputs' derivatives explode."""
        plant = self.model.plant
        lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
        joints = [self.model.index(name) for name in JOINTS]
        weight = 2.0 * self.options.alpha_weight / self.options.angle_sigma_rad**2
        for name, alpha in self.alpha.items():
            for row, i in enumerate(joints):
                self.prog.AddBoundingBoxConstraint(lower[i], upper[i], alpha[row])
            human = self.fits[name].alpha.ravel()
            self.prog.AddQuadraticErrorCost(weight / 2.0 * np.eye(human.size), human, alpha.ravel())

    def _add_cost(self, dv: DomainVariables) -> None:
        """Simpson's rule of ∫ Σ((θᵢ − B(α^H, τ))/σ)² + |u/u_ref|² over each domain's normalized
        time s ∈ [0, 1], weighted by the domain's human-data duration (§III, node by node).
        Why not dt: the domain durations are decision variables, and ∫ dt rewards a short
        domain for being short — from the seed, the solver drove most domains to their lower
        duration bound (strides of 0.84–0.96 s against the data's 1.12–1.16 s)."""
        o, n = self.options, self.model.num_positions
        human = self.fits[dv.segment].alpha
        S = self.angles.rows(JOINTS)
        u_weight = (U_SCALE / o.torque_reference_nm) ** 2
        params = self._phase_variables(dv)
        h = self.nominal_duration(dv.name) / o.intervals
        for k in range(o.nodes):
            weight = h * (1.0 if k in (0, o.nodes - 1) else (4.0 if k % 2 else 2.0)) / 6.0

            def cost(Z, k=k, weight=weight):
                q, u, rest = Z[:n], Z[n : n + 6], Z[n + 6 :]
                s = self.phase_terms(dv, k, q, q, q, rest)[0]
                error = (S @ q - bernstein(human, s)) / o.angle_sigma_rad
                return (weight * ((error**2).sum(0) + u_weight * (u**2).sum(0)))[None, :]

            self._cost(complex_step(cost, scalar=True), np.concatenate([dv.q[k], dv.u[k], params]),
                       description=f"cost_{dv.name}[{k}]")
