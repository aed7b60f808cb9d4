"""The planar human–prosthesis body plan of a subject: links, joints, contact points (paper §II,
DESIGN §3).

Eight rigid links — torso (head, arms, trunk), left thigh, shank and foot, right thigh (carrying
the folded right shank and foot and the iWalk adapter), prosthesis socket link, shank and foot —
plus one shoe sole under each foot, the moving body of that foot's ground-spring joint. Every
link frame sits at its proximal joint and, in the standing pose (all angles zero), is aligned
with the world: x forward, z up, y to the subject's left. All planar angles are positive
counter-clockwise seen with x to the right and z up (rotation about −y), except the knees,
whose axis is +y, so that hip flexion, knee flexion and ankle dorsiflexion are all positive.

The shoe lift on the left sole evens the legs: see ``prosthesis`` for the build heights.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hzd_drake import anthropometrics as anthro
from hzd_drake import prosthesis as pros
from hzd_drake.subject import Subject

HIP_FLEX = (0.0, -1.0, 0.0)
KNEE_FLEX = (0.0, 1.0, 0.0)
ANKLE_DORSIFLEX = (0.0, -1.0, 0.0)
SPRING_COMPRESSION = (0.0, 0.0, 1.0)  # + = sole pushed up towards the foot

TORSO_COLOR, HUMAN_COLOR, ADAPTER_COLOR = "#4c72b0", "#6a8fc7", "#8c8c8c"
PROSTHESIS_COLOR, SOLE_COLOR = "#c44e52", "#3a3a3a"
LIMB_THICKNESS = {"thigh": 0.07, "shank": 0.05}

HUMAN_VELOCITY_LIMIT_RAD_S = 20.0
PROSTHESIS_VELOCITY_LIMIT_RAD_S = 15.0
HUMAN_RANGES_DEG = {"hip": (-30.0, 120.0), "knee": (-5.0, 140.0), "ankle": (-45.0, 35.0)}
"""Anatomical ranges of motion, wide enough for walking and a fall."""


Point = tuple[float, float]


@dataclass(frozen=True)
class Bar:
    """Visual geometry: a bar of ``thickness`` from ``start`` to ``end`` (x, z) in the link frame."""

    start: Point
    end: Point
    thickness: float


@dataclass(frozen=True)
class Link:
    """A rigid body: mass, CoM (x, z) in the link frame, sagittal inertia about the CoM, and
    its look."""

    name: str
    mass: float
    com: Point
    inertia: float
    bars: tuple[Bar, ...]
    color: str


@dataclass(frozen=True)
class Joint:
    """A joint placed at ``origin`` (x, z) in the parent link's frame."""

    name: str
    kind: str  # revolute | prismatic | fixed
    parent: str
    child: str
    origin: tuple[float, float]
    axis: tuple[float, float, float] = (0.0, -1.0, 0.0)
    limits: tuple[float, float] | None = None
    effort: float = 0.0
    velocity: float = 0.0
    damping: float = 0.0
    stiffness: float = 0.0
    reflected_inertia: float = 0.0  # of the joint's drive, kg·m² (URDF drake:rotor_inertia, gear ratio 1)


@dataclass(frozen=True)
class MassBudget:
    """Where the model's mass comes from."""

    body_kg: float
    prosthesis_kg: float
    adapter_system_kg: float
    shoes_kg: float

    @property
    def total_kg(self) -> float:
        return self.body_kg + self.prosthesis_kg + self.adapter_system_kg + self.shoes_kg


@dataclass(frozen=True)
class BodyPlan:
    subject: Subject
    links: dict[str, Link]
    joints: list[Joint]
    contacts: dict[str, tuple[str, tuple[float, float]]]  # name -> (link, (x, z))
    budget: MassBudget
    dimensions: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class _Part:
    """A point mass with its own sagittal inertia, for composite links."""

    mass: float
    x: float
    z: float
    inertia: float


def _combine(parts: list[_Part]) -> tuple[float, tuple[float, float], float]:
    """Total mass, CoM and inertia about it (parallel-axis theorem)."""
    m = sum(p.mass for p in parts)
    x = sum(p.mass * p.x for p in parts) / m
    z = sum(p.mass * p.z for p in parts) / m
    inertia = sum(p.inertia + p.mass * ((p.x - x) ** 2 + (p.z - z) ** 2) for p in parts)
    return m, (x, z), inertia


