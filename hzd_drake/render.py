"""Pictures of the model, drawn from the URDF's own geometry: each visual box and contact sphere
of the plant's SceneGraph, placed by the plant's forward kinematics, projected on the sagittal
plane. What the picture shows is therefore what every consumer loads."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon
from pydrake.geometry import Box, Role, Sphere
from pydrake.systems.framework import DiagramBuilder

from hzd_drake.atomic import save_figure
from hzd_drake.body import body_plan
from hzd_drake.model import CONTACT_POINTS, Model
from hzd_drake.subject import Subject


def standing_positions(model: Model) -> np.ndarray:
    """The standing pose: all joints at zero, soles flat on z = 0, springs unloaded."""
    return model.positions(q_z=body_plan(model.subject).dimensions["hip_height_m"])


def step_positions(model: Model) -> np.ndarray:
    """A mid-stride pose, so that the two legs do not hide each other in the side view."""
    q = standing_positions(model)
    for name, degrees in (("theta_lh", 20.0), ("theta_lk", 5.0), ("theta_rh", -15.0), ("theta_pa", 15.0)):
        q[model.index(name)] = np.deg2rad(degrees)
    q[model.index("q_z")] -= model.contact_positions(q)[:, 1].min()  # lowest point on the ground
    return q


def _draw_geometry(ax, model: Model, context) -> None:
    """Far (left) side first and paler, then the near side."""
    plant, inspector = model.plant, model.scene_graph.model_inspector()
    ids = [(gid, role) for role in (Role.kIllustration, Role.kProximity) for gid in inspector.GetAllGeometryIds(role)]
    bodies = {gid: plant.GetBodyFromFrameId(inspector.GetFrameId(gid)) for gid, _ in ids}
    ids.sort(key=lambda item: not bodies[item[0]].name().startswith("left"))
    for gid, role in ids:
        body = bodies[gid]
        far = body.name().startswith("left")
        X_WG = plant.EvalBodyPoseInWorld(context, body).multiply(inspector.GetPoseInFrame(gid))
        shape = inspector.GetShape(gid)
        if isinstance(shape, Box) and role == Role.kIllustration:
            rgba = inspector.GetIllustrationProperties(gid).GetProperty("phong", "diffuse")
            hx, hz = shape.width() / 2, shape.height() / 2
            corners = np.array([[-hx, 0, -hz], [hx, 0, -hz], [hx, 0, hz], [-hx, 0, hz]]).T
            xz = (X_WG.rotation().matrix() @ corners + X_WG.translation()[:, None])[[0, 2]].T
            face = (rgba.r(), rgba.g(), rgba.b(), 0.45 if far else 0.9)
            ax.add_patch(Polygon(xz, closed=True, fc=face, ec="k", lw=0.5))
        elif isinstance(shape, Sphere):
            p = X_WG.translation()
            ax.add_patch(Circle((p[0], p[2]), shape.radius(), fc="#f0c000", ec="k", lw=0.5, zorder=5))


def _draw(ax, model: Model, q: np.ndarray, title: str) -> None:
    context = model.set_state(q)
    _draw_geometry(ax, model, context)
    plant = model.plant
    for joint in (plant.get_joint(i) for i in plant.GetJointIndices()):
        if joint.type_name() == "revolute":
            p = joint.frame_on_child().CalcPoseInWorld(context).translation()
            ax.plot(p[0], p[2], "o", ms=3.5, mfc="w", mec="k", zorder=6)
    com = plant.CalcCenterOfMassPositionInWorld(context)
    ax.plot(com[0], com[2], "o", ms=9, mfc="none", mec="k", mew=1.5, zorder=7, label="centre of mass")
    ax.plot(com[0], com[2], "+", ms=9, color="k", zorder=7)
    for name, p in zip(CONTACT_POINTS, model.contact_positions(q)):
        ax.annotate(name, (p[0], p[1]), xytext=(0, -10), textcoords="offset points", ha="center", fontsize=6.5)
    ax.axhline(0.0, color="#8b5a2b", lw=2, zorder=0)
    ax.set_title(title, fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlim(-0.5, 0.5)
    ax.set_ylim(-0.08, model.subject.height_m * 1.06)
    ax.set_xlabel("x, forward (m)", fontsize=8)
    ax.tick_params(labelsize=7)


def render_standing(subject: Subject, path: Path) -> Path:
    """Draw ``subject``'s model standing and in a mid-stride pose, with joints, CoM and contact
    points; writes a PNG (or any format matplotlib knows from the suffix)."""
    model = Model(subject, builder=DiagramBuilder())
    plan = body_plan(subject)
    fig = Figure(figsize=(6.4, 6.0), dpi=150)
    standing, step = fig.subplots(1, 2, sharey=True)
    _draw(standing, model, standing_positions(model), "standing (all joints at 0)")
    _draw(step, model, step_positions(model), "mid-stride (left side pale)")
    standing.set_ylabel("z (m)", fontsize=8)
    standing.legend(loc="upper left", fontsize=6.5, frameon=False)
    standing.text(0.02, 0.93, "blue: human\ngrey: right thigh, folded\n  shank, iWalk adapter\n"
                  "red: AMPRO3\nblack: shoes (left: + lift)\nyellow: contacts",
                  transform=standing.transAxes, fontsize=6, va="top")
    d = plan.dimensions
    fig.suptitle(
        f"{subject.name}: {subject.sex}, {subject.height_m:.2f} m, {subject.mass_kg:.0f} kg body — "
        f"model {plan.budget.total_kg:.1f} kg, iWalk {100 * d['adapter_m']:.1f} cm, "
        f"left shoe lift {100 * d['shoe_lift_m']:.1f} cm",
        fontsize=8.5,
    )
    fig.tight_layout()
    return save_figure(fig, path)
