"""Fault injection (``faults``) and the robustness campaign (``robustness``, ``hzd-drake robustness``):
each fault changes its signal exactly as specified inside its window and not outside, latency
delays by whole samples, model mismatch scales the plant's masses, the push applies its impulse,
parse errors name the fault, and the quick campaign writes both tables with bounded, finite
torques — whether or not the walker falls."""

import contextlib
import dataclasses
import csv
import io
import json
import math
import tempfile
import unittest
from pathlib import Path
from types import SimpleNamespace
from unittest import mock

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from hzd_drake import cli, ports, robustness
from hzd_drake.closed_loop import build_closed_loop, simulate
from hzd_drake.controllers.safety import Status
from hzd_drake.faults import (
    FAULTS,
    HUMAN_LINKS,
    PROSTHESIS_LINKS,
    Fault,
    Push,
    Wiring,
    default_faults,
    insert_faults,
    parse_fault,
)
from hzd_drake.gait import load_shipped_gait
from hzd_drake.sensors import load_config
from hzd_drake.station import make_station
from hzd_drake.subject import REFERENCE_SUBJECTS
from momentum import external_impulse

H, TICK = 0.001, 1.0 / 111.0  # plant step, controller period
SIZES = {ports.ENCODERS: 4, ports.IMU: 4, ports.LOAD_CELL: 3, ports.INSOLE: 2, ports.DOMAIN: 1}
CONFIG = load_config()
STATION = SimpleNamespace(config=CONFIG, model=SimpleNamespace(plant=SimpleNamespace(time_step=lambda: H)))
ONSET, DURATION = 0.1, 0.2


class Ramp(LeafSystem):
    """A test input held on a grid like the station's sensors: k·(1, 2, …) after k updates."""

    def __init__(self, size: int, period: float):
        super().__init__()
        self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period, 0.0, lambda context, state: state.set_value([context.get_discrete_state_vector()[0] + 1]))
        self.DeclareVectorOutputPort("y", size, lambda context, out: out.SetFromVector(
            context.get_discrete_state_vector()[0] * np.arange(1.0, size + 1)), {self.xd_ticket()})


def spliced(faults):
    """Ramps on the five prosthesis sensor ports (1 ms) and the torque (controller period) through
    ``faults``; returns the Diagram with the faulted signals exported under the port names."""
    builder = DiagramBuilder()
    sensors = {name: builder.AddSystem(Ramp(size, H)).get_output_port() for name, size in SIZES.items()}
    wiring = Wiring(builder, STATION, TICK, sensors, builder.AddSystem(Ramp(2, TICK)).get_output_port())
    insert_faults(faults, wiring)
    for name, port in wiring.sensors.items():
        builder.ExportOutput(port, name)
    builder.ExportOutput(wiring.torque, ports.PROSTHESIS_TORQUE)
    return builder.Build()


def logged(faults, duration=0.4) -> dict:
    """Port name → (t, data) of :func:`spliced`, sensors logged every 1 ms, the torque every tick."""
    builder = DiagramBuilder()
    diagram = builder.AddSystem(spliced(faults))
    loggers = {name: LogVectorOutput(diagram.GetOutputPort(name), builder, TICK if name == ports.PROSTHESIS_TORQUE else H)
               for name in [*SIZES, ports.PROSTHESIS_TORQUE]}
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(duration)
    root = simulator.get_context()
    return {name: (log.FindLog(root).sample_times(), log.FindLog(root).data()) for name, log in loggers.items()}


NOMINAL = logged(())