class _Segments:
    """de Leva (or Plagenhoef) segments scaled to one subject."""

    def __init__(self, subject: Subject):
        self.subject = subject

    def fractions(self, segment: str) -> anthro.SegmentFractions:
        return anthro.segment_fractions(segment, self.subject.sex, self.subject.anthropometry)

    def mass(self, segment: str) -> float:
        return self.fractions(segment).mass * self.subject.mass_kg

    def length(self, segment: str) -> float:
        return self.fractions(segment).length * self.subject.height_m

    def hanging(self, segment: str, top_z: float, x: float = 0.0) -> _Part:
        """The segment hanging straight down from a joint at height ``top_z``."""
        f = self.fractions(segment)
        length = self.length(segment)
        return _Part(
            self.mass(segment),
            x,
            top_z - f.com_from_proximal * length,
            self.mass(segment) * (f.radius_of_gyration * length) ** 2,
        )


def _torso(seg: _Segments) -> Link:
    """Head, arms and trunk (HAT) above the hip-joint centre, arms hanging at the sides.

    de Leva names the trunk (CERV-MIDH) and head (VERT-CERV) top end first, so both hang from
    their upper end like the limbs do."""
    trunk_length = seg.length("trunk")
    top = trunk_length + seg.length("head_neck")
    shoulder = anthro.shoulder_height_fraction(seg.subject.sex) * seg.subject.height_m
    elbow = shoulder - seg.length("upper_arm")
    wrist = elbow - seg.length("forearm")
    arm = [seg.hanging("upper_arm", shoulder), seg.hanging("forearm", elbow), seg.hanging("hand", wrist)]
    parts = [seg.hanging("trunk", trunk_length), seg.hanging("head_neck", top)]
    parts += [_Part(2 * p.mass, p.x, p.z, 2 * p.inertia) for p in arm]  # both arms
    mass, com, inertia = _combine(parts)
    bars = (Bar((0.0, 0.0), (0.0, trunk_length), 0.12), Bar((0.0, trunk_length), (0.0, top), 0.09))
    return Link("torso", mass, com, inertia, bars, TORSO_COLOR)


def _foot_parts(seg: _Segments) -> tuple[_Part, float, float]:
    """The foot in its ankle frame, with the heel and toe contact x-positions."""
    f = seg.fractions("foot")
    length = seg.length("foot")
    heel = -anthro.HEEL_TO_ANKLE_FRACTION_OF_FOOT * length
    toe = heel + anthro.HEEL_TO_TOE_CONTACT_FRACTION_OF_FOOT * length
    ankle_height = anthro.ANKLE_HEIGHT_FRACTION * seg.subject.height_m
    # de Leva's foot CoM lies on the heel-toe line; it sits about half-way up the foot.
    part = _Part(
        seg.mass("foot"),
        heel + f.com_from_proximal * length,
        -0.5 * ankle_height,
        seg.mass("foot") * (f.radius_of_gyration * length) ** 2,
    )
    return part, heel, toe


def _right_thigh(seg: _Segments, adapter: float) -> Link:
    """Thigh, plus the shank folded 90° backwards on the iWalk platform with its foot hanging
    toes down, plus the adapter system above the load cell (see ``prosthesis``)."""
    knee = -seg.length("thigh")
    shank_length = seg.length("shank")
    shank = seg.hanging("shank", 0.0)
    foot, _, _ = _foot_parts(seg)
    # Knee flexed 90°: a point (x, z) of the shank frame moves to (z, -x) about the knee.
    folded_shank = _Part(shank.mass, shank.z, knee, shank.inertia)
    folded_foot = _Part(foot.mass, -shank_length + foot.z, knee - foot.x, foot.inertia)
    adapter_part = _Part(
        pros.ADAPTER_SYSTEM_MASS_KG,
        0.0,
        knee - pros.ADAPTER_COM_BELOW_KNEE_FRACTION * adapter,
        pros.ADAPTER_SYSTEM_MASS_KG * pros.ADAPTER_RADIUS_OF_GYRATION_M**2,
    )
    mass, com, inertia = _combine([seg.hanging("thigh", 0.0), folded_shank, folded_foot, adapter_part])
    bars = (
        Bar((0.0, 0.0), (0.0, knee), 0.07),
        Bar((0.0, knee), (-shank_length, knee), 0.05),
        Bar((0.0, knee), (0.0, knee - adapter), 0.04),
    )
    return Link("right_thigh", mass, com, inertia, bars, ADAPTER_COLOR)


