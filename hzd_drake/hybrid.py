"""The multi-domain hybrid control system of paper §II as data: the tuple
(Γ, D, U, S, Δ, FG) with Γ = (V, E) a directed cycle (DESIGN §4).

A ``Domain`` is a vertex v (its contact set fixes the holonomic constraints of eq. (1)), an
``Edge`` e = {v → v⁺} carries its guard S_e and the kind of its reset map Δ_e. The numbers —
constrained dynamics, guard values, impact maps — are in ``domain_dynamics``; this module only
says which domains exist and how they connect, and checks that the description is consistent.

A user declares another walk (say a two-domain flat-foot gait) by building ``Domain`` and
``Edge`` objects and passing them to ``HybridSystem``; nothing here needs to change.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from hzd_drake.model import CONTACT_POINTS, HUMAN_ACTUATORS, PROSTHESIS_ACTUATORS
from hzd_drake.outputs import output_names
from hzd_drake.phase import TIME_PHASE_DOMAINS

ACTUATORS = HUMAN_ACTUATORS + PROSTHESIS_ACTUATORS
GUARD_KINDS = ("height", "normal_force")
RESET_KINDS = ("impact", "identity")
GUARD_RESET = {"height": "impact", "normal_force": "identity"}
"""A point reaching the ground strikes it (plastic impact); a contact whose normal force
vanishes releases without a velocity jump."""


class HybridSystemError(ValueError):
    """The hybrid system's description is inconsistent (paper §II requirements)."""


@dataclass(frozen=True)
class Domain:
    """A vertex v of Γ: its contact points and actuated inputs (B_v, u_v of eq. (1)), and, as
    plain data for the output and gait modules, the names of its outputs and phase variable (§III).

    ``contacts`` is ordered: of two points on one rigid sole, the first-listed carries (x, z)
    rows in J_h and the second only its z row (see ``domain_dynamics.constraint_rows``).
    """

    name: str
    contacts: tuple[str, ...]
    actuated: tuple[str, ...] = ACTUATORS
    outputs: tuple[str, ...] = ()
    phase_variable: str = ""
    locked: tuple[str, ...] = ()  # ground-spring coordinates held at rest (``six_domain_walk``)


@dataclass(frozen=True)
class Guard:
    """S_e: ``height`` — the named point's height above the ground crosses zero (strike);
    ``normal_force`` — the named contact's normal force λ_z crosses zero (lift)."""

    kind: str
    point: str

    def describe(self) -> str:
        return f"{self.kind}({self.point}) = 0"


@dataclass(frozen=True)
class Edge:
    """e = {source → target} with guard S_e and reset Δ_e (``impact`` | ``identity``)."""

    source: str
    target: str
    guard: Guard
    reset: str


class HybridSystem:
    """A validated directed cycle of domains (paper §II): every domain has exactly one outgoing
    edge, following the edges from any domain visits all of them and returns, and each edge's
    guard and reset agree with how the contact set changes."""

    def __init__(self, domains, edges, points=CONTACT_POINTS):
        self.domains = tuple(domains)
        self.edges = tuple(edges)
        self.points = tuple(points)
        self._by_name = {d.name: d for d in self.domains}
        self._check_domains()
        self._out = self._check_edges()
        self._check_cycle()

    # -- queries -------------------------------------------------------------------------------
    def domain(self, name: str) -> Domain:
        return self._by_name[name]

    def index(self, name: str) -> int:
        return [d.name for d in self.domains].index(name)

    def outgoing(self, name: str) -> Edge:
        """The unique edge leaving domain ``name``."""
        return self._out[name]

    def cycle(self, start: str | None = None) -> list[str]:
        """Domain names in cycle order from ``start`` (default: the first domain)."""
        order = [start or self.domains[0].name]
        while len(order) < len(self.domains):
            order.append(self._out[order[-1]].target)
        return order

    # -- validation ----------------------------------------------------------------------------
    def _check_domains(self) -> None:
        if not self.domains:
            raise HybridSystemError("a hybrid system needs at least one domain")
        if len(self._by_name) != len(self.domains):
            raise HybridSystemError(f"domain names must be unique, got {[d.name for d in self.domains]}")
        for d in self.domains:
            unknown = set(d.contacts) - set(self.points)
            if unknown or len(set(d.contacts)) != len(d.contacts):
                raise HybridSystemError(
                    f"domain {d.name!r}: contacts {d.contacts} must be distinct points of {self.points}"
                )
            if set(d.actuated) - set(ACTUATORS):
                raise HybridSystemError(f"domain {d.name!r}: actuated {d.actuated} not all in {ACTUATORS}")

    def _check_edges(self) -> dict[str, Edge]:
        out: dict[str, Edge] = {}
        for e in self.edges:
            for end in (e.source, e.target):
                if end not in self._by_name:
                    raise HybridSystemError(f"edge {e.source}->{e.target}: unknown domain {end!r}")
            if e.source in out:
                raise HybridSystemError(f"domain {e.source!r} has more than one outgoing edge")
            out[e.source] = e
            _check_edge(e, self._by_name[e.source], self._by_name[e.target], self.points)
        missing = [d.name for d in self.domains if d.name not in out]
        if missing:
            raise HybridSystemError(f"domains without an outgoing edge: {missing}")
        return out

    def _check_cycle(self) -> None:
        start = self.domains[0].name
        seen, name = [start], self._out[start].target
        while name != start:
            if name in seen:
                raise HybridSystemError(f"edges do not form one directed cycle: {seen + [name]}")
            seen.append(name)
            name = self._out[name].target
        if len(seen) != len(self.domains):
            rest = sorted(set(self._by_name) - set(seen))
            raise HybridSystemError(f"edges do not form one directed cycle: {seen} leaves out {rest}")