class SignalFaults(unittest.TestCase):
    def assertOnlyChanged(self, logs, name):
        for other in set(NOMINAL) - {name}:
            np.testing.assert_array_equal(logs[other][1], NOMINAL[other][1], err_msg=other)

    def window(self, name):
        t = NOMINAL[name][0]
        return (t >= ONSET) & (t <= ONSET + DURATION)

    def test_dropouts_are_nan_over_their_window_only(self):
        for fault, port in (("load_cell_dropout", ports.LOAD_CELL), ("insole_dropout", ports.INSOLE)):
            logs = logged([Fault(fault, (DURATION,), onset_s=ONSET)])
            inside = self.window(port)
            self.assertTrue(np.isnan(logs[port][1][:, inside]).all(), fault)
            np.testing.assert_array_equal(logs[port][1][:, ~inside], NOMINAL[port][1][:, ~inside])
            self.assertOnlyChanged(logs, port)

    def test_load_cell_drift_ramps_f_z_and_the_moment_from_the_onset(self):
        logs = logged([Fault("load_cell_drift", (5.0, 0.5), onset_s=ONSET)])
        t = NOMINAL[ports.LOAD_CELL][0]
        expected = np.outer([0.0, 5.0, 0.5], np.maximum(t - ONSET, 0.0))
        np.testing.assert_allclose(logs[ports.LOAD_CELL][1] - NOMINAL[ports.LOAD_CELL][1], expected, atol=1e-9)
        self.assertOnlyChanged(logs, ports.LOAD_CELL)

    def test_imu_pitch_bias_offsets_the_pitch_only_from_the_onset(self):
        bias = parse_fault("imu_pitch_bias").level[0]
        self.assertAlmostEqual(bias, math.radians(2.0))
        logs = logged([Fault("imu_pitch_bias", (bias,), onset_s=ONSET)])
        t = NOMINAL[ports.IMU][0]
        expected = np.outer([1.0, 0.0, 0.0, 0.0], np.where(t >= ONSET, bias, 0.0))
        np.testing.assert_allclose(logs[ports.IMU][1] - NOMINAL[ports.IMU][1], expected, atol=1e-12)
        self.assertOnlyChanged(logs, ports.IMU)

    def test_insole_noise_from_the_onset_held_per_scan_deterministic(self):
        fault = Fault("insole_noise", (3.0,), onset_s=ONSET)
        logs, again = logged([fault]), logged([fault])
        np.testing.assert_array_equal(logs[ports.INSOLE][1], again[ports.INSOLE][1])
        t = NOMINAL[ports.INSOLE][0]
        extra = logs[ports.INSOLE][1] - NOMINAL[ports.INSOLE][1]
        self.assertTrue((extra[:, t < ONSET] == 0).all())
        after = extra[:, t >= ONSET]
        self.assertTrue((after != 0).all())
        scan = np.floor(t[t >= ONSET] / CONFIG.insole.scan_period_s + 1e-9)
        for k in np.unique(scan):  # one draw per scan
            draw = after[:, scan == k]
            np.testing.assert_allclose(draw, np.repeat(draw[:, :1], draw.shape[1], axis=1), atol=1e-9)
        self.assertOnlyChanged(logs, ports.INSOLE)

    def test_insole_noise_total_std_is_the_factor_times_the_configured(self):
        diagram = spliced([Fault("insole_noise", (3.0,), onset_s=0.0)])
        context = diagram.CreateDefaultContext()  # the Ramps hold 0: the output is the added noise
        samples = []
        for k in range(4000):
            context.SetTime(k * CONFIG.insole.scan_period_s)
            samples.append(diagram.GetOutputPort(ports.INSOLE).Eval(context))
        c = CONFIG.insole
        configured = np.array([c.force_noise_n, c.moment_noise_nm]) / math.sqrt(c.average_scans)
        total = np.sqrt(configured ** 2 + np.var(samples, axis=0))
        np.testing.assert_allclose(total / configured, 3.0, rtol=0.05)

    def test_latency_delays_every_sensor_signal_by_whole_samples(self):
        latency = parse_fault("sensor_latency")
        self.assertEqual(latency.level, (0.020,))
        logs = logged([latency])
        for name in SIZES:
            nominal, delayed, steps = NOMINAL[name][1], logs[name][1], 20
            np.testing.assert_array_equal(delayed[:, steps:], nominal[:, :-steps], err_msg=name)
            np.testing.assert_array_equal(delayed[:, :steps], np.repeat(nominal[:, :1], steps, axis=1))
        np.testing.assert_array_equal(logs[ports.PROSTHESIS_TORQUE][1], NOMINAL[ports.PROSTHESIS_TORQUE][1])

    def test_stuck_encoder_holds_that_joint_from_the_onset(self):
        for joint, name in enumerate(("knee", "ankle")):
            logs = logged([Fault("stuck_encoder", (name,), onset_s=ONSET)])
            t, nominal = NOMINAL[ports.ENCODERS]
            stuck = logs[ports.ENCODERS][1]
            before, after = t < ONSET, t > ONSET + H  # (the sample at the onset itself may be either)
            np.testing.assert_array_equal(stuck[:, before], nominal[:, before])
            last = nominal[joint, np.flatnonzero(t <= ONSET)[-1]]  # the last reading before the onset
            np.testing.assert_array_equal(stuck[joint, after], last)
            np.testing.assert_array_equal(stuck[2 + joint, after], 0.0)
            other = 1 - joint
            np.testing.assert_array_equal(stuck[[other, 2 + other]], nominal[[other, 2 + other]])
            self.assertOnlyChanged(logs, ports.ENCODERS)

    def test_missed_tick_repeats_the_previous_command_every_nth_tick(self):
        logs = logged([Fault("missed_tick", (3.0,))])
        t, nominal = NOMINAL[ports.PROSTHESIS_TORQUE]
        applied = logs[ports.PROSTHESIS_TORQUE][1]
        ticks = np.round(t / TICK).astype(int)
        for k in range(1, t.size):
            expected = nominal[:, k - 1] if ticks[k] % 3 == 0 else nominal[:, k]
            np.testing.assert_array_equal(applied[:, k], expected, err_msg=f"tick {ticks[k]}")
        self.assertTrue((ticks % 3 == 0).sum() >= 10)
        self.assertOnlyChanged(logs, ports.PROSTHESIS_TORQUE)

    def test_torque_limit_saturates_the_applied_torque(self):
        logs = logged([Fault("torque_limit", (20.0,))])
        nominal = NOMINAL[ports.PROSTHESIS_TORQUE][1]
        self.assertGreater(nominal.max(), 20.0)
        np.testing.assert_array_equal(logs[ports.PROSTHESIS_TORQUE][1], np.clip(nominal, -20.0, 20.0))


