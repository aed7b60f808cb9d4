"""The walker with an ideal prosthesis (``impedance_human.ideal_walker``): the gait's own torque
plus PD toward the gait, on the wearer's clock or on the device's own phase (the station's
contact domain and the time since its entry, the paper's time-based phase in every domain).
Prints when the walker fell, if it did, and the cycles the wearer's clock completed
(docs/findings.md §6).

    python systems/ideal_device.py [--subject 1] [--clock human|domain] [--kp 300] [--kd 20]
                                   [--rate 111] [--duration 12]
"""

import argparse
import json
import sys

import numpy as np
from pydrake.systems.analysis import Simulator

from hzd_drake.closed_loop import FallCriteria, gait_state
from hzd_drake.controllers.impedance_human import GAIT_TIME, GaitPlayback, ideal_walker
from hzd_drake.gait import load_shipped_gait
from hzd_drake.model import Model
from hzd_drake.subject import reference_subject

CHECK_EVERY_S = 0.05


def walk(subject_number: int, clock: str, k_p: float, k_d: float, rate_hz: float, duration: float) -> dict:
    subject, gait = reference_subject(subject_number), load_shipped_gait(subject_number)
    model = Model(subject)
    diagram, station = ideal_walker(subject, gait, clock=clock, k_p=k_p, k_d=k_d, rate_hz=rate_hz)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    q, v = gait_state(model, gait)
    station.set_state(context, q, v)
    simulator.Initialize()
    z, pitch, fall = model.index("q_z"), model.index("q_pitch"), FallCriteria()
    fell_at = None
    for t in np.arange(CHECK_EVERY_S, duration + 1e-9, CHECK_EVERY_S):
        simulator.AdvanceTo(t)
        x = diagram.GetOutputPort("state").Eval(context)
        if x[z] < fall.hip_height_fraction * q[z] or abs(x[pitch]) > fall.max_abs_torso_pitch:
            fell_at = round(float(t), 3)
            break
    cycles = float(diagram.GetOutputPort(GAIT_TIME).Eval(context)[0]) / gait.period
    return {"subject": subject_number, "clock": clock, "k_p": k_p, "k_d": k_d, "rate_hz": rate_hz,
            "duration": duration, "fell_at_s": fell_at, "cycles": round(cycles, 2)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--subject", type=int, choices=(1, 2), default=1)
    parser.add_argument("--clock", choices=GaitPlayback.CLOCKS, default="human")
    parser.add_argument("--kp", type=float, default=300.0, help="N·m/rad")
    parser.add_argument("--kd", type=float, default=20.0, help="N·m·s/rad")
    parser.add_argument("--rate", type=float, default=111.0, help="device rate, Hz")
    parser.add_argument("--duration", type=float, default=12.0, help="simulated seconds")
    args = parser.parse_args(argv)
    result = walk(args.subject, args.clock, args.kp, args.kd, args.rate, args.duration)
    print(f"subject {args.subject}, device on the {args.clock} clock: "
          + (f"fell at {result['fell_at_s']} s" if result["fell_at_s"] else f"walked {args.duration} s")
          + f", {result['cycles']} cycles of the wearer's clock")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
