"""The safety layer (DESIGN §5): whatever the sensors say, the torque is finite and within
±u_max, bad inputs and failed QPs fall back (PD, damping, zero) and are counted."""

import collections
import unittest

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydrake.solvers import MathematicalProgramResult

from hzd_drake import human_data as hd
from hzd_drake import ports
from hzd_drake.controllers import Memory, ProsthesisControl, Status, human_data_gait, sensor_vectors, surface_state
from hzd_drake.gait import load_shipped_gait
from hzd_drake.model import Model
from hzd_drake.subject import reference_subject

MODEL = Model(reference_subject(1), subsystem=True)
GAIT = human_data_gait(MODEL.subject, hd.subject_data(1))
U_MAX = MODEL.effort_limits()
CONTROLS = {mode: ProsthesisControl(MODEL, GAIT, mode) for mode in ("sensor", "no-sensor", "pd")}
# The impedance mode needs the gait's nodes: the shipped gait's, at the same phases.
CONTROLS["impedance"] = ProsthesisControl(MODEL, load_shipped_gait(1), "impedance")
Q, V, T = surface_state(MODEL, GAIT, "rhl", 0.4)
ENCODERS, IMU = sensor_vectors(MODEL, Q, V)
GOOD = dict(encoders=ENCODERS, imu=IMU, load_cell=np.array([0.0, -400.0, 0.0]), insole=np.array([400.0, 40.0]))
RHL = ports.DOMAIN_NAMES.index("rhl")

# Mostly plausible numbers, with NaN, ±inf and huge values mixed in.
number = st.one_of(
    st.floats(-3.0, 3.0),
    st.floats(-1e3, 1e3),
    st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1e308, 1e12, 0.0]),
    st.floats(allow_nan=True, allow_infinity=True),
)


def sensor(name):
    """Half near the good reading (the QP path), half anything."""
    good = GOOD[name]
    near = st.lists(st.floats(-0.1, 0.1), min_size=good.size, max_size=good.size).map(lambda d: good * (1 + np.array(d)))
    return st.one_of(near, st.lists(number, min_size=good.size, max_size=good.size).map(np.array))


domain = st.one_of(st.integers(0, 5), st.integers(-2, 7), number)
SEEN = collections.Counter()


def tick(mode, memory=Memory(RHL, 0.0, 0), t=T, domain=RHL, **changes):
    inputs = {**GOOD, **changes}
    return CONTROLS[mode].tick(t, inputs["encoders"], inputs["imu"], inputs["load_cell"], inputs["insole"], domain, memory)


def assert_safe(test, command):
    test.assertTrue(np.all(np.isfinite(command.torque)))
    test.assertTrue(np.all(np.abs(command.torque) <= U_MAX))


class _FailingSolver:
    """Stands in for OSQP: every solve fails."""

    def Solve(self, prog, initial_guess=None, options=None):  # noqa: N802 (Drake's name)
        return MathematicalProgramResult()


