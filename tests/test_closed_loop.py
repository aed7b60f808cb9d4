"""The closed loop (``closed_loop``): station + prosthesis controller + human controller build,
run from the gait's start state and log every signal; the fall detector stops a walker whose
human applies no torque."""

import unittest

import numpy as np

from hzd_drake import human_data as hd
from hzd_drake import ports
from hzd_drake.closed_loop import (
    LOGGED,
    FallCriteria,
    build_closed_loop,
    gait_state,
    simulate,
    with_hip_velocity,
)
from hzd_drake.controllers.gait import human_data_gait
from hzd_drake.controllers.human import HumanController
from hzd_drake.controllers.impedance_human import GAIT_TIME, ImpedanceHuman
from hzd_drake.controllers.prosthesis_controller import GROUND_FORCE_X
from hzd_drake.controllers.safety import Status
from hzd_drake.domain_dynamics import constraint_jacobian
from hzd_drake.domain_tracker import TRUE_DOMAIN
from hzd_drake.gait import load_shipped_gait
from hzd_drake.hybrid import six_domain_walk
from hzd_drake.model import Model
from hzd_drake.subject import REFERENCE_SUBJECTS

SUBJECT = REFERENCE_SUBJECTS[1]
GAIT = human_data_gait(SUBJECT, hd.subject_data(1))


class StartState(unittest.TestCase):
    def test_start_is_consistent_with_rhs(self):
        """Contacts of rhs on the ground and still (J_h q̇ = 0), torso upright, springs loaded."""
        model = Model(SUBJECT)
        q, v = gait_state(model, GAIT)
        contacts = six_domain_walk().domain("rhs").contacts
        np.testing.assert_allclose(model.contact_positions(q, contacts)[:, 1], 0.0, atol=1e-9)
        np.testing.assert_allclose(constraint_jacobian(model, q, contacts) @ v, 0.0, atol=1e-9)
        self.assertLess(abs(q[model.index("q_pitch")]), 0.05)  # upright up to the placing correction
        self.assertGreater(q[model.index("q_rs")], 0.0)

    def test_prosthesis_gets_the_papers_zero_hip_velocity(self):
        self.assertEqual(with_hip_velocity(GAIT, 0.0).v_hip["rts"], 0.0)
        self.assertEqual(with_hip_velocity(GAIT, None).v_hip, GAIT.v_hip)
        optimized = load_shipped_gait(1)  # stays an optimized gait: the controller's fallback reads its nodes
        changed = with_hip_velocity(optimized, 0.0)
        self.assertEqual((changed.v_hip["rts"], type(changed)), (0.0, type(optimized)))
        self.assertGreater(optimized.v_hip["rts"], 0.1)
        np.testing.assert_array_equal(changed.domains["rts"].u, optimized.domains["rts"].u)


class Runs(unittest.TestCase):
    def test_short_run_logs_every_signal(self):
        loop = build_closed_loop(SUBJECT, GAIT, "sensor")
        result = simulate(loop, 0.3)
        self.assertEqual(set(result.logs), set(LOGGED))
        solved = (result.logs["qp_status"][1][0] == Status.OK) & (result.logs["qp_status"][0] > 0)
        for name, (t, data) in result.logs.items():
            with self.subTest(name):
                self.assertGreater(t.size, 100)
                if name == GROUND_FORCE_X:  # the QP's λ̄_g,x: there once a QP is solved, else NaN
                    np.testing.assert_array_equal(np.isfinite(data[0]), solved)
                    self.assertGreater(solved.mean(), 0.9)
                else:
                    self.assertTrue(np.all(np.isfinite(data)))
        torque = result.logs["human_torque"][1]
        self.assertTrue(np.all(np.abs(torque) <= loop.human.control.u_max[:, None]))
        self.assertGreater(np.abs(torque).max(), 1.0)  # the human controller acts
        self.assertGreater(result.realtime_factor, 0.0)
        self.assertAlmostEqual(result.sim_time, result.logs["state"][0][-1], delta=2e-3)
        summary = result.summary()
        for key in ("steps_completed", "fell", "realtime_factor", "knee_rmse_rad", "ankle_rmse_rad"):
            self.assertIn(key, summary)

    def test_closed_loop_runs_through_the_hardware_stub(self):
        # The controller talks to the station only over in-process LCM (hardware station +
        # device emulator). It cannot match the direct loop sample for sample — on the device
        # it ticks before the first messages arrive — but it must drive the plant; the exact
        # equivalence for a given sensor stream is tests/test_hardware.py's.
        loop = build_closed_loop(SUBJECT, GAIT, "sensor", hardware_stub=True)
        result = simulate(loop, 0.15)
        torque = result.logs["prosthesis_torque"][1]
        self.assertTrue(np.all(np.isfinite(result.logs["state"][1])))
        self.assertGreater(np.abs(torque[:, 20:]).max(), 1.0)
        self.assertGreater(result.logs["state"][0].size, 100)

    def test_limp_human_falls_and_is_reported(self):
        loop = build_closed_loop(SUBJECT, GAIT, "pd", limp_human=True)
        result = simulate(loop, 3.0, initial_state=gait_state(loop.model, GAIT, at_rest=True))
        self.assertTrue(result.fell)
        self.assertLess(result.sim_time, 3.0)  # stopped early
        self.assertTrue(result.fall_reason)
        self.assertGreater(np.abs(result.logs["human_torque"][1]).max(), 1.0)  # computed, not applied

    def test_stuck_tracker_is_a_fall(self):
        loop = build_closed_loop(SUBJECT, GAIT, "pd")
        result = simulate(loop, 1.0, criteria=FallCriteria(stuck_s=0.005))
        self.assertTrue(result.fell)
        self.assertIn("unchanged", result.fall_reason)