def _limb(seg: _Segments, segment: str, name: str) -> Link:
    part = seg.hanging(segment, 0.0)
    bars = (Bar((0.0, 0.0), (0.0, -seg.length(segment)), LIMB_THICKNESS[segment]),)
    return Link(name, part.mass, (part.x, part.z), part.inertia, bars, HUMAN_COLOR)


def _prosthesis_link(name: str, spec: pros.ProsthesisLink, bars: tuple[Bar, ...], com_x: float = 0.0) -> Link:
    return Link(
        name,
        spec.mass_kg,
        (com_x, -spec.com_below_joint_m),
        spec.mass_kg * spec.radius_of_gyration_m**2,
        bars,
        PROSTHESIS_COLOR,
    )


def _sole(name: str, heel: float, toe: float, thickness: float, lift_mass: float) -> Link:
    """A shoe sole (plus lift) as a uniform slab under the foot."""
    mass = pros.SOLE_MASS_KG + lift_mass
    inertia = mass * ((toe - heel) ** 2 + thickness**2) / 12.0
    bar = Bar((heel, -0.5 * thickness), (toe, -0.5 * thickness), thickness)
    return Link(name, mass, (0.5 * (heel + toe), -0.5 * thickness), inertia, (bar,), SOLE_COLOR)


def _leg_lengths(seg: _Segments) -> tuple[float, float]:
    """iWalk adapter setting and left shoe-lift thickness that even the legs.

    The adapter extends as far as needed (within its range); whatever the shortest adapter
    setting leaves over is made up by the lift, as on the paper's subjects."""
    sound = seg.length("shank") + anthro.ANKLE_HEIGHT_FRACTION * seg.subject.height_m
    adapter = sound - pros.AMPRO3.build_height_m
    if adapter > pros.ADAPTER_MAX_M:
        raise ValueError(
            f"a {seg.subject.height_m} m subject needs the iWalk adapter at {adapter:.3f} m, "
            f"beyond its {pros.ADAPTER_MAX_M} m range"
        )
    adapter = max(adapter, pros.ADAPTER_MIN_M)
    return adapter, adapter + pros.AMPRO3.build_height_m - sound


