"""The simulated station (DESIGN §1): its port contract, the routing of the two torque inputs
to the plant's actuators, and the weight check of standing on the compliant ground (§II)."""

import unittest

import numpy as np

from hzd_drake import ports
from hzd_drake.model import HUMAN_ACTUATORS, PROSTHESIS_ACTUATORS
from hzd_drake.station import PROSTHESIS_OUTPUTS, TRUTH, make_station, standing_simulator
from hzd_drake.subject import REFERENCE_SUBJECTS

SUBJECT = REFERENCE_SUBJECTS[1]


class StationPorts(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.station = make_station(SUBJECT)

    def names(self, kind):
        d = self.station.diagram
        ports_ = [d.get_input_port(i) for i in range(d.num_input_ports())] if kind == "in" else \
            [d.get_output_port(i) for i in range(d.num_output_ports())]
        return {p.get_name(): p.size() for p in ports_}

    def test_ports_follow_the_contract(self):
        self.assertEqual(self.names("in"), {ports.PROSTHESIS_TORQUE: 2, ports.HUMAN_TORQUE: 4})
        outputs = self.names("out")
        sizes = {ports.ENCODERS: 4, ports.IMU: 4, ports.LOAD_CELL: 3, ports.INSOLE: 2}
        for name, size in sizes.items():
            self.assertEqual(outputs[name], size)
            self.assertEqual(outputs[TRUTH[name]], size)
        self.assertTrue(set(PROSTHESIS_OUTPUTS) <= set(outputs))
        self.assertEqual(outputs[ports.DOMAIN], 1)
        self.assertEqual(outputs["true_domain"], 1)
        self.assertEqual(outputs["contact_forces"], 8)
        self.assertEqual(outputs[ports.STATE], self.station.model.plant.num_multibody_states())

    def test_torques_reach_the_actuators_by_name(self):
        d, plant = self.station.diagram, self.station.model.plant
        root = d.CreateDefaultContext()
        d.GetInputPort(ports.HUMAN_TORQUE).FixValue(root, [1.0, 2.0, 3.0, 4.0])
        d.GetInputPort(ports.PROSTHESIS_TORQUE).FixValue(root, [5.0, 6.0])
        u = plant.get_actuation_input_port().Eval(self.station.plant_context(root))
        by_name = dict(zip(self.station.model.actuator_names(), u))
        expected = dict(zip(HUMAN_ACTUATORS + PROSTHESIS_ACTUATORS, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]))
        self.assertEqual(by_name, expected)


class Standing(unittest.TestCase):
    def test_contact_forces_carry_the_weight(self):
        """Joints locked, released standing on the shoe springs: after 1 s the four contact
        points carry the whole weight within 0.5 % and no horizontal force to speak of."""
        station = make_station(SUBJECT)
        simulator = standing_simulator(station)
        simulator.AdvanceTo(1.0)
        forces = station.diagram.GetOutputPort("contact_forces").Eval(simulator.get_context()).reshape(4, 2)
        weight = station.model.total_mass() * 9.81
        self.assertLess(abs(forces[:, 1].sum() - weight) / weight, 0.005)
        self.assertTrue(np.all(forces[:, 1] > 0))  # all four points on the ground
        self.assertLess(abs(forces[:, 0].sum()), 0.01 * weight)


if __name__ == "__main__":
    unittest.main()


class CompliantSocket(unittest.TestCase):
    """``sensors.SocketConfig``: the weld replaced by a bushing (the wearer–device interface)."""

    def test_standing_the_load_cell_balances_the_prosthesis_and_the_socket_deflects_by_load_over_stiffness(self):
        """Free body of everything below the load cell, standing still: F_f = m g − (ground
        force on the right sole), for the weld and for the bushing (which carries less: the
        softer leg unloads onto the other); the bushing deflects |F_f| / k."""
        import dataclasses

        from hzd_drake.model import SOCKET_JOINT
        from hzd_drake.sensors import SocketConfig, load_config

        below = ("prosthesis_socket", "prosthesis_shank", "prosthesis_foot", "right_sole")
        for socket in (SocketConfig(), SocketConfig(5e4, 550.0, 3000.0, 40.0)):
            station = make_station(SUBJECT, dataclasses.replace(load_config(), socket=socket))
            plant = station.model.plant
            simulator = standing_simulator(station)
            simulator.AdvanceTo(1.0)
            root = simulator.get_context()
            f_x, f_z, _ = station.diagram.GetOutputPort(TRUTH[ports.LOAD_CELL]).Eval(root)
            ground = station.diagram.GetOutputPort("contact_forces").Eval(root).reshape(4, 2)[:2].sum(axis=0)
            weight = sum(plant.GetBodyByName(b).default_mass() for b in below) * 9.81
            with self.subTest(compliant=socket.compliant):
                self.assertGreater(-f_z, 100.0)  # it carries the body above it
                np.testing.assert_allclose([f_x, f_z], [-ground[0], weight - ground[1]], atol=0.01 * abs(f_z))
                x = plant.GetPositionsAndVelocities(station.plant_context(root))
                np.testing.assert_array_equal(station.diagram.GetOutputPort(ports.STATE).Eval(root), x[station.state_rows])
                self.assertEqual(station.state_rows.size, 22)
        offset = plant.GetJointByName(SOCKET_JOINT).get_translation(station.plant_context(root))
        np.testing.assert_allclose(np.linalg.norm(offset), np.hypot(f_x, f_z) / 5e4, rtol=0.05)

    def test_one_stiffness_alone_is_refused(self):
        import dataclasses

        from hzd_drake.sensors import SocketConfig, check_config, load_config

        with self.assertRaisesRegex(ValueError, "socket"):
            check_config(dataclasses.replace(load_config(), socket=SocketConfig(5e4, 550.0, 0.0, 0.0)))