def _check_edge(e: Edge, source: Domain, target: Domain, points) -> None:
    """Guard and reset must match the change of contact set along ``e``: a strike adds the
    guard's point (other new points strike with it, e.g. a flat foot), a lift removes the
    guard's contact and adds none. Contacts may be released at a strike (rts: lt leaves)."""
    name = f"edge {e.source}->{e.target}"
    if e.guard.kind not in GUARD_KINDS or e.reset not in RESET_KINDS:
        raise HybridSystemError(f"{name}: guard kind must be in {GUARD_KINDS}, reset in {RESET_KINDS}")
    if e.guard.point not in points:
        raise HybridSystemError(f"{name}: guard point {e.guard.point!r} not in {points}")
    if e.reset != GUARD_RESET[e.guard.kind]:
        raise HybridSystemError(f"{name}: a {e.guard.kind} guard needs reset {GUARD_RESET[e.guard.kind]!r}")
    new = set(target.contacts) - set(source.contacts)
    p = e.guard.point
    if e.guard.kind == "height" and p not in new:
        raise HybridSystemError(
            f"{name}: height({p}) must strike a point that is not yet in contact and is in the target's "
            f"contacts; {source.name} has {source.contacts}, {target.name} has {target.contacts}"
        )
    if e.guard.kind == "normal_force" and (p not in source.contacts or p in target.contacts or new):
        raise HybridSystemError(
            f"{name}: normal_force({p}) must release a contact of {source.name} {source.contacts} "
            f"and add none; {target.name} has {target.contacts}"
        )


def _outputs(domain: str) -> tuple[str, ...]:
    """The domain's outputs of §III, relative degree 1 first (``outputs.output_names``)."""
    velocity, position = output_names(domain)
    return velocity + position


SOLE_SPRINGS = {"r": "q_rs", "l": "q_ls"}  # contact points r*, l* and their sole's ground spring


def six_domain_walk(lock_swing_springs: bool = False) -> HybridSystem:
    """The paper's six-domain cycle rhs → rts → rhl → lhs → lts → lhl → rhs (§II, Fig. 2),
    with the contact sets of DESIGN §4; phase variables δ_v of §III, time-based in rhs, lhs, lts and
    lhl (``phase.TIME_PHASE_DOMAINS``; the paper has rhs and lhs state-based: ``phase`` docstring says why).

    ``lock_swing_springs``: a sole with no contact has its ground spring held at rest (one more
    constraint row; its impact stops it), as the gait NLP holds it (``collocation`` docstring).
    The certificate's default (``stability``): with it the shipped 16-interval gaits are fixed
    points to 2.9·10⁻⁵ and 6.5·10⁻⁵; with the free springs to 7.3·10⁻⁴ and 3.9·10⁻⁴
    (docs/findings.md §3)."""
    contacts = {"rhs": ("rh", "lt"), "rts": ("rh", "rt"), "rhl": ("rt",), "lhs": ("rt", "lh"), "lts": ("lh", "lt"),
                "lhl": ("lt",)}
    domains = tuple(Domain(name, points, outputs=_outputs(name),
                           phase_variable="time" if name in TIME_PHASE_DOMAINS else "socket_linearized_hip_position")
                    for name, points in contacts.items())
    edges = (
        Edge("rhs", "rts", Guard("height", "rt"), "impact"),
        Edge("rts", "rhl", Guard("normal_force", "rh"), "identity"),
        Edge("rhl", "lhs", Guard("height", "lh"), "impact"),
        Edge("lhs", "lts", Guard("height", "lt"), "impact"),
        Edge("lts", "lhl", Guard("normal_force", "lh"), "identity"),
        Edge("lhl", "rhs", Guard("height", "rh"), "impact"),
    )
    if lock_swing_springs:
        domains = tuple(replace(d, locked=tuple(spring for side, spring in SOLE_SPRINGS.items()
                                                if not any(c.startswith(side) for c in d.contacts)))
                        for d in domains)
    return HybridSystem(domains, edges)


def describe_hybrid(system: HybridSystem) -> dict:
    """JSON-ready structure for ``hzd-drake describe --json`` (DESIGN §6)."""
    return {
        "domains": [
            {
                "name": d.name,
                "contacts": list(d.contacts),
                "actuated": list(d.actuated),
                "outputs": list(d.outputs),
                "phase_variable": d.phase_variable,
            }
            for d in system.domains
        ],
        "edges": [
            {
                "from": e.source,
                "to": e.target,
                "guard": {"kind": e.guard.kind, "point": e.guard.point, "text": e.guard.describe()},
                "reset": e.reset,
            }
            for e in system.edges
        ],
    }