class HumanChoice(unittest.TestCase):
    def test_a_gait_file_gets_the_impedance_human_and_a_bezier_gait_the_inverse_dynamics_one(self):
        shipped = load_shipped_gait(1)
        self.assertIsInstance(build_closed_loop(SUBJECT, shipped, "pd").human, ImpedanceHuman)
        self.assertIsInstance(build_closed_loop(SUBJECT, GAIT, "pd").human, HumanController)
        chosen = build_closed_loop(SUBJECT, shipped, "pd", human="inverse-dynamics").human
        self.assertIsInstance(chosen, HumanController)

    def test_true_domain_feeds_the_prosthesis_the_stations_contact_domain(self):
        shipped = load_shipped_gait(1)
        for true_domain, source in ((True, TRUE_DOMAIN), (False, ports.DOMAIN)):
            loop = build_closed_loop(SUBJECT, shipped, "pd", true_domain=true_domain)
            station = loop.diagram.GetSubsystemByName("station")
            self.assertTrue(loop.diagram.AreConnected(station.GetOutputPort(source),
                                                      loop.prosthesis.GetInputPort(ports.DOMAIN)), source)

    def test_wearer_clock_feeds_the_prosthesis_the_gait_domain_on_the_human_clock(self):
        shipped = load_shipped_gait(1)
        loop = build_closed_loop(SUBJECT, shipped, "pd", wearer_clock=True)
        wearer = loop.diagram.GetSubsystemByName("wearer_domain")
        self.assertTrue(loop.diagram.AreConnected(loop.human.GetOutputPort(GAIT_TIME), wearer.get_input_port()))
        self.assertTrue(loop.diagram.AreConnected(wearer.get_output_port(), loop.prosthesis.GetInputPort(ports.DOMAIN)))
        # The domain at gait times across two cycles, mid-domain and just after each entry.
        context = wearer.CreateDefaultContext()
        for cycle in (0, 1):
            for name, d in shipped.domains.items():
                for offset in (1e-4, 0.5 * d.duration):
                    wearer.get_input_port().FixValue(context, [cycle * shipped.period + d.start + offset])
                    self.assertEqual(wearer.get_output_port().Eval(context)[0], ports.DOMAIN_NAMES.index(name))
        with self.assertRaisesRegex(ValueError, "pick one"):
            build_closed_loop(SUBJECT, shipped, "pd", wearer_clock=True, true_domain=True)
        with self.assertRaisesRegex(ValueError, "gait clock"):
            build_closed_loop(SUBJECT, GAIT, "pd", wearer_clock=True)

    def test_logged_phase_is_the_one_the_controller_ran_on(self):
        """With the station's true domain fed to the controller, the logged prosthesis domain is
        the true domain at the controller's last tick, and its entry time the tick at which the
        controller first saw it (the RMSE is evaluated on this phase)."""
        loop = build_closed_loop(SUBJECT, load_shipped_gait(1), "sensor", true_domain=True)
        logs = simulate(loop, 0.3).logs
        t, true = logs["true_domain"][0], logs["true_domain"][1][0]
        believed, entry = logs["prosthesis_domain"][1][0], logs["prosthesis_domain_time"][1][0]
        period = loop.prosthesis.period
        ticks = np.floor(t / period + 1e-9) * period  # the last tick at or before each sample
        at_tick = true[np.searchsorted(t, ticks + 1e-9, side="right") - 1]  # held between its 1 ms updates
        later = t > 0.0
        np.testing.assert_array_equal(believed[later], at_tick[later])
        self.assertGreater(np.unique(believed[later]).size, 1)  # it saw the domain change
        for value in np.unique(entry[later]):
            self.assertAlmostEqual(np.mod(value + 1e-6, period), 1e-6, places=5)  # an entry is a tick

    def test_the_impedance_human_refuses_a_gait_without_node_trajectories(self):
        with self.assertRaisesRegex(ValueError, "node trajectories"):
            build_closed_loop(SUBJECT, GAIT, "pd", human="impedance")
        with self.assertRaisesRegex(ValueError, "unknown human controller"):
            build_closed_loop(SUBJECT, GAIT, "pd", human="reflex")


if __name__ == "__main__":
    unittest.main()
