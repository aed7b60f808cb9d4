"""Sensor models (paper §II, §V) against independent computations: free bodies of the parts
below the load cell and below the insole, exact quantization, moving-average lag, and the
socket-frame kinematics of the IMU."""

import unittest

import numpy as np
from pydrake.multibody.math import SpatialForce
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from hzd_drake import ports
from hzd_drake.model import GROUND_NAME, Model
from hzd_drake.render import standing_positions
from hzd_drake.sensors import (
    INSOLE_JOINT,
    Encoders,
    Insole,
    InsoleConfig,
    LoadCell,
    ThighImu,
    EncoderConfig,
    imu_truth,
    load_config,
    noiseless,
)
from hzd_drake.station import make_station, standing_simulator
from hzd_drake.subject import REFERENCE_SUBJECTS

SUBJECT = REFERENCE_SUBJECTS[1]
PROSTHESIS_BODIES = ("prosthesis_socket", "prosthesis_shank", "prosthesis_foot", "right_sole")


def ground_wrench(plant, context, body_name, p_WO):
    """Force and moment (world frame, about the world point p_WO) of the ground on a body,
    summed from the plant's contact results at their contact points."""
    results = plant.get_contact_results_output_port().Eval(context)
    inspector = plant.get_geometry_query_input_port().Eval(context).inspector()
    f_total, m_total = np.zeros(3), np.zeros(3)
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        pair = info.point_pair()
        ground_is_b = inspector.GetName(pair.id_B) == GROUND_NAME
        body = plant.GetBodyFromFrameId(inspector.GetFrameId(pair.id_A if ground_is_b else pair.id_B))
        if body.name() != body_name:
            continue
        f = -info.contact_force() if ground_is_b else info.contact_force()
        f_total += f
        m_total += np.cross(info.contact_point() - p_WO, f)
    return f_total, m_total


def gravity_wrench(plant, context, body_names, p_WO):
    g = plant.gravity_field().gravity_vector()
    f_total, m_total = np.zeros(3), np.zeros(3)
    for name in body_names:
        body = plant.GetBodyByName(name)
        p_WBcm = plant.EvalBodyPoseInWorld(context, body).multiply(body.CalcCenterOfMassInBodyFrame(context))
        f = body.get_mass(context) * g
        f_total += f
        m_total += np.cross(p_WBcm - p_WO, f)
    return f_total, m_total


class StandingReadings(unittest.TestCase):
    """One noiseless standing run (joints locked, 1 s, settled), shared by the free-body checks."""

    @classmethod
    def setUpClass(cls):
        cls.station = make_station(SUBJECT, noiseless(load_config()))
        cls.simulator = standing_simulator(cls.station)
        cls.simulator.AdvanceTo(1.0)
        cls.root = cls.simulator.get_context()
        cls.plant = cls.station.model.plant
        cls.pc = cls.station.plant_context(cls.root)

    def port(self, name):
        return self.station.diagram.GetOutputPort(name).Eval(self.root)

    def test_load_cell_equals_free_body_below_the_socket(self):
        """F_f + gravity of the prosthesis + ground on its sole = 0, moments about the load cell."""
        X_WS = self.plant.EvalBodyPoseInWorld(self.pc, self.plant.GetBodyByName("prosthesis_socket"))
        o = X_WS.translation()
        fg, mg = ground_wrench(self.plant, self.pc, "right_sole", o)
        fw, mw = gravity_wrench(self.plant, self.pc, PROSTHESIS_BODIES, o)
        R = X_WS.rotation().matrix()
        f_S, m_S = R.T @ -(fg + fw), R.T @ -(mg + mw)
        expected = np.array([f_S[0], f_S[2], -m_S[1]])
        np.testing.assert_allclose(self.port("true_load_cell"), expected, atol=0.02)
        np.testing.assert_allclose(self.port(ports.LOAD_CELL), expected, atol=0.02)
        np.testing.assert_allclose(self.port("true_load_cell"), self.station.model.socket_reaction(self.pc), atol=1e-9)
        self.assertLess(expected[1], -300.0)  # the human pushes down on the prosthesis

    def test_insole_equals_free_body_of_the_shoe_sole(self):
        """Force on the foot from the sole = ground on the sole + its weight (statics of the
        sole); moment about the insole point P, in the foot frame."""
        joint = self.plant.GetJointByName(INSOLE_JOINT)
        X_WP = joint.frame_on_parent().CalcPoseInWorld(self.pc)
        p = X_WP.translation()
        fg, mg = ground_wrench(self.plant, self.pc, "right_sole", p)
        fw, mw = gravity_wrench(self.plant, self.pc, ("right_sole",), p)
        R = X_WP.rotation().matrix()
        f_P, m_P = R.T @ (fg + fw), R.T @ (mg + mw)
        expected = np.array([f_P[2], -m_P[1]])
        np.testing.assert_allclose(self.port("true_insole"), expected, atol=0.02)
        # the reading averages the last 64 ms, while the stand still settles by ~0.1 N
        np.testing.assert_allclose(self.port(ports.INSOLE), expected, atol=0.2)
        self.assertGreater(expected[0], 300.0)

    def test_reaction_force_already_contains_the_shoe_spring(self):
        """Drake's reaction force of the spring joint includes the spring and damper along the
        axis: its axial part equals k q_rs + d q̇_rs (so insole_truth must not add them)."""
        joint = self.plant.GetJointByName(INSOLE_JOINT)
        on_sole = self.plant.get_reaction_forces_output_port().Eval(self.pc)[int(joint.index())]
        q = self.plant.GetPositions(self.pc)[joint.position_start()]
        v = self.plant.GetVelocities(self.pc)[joint.velocity_start()]
        spring = 60000.0 * q + joint.default_damping() * v
        self.assertAlmostEqual(-on_sole.translational()[2], spring, delta=0.5)
        self.assertGreater(spring, 300.0)


