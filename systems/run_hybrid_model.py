"""Simulate the exact hybrid model (paper §II) of subject 1 from right heel strike and print the
domain sequence.

    /work/main/.venv/bin/python systems/run_hybrid_model.py [--controller zero|pd] [--duration S]

``zero``: no torque (the walker slaps its right foot down, rolls over it and collapses);
``pd``: a joint PD holding the start pose's joint angles, which keeps the torso up for longer.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hzd_drake import domain_dynamics as dd  # noqa: E402
from hzd_drake.body import body_plan  # noqa: E402
from hzd_drake.hybrid import ACTUATORS, six_domain_walk  # noqa: E402
from hzd_drake.hybrid_model import HybridModel, make_simulator  # noqa: E402
from hzd_drake.model import Model  # noqa: E402
from hzd_drake.subject import REFERENCE_SUBJECTS  # noqa: E402

JOINTS = ("theta_lh", "theta_lk", "theta_la", "theta_rh", "theta_pk", "theta_pa")  # actuator order


class JointPd(LeafSystem):
    """u = Kp (θ_ref − θ) − Kd θ̇ on the six actuated joints, clipped to the effort limits."""

    def __init__(self, model: Model, reference: np.ndarray, kp=400.0, kd=20.0):
        super().__init__()
        self.rows = [model.index(j) for j in JOINTS]
        self.nq, self.reference, self.kp, self.kd = model.num_positions, reference[self.rows], kp, kd
        self.limits = model.effort_limits()
        self.DeclareVectorInputPort("state", 2 * self.nq)
        self.DeclareVectorOutputPort("u", len(ACTUATORS), self._calc)

    def _calc(self, context, output: BasicVector):
        x = self.get_input_port(0).Eval(context)
        q, v = x[self.rows], x[self.nq + np.array(self.rows)]
        output.SetFromVector(np.clip(self.kp * (self.reference - q) - self.kd * v, -self.limits, self.limits))


def start_state(model: Model, walk, split=0.3, speed=1.0):
    """rhs: right leg forward, left leg back by ``split`` rad, right heel and left toe on the
    ground, moving forward at ``speed`` with velocities consistent with both contacts."""
    hip_height = body_plan(model.subject).dimensions["hip_height_m"]
    q = model.positions(q_z=hip_height * np.cos(split), theta_rh=split, theta_lh=-split)
    return dd.consistent_state(model, walk.domain("rhs"), q, model.positions(q_x=speed))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", choices=("zero", "pd"), default="zero")
    parser.add_argument("--duration", type=float, default=0.5)
    args = parser.parse_args(argv)

    model, walk = Model(REFERENCE_SUBJECTS[1]), six_domain_walk()
    q, v = start_state(model, walk)
    builder = DiagramBuilder()
    hybrid = builder.AddSystem(HybridModel(model, walk))
    torque = builder.AddSystem(JointPd(model, q) if args.controller == "pd" else ConstantVectorSource(np.zeros(6)))
    if args.controller == "pd":
        builder.Connect(hybrid.GetOutputPort("state"), torque.get_input_port(0))
    builder.Connect(torque.get_output_port(0), hybrid.GetInputPort("u"))
    simulator = make_simulator(builder.Build())
    context = hybrid.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    hybrid.set_state(context, q, v, "rhs")

    start = time.perf_counter()
    simulator.AdvanceTo(args.duration)
    wall = time.perf_counter() - start
    print(f"controller={args.controller}  simulated {args.duration} s in {wall:.2f} s wall "
          f"({simulator.get_integrator().get_num_steps_taken()} steps)")
    print("start rhs")
    previous = None
    for t in hybrid.transitions(context):
        chained = "  (zero duration: its guard had already crossed on entry)" if t.time == previous else ""
        print(f"  t={t.time:.5f} s  {t.source} -> {t.target}  guard value at event {t.guard_value:+.2e}{chained}")
        previous = t.time
    x = context.get_continuous_state_vector().CopyToVector()
    print(f"end in {hybrid.domain_name(context)}, hip height {x[model.index('q_z')]:.3f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