class PlantFaults(unittest.TestCase):
    def test_model_mismatch_scales_the_named_links_in_the_plant_context(self):
        station = make_station(REFERENCE_SUBJECTS[1])
        wiring = Wiring(DiagramBuilder(), station, TICK, {}, None)
        insert_faults([parse_fault("human_mass=1.1"), parse_fault("prosthesis_mass=0.9")], wiring)
        root = station.diagram.CreateDefaultContext()
        for setup in wiring.setup:
            setup(root)
        plant = station.model.plant
        context = plant.GetMyContextFromRoot(root)
        factors = {**{name: 1.1 for name in HUMAN_LINKS}, **{name: 0.9 for name in PROSTHESIS_LINKS},
                   "left_sole": 1.0, "right_sole": 1.0}
        for name, factor in factors.items():
            body = plant.GetBodyByName(name)
            nominal, actual = body.default_spatial_inertia(), body.CalcSpatialInertiaInBodyFrame(context)
            self.assertAlmostEqual(actual.get_mass(), factor * nominal.get_mass(), places=12, msg=name)
            np.testing.assert_allclose(actual.CalcRotationalInertia().CopyToFullMatrix3(),
                                       factor * nominal.CalcRotationalInertia().CopyToFullMatrix3(), rtol=1e-12)
            np.testing.assert_allclose(actual.get_com(), nominal.get_com())

    def test_push_applies_force_times_duration_on_a_free_body(self):
        builder = DiagramBuilder()
        plant = builder.AddSystem(MultibodyPlant(H))
        body = plant.AddRigidBody("box", SpatialInertia.SolidBoxWithMass(2.0, 0.1, 0.1, 0.1))
        plant.mutable_gravity_field().set_gravity_vector(np.zeros(3))
        plant.Finalize()
        push = builder.AddSystem(Push(plant, body, 10.0, ONSET, DURATION))
        simulator = Simulator(builder.Build())
        push.attach(simulator.get_mutable_context())
        context = plant.GetMyContextFromRoot(simulator.get_context())
        for t, v in ((ONSET, 0.0), (ONSET + DURATION / 2, 0.5), (ONSET + DURATION, 1.0), (0.5, 1.0)):
            simulator.AdvanceTo(t)  # Δv = F·duration/m = 1 m/s, reached at the window's end
            np.testing.assert_allclose(plant.GetVelocities(context)[3:], [v, 0.0, 0.0], atol=1e-12, err_msg=f"t = {t}")

    def test_push_in_the_closed_loop_adds_its_impulse_to_the_momentum(self):
        """M Δv_com − ∫ Σ f_x,ground dt is the impulse of the external forces
        (``momentum.external_impulse``): 0 without the push, F·d with it; the runs agree before it.
        (Summed one sample early, the balance misses by 0.11 N·s.)"""
        gait, force, duration = load_shipped_gait(1), 200.0, 0.1
        residual, states = [], []
        for faults in ((), (Fault("push", (force, duration), onset_s=ONSET),)):
            loop = build_closed_loop(REFERENCE_SUBJECTS[1], gait, "pd", faults=faults)
            logs = simulate(loop, 0.3).logs
            residual.append(external_impulse(loop, logs, ONSET / 2, ONSET + 1.5 * duration)[0])
            t, x = logs["state"]
            states.append(x[:, t < ONSET])
        np.testing.assert_array_equal(states[0], states[1])
        self.assertLess(abs(residual[0]), 0.01)
        self.assertLess(abs(residual[1] - force * duration), 0.01)