class EncoderModel(unittest.TestCase):
    def test_quantized_angles_and_differenced_rate(self):
        model = Model(SUBJECT, builder=DiagramBuilder())
        config = EncoderConfig(counts_per_rev=4096, period_s=0.001)  # coarse: quantization visible
        nq, nx = model.num_positions, model.plant.num_multibody_states()
        x0, x1 = np.zeros(nx), np.zeros(nx)
        k, a = model.index("theta_pk"), model.index("theta_pa")
        x0[k], x1[k], x1[a] = 0.2, 0.7, -0.1  # ramps over 1 s: 0.5 rad/s, −0.1 rad/s
        x0[nq + k], x1[nq + k], x0[nq + a], x1[nq + a] = 0.5, 0.5, -0.1, -0.1
        builder = DiagramBuilder()
        source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.column_stack([x0, x1]))))
        encoders = builder.AddSystem(Encoders(model, config))
        builder.Connect(source.get_output_port(), encoders.GetInputPort("state"))
        diagram = builder.Build()
        simulator = Simulator(diagram)
        simulator.AdvanceTo(0.05)
        reading = encoders.GetOutputPort(ports.ENCODERS).Eval(encoders.GetMyContextFromRoot(simulator.get_context()))
        resolution = 2 * np.pi / 4096
        t_sample = 0.049  # the last sample taken before t = 0.05
        true = np.array([0.2 + 0.5 * t_sample, -0.1 * t_sample])
        np.testing.assert_allclose(reading[:2] / resolution, np.round(reading[:2] / resolution), atol=1e-9)
        self.assertTrue(np.all(np.abs(reading[:2] - true) <= resolution / 2 + 1e-12))
        # the rate is a whole number of counts per period, within one count of the true rate
        counts = reading[2:] * config.period_s / resolution
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
        self.assertTrue(np.all(np.abs(reading[2:] - [0.5, -0.1]) <= resolution / config.period_s + 1e-9))


class InsoleLag(unittest.TestCase):
    def test_moving_average_ramps_over_n_scans(self):
        """A force step reaches the reading in N equal steps: the mean of the last N scans."""
        model = Model(SUBJECT, builder=DiagramBuilder())
        config = InsoleConfig(scan_period_s=0.002, average_scans=8)
        insole = Insole(model, config)
        context = insole.CreateDefaultContext()
        insole.GetInputPort("state").FixValue(context, np.concatenate([standing_positions(model),
                                                                       np.zeros(model.plant.num_velocities())]))
        forces = [SpatialForce.Zero() for _ in range(model.plant.num_joints())]
        port = insole.GetInputPort("reaction_forces")
        port.FixValue(context, forces)
        simulator = Simulator(insole, context)
        simulator.AdvanceTo(0.0101)
        forces[int(model.plant.GetJointByName(INSOLE_JOINT).index())] = SpatialForce([0, 0, 0], [0, 0, -100.0])
        port.FixValue(context, forces)  # 100 N pushing the foot up from now on
        readings = []
        for k in range(1, 11):
            simulator.AdvanceTo(0.0101 + k * config.scan_period_s)
            readings.append(insole.GetOutputPort(ports.INSOLE).Eval(context)[0])
        np.testing.assert_allclose(readings, 100.0 * np.minimum(np.arange(1, 11), 8) / 8, atol=1e-9)


