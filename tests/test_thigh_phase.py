"""The device's phase from its thigh IMU (``hzd_drake.thigh_phase``): the gait's thigh loop
against the plant's own socket kinematics, the estimator on a synthetic wearer (locking,
pace, dropouts, acquisition), the System's extrapolation, and a closed-loop walk on it."""

import dataclasses
import unittest
from pathlib import Path

import numpy as np

from hzd_drake import ports, sensors
from hzd_drake.closed_loop import build_closed_loop, simulate
from hzd_drake.controllers import config as controller_config
from hzd_drake.gait import load_shipped_gait
from hzd_drake.model import Model
from hzd_drake.subject import REFERENCE_SUBJECTS
from hzd_drake.support import SupportConfig
from hzd_drake.thigh_phase import THIGH_PHASE, ThighLoop, ThighPhase, ThighPhaseTracker

DT = 1.0 / 111.0
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def wrapped(a, b, period):
    """a − b on the stride's circle, in (−period/2, period/2]."""
    return (a - b + period / 2) % period - period / 2


class Estimator(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.gait = load_shipped_gait(1)
        cls.full, cls.sub = Model(REFERENCE_SUBJECTS[1]), Model(REFERENCE_SUBJECTS[1], subsystem=True)
        cls.loop = ThighLoop(cls.full, cls.sub, cls.gait)
        cls.config = sensors.ThighPhaseConfig()

    def test_loop_is_the_socket_imu_of_the_gait(self):
        """The splines against the IMU's truth (the socket body's pose and velocity in the plant) at
        the gait's nodes, which are not among the spline's samples."""
        context = self.full.plant.CreateDefaultContext()
        for name, d in self.gait.domains.items():
            for k in (1, len(d.t) // 2):
                self.full.plant.SetPositionsAndVelocities(context, np.concatenate([d.q[k], d.v[k]]))
                pitch, rate = sensors.imu_truth(self.full, context)[:2]
                t = d.start + d.t[k]
                self.assertAlmostEqual(float(self.loop.pitch(t)), pitch, delta=2e-3, msg=name)
                self.assertAlmostEqual(float(self.loop.rate(t)), rate, delta=0.05, msg=name)

    def follow(self, pace, t0_error, seconds, dropout=(), config=None):
        """Run the estimator on a noiseless wearer at ``pace`` × the gait's rate, started
        ``t0_error`` s off; the errors (s) of every tick and the last rate."""
        estimator, state = ThighPhase(self.loop, config or self.config), (t0_error, 1.0, True, np.nan)
        errors, period = [], self.loop.period
        for k in range(1, int(seconds / DT)):
            truth = (pace * k * DT) % period
            pitch, rate = self.loop.pitch(truth), pace * self.loop.rate(truth)
            if any(a <= k * DT < b for a, b in dropout):
                pitch = rate = np.nan
            state = estimator.step(state, pitch, rate, DT)
            errors.append(wrapped(state[0], truth, period))
        return np.array(errors), state[1]

    def test_locks_from_an_offset(self):
        """Started 100 ms off either way: within 10 ms after a second; the rate estimate, kicked
        by the start, settles over the next seconds."""
        for offset in (0.1, -0.1):
            errors, rate = self.follow(1.0, offset, 8.0)
            self.assertLess(np.abs(errors[int(1.0 / DT):int(2.0 / DT)]).max(), 0.01)
            self.assertLess(np.abs(errors[int(6.0 / DT):]).max(), 0.003)
            self.assertAlmostEqual(rate, 1.0, delta=0.005)

    def test_follows_a_slower_or_faster_wearer(self):
        """The rate estimate takes up the pace (8 % off, subject 1's spread); on a fixed rate the
        estimate would settle ~30 ms behind or ahead."""
        fixed = dataclasses.replace(self.config, rate_gain_per_s2=0.0)
        for pace in (0.92, 1.08):
            errors, rate = self.follow(pace, 0.0, 8.0)
            self.assertAlmostEqual(rate, pace, delta=0.01)
            self.assertLess(np.abs(errors[int(6.0 / DT):]).max(), 0.005)
            errors, rate = self.follow(pace, 0.0, 8.0, config=fixed)
            self.assertEqual(rate, 1.0)
            self.assertGreater(np.abs(errors[int(6.0 / DT):]).mean(), 0.02)

    def test_dead_reckons_through_a_dropout(self):
        errors, _ = self.follow(1.0, 0.0, 3.0, dropout=((1.0, 1.5),))
        self.assertTrue(np.all(np.isfinite(errors)))
        self.assertLess(np.abs(errors[int(0.5 / DT):int(1.5 / DT)]).max(), 0.005)  # rate was 1: exact
        self.assertLess(np.abs(errors[-int(1.0 / DT):]).max(), 0.003)

    def test_acquires_anywhere_on_the_stride(self):
        """On the second of two consecutive samples that agree; a first sample alone never locks."""
        estimator, period = ThighPhase(self.loop, self.config), self.loop.period
        for truth in np.linspace(0.05, period - 0.05, 7):
            state = estimator.step((0.0, 1.0, False, np.nan), self.loop.pitch(truth), self.loop.rate(truth), DT)
            self.assertFalse(state[2])
            t, _, locked, _ = estimator.step(state, self.loop.pitch(truth + DT), self.loop.rate(truth + DT), DT)
            self.assertTrue(locked)
            self.assertLess(abs(wrapped(t, truth + DT, period)), 0.03, msg=truth)
        state = estimator.step((0.3, 1.0, False, 0.5), np.nan, 0.0, DT)  # waits, and forgets the candidate
        self.assertEqual(state[:3], (0.3, 1.0, False))
        self.assertTrue(np.isnan(state[3]))

    def test_a_placeholder_sample_does_not_take_the_lock(self):
        """The hardware stub's zeros before its first message, then the walk from the gait's start:
        locked on the first two real samples, at the real phase."""
        estimator, state = ThighPhase(self.loop, self.config), (0.0, 1.0, False, np.nan)
        state = estimator.step(state, 0.0, 0.0, DT)
        for k in (1, 2):
            state = estimator.step(state, self.loop.pitch(k * DT), self.loop.rate(k * DT), DT)
        self.assertTrue(state[2])
        self.assertLess(abs(wrapped(state[0], 2 * DT, self.loop.period)), 0.03)

    def test_a_known_start_is_locked_from_the_first_tick(self):
        """With ``initial_phase_s`` the estimate is that phase at t = 0, before and after the first
        update on a sample of the gait there (the state is the previous tick's)."""
        start = self.gait.domains["lhs"].start
        tracker = ThighPhaseTracker(self.full, self.sub, self.gait, self.config, DT, 0.004, initial_phase_s=start)
        context = tracker.CreateDefaultContext()
        imu = np.array([self.loop.pitch(start), self.loop.rate(start), 0.0, 0.0])
        tracker.get_input_port().FixValue(context, imu)
        self.assertAlmostEqual(tracker.GetOutputPort(THIGH_PHASE).Eval(context)[0], start + 0.002, places=12)
        state = context.get_mutable_discrete_state()
        tracker.CalcForcedDiscreteVariableUpdate(context, state)
        context.SetDiscreteState(state.get_vector().CopyToVector())
        phase = tracker.GetOutputPort(THIGH_PHASE).Eval(context)
        self.assertLess(abs(phase[0] - start - 0.002), 1e-3)
        self.assertEqual(list(phase[1:]), [1.0, 1.0])

    def test_system_extrapolates_to_the_read(self):
        """The output is the gait's domain at t̂ + r̂ (time since the update + half an IMU period)."""
        tracker = ThighPhaseTracker(self.full, self.sub, self.gait, self.config, DT, imu_period_s=0.004)
        context = tracker.CreateDefaultContext()
        tracker.get_input_port().FixValue(context, np.zeros(ports.IMU_SIZE))
        start = self.gait.domains["rts"].start - 0.004  # 4 ms before rts on the gait
        context.SetDiscreteState(np.array([start, 1.1, 1.0, np.nan, 2.0]))
        context.SetTime(2.005)
        phase = tracker.GetOutputPort(THIGH_PHASE).Eval(context)
        self.assertAlmostEqual(phase[0], start + 1.1 * (0.005 + 0.002), places=12)
        self.assertEqual(list(phase[1:]), [1.1, 1.0])  # r̂, locked
        self.assertEqual(tracker.GetOutputPort(ports.DOMAIN).Eval(context)[0], ports.DOMAIN_NAMES.index("rts"))
        context.SetTime(2.0)  # at the update itself: 2.2 ms ahead, still rhs
        self.assertEqual(tracker.GetOutputPort(ports.DOMAIN).Eval(context)[0], ports.DOMAIN_NAMES.index("rhs"))


class Config(unittest.TestCase):
    def test_bad_values_are_refused(self):
        good = sensors.load_config()
        for change in ({"rate_bounds": [1.1, 1.3]}, {"rate_bounds": [0.7]}, {"gain_per_s": 0.0},
                       {"rate_gain_per_s2": -1.0}, {"max_step_s": 0.0}, {"acquire_window_s": 0.0}):
            bad = dataclasses.replace(good, thigh_phase=dataclasses.replace(good.thigh_phase, **change))
            with self.assertRaisesRegex(ValueError, "thigh_phase"):
                sensors.check_config(bad)

    def test_runs_through_the_hardware_stub(self):
        """Over LCM the tracker reads the hardware station's decoded IMU, as the controller does;
        the placeholder of zeros before the first message moves the known start by one bounded
        step at most."""
        loop = build_closed_loop(REFERENCE_SUBJECTS[1], load_shipped_gait(1), hardware_stub=True, thigh_phase=True)
        walk = simulate(loop, 0.05)
        t, phase = walk.logs[THIGH_PHASE]
        self.assertTrue(np.all(phase[2] == 1))
        self.assertLess(np.abs(wrapped(phase[0], t, loop.gait.period)).max(), 0.01)

    def test_one_phase_source_at_a_time(self):
        with self.assertRaisesRegex(ValueError, "pick one"):
            build_closed_loop(REFERENCE_SUBJECTS[1], load_shipped_gait(1), thigh_phase=True, wearer_clock=True)


class ClosedLoop(unittest.TestCase):
    def test_device_phase_keeps_the_wearers_time(self):
        """Subject 2, the stiff example configs, ≤ 100 N of handrail: 3 s on the thigh phase, no
        fall, and every domain the device enters it enters within 40 ms of the wearer's clock
        (the insole tracker is 200 ms early at lhs on such walks, findings §6)."""
        subject, gait = REFERENCE_SUBJECTS[2], load_shipped_gait(2)
        loop = build_closed_loop(
            subject, gait, thigh_phase=True, support=SupportConfig(bound=(100.0, 100.0, 0.0)),
            prosthesis_config=controller_config.load_config(EXAMPLES / "stiff_controller.yaml"),
            station_config=sensors.load_config(EXAMPLES / "unaveraged_insole.yaml"))
        walk = simulate(loop, 3.0)
        self.assertFalse(walk.fell, walk.fall_reason)
        t, clock = walk.logs["gait_time"]
        t_phase, phase = walk.logs[THIGH_PHASE]  # logged whenever the thigh phase runs
        np.testing.assert_array_equal(t_phase, t)
        error = wrapped(phase[0], clock[0] % gait.period, gait.period)[t >= 1.0]
        self.assertLess(np.abs(error).max(), 0.04)
        summary = walk.extra["thigh_phase"]  # what `simulate` reports
        self.assertAlmostEqual(summary["median_ms"], 1e3 * np.median(error), places=9)
        self.assertAlmostEqual(summary["p95_abs_ms"], 1e3 * np.percentile(np.abs(error), 95), places=9)
        self.assertLess(summary["lock_s"], 0.03)
        self.assertTrue(np.all((phase[1] >= 0.7) & (phase[1] <= 1.3)))
        self.assertTrue(np.all(phase[2, t >= 0.03] == 1))  # locked from the second tick on
        wearer = np.array([ports.DOMAIN_NAMES.index(gait.domain_at(x)) for x in clock[0]])
        t_device, device = walk.logs["prosthesis_domain"]
        device = np.interp(t, t_device, device[0]).round().astype(int)
        offsets = []
        for d in range(len(ports.DOMAIN_NAMES)):
            entered = t[1:][(wearer[1:] == d) & (wearer[:-1] != d)]
            followed = t[1:][(device[1:] == d) & (device[:-1] != d)]
            offsets += [followed[np.argmin(np.abs(followed - x))] - x for x in entered]
        self.assertGreaterEqual(len(offsets), 10)
        self.assertLess(np.abs(offsets).max(), 0.04, np.round(offsets, 3))

    def test_the_impedance_device_walks_without_a_handrail(self):
        """The "impedance" mode (the gait's torque plus PD; not the paper's) on the thigh phase,
        shipped configs, no handrail: subject 1 walks two strides, tracking its knee and ankle
        within the paper's hardware RMSE (0.0228 / 0.0179 rad; findings §6, session 18)."""
        gait = load_shipped_gait(1)
        walk = simulate(build_closed_loop(REFERENCE_SUBJECTS[1], gait, "impedance", thigh_phase=True),
                        2 * gait.period)
        self.assertFalse(walk.fell, walk.fall_reason)
        self.assertGreaterEqual(walk.steps_completed, 1)
        self.assertLess(walk.knee_rmse_rad, 0.0228)
        self.assertLess(walk.ankle_rmse_rad, 0.0179)

    def test_the_impedance_device_walks_through_the_hardware_stub(self):
        """The same walk with the controller behind LCM and the hardware safety layer (watchdog,
        clamp, slew limit): no fall in two strides, the knee and ankle within 0.05 rad RMSE
        (9 steps: 0.043 / 0.027 rad, findings §6, session 18)."""
        gait = load_shipped_gait(1)
        loop = build_closed_loop(REFERENCE_SUBJECTS[1], gait, "impedance", thigh_phase=True, hardware_stub=True)
        walk = simulate(loop, 2 * gait.period)
        self.assertFalse(walk.fell, walk.fall_reason)
        self.assertGreaterEqual(walk.steps_completed, 1)
        self.assertLess(max(walk.knee_rmse_rad, walk.ankle_rmse_rad), 0.05)
