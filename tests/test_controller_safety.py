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
from hzd_drake.model import Model
from hzd_drake.subject import reference_subject

MODEL = Model(reference_subject(1), subsystem=True)
GAIT = human_data_gait(MODEL.subject, hd.subject_data(1))
U_MAX = MODEL.effort_limits()
CONTROLS = {mode: ProsthesisControl(MODEL, GAIT, mode) for mode in ("sensor", "no-sensor", "pd")}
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
        for mode, expected in (("sensor", Status.BAD_FORCE), ("no-sensor", Status.OK), ("pd", Status.OK)):
            command = tick(mode, load_cell=np.array([np.nan, 0.0, 0.0]))
            self.assertEqual(command.status, expected, mode)
            assert_safe(self, command)

    def test_bad_state_gives_damping_or_zero(self):
        command = tick("sensor", imu=np.array([np.nan, 0.0, 0.0, 0.0]))
        self.assertEqual(command.status, Status.BAD_STATE)
        np.testing.assert_allclose(command.torque, np.clip(-CONTROLS["sensor"].config.damping * ENCODERS[2:], -U_MAX, U_MAX))
        command = tick("sensor", encoders=np.array([0.1, 0.1, np.inf, 0.0]))
        np.testing.assert_array_equal(command.torque, 0.0)

    def test_unknown_domain_gives_damping(self):
        for bad in (6, -1, 2.5, np.nan, [1, 2]):
            command = tick("sensor", domain=bad)
            self.assertEqual(command.status, Status.BAD_DOMAIN, bad)
            assert_safe(self, command)

    def test_huge_gains_are_clamped(self):
        control = ProsthesisControl(MODEL, GAIT, "pd", CONTROLS["pd"].config.replace(pd_kp=1e9))
        command = control.tick(T, ENCODERS + 0.2, IMU, GOOD["load_cell"], GOOD["insole"], RHL)
        np.testing.assert_allclose(np.abs(command.torque), U_MAX)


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
