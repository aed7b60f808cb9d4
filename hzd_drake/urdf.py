"""URDF files from a body plan: the one source of truth every consumer loads (DESIGN §3).

Two files per subject: the full human–prosthesis model (planar floating base at the hip-joint
centre, the socket joint q_f as a weld named ``socket`` — its reaction force is the load cell's
F_f — and two ground-spring prismatic joints) and the prosthesis subsystem of eqs. (2)–(3)
(planar floating base ``socket_base`` at the socket, knee, ankle, no ground model).

Non-standard content, read by ``hzd_drake.model``: ``<frame>`` elements (a Drake URDF
extension) for the contact points rh, rt, lh, lt, and ``<hzd:ground_spring>`` elements giving
each ground-spring joint's stiffness (URDF has no joint stiffness; the damping is the joint's
standard ``<dynamics damping>``). Drake ignores the latter.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

from hzd_drake.atomic import write_text
from hzd_drake.body import BodyPlan, Joint, Link, body_plan, prosthesis_plan
from hzd_drake.subject import Subject

HZD_NAMESPACE = "https://github.com/hzd-drake/hzd-drake/urdf"
BASE_JOINT = "base"
SUBSYSTEM_BASE_JOINT = "socket_base"
CONTACT_SPHERE_RADIUS_M = 0.002
CONTACT_STIFFNESS_N_PER_M = 1.0e7
"""Point-contact stiffness of the sole spheres for contact simulation: the shoe compliance is
the ground-spring joint, so the sphere only needs to be stiff (k ≫ 60 000 N/m)."""
CONTACT_DISSIPATION_S_PER_M = 5.0
FRICTION = (1.0, 0.8)  # static, dynamic: rubber sole on a walkway


def _num(x: float) -> str:
    return f"{x:.9g}" if x != 0 else "0"


def _vec(*xs: float) -> str:
    return " ".join(_num(x) for x in xs)


def _origin(parent: ET.Element, x: float, z: float, pitch: float = 0.0) -> None:
    ET.SubElement(parent, "origin", xyz=_vec(x, 0.0, z), rpy=_vec(0.0, pitch, 0.0))


def _link(robot: ET.Element, link: Link, collisions: list[tuple[str, tuple[float, float]]]) -> None:
    el = ET.SubElement(robot, "link", name=link.name)
    inertial = ET.SubElement(el, "inertial")
    _origin(inertial, *link.com)
    ET.SubElement(inertial, "mass", value=_num(link.mass))
    # Planar model: only iyy matters; ixx = izz = iyy keeps the 3-D inertia physically valid.
    i = _num(link.inertia)
    ET.SubElement(inertial, "inertia", ixx=i, iyy=i, izz=i, ixy="0", ixz="0", iyz="0")
    for k, bar in enumerate(link.bars):
        dx, dz = bar.end[0] - bar.start[0], bar.end[1] - bar.start[1]
        visual = ET.SubElement(el, "visual", name=f"{link.name}_{k}")
        _origin(visual, 0.5 * (bar.start[0] + bar.end[0]), 0.5 * (bar.start[1] + bar.end[1]), math.atan2(dx, dz))
        geometry = ET.SubElement(visual, "geometry")
        ET.SubElement(geometry, "box", size=_vec(bar.thickness, 0.05, math.hypot(dx, dz)))
        material = ET.SubElement(visual, "material", name=link.color)
        rgb = [int(link.color[j : j + 2], 16) / 255 for j in (1, 3, 5)]
        ET.SubElement(material, "color", rgba=_vec(*rgb, 1.0))
    for name, (x, z) in collisions:
        collision = ET.SubElement(el, "collision", name=name)
        _origin(collision, x, z + CONTACT_SPHERE_RADIUS_M)  # sphere bottom on the contact point
        ET.SubElement(ET.SubElement(collision, "geometry"), "sphere", radius=_num(CONTACT_SPHERE_RADIUS_M))
        props = ET.SubElement(collision, "drake:proximity_properties")
        ET.SubElement(props, "drake:point_contact_stiffness", value=_num(CONTACT_STIFFNESS_N_PER_M))
        ET.SubElement(props, "drake:hunt_crossley_dissipation", value=_num(CONTACT_DISSIPATION_S_PER_M))
        ET.SubElement(props, "drake:mu_static", value=_num(FRICTION[0]))
        ET.SubElement(props, "drake:mu_dynamic", value=_num(FRICTION[1]))


def _joint(robot: ET.Element, joint: Joint) -> None:
    el = ET.SubElement(robot, "joint", name=joint.name, type=joint.kind)
    _origin(el, *joint.origin)
    ET.SubElement(el, "parent", link=joint.parent)
    ET.SubElement(el, "child", link=joint.child)
    if joint.kind == "fixed":
        return
    ET.SubElement(el, "axis", xyz=_vec(*joint.axis))
    lower, upper = joint.limits
    ET.SubElement(el, "limit", lower=_num(lower), upper=_num(upper), effort=_num(joint.effort),
                  velocity=_num(joint.velocity))
    ET.SubElement(el, "dynamics", damping=_num(joint.damping), friction="0")
    if joint.stiffness:
        ET.SubElement(robot, "hzd:ground_spring", joint=joint.name, stiffness=_num(joint.stiffness))
    if joint.effort > 0:
        transmission = ET.SubElement(robot, "transmission", name=f"{joint.name}_transmission")
        ET.SubElement(transmission, "type").text = "transmission_interface/SimpleTransmission"
        ET.SubElement(transmission, "joint", name=joint.name)
        actuator = ET.SubElement(transmission, "actuator", name=joint.name)
        ET.SubElement(actuator, "mechanicalReduction").text = "1"
        if joint.reflected_inertia:
            ET.SubElement(actuator, "drake:rotor_inertia", value=_num(joint.reflected_inertia))
            ET.SubElement(actuator, "drake:gear_ratio", value="1")


def _planar_base(robot: ET.Element, name: str, child: str) -> None:
    # axis -y: q = (x, z, pitch) with pitch counter-clockwise (x right, z up); see notes on the
    # planar-joint axis sign.
    el = ET.SubElement(robot, "joint", name=name, type="planar")
    ET.SubElement(el, "parent", link="world")
    ET.SubElement(el, "child", link=child)
    ET.SubElement(el, "axis", xyz="0 -1 0")
    ET.SubElement(el, "dynamics", damping="0 0 0")


def urdf_text(plan: BodyPlan, robot_name: str, base_joint: str, base_link: str, collide: bool) -> str:
    s = plan.subject
    robot = ET.Element("robot", {"name": robot_name, "xmlns:drake": "http://drake.mit.edu",
                                 "xmlns:hzd": HZD_NAMESPACE})
    robot.append(ET.Comment(
        f" Generated by hzd-drake from Subject(height_m={s.height_m}, mass_kg={s.mass_kg}, "
        f"sex={s.sex!r}, anthropometry={s.anthropometry!r}). Do not edit: run `hzd-drake model`. "
    ))
    ET.SubElement(robot, "link", name="world")
    _planar_base(robot, base_joint, base_link)
    by_link: dict[str, list] = {}
    for name, (link, point) in plan.contacts.items():
        by_link.setdefault(link, []).append((name, point))
    for link in plan.links.values():
        _link(robot, link, by_link.get(link.name, []) if collide else [])
    for joint in plan.joints:
        _joint(robot, joint)
    for name, (link, (x, z)) in plan.contacts.items():
        ET.SubElement(robot, "frame", name=name, link=link, xyz=_vec(x, 0.0, z), rpy="0 0 0")
    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def model_files(subject: Subject) -> dict[str, str]:
    """File name → URDF text for the full model and the prosthesis subsystem of ``subject``."""
    plan = body_plan(subject)
    return {
        f"{subject.name}.urdf": urdf_text(plan, subject.name, BASE_JOINT, "torso", collide=True),
        f"{subject.name}_prosthesis.urdf": urdf_text(
            prosthesis_plan(plan), f"{subject.name}_prosthesis", SUBSYSTEM_BASE_JOINT, "prosthesis_socket",
            collide=False,
        ),
    }


def write_model(subject: Subject, out_dir: Path) -> list[Path]:
    """Write the subject's URDF files into ``out_dir``; returns their paths."""
    paths = []
    for name, text in model_files(subject).items():
        write_text(Path(out_dir) / name, text)
        paths.append(Path(out_dir) / name)
    return paths


def dynamics_text(urdf_text: str) -> str:
    """The URDF without its ``<visual>`` and ``<collision>`` elements: what the dynamics (and so
    a gait) depend on. Contact-simulation geometry and looks can change without invalidating
    gaits; inertias, joints, limits, frames and springs cannot."""
    root = ET.fromstring(urdf_text)
    for link in root.iter("link"):
        for child in [c for c in link if c.tag in ("visual", "collision")]:
            link.remove(child)
    return ET.tostring(root, encoding="unicode")


def compliant_socket(urdf_text: str) -> str:
    """The full model's URDF with its socket weld made a planar joint (x–z plane, pitch about
    y), for ``Model(socket=...)`` to hold with a bushing."""
    weld = '<joint name="socket" type="fixed">'
    if urdf_text.count(weld) != 1:
        raise ValueError("the URDF has no single fixed socket joint to make compliant")
    return urdf_text.replace(weld, '<joint name="socket" type="planar">\n    <axis xyz="0 1 0" />')
