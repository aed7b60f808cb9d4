"""Domain trackers (paper §II guards; DESIGN §4 contact sets) on scripted contact sequences:
they reproduce the domain cycle, do not chatter on a chattering contact, and count a skipped
domain. The prosthesis tracker is fed through the insole model, whose moving average is the
pipeline's anti-aliasing filter on hardware as well."""

import unittest

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from hzd_drake import ports
from hzd_drake.domain_tracker import (
    CONTACT_FORCES,
    DOMAIN_ANOMALIES,
    DOMAIN_TIME,
    ProsthesisDomainTracker,
    TrueDomainTracker,
    heel_toe_loads,
)
from hzd_drake.model import CONTACT_POINTS, Model
from hzd_drake.render import standing_positions
from hzd_drake.sensors import INSOLE_JOINT, Insole, load_config, noiseless
from hzd_drake.station import TRUTH, make_station, standing_simulator
from hzd_drake.subject import REFERENCE_SUBJECTS

CONFIG = load_config()
NAMES = ports.DOMAIN_NAMES
ONE_CYCLE = [  # (time, contacts) with the transient three-point sets real strikes produce
    (0.05, "rh lt"), (0.15, "rh rt lt"), (0.20, "rh rt"), (0.35, "rt"), (0.55, "rt lh"),
    (0.65, "rt lh lt"), (0.70, "lh lt"), (0.85, "lt"),
]


def zoh(times, values) -> TrajectorySource:
    values = np.asarray(values, dtype=float)
    return TrajectorySource(PiecewisePolynomial.ZeroOrderHold(list(times) + [times[-1] + 10.0],
                                                              np.column_stack([*values, values[-1]])))


def transitions(log) -> list[tuple[float, str]]:
    """(time, domain) at each change of the logged domain."""
    d = log.data()[0]
    changes = np.flatnonzero(np.diff(d)) + 1
    return [(log.sample_times()[i], NAMES[int(d[i])]) for i in changes]


def run(tracker, source, input_name, t_end, upstream=None):
    builder = DiagramBuilder()
    builder.AddSystem(tracker)
    builder.AddSystem(source)
    if upstream is None:
        builder.Connect(source.get_output_port(), tracker.GetInputPort(input_name))
    else:
        builder.AddSystem(upstream)
        upstream.connect(builder, source, tracker)
    domain = LogVectorOutput(tracker.get_output_port(0), builder)
    anomalies = LogVectorOutput(tracker.get_output_port(2), builder)
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(t_end)
    root = simulator.get_context()
    return transitions(domain.FindLog(root)), anomalies.FindLog(root).data()[0, -1]


class TrueTracker(unittest.TestCase):
    def contact_script(self, cycles=2, chatter=()):
        """Forces: 200 N on each point in contact; ``chatter`` = (point, start, end): that point
        toggles between 0 and 50 N every ms before the change at ``end``."""
        events = [(t + c, set(s.split())) for c in range(cycles) for t, s in ONE_CYCLE]
        times, rows = [0.0], [self.forces({"lt"})]
        for t, contacts in events:
            for point, start, end in chatter:
                if abs(end - t) < 1e-12:
                    for k, tc in enumerate(np.arange(start, end - 1e-9, 0.001)):
                        times.append(tc)
                        rows.append(self.forces(contacts ^ {point} if k % 2 else contacts, chatter_point=point))
            times.append(t)
            rows.append(self.forces(contacts))
        return zoh(times, rows)

    @staticmethod
    def forces(contacts, chatter_point=None):
        row = np.zeros(8)
        for i, p in enumerate(CONTACT_POINTS):
            if p in contacts:
                row[2 * i + 1] = 50.0 if p == chatter_point else 200.0
        return row

    def test_reproduces_the_cycle(self):
        seen, anomalies = run(TrueDomainTracker(CONFIG.true_tracker, "lhl"), self.contact_script(), CONTACT_FORCES, 2.0)
        self.assertEqual([d for _, d in seen], list(NAMES) * 2)
        self.assertEqual(anomalies, 0)
        expected = [0.05, 0.15, 0.35, 0.55, 0.65, 0.85]
        np.testing.assert_allclose([t for t, _ in seen][:6], np.array(expected) + 0.003, atol=0.0015)

    def test_chattering_contacts_do_not_make_it_chatter(self):
        """The toe bouncing at its strike and the heel at its lift, 1 ms on / 1 ms off for 40 ms."""
        chatter = [("rt", 0.11, 0.15), ("rh", 0.31, 0.35), ("lh", 0.51, 0.55)]
        seen, anomalies = run(TrueDomainTracker(CONFIG.true_tracker, "lhl"), self.contact_script(1, chatter),
                              CONTACT_FORCES, 1.0)
        self.assertEqual([d for _, d in seen], list(NAMES))
        self.assertEqual(anomalies, 0)

    def test_a_bouncing_heel_does_not_send_it_around_the_cycle(self):
        """A struck heel that bounces off for 20 ms leaves a contact set that only a domain
        four or five ahead has (lhs → {rt}: rhl; rhs → {lt}: lhl). The tracker stays put; before
        MAX_AHEAD it jumped there, one domain behind in effect (seen on the station, session 6)."""
        bounces = [(0.57, 0.59, "rt"), (1.07, 1.09, "lt")]  # lh off in lhs, rh off in the next rhs
        events = [(t, set(s.split())) for t, s in ONE_CYCLE] + [(1.05, {"rh", "lt"})]
        for start, end, left in bounces:
            resume = max((e for e in events if e[0] <= start), key=lambda e: e[0])[1]
            events += [(start, {left}), (end, set(resume))]
        events.sort(key=lambda e: e[0])
        times, rows = [0.0] + [t for t, _ in events], [self.forces({"lt"})] + [self.forces(c) for _, c in events]
        seen, anomalies = run(TrueDomainTracker(CONFIG.true_tracker, "lhl"), zoh(times, rows), CONTACT_FORCES, 1.2)
        self.assertEqual([d for _, d in seen], list(NAMES) + ["rhs"])
        self.assertEqual(anomalies, 0)


