"""The stability certificate's parts (``controllers.output_zeroing``, ``stability``): the
output-zeroing torques realize the commanded output dynamics exactly (checked through the
independent ``domain_dynamics.solve_dynamics``), the closed loop stops exactly at a domain entry
with the reset applied, a failed cycle is reported as such, the map is smooth, and the
finite-difference Jacobian and its eigenvalues are right on maps with a known answer."""

import io
import json
import multiprocessing
import unittest
from concurrent.futures import ProcessPoolExecutor
from contextlib import redirect_stdout
from unittest import mock

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from hzd_drake import domain_dynamics as dd
from hzd_drake import human_data as hd
from hzd_drake import stability
from hzd_drake.cli import main
from hzd_drake.closed_loop import gait_state
from hzd_drake.controllers.gait import human_data_gait
from hzd_drake.controllers.output_zeroing import OutputZeroingControl, OutputZeroingController, OutputZeroingGains
from hzd_drake.hybrid import six_domain_walk
from hzd_drake.hybrid_model import HybridModel, make_simulator
from hzd_drake.gait import load_shipped_gait
from hzd_drake.model import Model
from hzd_drake.stability import (
    ClosedLoop,
    CycleError,
    ReturnMap,
    StabilityReport,
    central_jacobian,
    certify,
    eigenvalues_by_magnitude,
    tangent_basis,
)
from hzd_drake.subject import REFERENCE_SUBJECTS

SUBJECT = REFERENCE_SUBJECTS[1]
WALK = six_domain_walk()
RNG = np.random.default_rng(7)