class Fallback(unittest.TestCase):
    def test_a_load_cell_dropout_keeps_the_gaits_stance_torque(self):
        """The force-sensing QP loses its load cell for 1 s (0.5–1.5 s of a 2 s walk, subject 1,
        under session 11's diagnostics, where it walks): its fallback, the gait's torque plus PD,
        tracks the knee at 0.025 rad RMSE over the run. The PD fallback alone let the stance knee
        give way: 0.126 rad, and a fall at 3.5 s."""
        from hzd_drake.controllers.config import load_config as controller_config
        from hzd_drake.support import SupportConfig

        examples = Path(__file__).resolve().parents[1] / "examples"
        loop = build_closed_loop(REFERENCE_SUBJECTS[1], load_shipped_gait(1), "sensor", wearer_clock=True,
                                 support=SupportConfig(bound=(100.0, 100.0, 0.0)),
                                 faults=[parse_fault("load_cell_dropout")],
                                 prosthesis_config=controller_config(examples / "stiff_controller.yaml"),
                                 station_config=load_config(examples / "unaveraged_insole.yaml"))
        walk = simulate(loop, 2.0)
        t, status = walk.logs["qp_status"]
        self.assertTrue(np.all(status[0][(t > 0.52) & (t < 1.5)] == float(Status.BAD_FORCE)))  # it met the dropout
        self.assertFalse(walk.fell)
        self.assertLess(walk.knee_rmse_rad, 0.06)

    def test_a_stuck_knee_encoder_is_caught_within_the_watchdogs_ticks_and_the_knee_goes_limp(self):
        """Before the watchdog the controller drove the knee it could not see to its 140 N·m bound."""
        fault = parse_fault("stuck_encoder")
        loop = build_closed_loop(REFERENCE_SUBJECTS[1], load_shipped_gait(1), "sensor", faults=[fault])
        walk = simulate(loop, 0.8)
        t, status = walk.logs["qp_status"]
        ticks = loop.prosthesis.control.config.stuck_encoder_ticks
        caught = t > fault.onset_s + (ticks + 1) * TICK
        self.assertGreater(caught.sum(), 100)  # the walk lasted well past the fault
        self.assertTrue(np.all(status[0][caught] == float(Status.STUCK_ENCODER)))
        self.assertTrue(np.all(status[0][t < fault.onset_s] != float(Status.STUCK_ENCODER)))
        _, torque = walk.logs["prosthesis_torque"]
        np.testing.assert_array_equal(torque[0][caught], 0.0)  # damping on a frozen count's zero rate