class FallbackTest(unittest.TestCase):
    def test_good_inputs_are_no_fault(self):
        for mode in CONTROLS:
            command = tick(mode)
            self.assertEqual(command.status, Status.OK, mode)
            self.assertEqual(command.memory.faults, 0)

    def test_failed_qp_falls_back_to_saturated_pd_and_counts(self):
        control = ProsthesisControl(MODEL, GAIT, "sensor")
        pd = CONTROLS["pd"].tick(T, ENCODERS + 0.3, IMU, GOOD["load_cell"], GOOD["insole"], RHL, Memory(RHL, 0.0, 0))
        for d in control.domains:
            d.qp.solvers = [(_FailingSolver(), None), (_FailingSolver(), None)]
        command = control.tick(T, ENCODERS + 0.3, IMU, GOOD["load_cell"], GOOD["insole"], RHL, Memory(RHL, 0.0, 4))
        self.assertEqual(command.status, Status.QP_FAILED)
        self.assertEqual(command.memory.faults, 5)
        np.testing.assert_allclose(command.torque, pd.torque)
        # A failure is not used as the next warm start.
        self.assertTrue(np.all(control.domains[RHL].qp.x_prev == 0.0))

    def test_a_failed_osqp_solve_is_retried_with_clarabel(self):
        control = ProsthesisControl(MODEL, GAIT, "sensor")
        reference = ProsthesisControl(MODEL, GAIT, "sensor", solver="clarabel")
        qp = control.domains[RHL].qp
        qp.solvers = [(_FailingSolver(), None)] + qp.solvers[1:]
        args = (T, ENCODERS + 0.3, IMU, GOOD["load_cell"], GOOD["insole"], RHL, Memory(RHL, 0.0, 0))
        command, expected = control.tick(*args), reference.tick(*args)
        self.assertEqual(command.status, Status.OK)
        np.testing.assert_allclose(command.torque, expected.torque, atol=1e-6)

    def test_bad_forces_fall_back_to_pd_in_the_sensor_mode_only(self):
        for mode, expected in (("sensor", Status.BAD_FORCE), ("no-sensor", Status.OK), ("pd", Status.OK),
                               ("impedance", Status.OK)):
            command = tick(mode, load_cell=np.array([np.nan, 0.0, 0.0]))
            self.assertEqual(command.status, expected, mode)
            assert_safe(self, command)
        # off the surface, where the PD law's torque is not ~0: the fallback is that torque
        off = ENCODERS + 0.3
        command, pd = tick("sensor", encoders=off, load_cell=np.array([np.nan, 0.0, 0.0])), tick("pd", encoders=off)
        self.assertEqual(command.status, Status.BAD_FORCE)
        self.assertGreater(np.abs(pd.torque).max(), 1.0)
        np.testing.assert_allclose(command.torque, pd.torque)

    def test_bad_state_gives_damping_or_zero(self):
        command = tick("sensor", imu=np.array([np.nan, 0.0, 0.0, 0.0]))
        self.assertEqual(command.status, Status.BAD_STATE)
        np.testing.assert_allclose(command.torque, np.clip(-CONTROLS["sensor"].config.damping * ENCODERS[2:], -U_MAX, U_MAX))
        command = tick("sensor", encoders=np.array([0.1, 0.1, np.inf, 0.0]))
        np.testing.assert_array_equal(command.torque, 0.0)

    def test_unknown_domain_gives_damping(self):
        damping = np.clip(-CONTROLS["sensor"].config.damping * ENCODERS[2:], -U_MAX, U_MAX)
        self.assertGreater(np.abs(damping).max(), 0.1)  # distinguishable from zero torque
        for bad in (6, -1, 2.5, np.nan, [1, 2]):
            command = tick("sensor", domain=bad)
            self.assertEqual(command.status, Status.BAD_DOMAIN, bad)
            np.testing.assert_allclose(command.torque, damping)

    def test_misshapen_or_implausible_sensor_vectors(self):
        """The shape branch of the plausibility check and finite rates beyond ``max_abs_rate``,
        which the fuzz test below reaches only by chance: damping while the encoder rates are
        usable, else zero."""
        config = CONTROLS["sensor"].config
        damping = np.clip(-config.damping * ENCODERS[2:], -U_MAX, U_MAX)
        for bad, expected in ((dict(imu=np.append(IMU, 0.0)), damping), (dict(encoders=ENCODERS[:3]), 0.0),
                              (dict(encoders=np.array([*ENCODERS[:2], 2.5 * config.max_abs_rate, 0.0])), 0.0)):
            command = tick("sensor", **bad)
            self.assertEqual(command.status, Status.BAD_STATE, bad)
            np.testing.assert_allclose(command.torque, expected)

    def test_huge_gains_are_clamped(self):
        control = ProsthesisControl(MODEL, GAIT, "pd", CONTROLS["pd"].config.replace(pd_kp=1e9))
        command = control.tick(T, ENCODERS + 0.2, IMU, GOOD["load_cell"], GOOD["insole"], RHL)
        np.testing.assert_allclose(np.abs(command.torque), U_MAX)


