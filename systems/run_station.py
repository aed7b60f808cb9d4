"""Run the simulated AMPRO3 station on its standing stand (actuated joints locked, zero torque)
and print the prosthesis's sensor readings, its domain estimate and the truth.

    python systems/run_station.py [--subject 1] [--duration 1.0] [--every 0.1] [--config FILE]
"""

import argparse
import sys

import numpy as np

from hzd_drake import ports
from hzd_drake.sensors import CONFIG_PATH, load_config
from hzd_drake.station import make_station, standing_simulator
from hzd_drake.subject import reference_subject

SHOWN = (ports.ENCODERS, ports.IMU, ports.LOAD_CELL, "true_load_cell", ports.INSOLE, "true_insole", ports.DOMAIN,
         "true_domain")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--subject", type=int, default=1)
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--every", type=float, default=0.1, help="print interval, s")
    parser.add_argument("--config", default=str(CONFIG_PATH), help="sensor configuration YAML")
    args = parser.parse_args(argv)
    station = make_station(reference_subject(args.subject), load_config(args.config))
    simulator = standing_simulator(station)
    root = simulator.get_context()
    np.set_printoptions(precision=3, suppress=True)
    for t in np.arange(0.0, args.duration + 1e-9, args.every):
        simulator.AdvanceTo(t)
        print(f"t = {t:.2f} s")
        for name in SHOWN:
            print(f"  {name:20s} {station.diagram.GetOutputPort(name).Eval(root)}")
    forces = station.diagram.GetOutputPort("contact_forces").Eval(root)[1::2]
    print(f"ground carries {forces.sum():.1f} N of the {station.model.total_mass() * 9.81:.1f} N weight")
    return 0


if __name__ == "__main__":
    sys.exit(main())