class ImuKinematics(unittest.TestCase):
    def test_socket_pitch_rate_and_velocity_match_finite_differences(self):
        model = Model(SUBJECT)
        q = model.positions(q_x=0.1, q_z=0.9, q_pitch=0.1, theta_rh=0.2)
        v = model.positions(q_x=1.2, q_z=-0.1, q_pitch=0.5, theta_rh=-1.0)  # nq = nv for this model
        context = model.set_state(q, v)
        reading = imu_truth(model, context)
        self.assertAlmostEqual(reading[0], 0.1 + 0.2, places=12)  # both rotate about −y
        h = 1e-6
        socket = model.plant.GetBodyByName("prosthesis_socket")

        def pose(qq):
            X = model.plant.EvalBodyPoseInWorld(model.set_state(qq), socket)
            return np.array([imu_truth(model, model.context)[0], *X.translation()[[0, 2]]])

        rate = (pose(q + h * v) - pose(q - h * v)) / (2 * h)
        np.testing.assert_allclose(reading[1:], rate, atol=1e-6)


class Noise(unittest.TestCase):
    def test_noisy_readings_are_reproducible(self):
        def run():
            station = make_station(SUBJECT)
            simulator = standing_simulator(station)
            simulator.AdvanceTo(0.05)
            root = simulator.get_context()
            return {name: station.diagram.GetOutputPort(name).Eval(root).copy()
                    for name in (ports.IMU, ports.LOAD_CELL, ports.INSOLE, "true_load_cell")}

        a, b = run(), run()
        for name in a:
            np.testing.assert_array_equal(a[name], b[name])
        self.assertGreater(np.abs(a[ports.LOAD_CELL] - a["true_load_cell"]).max(), 1e-3)

    def test_noise_and_bias_have_the_configured_sizes(self):
        """2000 samples of the thigh IMU and the load cell on a fixed state: the errors' means are
        the configured biases and their standard deviations the configured noise, channel by
        channel (a swapped or dropped channel shows)."""
        config, model, n = load_config(), Model(SUBJECT), 2000
        x = np.concatenate([standing_positions(model), 0.1 * np.ones(model.plant.num_velocities())])
        c = config.imu
        cases = (
            (ThighImu(model, c), c.period_s, [c.pitch_bias_rad, c.pitch_rate_bias_rad_s, 0.0, 0.0],
             [c.pitch_noise_rad, c.pitch_rate_noise_rad_s, c.velocity_noise_m_s, c.velocity_noise_m_s]),
            (LoadCell(model, config.load_cell), config.load_cell.period_s, [0.0, 0.0, 0.0],
             [config.load_cell.force_noise_n, config.load_cell.force_noise_n, config.load_cell.moment_noise_nm]),
        )
        for sensor, period, bias, std in cases:
            with self.subTest(sensor=type(sensor).__name__):
                self.assertGreater(min(std), 0.0)
                context = sensor.CreateDefaultContext()
                sensor.GetInputPort("state").FixValue(context, x)
                if sensor.HasInputPort("reaction_forces"):
                    forces = [SpatialForce.Zero() for _ in range(model.plant.num_joints())]
                    sensor.GetInputPort("reaction_forces").FixValue(context, forces)
                truth = sensor.GetOutputPort("truth").Eval(context).copy()
                errors = []
                for k in range(n):
                    context.SetTime(k * period)
                    errors.append(sensor.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector() - truth)
                errors = np.array(errors)
                within = np.abs(errors.mean(axis=0) - bias) <= 4 * np.asarray(std) / np.sqrt(n)  # per channel
                self.assertTrue(np.all(within), (errors.mean(axis=0), bias))
                np.testing.assert_allclose(errors.std(axis=0), std, rtol=0.1)


if __name__ == "__main__":
    unittest.main()
