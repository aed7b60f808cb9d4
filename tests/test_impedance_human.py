"""The impedance human (``controllers.impedance_human``): on the gait it returns the gait's own
torques and runs its clock at rate 1; its clock waits for a lagging hip; its stance hip holds the
torso; it never returns a non-finite or out-of-bound torque; and with the ideal prosthesis it
walks the shipped gait on the contact station."""

import unittest

import numpy as np
from pydrake.systems.analysis import Simulator

from hzd_drake.closed_loop import gait_state
from hzd_drake.contact_plant import FALL_HEIGHT_FRACTION
from hzd_drake.controllers.human import HumanStatus
from hzd_drake.controllers.impedance_human import GAIT_TIME, GaitPlayback, ImpedanceHumanControl, ideal_walker
from hzd_drake.gait import load_shipped_gait
from hzd_drake.model import HUMAN_ACTUATORS, PROSTHESIS_ACTUATORS, Model
from hzd_drake.subject import REFERENCE_SUBJECTS

SUBJECT = REFERENCE_SUBJECTS[1]


class Fixture(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.model = Model(SUBJECT)
        cls.gait = load_shipped_gait(1)
        cls.control = ImpedanceHumanControl(cls.model, cls.gait)
        cls.nq = cls.model.num_positions

    def on_gait(self, tau):
        q, v, u, domain = self.gait.sample(tau)
        return np.concatenate([q, v]), u, domain


class OnTheGait(Fixture):
    def test_returns_the_gaits_torques_and_keeps_the_clock(self):
        for tau in (0.05, 0.3, 0.7, 1.1):
            x, u, _ = self.on_gait(tau)
            torque, status, tau_next = self.control.tick(x, tau)
            expected = u[[self.gait.actuators.index(a) for a in HUMAN_ACTUATORS]]
            np.testing.assert_allclose(torque, expected, atol=1e-9)
            self.assertEqual(status, HumanStatus.EXACT)
            self.assertAlmostEqual(tau_next, tau + self.control.period, places=12)

    def test_the_next_cycle_is_the_same_gait_one_stride_ahead(self):
        x, u, _ = self.on_gait(0.3)
        x[self.model.index("q_x")] += self.gait.stride_length
        torque, _, tau_next = self.control.tick(x, 0.3 + self.gait.period)
        np.testing.assert_allclose(torque, u[[self.gait.actuators.index(a) for a in HUMAN_ACTUATORS]], atol=1e-9)
        self.assertAlmostEqual(tau_next, 0.3 + self.gait.period + self.control.period, places=12)


class Reflexes(Fixture):
    def test_clock_slows_for_a_lagging_hip_and_speeds_up_for_a_leading_one_within_bounds(self):
        c = self.control.config
        for shift, rate in ((-0.04, 1.0 - 0.04 * c.clock_gain), (0.04, 1.0 + 0.04 * c.clock_gain),
                            (-1.0, c.rate_bounds[0]), (1.0, c.rate_bounds[1])):
            x, _, _ = self.on_gait(0.3)
            x[self.model.index("q_x")] += shift
            _, _, tau_next = self.control.tick(x, 0.3)
            self.assertAlmostEqual((tau_next - 0.3) / self.control.period, rate, places=9)

    def test_the_stance_hip_answers_the_torso_pitch_and_the_other_joints_do_not(self):
        pitch = self.model.index("q_pitch")
        for tau in (0.3, 0.3 + self.gait.period / 2):  # rts (right stance), lts (left stance)
            x, _, domain = self.on_gait(tau)
            hip = HUMAN_ACTUATORS.index("right_hip" if domain.startswith("r") else "left_hip")
            base, _, _ = self.control.tick(x, tau)
            x[pitch] += 0.01
            leaned, _, _ = self.control.tick(x, tau)
            change = leaned - base
            self.assertAlmostEqual(change[hip], self.control.config.torso_k_p * 0.01, places=6, msg=domain)
            np.testing.assert_allclose(np.delete(change, hip), 0.0, atol=1e-9)

    def test_push_off_grows_with_the_speed_deficit_in_left_stance(self):
        tau = self.gait.domains["lhl"].start + 0.5 * self.gait.duration["lhl"]
        x, u, _ = self.on_gait(tau)
        x[self.nq + self.model.index("q_x")] -= 0.1  # 0.1 m/s slow
        torque, _, _ = self.control.tick(x, tau)
        ankle = HUMAN_ACTUATORS.index("left_ankle")
        u_ff = u[self.gait.actuators.index("left_ankle")]
        self.assertAlmostEqual(torque[ankle], u_ff * (1.0 + 0.1 * self.control.config.push_off), places=6)


class Safety(Fixture):
    def test_bad_input_gives_zero_torque(self):
        x, _, _ = self.on_gait(0.3)
        nan = x.copy()
        nan[4] = np.nan
        fast = x.copy()
        fast[self.nq + 4] = 1e3
        for state, tau in ((nan, 0.3), (fast, 0.3), (x[:-1], 0.3), (x, np.nan)):
            torque, status, tau_next = self.control.tick(state, tau)
            self.assertEqual(status, HumanStatus.BAD_INPUT)
            np.testing.assert_array_equal(torque, 0.0)
            self.assertTrue(np.isfinite(tau_next))

    def test_torque_is_finite_and_bounded_whatever_the_state(self):
        rng = np.random.default_rng(3)
        x0, _, _ = self.on_gait(0.3)
        for _ in range(50):
            x = x0 + rng.normal(0.0, 1.0, x0.size) * rng.choice([0.1, 1.0, 10.0])
            torque, status, _ = self.control.tick(x, rng.uniform(0, 5))
            self.assertTrue(np.all(np.isfinite(torque)))
            self.assertTrue(np.all(np.abs(torque) <= self.control.u_max))


class Playback(Fixture):
    def test_on_the_gait_the_ideal_prosthesis_commands_the_gaits_torque_and_pd_off_it(self):
        from pydrake.systems.framework import DiagramBuilder

        builder = DiagramBuilder()
        device = builder.AddSystem(GaitPlayback(self.model, self.gait))
        diagram = builder.Build()
        context = device.GetMyContextFromRoot(diagram.CreateDefaultContext())
        columns = [self.gait.actuators.index(a) for a in PROSTHESIS_ACTUATORS]
        knee = self.model.index("theta_pk")
        for tau, offset in ((0.3, 0.0), (0.9, 0.0), (0.9, 0.01)):
            x, u, _ = self.on_gait(tau)
            x[knee] += offset
            device.GetInputPort("state").FixValue(context, x)
            device.GetInputPort(GAIT_TIME).FixValue(context, [tau])
            torque = device.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector()
            expected = u[columns] - np.array([device.k_p * offset, 0.0])
            np.testing.assert_allclose(torque, np.clip(expected, -device.u_max, device.u_max), atol=1e-9)

    def test_on_its_own_phase_it_plays_the_sensed_domain_from_its_entry(self):
        from pydrake.systems.framework import DiagramBuilder

        from hzd_drake import ports
        from hzd_drake.controllers.impedance_human import domain_clock

        for i, name in enumerate(ports.DOMAIN_NAMES):
            start, duration = self.gait.domains[name].start, self.gait.duration[name]
            self.assertEqual(domain_clock(self.gait, i, 0.0), start)
            self.assertAlmostEqual(domain_clock(self.gait, i, 0.4 * duration), start + 0.4 * duration, places=12)
            late = domain_clock(self.gait, i, 3.0 * duration)  # the next domain not yet sensed: held
            self.assertEqual(self.gait.domain_at(late), name)
            self.assertAlmostEqual(late, start + duration, places=5)
        self.assertTrue(np.isnan(domain_clock(self.gait, -1, 0.1)))

        builder = DiagramBuilder()
        device = builder.AddSystem(GaitPlayback(self.model, self.gait, clock="domain"))
        diagram = builder.Build()
        root = diagram.CreateDefaultContext()
        context = device.GetMyContextFromRoot(root)
        lts = ports.DOMAIN_NAMES.index("lts")
        entry, since = 2.0, 0.05
        root.SetTime(entry + since)
        x, u, _ = self.on_gait(self.gait.domains["lts"].start + since)
        device.GetInputPort("state").FixValue(context, x)
        device.GetInputPort("true_domain").FixValue(context, [lts])
        device.GetInputPort("true_domain_time").FixValue(context, [entry])
        torque = device.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector()
        columns = [self.gait.actuators.index(a) for a in PROSTHESIS_ACTUATORS]
        np.testing.assert_allclose(torque, np.clip(u[columns], -device.u_max, device.u_max), atol=1e-6)
        device.GetInputPort("true_domain").FixValue(context, [-1])  # no domain known: no torque
        np.testing.assert_array_equal(device.EvalUniquePeriodicDiscreteUpdate(context).get_vector().CopyToVector(),
                                      np.zeros(2))
        with self.assertRaises(ValueError):
            GaitPlayback(self.model, self.gait, clock="wall")


class IdealWalker(Fixture):
    def test_walks_three_cycles_of_the_shipped_gait_on_the_contact_station(self):
        diagram, station = ideal_walker(SUBJECT, self.gait)
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        q, v = gait_state(self.model, self.gait)
        station.set_state(context, q, v)
        simulator.Initialize()
        z, x_index = self.model.index("q_z"), self.model.index("q_x")
        duration = 3.0 * self.gait.period
        for t in np.arange(0.1, duration, 0.1):
            simulator.AdvanceTo(t)
            x = diagram.GetOutputPort("state").Eval(context)
            self.assertGreater(x[z], FALL_HEIGHT_FRACTION * q[z], f"fell at {t:.1f} s")
            self.assertLess(abs(x[self.model.index("q_pitch")]), 0.5)
        tau = diagram.GetOutputPort(GAIT_TIME).Eval(context)[0]
        self.assertGreater(tau, 2.7 * self.gait.period)  # the clock kept (nearly) the gait's pace
        self.assertGreater(x[x_index] - q[x_index], 2.7 * self.gait.stride_length)


if __name__ == "__main__":
    unittest.main()
