"""The LCM hardware station (paper §V; notes §7): messages survive a memq round trip, its ports
are the simulated station's, the watchdog fires within a control period, torque clamp and slew
limit hold, and a controller gives the same torques through LCM and the device emulator as
connected directly to the simulated station."""

import dataclasses
import unittest

import numpy as np
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from hzd_drake import ports
from hzd_drake.hardware import (
    COMMAND_STREAM,
    FAULT,
    SAFETY_STATUS,
    SENSOR_STREAMS,
    WAITING,
    _force_torque,
    make_device_emulator,
    make_hardware_station,
    stream_periods,
)
from hzd_drake.lcm_messages import insole_t, thigh_imu_t
from hzd_drake.model import HUMAN_ACTUATORS
from hzd_drake.render import standing_positions
from hzd_drake.sensors import load_config
from hzd_drake.station import PROSTHESIS_INPUTS, PROSTHESIS_OUTPUTS, make_station
from hzd_drake.subject import REFERENCE_SUBJECTS

SUBJECT = REFERENCE_SUBJECTS[1]
CONFIG = load_config()
CONTROL_PERIOD_S = 1.0 / 111.0  # paper §V
DAMPING = -CONFIG.safety.fault_damping_nm_s_per_rad * np.array([0.5, -1.0])  # the fault torque at rates (0.5, −1)


class Messages(unittest.TestCase):
    def test_every_message_survives_a_memq_round_trip(self):
        lcm = DrakeLcm("memq://")
        rng = np.random.default_rng(0)
        for stream in SENSOR_STREAMS + (COMMAND_STREAM,):
            t, x = 1.234, rng.normal(size=stream.size)
            sent = stream.to_message(t, x)
            received = []
            lcm.Subscribe(stream.channel, lambda data, s=stream: received.append(s.lcm_type.decode(data)))
            lcm.Publish(stream.channel, sent.encode())
            self.assertEqual(lcm.HandleSubscriptions(0), 1)
            self.assertEqual(received[0].encode(), sent.encode(), stream.port)
            stamp, value = stream.from_message(received[0])
            self.assertEqual(stamp, t)
            np.testing.assert_array_equal(value, x)

    def test_a_message_of_another_type_is_refused(self):
        with self.assertRaises(ValueError):
            insole_t.decode(thigh_imu_t(1, [1.0, 2.0, 3.0, 4.0]).encode())


class Ports(unittest.TestCase):
    def test_hardware_station_has_the_prosthesis_ports_of_the_simulated_one(self):
        hardware = make_hardware_station(SUBJECT, DrakeLcm("memq://"), CONFIG)
        simulated = make_station(SUBJECT, CONFIG).diagram

        def outputs(d):
            return {d.get_output_port(i).get_name(): d.get_output_port(i).size() for i in range(d.num_output_ports())}

        hw, sim = outputs(hardware), outputs(simulated)
        self.assertEqual(set(hw) - {SAFETY_STATUS}, set(PROSTHESIS_OUTPUTS))
        self.assertEqual({n: hw[n] for n in PROSTHESIS_OUTPUTS}, {n: sim[n] for n in PROSTHESIS_OUTPUTS})
        self.assertEqual([hardware.get_input_port(i).get_name() for i in range(hardware.num_input_ports())],
                         list(PROSTHESIS_INPUTS))


class Bench:
    """The hardware station alone on memq, fed sensor messages by hand at their rates."""

    def __init__(self, request):
        self.lcm = DrakeLcm("memq://")
        builder = DiagramBuilder()
        self.station = builder.AddSystem(make_hardware_station(SUBJECT, self.lcm, CONFIG))
        self.status = LogVectorOutput(self.station.GetOutputPort(SAFETY_STATUS), builder, CONFIG.safety.period_s / 4)
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.station.GetMyMutableContextFromRoot(self.simulator.get_mutable_context())
        self.request = self.station.GetInputPort(ports.PROSTHESIS_TORQUE).FixValue(self.context, request)
        self.periods_us = {p: round(1e6 * t) for p, t in stream_periods(CONFIG).items()}
        self.t_us = 0
        self.last_sent = {}

    def run(self, until_s, streams=None, encoder_rates=(0.0, 0.0)):
        """Advance to ``until_s`` publishing, every 50 µs step, the messages of ``streams``
        (default: all) that are due."""
        while self.t_us < round(until_s * 1e6):
            for stream in SENSOR_STREAMS:
                if (streams is None or stream.port in streams) and self.t_us % self.periods_us[stream.port] == 0:
                    x = np.zeros(stream.size)
                    if stream.port == ports.ENCODERS:
                        x[2:] = encoder_rates
                    self.lcm.Publish(stream.channel, stream.to_message(self.t_us * 1e-6 + 1e-6, x).encode())
                    self.last_sent[stream.port] = self.t_us * 1e-6
            self.t_us += 50
            self.simulator.AdvanceTo(self.t_us * 1e-6)

    def command(self):
        safety = self.diagram.GetSubsystemByName("hardware_station").GetSubsystemByName("safety_filter")
        return safety.GetOutputPort("command").Eval(safety.GetMyContextFromRoot(self.simulator.get_context()))

    def statuses(self, after: float = -1.0):
        """The logged safety status at the samples after time ``after``."""
        log = self.status.FindLog(self.simulator.get_context())
        return log.data()[0][log.sample_times() > after]

    def fault_time(self):
        log = self.status.FindLog(self.simulator.get_context())
        faults = np.flatnonzero(log.data()[0] == FAULT)
        return log.sample_times()[faults[0]] if len(faults) else None