class Fixture(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.model = Model(SUBJECT)
        cls.gait = human_data_gait(SUBJECT, hd.subject_data(1))
        cls.start = gait_state(cls.model, cls.gait, "rhs")


class OutputZeroingExactness(Fixture):
    def test_torques_realize_the_commanded_output_dynamics_in_every_domain(self):
        """(ẏ₁, ÿ₂) = −(K y₁; K_p y₂ + K_d ẏ₂) under eq. (1), on random consistent states."""
        control = OutputZeroingControl(self.model, self.gait, OutputZeroingGains(0.05))
        n = self.model.num_positions
        for domain in WALK.domains:
            for _ in range(3):
                with self.subTest(domain=domain.name):
                    q, v = gait_state(self.model, self.gait, domain.name, RNG.uniform(0.1, 0.9))
                    q, v = dd.consistent_state(self.model, domain, q + 0.03 * RNG.normal(size=n),
                                               v + 0.3 * RNG.normal(size=n))
                    t = RNG.uniform(0.0, self.gait.duration[domain.name])
                    command = control.command(domain.name, q, v, t)
                    vdot = dd.solve_dynamics(self.model, domain, q, v, command.u).vdot
                    s = control.outputs[domain.name].evaluate(q, v, t)
                    achieved = s.J @ vdot + s.Jdot_v
                    np.testing.assert_allclose(achieved, command.commanded, rtol=1e-8,
                                               atol=1e-8 * np.abs(command.commanded).max())
                    self.assertGreater(np.abs(command.commanded).max(), 1.0)  # a real command

    def test_system_output_and_domain_entry_time(self):
        """In a Diagram with the hybrid model: after rhs → rts the controller has recorded the
        transition time as the entry, and its output is the control law at that state."""
        gait = load_shipped_gait(1)  # its rhs reaches the toe strike (the human-data gait's does not)
        rhs = gait.domains["rhs"]
        builder = DiagramBuilder()
        # The toe strike ending rhs is tangential on the optimum: on the clock, as in the certificate.
        hybrid = builder.AddSystem(HybridModel(self.model, WALK, clock_strikes={"rhs": rhs.duration}))
        controller = builder.AddSystem(OutputZeroingController(self.model, gait))
        builder.Connect(hybrid.GetOutputPort("state"), controller.GetInputPort("state"))
        builder.Connect(hybrid.GetOutputPort("domain"), controller.GetInputPort("domain"))
        builder.Connect(controller.GetOutputPort("u"), hybrid.GetInputPort("u"))
        simulator = make_simulator(builder.Build(), accuracy=1e-6)
        root = simulator.get_mutable_context()
        hc, cc = hybrid.GetMyMutableContextFromRoot(root), controller.GetMyMutableContextFromRoot(root)
        hybrid.set_state(hc, rhs.q[0], rhs.v[0], "rhs")
        controller.set_entry(cc, "rhs", 0.0)
        simulator.AdvanceTo(rhs.duration + 0.01)  # rhs → rts at the planned duration
        (transition,) = hybrid.transitions(hc)
        self.assertEqual(hybrid.domain_name(hc), "rts")
        self.assertEqual(controller.entry_time(cc), transition.time)
        x = hc.get_continuous_state_vector().CopyToVector()
        n = self.model.num_positions
        expected = controller.control.command("rts", x[:n], x[n:], root.get_time() - transition.time).u
        np.testing.assert_allclose(controller.GetOutputPort("u").Eval(cc), expected, rtol=1e-12)


class ClosedLoopRuns(Fixture):
    @classmethod
    def setUpClass(cls):
        super().setUpClass()
        cls.loop = ClosedLoop(cls.model, cls.gait, accuracy=1e-7)

    def test_run_stops_just_after_the_entry_with_the_reset_applied(self):
        passage = self.loop.run(*self.start, "rhs", "rts", max_time=0.5)
        self.assertEqual(passage.failure, "")
        self.assertEqual(passage.domains, ["rhs", "rts"])
        self.assertEqual(passage.time, passage.transitions[-1].time)
        self.assertLess(abs(passage.transitions[-1].guard_value), 1e-6)
        contacts = WALK.domain("rts").contacts
        np.testing.assert_allclose(self.model.contact_positions(passage.q, contacts)[:, 1], 0.0, atol=1e-12)
        self.assertLess(np.abs(dd.constraint_jacobian(self.model, passage.q, contacts) @ passage.v).max(), 1e-9)
        self.assertTrue(np.all(np.isfinite(passage.peak_torque)) and passage.peak_torque.max() > 0.0)

    def test_a_cycle_that_fails_is_reported_with_where_it_failed(self):
        """The human-data stand-in gait is not a periodic orbit of the model (its start is off
        the zero-dynamics surface by ~0.2 rad): the output-zeroing torques are huge and the
        walker diverges in rts. The map says so instead of returning a state."""
        P = ReturnMap(self.loop, max_time=2.0)
        with self.assertRaises(CycleError) as raised:
            P(P.project(P.to_section(*self.start)))
        message = str(raised.exception)
        self.assertIn("no cycle from rhs", message)
        self.assertIn("rhs → rts", message)
        self.assertIn("diverging in rts", message)

    def test_certify_reports_the_failed_cycle(self):
        report = certify(SUBJECT, self.gait, accuracy=1e-7)
        data = json.loads(json.dumps(report.to_json()))
        self.assertFalse(data["stable"])
        self.assertIsNone(data["fixed_point_error"])
        self.assertIn("diverging in rts", data["failure"])
        self.assertEqual(data["domains"], ["rhs", "rts"])
        self.assertLess(data["checks"]["start_projection_distance"], 1e-9)  # gait_state is consistent

    def test_section_names_label_the_section_coordinates(self):
        P = ReturnMap(self.loop)
        names = P.section_names()
        self.assertEqual(len(names), 21)
        self.assertNotIn("q_x", names)
        q, v = np.zeros(self.model.num_positions), np.zeros(self.model.num_positions)
        q[self.model.index("theta_pk")], v[self.model.index("q_x")], v[self.model.index("q_ls")] = 1.0, 2.0, 3.0
        labelled = dict(zip(names, P.to_section(q, v)))
        self.assertEqual((labelled["theta_pk"], labelled["v_q_x"], labelled["v_q_ls"]), (1.0, 2.0, 3.0))
        self.assertEqual(sum(labelled.values()), 6.0)

    def test_certify_refuses_fewer_than_one_worker(self):
        with self.assertRaisesRegex(ValueError, "workers must be ≥ 1"):
            certify(SUBJECT, self.gait, workers=0)

    def test_a_pool_worker_maps_as_the_certifying_process_does(self):
        """``certify(workers=N)``'s worker: its own closed loop from the same arguments, run in a
        spawned process, ends the cycle as the in-process return map does (here: the same
        failure, raised through the pool)."""
        gains, max_time = OutputZeroingGains(), 2.0 * sum(self.gait.duration.values())
        P = ReturnMap(ClosedLoop(self.model, self.gait, gains=gains, accuracy=1e-7), max_time=max_time)
        z0 = P.project(P.to_section(*self.start))
        with self.assertRaises(CycleError) as here:
            P(P.project(z0))
        arguments = (SUBJECT, self.gait, WALK, gains, 1e-7, 1e-10, max_time)
        with ProcessPoolExecutor(1, multiprocessing.get_context("spawn"), stability._start_worker, arguments) as pool:
            with self.assertRaises(CycleError) as there:
                list(pool.map(stability._projected_return, [z0]))
        self.assertIn("diverging in rts", str(there.exception))
        self.assertEqual(str(there.exception), str(here.exception))

    def test_the_map_to_the_next_entry_is_deterministic_and_smooth(self):
        """The rhs → rts passage, as a function of the rhs start state on its manifold: equal
        results on repetition, and central differences with two steps agree along two directions
        (of the tangent space: the projection is part of the map)."""
        P = ReturnMap(self.loop)
        z0 = P.project(P.to_section(*self.start))

        def to_rts(z):
            q, v = P.from_section(P.project(z))
            passage = self.loop.run(q, v, "rhs", "rts", max_time=0.5)
            self.assertEqual(passage.failure, "")
            return np.concatenate([np.delete(passage.q, P.forward), passage.v, [passage.time]])

        np.testing.assert_array_equal(to_rts(z0), to_rts(z0))
        U = tangent_basis(P.project, z0)
        self.assertEqual(U.shape, (21, 15))
        basis = U[:, [0, 7]]
        fine, coarse = (central_jacobian(to_rts, z0, basis, h) for h in (1e-4, 1e-3))
        scale = np.abs(coarse).max()
        self.assertGreater(scale, 1e-2)
        np.testing.assert_allclose(fine, coarse, atol=1e-3 * scale)


class ShippedGaitCycle(unittest.TestCase):
    """One cycle of each shipped gait on the exact model (the certificate's closed loop,
    the toe strikes on the clock): all six domains in the cycle's order, each guard close to the
    gait's own time, and back at rhs within the gait's mesh error of its start (with the free
    swing springs of this default model: their sag, docs/findings.md §3). The full certificate
    (34 cycles, ~3 min on one core) is ``hzd-drake stability``; its result is in findings §3."""

    def test_one_cycle_returns_near_its_start(self):
        for number in (1, 2):  # guards here 3.4e-4 and 1.9e-4 s off, errors 3.6e-4 and 2.4e-4
            with self.subTest(subject=number):
                model, gait = Model(REFERENCE_SUBJECTS[number]), load_shipped_gait(number)
                P = ReturnMap(ClosedLoop(model, gait, accuracy=1e-7), max_time=2.0 * gait.period)
                z0 = P.project(P.to_section(*gait_state(model, gait)))
                passage = P.cycle(z0)
                self.assertEqual(passage.failure, "")
                self.assertEqual(passage.domains, ["rhs", "rts", "rhl", "lhs", "lts", "lhl", "rhs"])
                planned = np.cumsum([gait.domains[d].duration for d in passage.domains[:-1]])
                np.testing.assert_allclose([t.time for t in passage.transitions], planned, atol=1e-3)
                self.assertLess(np.abs(P.end_state(passage) - z0).max(), 2e-3)


class JacobianAndEigenvalues(unittest.TestCase):
    def test_linear_map(self):
        """x ↦ A x + b: central differences give A exactly (no truncation error), so the
        eigenvalues are A's."""
        A = RNG.normal(size=(5, 5)) / 3.0
        b = RNG.normal(size=5)
        J = central_jacobian(lambda x: A @ x + b, RNG.normal(size=5), np.eye(5), 1e-3)
        np.testing.assert_allclose(J, A, atol=1e-12)
        lam = eigenvalues_by_magnitude(J)
        self.assertTrue(np.all(np.diff(np.abs(lam)) <= 1e-15))
        np.testing.assert_allclose(np.sort_complex(lam), np.sort_complex(np.linalg.eigvals(A)), atol=1e-10)

    def test_a_process_pool_map_gives_the_same_jacobian(self):
        z, basis = RNG.normal(size=4), np.linalg.qr(RNG.normal(size=(4, 4)))[0][:, :3]
        serial = central_jacobian(np.sin, z, basis, 1e-5)
        with ProcessPoolExecutor(2, multiprocessing.get_context("spawn")) as pool:
            np.testing.assert_array_equal(central_jacobian(np.sin, z, basis, 1e-5, pool.map), serial)
        np.testing.assert_allclose(serial, np.cos(z)[:, None] * basis, atol=1e-9)

    def test_map_on_a_manifold_through_its_projection(self):
        """f = A on the plane S ⊂ ℝ⁴ (A S ⊂ S), off-plane points first projected obliquely onto S
        (as ``consistent_state`` does): the tangent basis spans S and the reduced Jacobian has the
        eigenvalues of A on S; the two trivial zeros across S do not appear."""
        Q = np.linalg.qr(RNG.normal(size=(4, 4)))[0]
        S, N = Q[:, :2], Q[:, 2:]
        oblique = N + 0.3 * S  # project along these directions, not orthogonally
        project = lambda x: x - oblique @ np.linalg.solve(N.T @ oblique, N.T @ x)  # noqa: E731
        R = np.array([[0.6, -0.5], [0.4, 0.3]])  # on S, eigenvalues 0.45 ± 0.436i
        A = S @ R @ S.T
        x0 = project(RNG.normal(size=4))
        U = tangent_basis(project, x0)
        self.assertEqual(U.shape, (4, 2))
        np.testing.assert_allclose(U @ U.T, S @ S.T, atol=1e-8)
        lam = eigenvalues_by_magnitude(U.T @ central_jacobian(lambda x: A @ project(x), x0, U, 1e-4))
        np.testing.assert_allclose(np.sort_complex(lam), np.sort_complex(np.linalg.eigvals(R)), atol=1e-8)

    def test_the_command_names_the_largest_residual_components_first(self):
        residual = {"theta_pk": 1e-4, "v_q_z": -3e-4, "q_z": 2e-5}
        report = StabilityReport(5e-4, 1e-8, np.array([0.008]), 1.2, {}, [], 1.0, {},
                                 checks={"fixed_point_residual": residual})
        with mock.patch("hzd_drake.stability.certify", return_value=report), redirect_stdout(io.StringIO()) as out:
            main(["stability", "--subject", "1"])
        line = next(text for text in out.getvalue().splitlines() if "P(z) − z" in text)
        self.assertEqual(line, "largest components of P(z) − z: v_q_z -0.0003, theta_pk 0.0001, q_z 2e-05")

    def test_report_json_and_stability_verdict(self):
        report = StabilityReport(1e-6, 1e-9, np.array([0.9, -0.2 + 0.5j, 0.0]), 1.1, {}, [], 1.0, {})
        data = report.to_json()
        self.assertEqual(data["poincare_eigenvalues_abs"], sorted(data["poincare_eigenvalues_abs"], reverse=True))
        self.assertAlmostEqual(data["poincare_eigenvalues_abs"][0], 0.9)
        self.assertTrue(data["stable"])
        self.assertEqual(data["fixed_point_error"], 1e-6)
        report.eigenvalues = np.array([1.01, 0.1])
        self.assertFalse(report.stable)
        failed = StabilityReport(None, None, np.zeros(0), None, {}, ["rhs", "rts"], 1.0, {}, failure="diverged")
        self.assertFalse(failed.to_json()["stable"])


class LockedSwingSpringCertificateTest(unittest.TestCase):
    """Subject 1's shipped (16-interval) gait is a fixed point to the issue's 10⁻⁴ only on the
    hybrid model that holds an unloaded sole's spring at rest as its NLP does, the certificate's
    default; with the free springs the mismatch is 7·10⁻⁴ (docs/findings.md §3)."""

    def test_the_shipped_gait_is_a_fixed_point_on_the_locked_model(self):
        gait, model = load_shipped_gait(1), Model(SUBJECT)
        errors = {}
        for lock in (False, True):
            loop = ClosedLoop(model, gait, system=six_domain_walk(lock),
                              gains=OutputZeroingGains(gait.options.output_epsilon))
            P = ReturnMap(loop, max_time=2 * gait.period)
            z = P.project(P.to_section(*gait_state(model, gait)))
            errors[lock] = float(np.linalg.norm(P(z) - z))
        self.assertLess(errors[True], 1e-4)
        self.assertGreater(errors[False], 3e-4)


if __name__ == "__main__":
    unittest.main()
