"""A subject's model structure as plain data: what ``hzd-drake describe`` prints (DESIGN §6)."""

from __future__ import annotations

from hzd_drake.body import body_plan
from hzd_drake.hybrid import describe_hybrid, six_domain_walk
from hzd_drake.model import COORDINATES, SOCKET_COORDINATES, Model
from hzd_drake.subject import Subject


def describe(subject: Subject) -> dict:
    """Mass budget, coordinates (paper and Drake), bodies, joints, actuators of ``subject``'s
    model, and the domains and edges of the six-domain hybrid system."""
    model = Model(subject)
    plant = model.plant
    plan = body_plan(subject)
    b = plan.budget
    joints = [plant.get_joint(i) for i in plant.GetJointIndices()]
    paper_coordinates = [c.paper for c in COORDINATES[:7]] + list(SOCKET_COORDINATES) + [
        c.paper for c in COORDINATES[7:]
    ]
    return {
        "subject": {
            "name": subject.name,
            "height_m": subject.height_m,
            "mass_kg": subject.mass_kg,
            "sex": subject.sex,
            "anthropometry": subject.anthropometry,
        },
        "total_mass_kg": model.total_mass(),
        "mass_budget_kg": {
            "body_segments": b.body_kg,
            "prosthesis": b.prosthesis_kg,
            "adapter_system_above_load_cell": b.adapter_system_kg,
            "shoes_and_lift": b.shoes_kg,
            "total": b.total_kg,
            "note": (
                f"body segments = {subject.anthropometry} fractions x body mass (the right shank and foot are kept, "
                "folded on the iWalk: the adapter replaces them in the load path, not in the mass); "
                "worn system 10.54 kg = AMPRO3 5.95 kg below the load cell + 4.59 kg iWalk, IMU, "
                "battery and electronics on the right thigh (paper SV); shoes carry the ground springs"
            ),
        },
        "num_positions": plant.num_positions(),
        "num_velocities": plant.num_velocities(),
        "coordinates": {
            "paper": paper_coordinates,
            "paper_count": len(paper_coordinates),
            "paper_count_without_ground_springs": len(paper_coordinates) - 2,
            "drake": [{"index": model.index(c.paper), "paper": c.paper, "meaning": c.meaning} for c in COORDINATES],
            "drake_count": plant.num_positions(),
            "note": "the socket joint q_f is a weld in Drake: 3 coordinates in the paper, none in Drake",
        },
        "bodies": [
            {"name": plant.get_body(i).name(), "mass_kg": plant.get_body(i).default_mass()}
            for i in plant.GetBodyIndices(model.instance)
        ],
        "joints": [
            {"name": j.name(), "type": j.type_name(), "parent": j.parent_body().name(), "child": j.child_body().name()}
            for j in joints
        ],
        "actuators": [
            {"name": name, "effort_limit_nm": float(limit)}
            for name, limit in zip(model.actuator_names(), model.effort_limits())
        ],
        "contact_points": list(plan.contacts),
        "dimensions_m": plan.dimensions,
        **describe_hybrid(six_domain_walk()),
    }