class Watchdog(unittest.TestCase):
    def test_all_sensors_stop(self):
        bench = Bench([10.0, -10.0])
        bench.run(0.1)
        np.testing.assert_allclose(bench.command(), [10.0, -10.0])
        stop = max(bench.last_sent.values())
        bench.run(0.15, streams=())
        latency = bench.fault_time() - stop
        self.assertLessEqual(latency, CONTROL_PERIOD_S)
        np.testing.assert_array_equal(bench.command(), [0.0, 0.0])  # stale encoders: no damping either

    def test_the_imu_stops(self):
        """The slowest stream: stale after two missed messages; the encoders still run, so the
        fault torque is damping."""
        bench = Bench([10.0, -10.0])
        others = [s.port for s in SENSOR_STREAMS if s.port != ports.IMU]
        bench.run(0.1, encoder_rates=(0.5, -1.0))
        stop = bench.last_sent[ports.IMU]
        bench.run(0.15, streams=others, encoder_rates=(0.5, -1.0))
        missed = bench.fault_time() - (stop + CONFIG.imu.period_s)  # from the first missing message
        self.assertLessEqual(missed, CONTROL_PERIOD_S)
        # and not before the configured number of messages is missing
        self.assertGreaterEqual(bench.fault_time() - stop,
                                CONFIG.safety.missed_messages * CONFIG.imu.period_s - CONFIG.safety.period_s)
        np.testing.assert_allclose(bench.command(), DAMPING)

    def test_a_fault_latches_when_the_streams_come_back(self):
        bench = Bench([10.0, -10.0])
        bench.run(0.1)
        bench.run(0.15, streams=())
        fault = bench.fault_time()
        bench.run(0.3, encoder_rates=(0.5, -1.0))
        self.assertTrue(np.all(bench.statuses(after=fault) == FAULT))
        np.testing.assert_allclose(bench.command(), DAMPING)  # not the 10 N·m request

    def test_it_waits_for_every_stream(self):
        """Zero torque until each sensor stream has been seen once: here the insole never is."""
        bench = Bench([10.0, -10.0])
        bench.run(0.1, streams=[s.port for s in SENSOR_STREAMS if s.port != ports.INSOLE])
        self.assertTrue(np.all(bench.statuses() == WAITING))
        np.testing.assert_array_equal(bench.command(), [0.0, 0.0])

    def test_a_non_finite_request_faults(self):
        bench = Bench([np.nan, 0.0])
        bench.run(0.02, encoder_rates=(0.5, -1.0))
        self.assertIsNotNone(bench.fault_time())
        np.testing.assert_allclose(bench.command(), DAMPING)

    def test_the_fault_damping_ignores_implausible_rates(self):
        """A fresh encoder message can still carry a NaN or absurd rate: the fault command is then
        zero, as the controllers' own damping fallback is (``safety.damping_torque``)."""
        for rates in ((np.nan, 0.5), (1e9, 0.5)):
            bench = Bench([np.nan, 0.0])
            bench.run(0.02, encoder_rates=rates)
            self.assertIsNotNone(bench.fault_time())
            np.testing.assert_array_equal(bench.command(), [0.0, 0.0])


class Limits(unittest.TestCase):
    def test_a_clamp_looser_than_the_drives_is_refused(self):
        loose = dataclasses.replace(CONFIG, safety=dataclasses.replace(CONFIG.safety, torque_limit_nm=[150.0, 160.0]))
        with self.assertRaisesRegex(ValueError, "exceeds the prosthesis's effort limits"):
            make_hardware_station(SUBJECT, DrakeLcm("memq://"), loose)

    def test_clamp_and_slew(self):
        bench = Bench([1000.0, -1000.0])
        log = []
        for k in range(1, 50):
            bench.run(0.003 + k * CONFIG.safety.period_s)
            log.append(bench.command().copy())
        log = np.array(log)
        step = CONFIG.safety.slew_nm_per_s * CONFIG.safety.period_s
        self.assertLessEqual(np.abs(np.diff(log, axis=0)).max(), step + 1e-9)
        np.testing.assert_allclose(log[-1], [CONFIG.safety.torque_limit_nm[0], -CONFIG.safety.torque_limit_nm[1]])