class ScriptedFoot(LeafSystem):
    """A scripted foot load: the reaction-force list a plant would give, with the spring
    joint carrying heel and toe loads (h, t) from an input; plus the standing state."""

    def __init__(self, model: Model, x_heel: float, x_toe: float):
        super().__init__()
        self.model = model
        self.n = model.plant.num_joints()
        self.index = int(model.plant.GetJointByName(INSOLE_JOINT).index())
        self.x = (x_heel, x_toe)
        self._loads = self.DeclareVectorInputPort("loads", 2)
        self.DeclareAbstractOutputPort("reaction_forces", lambda: AbstractValue.Make([SpatialForce()]), self._calc)
        x = np.concatenate([standing_positions(model), np.zeros(model.plant.num_velocities())])
        self.DeclareVectorOutputPort("state", len(x), lambda c, out: out.SetFromVector(x))

    def _calc(self, context, output):
        h, t = self._loads.Eval(context)
        forces = [SpatialForce.Zero() for _ in range(self.n)]
        # on the sole at the joint frame: −F_gz along z, and the pitch moment M = x_h h + x_t t
        forces[self.index] = SpatialForce([0.0, self.x[0] * h + self.x[1] * t, 0.0], [0.0, 0.0, -(h + t)])
        output.set_value(forces)

    def connect(self, builder, source, tracker):
        insole = builder.AddSystem(Insole(self.model, noiseless(CONFIG).insole))
        builder.Connect(source.get_output_port(), self.GetInputPort("loads"))
        builder.Connect(self.GetOutputPort("reaction_forces"), insole.GetInputPort("reaction_forces"))
        builder.Connect(self.GetOutputPort("state"), insole.GetInputPort("state"))
        builder.Connect(insole.GetOutputPort(ports.INSOLE), tracker.GetInputPort(ports.INSOLE))


STRIDE = 1.1
FOOT_CYCLE = [  # (time, heel N, toe N): strike, flat foot, heel lift and push-off peak,
    (0.10, 300, 0), (0.22, 400, 300), (0.40, 0, 700),  # unloading at the left heel strike, toe-off
    (0.60, 0, 300), (0.72, 0, 0),
]


