"""Run the prosthesis controller (paper §IV–§V) in a Diagram fed by scripted sensor vectors and
print the logged torques: a smoke test of the ports, the 111 Hz update and the fallbacks.

    python systems/run_prosthesis_controller.py [--mode sensor|no-sensor|pd] [--domain rhl] [--seconds 0.1]

The sensors hold one state of the human-data gait (constant sources); pass ``--nan-load-cell``
to watch the sensor-mode fallback count faults.
"""

import argparse

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from hzd_drake import human_data as hd
from hzd_drake import ports
from hzd_drake.controllers import CONTROLLER_MODES, ContactSet, ProsthesisController, human_data_gait, prosthesis_contacts, sensor_vectors, surface_state
from hzd_drake.model import Model
from hzd_drake.subject import reference_subject


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", choices=CONTROLLER_MODES, default="sensor")
    parser.add_argument("--domain", choices=ports.DOMAIN_NAMES, default="rhl")
    parser.add_argument("--tau", type=float, default=0.5)
    parser.add_argument("--seconds", type=float, default=0.1)
    parser.add_argument("--nan-load-cell", action="store_true")
    args = parser.parse_args()

    model = Model(reference_subject(1), subsystem=True)
    gait = human_data_gait(model.subject, hd.subject_data(1))
    q, v, _ = surface_state(model, gait, args.domain, args.tau)
    encoders, imu = sensor_vectors(model, q, v)
    contacts = ContactSet(model, prosthesis_contacts(args.domain))
    insole = contacts.insole(np.full(contacts.z_rows.size, 450.0 / max(1, contacts.z_rows.size)))
    load_cell = np.array([np.nan if args.nan_load_cell else 0.0, -450.0, 0.0])

    builder = DiagramBuilder()
    controller = builder.AddSystem(ProsthesisController(model, gait, args.mode))
    for name, value in ((ports.ENCODERS, encoders + [0.05, -0.03, 0.0, 0.0]), (ports.IMU, imu),
                        (ports.LOAD_CELL, load_cell), (ports.INSOLE, insole),
                        (ports.DOMAIN, [ports.DOMAIN_NAMES.index(args.domain)])):
        source = builder.AddSystem(ConstantVectorSource(np.asarray(value, float)))
        builder.Connect(source.get_output_port(), controller.GetInputPort(name))
    loggers = {name: LogVectorOutput(controller.GetOutputPort(name), builder, publish_period=controller.period)
               for name in (ports.PROSTHESIS_TORQUE, "qp_status", "fault_count")}
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(args.seconds)
    logs = {name: logger.FindLog(simulator.get_context()) for name, logger in loggers.items()}
    print(f"{'t (s)':>8} {'tau_pk':>9} {'tau_pa':>9} status faults")
    torque = logs[ports.PROSTHESIS_TORQUE]
    for k, t in enumerate(torque.sample_times()):
        print(f"{t:8.4f} {torque.data()[0, k]:9.3f} {torque.data()[1, k]:9.3f} "
              f"{int(logs['qp_status'].data()[0, k]):6d} {int(logs['fault_count'].data()[0, k]):6d}")


if __name__ == "__main__":
    main()
