"""Guard/reset logic of the six-domain hybrid system (paper §II, Fig. 2; DESIGN §4) as
discrete-time Systems that decide which domain the walker is in.

Both trackers share one core: each tick they *propose* a domain — when the current domain's
guard holds or what they observe contradicts the current domain, the next domain in cycle
order that fits the observation (normally the successor) — and switch only after the proposal
persisted for ``debounce_s`` and the current domain lasted ``min_dwell_s`` (plus hysteresis on
every force threshold), so a chattering contact does not make them chatter. The proposal looks
at most ``MAX_AHEAD`` = 2 domains ahead: a flat-foot strike skips one domain, nothing in
walking skips more, and a contact set that matches only a domain further on is a bounce, not a
step. (On the compliant station a struck heel bounces for a few ms: searching the whole cycle
turned that into a jump four domains ahead, one behind in effect, and the prosthesis's phase
with it.) A switch to anything but the successor is counted on the ``anomalies`` port (a
skipped or out-of-order domain is reported, not hidden). Phase bookkeeping: the time the
current domain was entered.

* ``TrueDomainTracker``: from the plant's per-point contact forces; the guards are the hybrid
  system's own (a ``height`` guard: the point's normal force rises above ``on_n``; a
  ``normal_force`` guard: it falls below ``off_n``). For the human controller in simulation.
* ``ProsthesisDomainTracker``: from the prosthesis's own insole only (heel and toe loads from
  F_gz and M_gy). Its foot sees rhs (heel), rts (heel + toe), rhl (toe) and the swing (nothing)
  directly; the two contralateral events it cannot sense are inferred:
  - rhl → lhs, the LEFT heel strike: the human's weight moves to the left leg, so the insole
    load falls; the guard is F_gz < ``unload_fraction`` × its peak of this stance. It fires
    some tens of ms after the true strike (the unloading takes time, and the insole's moving
    average adds (N−1)/2 scans).
  - lts → lhl, the left heel lift, happens while the prosthesis swings and leaves no trace in
    its sensors; the guard is time: ``lts_fraction`` of the last measured stride (time between
    its own successive foot strikes) after its toe-off. The controller's outputs share one
    time-based Bézier over lts + lhl (DESIGN §4), so this boundary is only bookkeeping.
  The thigh IMU was considered for both and not used: no thigh-angle or thigh-rate event marks
  either contralateral event independently of the speed the human chooses. ``thigh_phase``
  reads the whole stride's phase from the thigh's (pitch, rate) loop instead, with a pace
  estimate: an option of the closed loop, not the paper's contact-based domain.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from hzd_drake import ports
from hzd_drake.hybrid import HybridSystem, six_domain_walk
from hzd_drake.model import CONTACT_POINTS, Model
from hzd_drake.sensors import INSOLE_JOINT, ProsthesisTrackerConfig, TrueTrackerConfig

DOMAIN_TIME = "prosthesis_domain_time"
"""[t]: simulation (or loop) time at which the tracker entered its current domain, s."""
DOMAIN_ANOMALIES = "prosthesis_domain_anomalies"
"""[n]: number of switches so far that did not go to the cycle successor."""
CONTACT_FORCES = "contact_forces"
"""Truth: [f_x, f_z] of the ground on each of rh, rt, lh, lt (N), 8 numbers."""
TRUE_DOMAIN = "true_domain"
_TOLERANCE_S = 1e-9  # periods are not exact in floating point
MAX_AHEAD = 2  # how far ahead in the cycle a proposal may look (module docstring)


class _DomainTracker(LeafSystem):
    """The shared core. Subclasses name extra state slots in ``EXTRA`` and implement
    ``_observe`` (read inputs, update their slots, return an observation), ``_guard`` and
    ``_matches``; ``_on_enter`` may update bookkeeping on a switch."""

    EXTRA: tuple[str, ...] = ()

    def __init__(self, system: HybridSystem, period_s: float, debounce_s: float, min_dwell_s: float,
                 initial_domain: str, port_names: tuple[str, str, str]):
        super().__init__()
        self.hybrid = system
        self.names = tuple(system.cycle())
        self.debounce_s, self.min_dwell_s = debounce_s, min_dwell_s
        self.initial = self.names.index(initial_domain)
        slots = ("domain", "entered", "anomalies", "pending", "pending_since") + self.EXTRA
        self.slot = {name: i for i, name in enumerate(slots)}
        self.DeclareDiscreteState(len(slots))
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        for name, slot in zip(port_names, ("domain", "entered", "anomalies")):
            self.DeclareVectorOutputPort(name, 1, self._reader(slot), {self.xd_ticket()})

    def _reader(self, slot: str):
        i = self.slot[slot]
        return lambda context, out: out.SetFromVector([context.get_discrete_state_vector()[i]])

    def successor(self, d: int) -> int:
        return (d + 1) % len(self.names)

    # -- the core -------------------------------------------------------------------------------
    def _initialize(self, context, discrete_state):
        s = np.zeros(len(self.slot))
        s[self.slot["domain"]] = self.initial
        s[self.slot["pending"]] = -1
        self._initial_extra(s)
        discrete_state.set_value(s)

    def _update(self, context, discrete_state):
        s = context.get_discrete_state_vector().CopyToVector()
        t = context.get_time()
        current = int(s[self.slot["domain"]])
        observation = self._observe(context, s, current)
        proposal = self._propose(current, observation, s, t)
        if proposal == current:
            s[self.slot["pending"]] = -1
        elif proposal != s[self.slot["pending"]]:
            s[self.slot["pending"]], s[self.slot["pending_since"]] = proposal, t
        elif (t - s[self.slot["pending_since"]] >= self.debounce_s - _TOLERANCE_S
              and t - s[self.slot["entered"]] >= self.min_dwell_s - _TOLERANCE_S):
            self._enter(s, current, proposal, t)
        discrete_state.set_value(s)

    def _propose(self, d: int, observation, s, t) -> int:
        """The first of the ``MAX_AHEAD`` domains after ``d`` that fits the observation, when
        the guard of ``d`` holds (normally the successor; a flat-foot strike skips a domain) or
        the observation contradicts ``d``; else ``d``. A guard whose observation fits none of
        them (a transient contact set) still moves to the successor; a contradiction that fits
        none of them (a bounce) keeps ``d``."""
        guard = self._guard(d, observation, s, t)
        if guard or not self._matches(d, observation):
            for k in range(1, MAX_AHEAD + 1):
                e = (d + k) % len(self.names)
                if self._matches(e, observation):
                    return e
        return self.successor(d) if guard else d

    def _enter(self, s, old: int, new: int, t: float) -> None:
        if new != self.successor(old):
            s[self.slot["anomalies"]] += 1
        s[self.slot["domain"]], s[self.slot["entered"]], s[self.slot["pending"]] = new, t, -1
        self._on_enter(s, old, new, t)

    # -- hooks ------------------------------------------------------------------------------------
    def _initial_extra(self, s) -> None:
        pass

    def _on_enter(self, s, old: int, new: int, t: float) -> None:
        pass

    def _observe(self, context, s, current: int):
        raise NotImplementedError

    def _guard(self, d: int, observation, s, t) -> bool:
        raise NotImplementedError

    def _matches(self, d: int, observation) -> bool:
        raise NotImplementedError


def _hysteresis(loaded: bool, force: float, on: float, off: float) -> bool:
    return force > on if not loaded else force >= off


class TrueDomainTracker(_DomainTracker):
    """Ground truth from the plant: input ``contact_forces`` ([f_x, f_z] per point in
    ``CONTACT_POINTS`` order); outputs ``true_domain``, ``true_domain_time``,
    ``true_domain_anomalies``. The observation is the set of points in contact."""

    EXTRA = CONTACT_POINTS

    def __init__(self, config: TrueTrackerConfig, initial_domain: str = "rhs", system: HybridSystem | None = None):
        self.config = config
        super().__init__(system or six_domain_walk(), config.period_s, config.debounce_s, config.min_dwell_s,
                         initial_domain, (TRUE_DOMAIN, f"{TRUE_DOMAIN}_time", f"{TRUE_DOMAIN}_anomalies"))
        self._forces = self.DeclareVectorInputPort(CONTACT_FORCES, 2 * len(CONTACT_POINTS))

    def _initial_extra(self, s):
        for p in self.hybrid.domain(self.names[self.initial]).contacts:
            s[self.slot[p]] = 1.0

    def _observe(self, context, s, current):
        fz = self._forces.Eval(context)[1::2]
        for p, f in zip(CONTACT_POINTS, fz):
            s[self.slot[p]] = _hysteresis(bool(s[self.slot[p]]), f, self.config.on_n, self.config.off_n)
        return frozenset(p for p in CONTACT_POINTS if s[self.slot[p]])

    def _guard(self, d, contacts, s, t):
        guard = self.hybrid.outgoing(self.names[d]).guard
        return (guard.point in contacts) == (guard.kind == "height")

    def _matches(self, d, contacts):
        return contacts == frozenset(self.hybrid.domain(self.names[d]).contacts)


FOOT = {"rhs": (1, 0), "rts": (1, 1), "rhl": (0, 1), "lhs": (0, 1), "lts": (0, 0), "lhl": (0, 0)}
"""What the prosthesis foot feels in each domain: (heel loaded, toe loaded)."""
STANCE = ("rhs", "rts", "rhl")


def heel_toe_loads(insole: np.ndarray, x_heel: float, x_toe: float) -> tuple[float, float]:
    """Split the insole's (F_gz, M_gy) into vertical heel and toe loads at the sole's contact
    points x_heel < 0 < x_toe (forward of the insole point): F = F_h + F_t, M = x_h F_h + x_t F_t
    (M about −y). Horizontal forces add a small moment (sole thickness × f_x) that this ignores."""
    force, moment = insole
    toe = (moment - x_heel * force) / (x_toe - x_heel)
    return force - toe, toe


class ProsthesisDomainTracker(_DomainTracker):
    """The prosthesis's own domain estimate (see the module docstring for what it infers and
    how): input ``insole``; outputs ``prosthesis_domain``, ``prosthesis_domain_time``,
    ``prosthesis_domain_anomalies``. ``model`` gives the heel and toe positions on the sole."""

    EXTRA = ("heel", "toe", "peak", "last_strike", "stride")

    def __init__(self, model: Model, config: ProsthesisTrackerConfig, initial_domain: str = "rhs"):
        self.config = config
        self.x_heel, self.x_toe = (_sole_point_x(model, p) for p in ("rh", "rt"))
        system = six_domain_walk()
        if tuple(system.cycle()) != ports.DOMAIN_NAMES:
            raise ValueError(f"the hybrid cycle {system.cycle()} is not ports.DOMAIN_NAMES {ports.DOMAIN_NAMES}")
        super().__init__(system, config.period_s, config.debounce_s, config.min_dwell_s, initial_domain,
                         (ports.DOMAIN, DOMAIN_TIME, DOMAIN_ANOMALIES))
        self._insole = self.DeclareVectorInputPort(ports.INSOLE, ports.INSOLE_SIZE)
        self._guards = {
            "rhs": lambda foot, force, s, t: foot[1],
            "rts": lambda foot, force, s, t: not foot[0],
            "rhl": lambda foot, force, s, t: force < self.config.unload_fraction * s[self.slot["peak"]],
            "lhs": lambda foot, force, s, t: not (foot[0] or foot[1]),
            "lts": lambda foot, force, s, t: t - s[self.slot["entered"]]
            >= self.config.lts_fraction * s[self.slot["stride"]],
            "lhl": lambda foot, force, s, t: foot[0],
        }

    def _initial_extra(self, s):
        s[self.slot["heel"]], s[self.slot["toe"]] = FOOT[self.names[self.initial]]
        s[self.slot["last_strike"]] = -1.0
        s[self.slot["stride"]] = self.config.nominal_stride_s

    def _observe(self, context, s, current):
        insole = self._insole.Eval(context)
        loads = heel_toe_loads(insole, self.x_heel, self.x_toe)
        for slot, load in zip(("heel", "toe"), loads):
            s[self.slot[slot]] = _hysteresis(bool(s[self.slot[slot]]), load, self.config.on_n, self.config.off_n)
        if self.names[current] in STANCE:
            s[self.slot["peak"]] = max(s[self.slot["peak"]], insole[0])
        return (bool(s[self.slot["heel"]]), bool(s[self.slot["toe"]])), insole[0]

    def _guard(self, d, observation, s, t):
        foot, force = observation
        return bool(self._guards[self.names[d]](foot, force, s, t))

    def _matches(self, d, observation):
        return observation[0] == tuple(bool(x) for x in FOOT[self.names[d]])

    def _on_enter(self, s, old, new, t):
        """A foot strike (swing → stance) starts a new stance peak and measures the stride."""
        if self.names[old] in STANCE or self.names[new] not in STANCE:
            return
        last = s[self.slot["last_strike"]]
        nominal = self.config.nominal_stride_s
        if last >= 0 and 0.5 * nominal <= t - last <= 2.0 * nominal:
            s[self.slot["stride"]] = t - last
        s[self.slot["last_strike"]], s[self.slot["peak"]] = t, 0.0


def _sole_point_x(model: Model, name: str) -> float:
    """Forward position of a sole contact point relative to the insole point (the spring
    joint's frame on the foot), with the spring unloaded."""
    plant = model.plant
    joint = plant.GetJointByName(INSOLE_JOINT)
    frame = plant.GetFrameByName(name)
    if frame.body().index() != joint.child_body().index():
        raise ValueError(f"contact point {name!r} is not on the insole's sole {joint.child_body().name()!r}")
    X_BJc = joint.frame_on_child().GetFixedPoseInBodyFrame()  # Jc coincides with P at q_rs = 0
    return float((X_BJc.inverse() @ frame.GetFixedPoseInBodyFrame()).translation()[0])