class Parsing(unittest.TestCase):
    def test_every_fault_has_a_valid_documented_default(self):
        self.assertEqual([f.name for f in default_faults()], list(FAULTS))
        for fault in default_faults():
            self.assertEqual(parse_fault(fault.name), fault)
            self.assertEqual(parse_fault(str(fault)), fault)
        self.assertEqual(parse_fault("load_cell_dropout").level, (1.0,))
        self.assertEqual(parse_fault("insole_noise").level, (3.0,))
        self.assertEqual(parse_fault("human_mass").level, (1.1,))
        self.assertEqual(parse_fault("push=-30").level, (-30.0, 0.2))  # missing values: defaults

    def test_errors_name_the_fault(self):
        cases = {"bogus=1": "unknown fault 'bogus'", "push=abc": "fault push", "push=1,2,3": "fault push",
                 "push=": "fault push", "insole_noise=0.5": "fault insole_noise", "missed_tick=1": "fault missed_tick",
                 "sensor_latency=0.0005": "fault sensor_latency", "torque_limit=-5": "fault torque_limit",
                 "stuck_encoder=hip": "fault stuck_encoder", "load_cell_dropout=nan": "fault load_cell_dropout",
                 "human_mass=0": "fault human_mass"}
        for text, message in cases.items():
            with self.assertRaises(ValueError, msg=text) as caught:
                parse_fault(text)
            self.assertIn(message, str(caught.exception))
        with self.assertRaisesRegex(ValueError, "fault push: onset"):
            Fault("push", (50.0, 0.2), onset_s=-1.0)

    def test_simulate_takes_repeatable_faults_and_refuses_bad_ones(self):
        args = cli.build_parser().parse_args(["simulate", "--fault", "push=10", "--fault", "sensor_latency"])
        self.assertEqual(args.fault, [parse_fault("push=10"), parse_fault("sensor_latency")])
        with contextlib.redirect_stderr(io.StringIO()) as err, self.assertRaises(SystemExit) as exit_:
            cli.build_parser().parse_args(["simulate", "--fault", "nope"])
        self.assertEqual(exit_.exception.code, 2)
        self.assertIn("unknown fault 'nope'", err.getvalue())


class QuickCampaign(unittest.TestCase):
    def test_quick_campaign_writes_both_tables_with_bounded_finite_torques(self):
        runs, run_campaign = [], robustness.run_campaign
        with tempfile.TemporaryDirectory() as out, contextlib.redirect_stdout(io.StringIO()) as stdout, \
                mock.patch.object(robustness, "run_campaign", lambda *a, **k: runs.extend(run_campaign(*a, **k)) or runs):
            self.assertEqual(cli.main(["robustness", "--quick", "--json", "--out", out]), 0)
            result = json.loads(stdout.getvalue().strip().splitlines()[-1])
            self.assertEqual(sorted(result["files"]), sorted(str(Path(out) / n) for n in ("robustness.csv", "robustness.md")))
            with open(Path(out) / "robustness.csv") as f:
                table = list(csv.DictReader(f))
            markdown = (Path(out) / "robustness.md").read_text()
        rows = result["rows"]
        self.assertEqual([r["fault"] for r in rows], ["none", "load_cell_dropout", "missed_tick", "push"])
        self.assertEqual([r["fault"] for r in table], [r["fault"] for r in rows])
        for row in rows:
            for key in ("subject", "controller", "fault", "level", "cycles", "fell", "knee_rmse_rad", "ankle_rmse_rad",
                        "peak_torque_nm", "torque_bound_nm", "fallbacks"):
                self.assertIn(key, row)
            self.assertEqual((row["subject"], row["controller"], row["cycles_requested"]), (1, "sensor", 1))
            self.assertEqual(row["fall_time_s"] is not None, row["fell"])  # a fall is reported with its time
            self.assertLessEqual(row["peak_torque_nm"], row["torque_bound_nm"])
            self.assertIn(row["fault"], markdown)
        self.assertIn(f"{sum(r['fell'] for r in rows)} of {len(rows)} runs fell", markdown)
        self.assertEqual({r["condition"] for r in rows}, {"paper"})
        self.assertNotIn("Diagnostic", markdown)
        diagnosed = [dataclasses.replace(r, case=dataclasses.replace(r.case, condition="the wearer's clock")) for r in runs]
        self.assertIn("**Diagnostic runs, not the paper's conditions:** the wearer's clock.",
                      robustness.table_markdown(diagnosed))
        self.assertEqual(len(runs), 4)
        for run in runs:  # from the logs: finite and within the controller's bound on each joint
            torque = run.case.walk.logs["prosthesis_torque"][1]
            self.assertTrue(np.isfinite(torque).all())
            self.assertTrue((np.abs(torque) <= run.bound[:, None] + 1e-9).all())
        if rows[1]["sim_time_s"] > parse_fault("load_cell_dropout").onset_s + 2 * TICK:  # it met the dropout
            self.assertGreater(rows[1]["fallbacks"], rows[0]["fallbacks"])  # caught: PD fallback


if __name__ == "__main__":
    unittest.main()