def body_plan(subject: Subject) -> BodyPlan:
    """The full human–prosthesis model of ``subject`` (DESIGN §3)."""
    seg = _Segments(subject)
    h = subject.height_m
    adapter, lift = _leg_lengths(seg)
    foot, heel, toe = _foot_parts(seg)
    ankle_height = anthro.ANKLE_HEIGHT_FRACTION * h
    thigh, shank = seg.length("thigh"), seg.length("shank")
    a = pros.AMPRO3
    lift_mass = pros.LIFT_DENSITY_KG_PER_M3 * lift * (toe - heel) * pros.FOOT_WIDTH_FRACTION_OF_HEIGHT * h
    left_sole_thickness = pros.SOLE_THICKNESS_M + lift
    links = [
        _torso(seg),
        _limb(seg, "thigh", "left_thigh"),
        _limb(seg, "shank", "left_shank"),
        Link("left_foot", foot.mass, (foot.x, foot.z), foot.inertia,
             (Bar((heel, -0.5 * ankle_height), (toe, -0.5 * ankle_height), ankle_height),), HUMAN_COLOR),
        _right_thigh(seg, adapter),
        _prosthesis_link("prosthesis_socket", a.upper, (Bar((0.0, 0.0), (0.0, -a.r_b), 0.06),)),
        _prosthesis_link("prosthesis_shank", a.shank, (Bar((0.0, 0.0), (0.0, -a.r_pk), 0.045),)),
        _prosthesis_link("prosthesis_foot", a.foot,
                         (Bar((0.0, 0.0), (0.0, -a.ankle_height), 0.03),
                          Bar((heel, -a.ankle_height + 0.01), (toe, -a.ankle_height + 0.01), 0.02)),
                         com_x=foot.x),
        _sole("left_sole", heel, toe, left_sole_thickness, lift_mass),
        _sole("right_sole", heel, toe, pros.SOLE_THICKNESS_M, 0.0),
    ]
    human_effort = pros.HUMAN_TORQUE_LIMIT_NM_PER_KG * subject.mass_kg
    rng = {k: tuple(np.deg2rad(v)) for k, v in HUMAN_RANGES_DEG.items()}

    def human(name, parent, child, origin, axis, kind):
        return Joint(name, "revolute", parent, child, origin, axis, rng[kind], human_effort, HUMAN_VELOCITY_LIMIT_RAD_S)

    def spring(name, parent, child, origin):
        return Joint(
            name, "prismatic", parent, child, origin, SPRING_COMPRESSION, pros.GROUND_SPRING_TRAVEL_M,
            velocity=10.0, damping=pros.GROUND_SPRING_DAMPING_NS_PER_M,
            stiffness=pros.GROUND_SPRING_STIFFNESS_N_PER_M,
        )

    v_p = PROSTHESIS_VELOCITY_LIMIT_RAD_S
    joints = [
        human("left_hip", "torso", "left_thigh", (0.0, 0.0), HIP_FLEX, "hip"),
        human("left_knee", "left_thigh", "left_shank", (0.0, -thigh), KNEE_FLEX, "knee"),
        human("left_ankle", "left_shank", "left_foot", (0.0, -shank), ANKLE_DORSIFLEX, "ankle"),
        spring("left_ground_spring", "left_foot", "left_sole", (0.0, -ankle_height)),
        human("right_hip", "torso", "right_thigh", (0.0, 0.0), HIP_FLEX, "hip"),
        Joint("socket", "fixed", "right_thigh", "prosthesis_socket", (0.0, -thigh - adapter)),
        Joint("prosthesis_knee", "revolute", "prosthesis_socket", "prosthesis_shank", (0.0, -a.r_b),
              KNEE_FLEX, a.knee_range_rad, a.knee_torque_limit_nm, v_p, reflected_inertia=a.reflected_inertia_kgm2),
        Joint("prosthesis_ankle", "revolute", "prosthesis_shank", "prosthesis_foot", (0.0, -a.r_pk),
              ANKLE_DORSIFLEX, a.ankle_range_rad, a.ankle_torque_limit_nm, v_p,
              reflected_inertia=a.reflected_inertia_kgm2),
        spring("right_ground_spring", "prosthesis_foot", "right_sole", (0.0, -a.ankle_height)),
    ]
    contacts = {
        "rh": ("right_sole", (heel, -pros.SOLE_THICKNESS_M)),
        "rt": ("right_sole", (toe, -pros.SOLE_THICKNESS_M)),
        "lh": ("left_sole", (heel, -left_sole_thickness)),
        "lt": ("left_sole", (toe, -left_sole_thickness)),
    }
    # The segment fractions need not sum to exactly 1 (de Leva female: 0.9999).
    body_segments = [link.mass for link in links[:4]] + [seg.mass(n) for n in ("thigh", "shank", "foot")]
    budget = MassBudget(
        body_kg=sum(body_segments),
        prosthesis_kg=pros.PROSTHESIS_MASS_KG,
        adapter_system_kg=pros.ADAPTER_SYSTEM_MASS_KG,
        shoes_kg=2 * pros.SOLE_MASS_KG + lift_mass,
    )
    dimensions = {
        "stature_m": h,
        "thigh_m": thigh,
        "shank_m": shank,
        "foot_m": seg.length("foot"),
        "ankle_height_m": ankle_height,
        "adapter_m": adapter,
        "shoe_lift_m": lift,
        "prosthesis_r_b_m": a.r_b,
        "prosthesis_r_pk_m": a.r_pk,
        "prosthesis_ankle_height_m": a.ankle_height,
        "hip_height_m": thigh + shank + ankle_height + left_sole_thickness,
    }
    return BodyPlan(subject, {link.name: link for link in links}, joints, contacts, budget, dimensions)


def prosthesis_plan(plan: BodyPlan) -> BodyPlan:
    """The prosthesis subsystem of eqs. (2)–(3): socket link, shank and foot on a floating base
    at the socket, with the heel and toe contacts at insole level (no ground model, §II)."""
    names = ("prosthesis_socket", "prosthesis_shank", "prosthesis_foot")
    joints = [j for j in plan.joints if j.name in ("prosthesis_knee", "prosthesis_ankle")]
    insole = -pros.AMPRO3.ankle_height
    _, (heel, _) = plan.contacts["rh"]
    _, (toe, _) = plan.contacts["rt"]
    contacts = {"rh": ("prosthesis_foot", (heel, insole)), "rt": ("prosthesis_foot", (toe, insole))}
    budget = MassBudget(0.0, pros.PROSTHESIS_MASS_KG, 0.0, 0.0)
    return BodyPlan(plan.subject, {n: plan.links[n] for n in names}, joints, contacts, budget, plan.dimensions)