class PdStandIn(LeafSystem):
    """A stand-in prosthesis controller with the contract's port names: a joint PD on the
    encoders at 111 Hz. Its first tick is one period in (no output before sensor data)."""

    def __init__(self):
        super().__init__()
        self._encoders = self.DeclareVectorInputPort(ports.ENCODERS, ports.ENCODERS_SIZE)
        state = self.DeclareDiscreteState(ports.PROSTHESIS_TORQUE_SIZE)
        self.DeclarePeriodicDiscreteUpdateEvent(CONTROL_PERIOD_S, CONTROL_PERIOD_S, self._update)
        self.DeclareStateOutputPort(ports.PROSTHESIS_TORQUE, state)

    def _update(self, context, discrete_state):
        e = self._encoders.Eval(context)
        discrete_state.set_value(-40.0 * (e[:2] - [0.1, -0.05]) - 2.0 * e[2:])


class EndToEnd(unittest.TestCase):
    def run_loop(self, through_hardware: bool):
        builder = DiagramBuilder()
        station = make_station(SUBJECT, CONFIG)
        controller = builder.AddSystem(PdStandIn())
        if through_hardware:
            lcm = DrakeLcm("memq://")
            device = builder.AddSystem(make_device_emulator(station, lcm))
            prosthesis = builder.AddSystem(make_hardware_station(SUBJECT, lcm, CONFIG))
        else:
            device = prosthesis = builder.AddSystem(station.diagram)
        builder.Connect(prosthesis.GetOutputPort(ports.ENCODERS), controller.get_input_port())
        builder.Connect(controller.get_output_port(), prosthesis.GetInputPort(ports.PROSTHESIS_TORQUE))
        logs = [LogVectorOutput(port, builder, 0.0005) for port in
                (controller.get_output_port(), device.GetOutputPort(ports.STATE), prosthesis.GetOutputPort(ports.DOMAIN))
                + tuple(prosthesis.GetOutputPort(name) for name in (ports.LOAD_CELL, ports.IMU, ports.INSOLE))]
        simulator = Simulator(builder.Build())
        root = simulator.get_mutable_context()
        device.GetInputPort(ports.HUMAN_TORQUE).FixValue(device.GetMyMutableContextFromRoot(root), np.zeros(4))
        plant_context = station.plant_context(root)
        station.model.plant.SetPositions(plant_context, standing_positions(station.model))
        station.lock_joints(root, HUMAN_ACTUATORS)  # the human stands still; the prosthesis moves
        simulator.AdvanceTo(0.3)
        self.times = logs[0].FindLog(root).sample_times()
        return [log.FindLog(root).data() for log in logs]

    def test_same_torques_through_lcm_as_direct(self):
        direct, hardware = self.run_loop(False), self.run_loop(True)
        torque, state, domain = (np.abs(a - b).max() for a, b in zip(direct[:3], hardware[:3]))
        self.assertGreater(np.abs(direct[0]).max(), 1.0)  # the controller does work
        self.assertLess(torque, 1e-9)
        self.assertLess(state, 1e-9)
        self.assertEqual(domain, 0.0)

    def test_every_sensor_reads_the_same_through_lcm(self):
        """Load cell, IMU and insole decoded by the hardware station equal the simulated station's
        ports (after the first messages arrived): a sign or channel swap in a codec shows here,
        where a round trip through the same codec cannot show it."""
        direct, hardware = self.run_loop(False), self.run_loop(True)
        arrived = self.times > 0.01
        for name, a, b in zip((ports.LOAD_CELL, ports.IMU, ports.INSOLE), direct[3:], hardware[3:]):
            self.assertGreater(np.abs(a[:, arrived]).max(), 0.01, name)  # a real reading, not zeros
            np.testing.assert_array_equal(a[:, arrived], b[:, arrived], err_msg=name)

    def test_the_wrench_message_keeps_the_planar_signs(self):
        """The device's convention, pinned: (f_x, f_z, m about −y) → message (fx, fz, ty = −m)."""
        message = _force_torque(0.0, [1.0, 2.0, 3.0])
        self.assertEqual((message.fx, message.fz, message.ty), (1.0, 2.0, -3.0))


if __name__ == "__main__":
    unittest.main()