class StuckEncoderTest(unittest.TestCase):
    """The watchdog (``controller.yaml``): an encoder count held for ``stuck_encoder_ticks`` ticks
    while the thigh turns faster than ``stuck_thigh_rate`` is stuck — damping, and counted — until
    the count changes; a still thigh or changing counts are no fault."""

    COUNT = 2 * np.pi / 400000  # one count of the shipped encoders (sensors.yaml)

    def ticks(self, n, thigh_rate, step=lambda k: np.zeros(4)):
        """n ticks of the sensor controller; encoders ENCODERS + step(k); returns the commands."""
        control, memory, commands = CONTROLS["sensor"], Memory(RHL, T, 0), []
        imu = IMU.copy()
        for k in range(n):
            imu[1] = thigh_rate(k) if callable(thigh_rate) else thigh_rate
            command = control.tick(T + k / 111.0, ENCODERS + step(k), imu, GOOD["load_cell"], GOOD["insole"], RHL, memory)
            memory = command.memory
            commands.append(command)
        return commands

    def test_a_held_count_under_a_turning_thigh_is_stuck_after_the_configured_ticks(self):
        n = CONTROLS["sensor"].config.stuck_encoder_ticks
        self.assertGreater(n, 0)
        commands = self.ticks(n + 3, thigh_rate=1.0)
        self.assertEqual([c.status for c in commands], [Status.OK] * n + [Status.STUCK_ENCODER] * 3)
        self.assertEqual(commands[-1].memory.faults, 3)
        damping = np.clip(-CONTROLS["sensor"].config.damping * ENCODERS[2:], -U_MAX, U_MAX)
        np.testing.assert_allclose(commands[-1].torque, damping)

    def test_a_still_thigh_or_changing_counts_are_no_fault(self):
        n = CONTROLS["sensor"].config.stuck_encoder_ticks
        for case, rate, step in (("thigh still", 0.1, lambda k: np.zeros(4)),
                                 ("one count a tick", 1.0, lambda k: k * self.COUNT * np.array([1.0, 1.0, 0.0, 0.0]))):
            with self.subTest(case):
                self.assertEqual({c.status for c in self.ticks(3 * n, rate, step)}, {Status.OK})
        # One joint held is enough.
        held_ankle = self.ticks(n + 1, 1.0, lambda k: k * self.COUNT * np.array([1.0, 0.0, 0.0, 0.0]))
        self.assertEqual(held_ankle[-1].status, Status.STUCK_ENCODER)

    def test_a_joint_on_its_stop_holds_its_count_without_a_fault(self):
        """The prosthesis ankle rests on its −30° stop at push-off: a held count there is real."""
        n = CONTROLS["sensor"].config.stuck_encoder_ticks
        stop = MODEL.plant.GetPositionLowerLimits()[MODEL.index("theta_pa")]
        on_stop = self.ticks(3 * n, 1.0, lambda k: np.array([k * self.COUNT, stop - ENCODERS[1], 0.0, 0.0]))
        self.assertNotIn(Status.STUCK_ENCODER, {c.status for c in on_stop})
        off_stop = self.ticks(n + 1, 1.0, lambda k: np.array([k * self.COUNT, stop + 0.05 - ENCODERS[1], 0.0, 0.0]))
        self.assertEqual(off_stop[-1].status, Status.STUCK_ENCODER)

    def test_once_stuck_it_stays_stuck_while_the_thigh_rests_and_clears_when_the_count_changes(self):
        n = CONTROLS["sensor"].config.stuck_encoder_ticks
        commands = self.ticks(n + 6, thigh_rate=lambda k: 1.0 if k <= n else 0.0,
                              step=lambda k: np.zeros(4) if k < n + 5 else self.COUNT * np.array([1.0, 1.0, 0.0, 0.0]))
        self.assertEqual([c.status for c in commands[n:]], [Status.STUCK_ENCODER] * 5 + [Status.OK])


class FuzzTest(unittest.TestCase):
    @settings(max_examples=10000, deadline=None, suppress_health_check=list(HealthCheck))
    @given(mode=st.sampled_from(sorted(CONTROLS)), encoders=sensor("encoders"), imu=sensor("imu"),
           load_cell=sensor("load_cell"), insole=sensor("insole"), domain=domain, t=st.one_of(st.floats(0, 1), number))
    def test_every_command_is_finite_and_bounded(self, mode, encoders, imu, load_cell, insole, domain, t):
        before = Memory(RHL, 0.0, 7)
        command = CONTROLS[mode].tick(t, encoders, imu, load_cell, insole, domain, before)
        assert_safe(self, command)
        self.assertEqual(command.memory.faults, 7 + (command.status != Status.OK))
        self.assertIsInstance(command.clf_value, float)
        SEEN[command.status.name] += 1

    @classmethod
    def tearDownClass(cls):
        # The fuzzing reached both the normal path and the fallbacks.
        if SEEN:
            assert SEEN[Status.OK.name] > 0 and sum(SEEN.values()) > SEEN[Status.OK.name], SEEN
            print(f"\nfuzz: {dict(SEEN)}")


if __name__ == "__main__":
    unittest.main()