class ProsthesisTracker(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.model = Model(REFERENCE_SUBJECTS[1], builder=DiagramBuilder())

    def tracker(self):
        return ProsthesisDomainTracker(self.model, CONFIG.prosthesis_tracker, "lhl")

    def run_script(self, rows, t_end):
        tracker = self.tracker()
        times = [r[0] for r in rows]
        source = zoh([0.0] + times, [[0.0, 0.0]] + [r[1:] for r in rows])
        foot = ScriptedFoot(self.model, tracker.x_heel, tracker.x_toe)
        return run(tracker, source, ports.INSOLE, t_end, upstream=foot)

    def test_heel_and_toe_loads_from_force_and_moment(self):
        tracker = self.tracker()
        h, t = 250.0, 120.0
        insole = np.array([h + t, tracker.x_heel * h + tracker.x_toe * t])
        np.testing.assert_allclose(heel_toe_loads(insole, tracker.x_heel, tracker.x_toe), (h, t))

    def test_heel_and_toe_loads_are_the_plants_on_the_standing_station(self):
        """Independent of the tracker's own geometry: the split of the true insole reading is the
        plant's contact force at rh and rt (heel behind, toe ahead of the insole point)."""
        station = make_station(REFERENCE_SUBJECTS[1], noiseless(CONFIG))
        simulator = standing_simulator(station)
        simulator.AdvanceTo(1.0)
        root = simulator.get_context()
        tracker = self.tracker()
        self.assertLess(tracker.x_heel, 0.0)
        self.assertGreater(tracker.x_toe, 0.0)
        plant = station.diagram.GetOutputPort(CONTACT_FORCES).Eval(root).reshape(-1, 2)[:2, 1]  # rh, rt: f_z
        self.assertTrue(np.all(plant > 50.0), plant)  # both loaded, so a swap would show
        insole = station.diagram.GetOutputPort(TRUTH[ports.INSOLE]).Eval(root)
        np.testing.assert_allclose(heel_toe_loads(insole, tracker.x_heel, tracker.x_toe), plant, atol=3.0)

    def test_reproduces_the_cycle_and_times_the_swing(self):
        """At the nominal stride and at a slower one: the lts → lhl guard of the second cycle runs
        on the stride measured between the two strikes, not on the configured nominal one."""
        self.assertNotEqual(CONFIG.prosthesis_tracker.nominal_stride_s, 1.3)
        for stride in (STRIDE, 1.3):
            with self.subTest(stride=stride):
                rows = [(t + c * stride, h, toe) for c in range(2) for t, h, toe in FOOT_CYCLE]
                seen, anomalies = self.run_script(rows, 2 * stride + 0.1)
                self.assertEqual([d for _, d in seen], list(NAMES) * 2)
                self.assertEqual(anomalies, 0)
                entered = dict((d, t) for t, d in seen[6:])  # second cycle: the stride has been measured
                lag = 0.5 * (CONFIG.insole.average_scans - 1) * CONFIG.insole.scan_period_s
                self.assertLess(entered["rhs"] - (stride + 0.10), lag + 0.03)  # detection latency
                # the guard is checked once a tick and must then persist for the debounce: ≤ 2 ticks late
                late = entered["lhl"] - entered["lts"] - CONFIG.prosthesis_tracker.lts_fraction * stride
                self.assertTrue(0.0 <= late <= 2 * CONFIG.prosthesis_tracker.period_s + 1e-9, late)

    def test_chattering_heel_does_not_make_it_chatter(self):
        """The heel bouncing 0 / 100 N every 2 ms for 60 ms before it settles."""
        rows = [(0.04 + 0.002 * k, 100.0 * (k % 2), 0) for k in range(30)] + list(FOOT_CYCLE)
        seen, anomalies = self.run_script(rows, 1.2)
        self.assertEqual([d for _, d in seen], list(NAMES))
        self.assertEqual(anomalies, 0)

    def test_a_domain_lasts_at_least_the_minimum_dwell(self):
        """The toe lands 20 ms after the heel, once rhs has been entered (sooner, the insole's
        average shows heel and toe together: a flat-foot strike): rts is proposed at once but
        entered only once rhs has lasted ``min_dwell_s`` (here 36 ms; without it, 18 ms)."""
        rows = [(0.10, 300, 0), (0.12, 300, 300)] + [r for r in FOOT_CYCLE if r[0] > 0.2]
        seen, _ = self.run_script(rows, 1.2)
        entered = dict((d, t) for t, d in seen)
        dwell = CONFIG.prosthesis_tracker.min_dwell_s
        self.assertGreater(dwell, 2 * CONFIG.prosthesis_tracker.period_s)  # longer than the debounce's reach
        self.assertGreaterEqual(entered["rts"] - entered["rhs"], dwell - 1e-9)
        self.assertLess(entered["rts"] - entered["rhs"], dwell + CONFIG.prosthesis_tracker.period_s + 1e-9)

    def test_an_implausible_stride_is_not_measured(self):
        """Strikes 3 × the nominal stride apart (a pause, not a stride): the lts guard keeps the
        nominal stride."""
        nominal = CONFIG.prosthesis_tracker.nominal_stride_s
        rows = [(t + c * 3 * nominal, h, toe) for c in range(2) for t, h, toe in FOOT_CYCLE]
        seen, _ = self.run_script(rows, 6 * nominal + 0.1)
        entered = dict((d, t) for t, d in seen[6:])
        late = entered["lhl"] - entered["lts"] - CONFIG.prosthesis_tracker.lts_fraction * nominal
        self.assertTrue(0.0 <= late <= 2 * CONFIG.prosthesis_tracker.period_s + 1e-9, late)

    def test_a_flat_foot_strike_is_reported_as_a_skipped_domain(self):
        rows = [(0.10, 300, 300), (0.40, 0, 700), (0.60, 0, 300), (0.72, 0, 0)]
        seen, anomalies = self.run_script(rows, 1.2)
        self.assertEqual([d for _, d in seen], ["rts", "rhl", "lhs", "lts", "lhl"])
        self.assertEqual(anomalies, 1)


class OutputPorts(unittest.TestCase):
    def test_names(self):
        tracker = ProsthesisDomainTracker(Model(REFERENCE_SUBJECTS[1], builder=DiagramBuilder()),
                                          CONFIG.prosthesis_tracker)
        self.assertEqual([tracker.get_output_port(i).get_name() for i in range(3)],
                         [ports.DOMAIN, DOMAIN_TIME, DOMAIN_ANOMALIES])


if __name__ == "__main__":
    unittest.main()
