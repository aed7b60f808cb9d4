"""The gait file: built from a (seeded, unsolved) one-interval gait program of subject 1 — solving
is too slow for a unit test, and every check here holds at any decision vector."""

import json
import shutil
import tempfile
import unittest
from dataclasses import replace
from importlib import resources
from pathlib import Path
from unittest import mock

import numpy as np

from hzd_drake import gait as gait_module
from hzd_drake import human_data as hd
from hzd_drake.collocation import F_SCALE, U_SCALE, GaitOptions, GaitProgram
from hzd_drake.controllers.gait import controller_outputs, has_nodes
from hzd_drake.gait import Gait, GaitFileError, load_shipped_gait, shipped_gait_path
from hzd_drake.gait_optimization import (
    SolveReport,
    max_violation,
    seed,
    set_initial_guess,
)
from hzd_drake.model import Model
from hzd_drake.outputs import output_names
from hzd_drake.subject import SubjectError, reference_subject
from hzd_drake.urdf import dynamics_text

ARRAYS = ("t", "q", "v", "a", "u", "lam")


def seeded(program):
    """The human-data seed as a decision vector, and a report that says so."""
    set_initial_guess(program, seed(program))
    x = program.prog.GetInitialGuess(program.prog.decision_variables())
    return x, SolveReport("ipopt", False, "seed", None, 0.0, 0.0, max_violation(program, x), x)


class GaitTestCase(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.subject = reference_subject(1)
        cls.program = GaitProgram(cls.subject, hd.subject_data(1), GaitOptions(intervals=1))
        cls.x, cls.report = seeded(cls.program)
        cls.gait = Gait.from_solution(cls.program, cls.report)

    def setUp(self):
        self.folder = Path(tempfile.mkdtemp())
        self.addCleanup(shutil.rmtree, self.folder)

    def saved(self) -> Path:
        return self.gait.save(self.folder / "gait.json")


class FromSolutionTest(GaitTestCase):
    def test_values_are_the_decision_vector_unscaled(self):
        prog = self.program.prog
        value = lambda v: self.x[prog.FindDecisionVariableIndices(list(np.ravel(v)))].reshape(np.shape(v))
        for dv in self.program.domains:
            d = self.gait.domains[dv.name]
            np.testing.assert_array_equal(d.q, value(dv.q))
            np.testing.assert_allclose(d.u, U_SCALE * value(dv.u), rtol=1e-15)
            np.testing.assert_allclose(d.lam, F_SCALE * value(dv.lam), rtol=1e-15)
            self.assertEqual(d.duration, value([dv.T])[0])
            self.assertEqual(list(d.lambda_rows), dv.rows)
        np.testing.assert_array_equal(self.gait.segment_alpha["rts_rhl"], value(self.program.alpha["rts_rhl"]))
        self.assertEqual(set(self.gait.domains[d].impulse_into for d in self.program.impulses),
                         {"rts", "lhs", "lts", "rhs"})

    def test_violation_is_reevaluated_not_copied(self):
        expected = max_violation(self.program, self.x)
        self.assertAlmostEqual(self.gait.max_constraint_violation, expected, delta=1e-9 * expected)
        np.testing.assert_allclose(self.gait.decision_vector(self.program), self.x, rtol=1e-15, atol=0)
        fake = replace(self.report, max_constraint_violation=-1.0)
        self.assertGreater(Gait.from_solution(self.program, fake).max_constraint_violation, 0.0)

    def test_user_data_needs_its_file(self):
        with self.assertRaisesRegex(ValueError, "not a shipped data set; pass the path"):
            gait_module.HumanDataSource.of(replace(hd.subject_data(1), name="my_walk"))
        with self.assertRaisesRegex(ValueError, "differs from the data in shipped data set 'winter_average'"):
            gait_module.HumanDataSource.of(replace(hd.subject_data(2), name="winter_average"))

    def test_model_hash_is_of_the_full_models_dynamics(self):
        import hashlib

        dynamics = dynamics_text(Model(self.subject).urdf_text)
        self.assertEqual(self.gait.model_sha256, hashlib.sha256(dynamics.encode()).hexdigest())
        self.assertNotIn("<collision", dynamics)
        self.assertIn("<inertial", dynamics)


class ProtocolTest(GaitTestCase):
    def test_controller_views(self):
        model = Model(self.subject)
        for name, d in self.gait.domains.items():
            self.assertEqual(self.gait.alpha[name].shape, (len(output_names(name)[1]), 6))
            self.assertEqual(self.gait.duration[name], d.duration)
            controller_outputs(model, self.gait, name)  # the controllers accept every domain
        # One τ per Bézier segment: the segment's first domain starts it, its last ends it, and
        # the time-based segment's two domains tile it (state-based ones do at a solution, where q
        # is continuous at the boundary; this gait is only the seed).
        tau = self.gait.tau_range
        for first, second in (("rts", "rhl"), ("lts", "lhl")):
            self.assertAlmostEqual(tau[first][0], 0.0, places=12)
            self.assertAlmostEqual(tau[second][1], 1.0, places=12)
        self.assertAlmostEqual(tau["lts"][1], tau["lhl"][0], places=12)
        for alone in ("rhs", "lhs"):  # a time-based segment of its own
            self.assertEqual(tuple(tau[alone]), (0.0, 1.0))
        lts = self.gait.domains["lts"]
        self.assertEqual(self.gait.phase_range["lts"], (lts.start, lts.start + lts.duration))
        self.assertEqual(list(self.gait.v_hip), ["rts"])
        rts = [hd.JOINTS.index(n) for n in output_names("rts")[1]]
        np.testing.assert_array_equal(self.gait.alpha["rhl"], self.gait.segment_alpha["rts_rhl"])
        np.testing.assert_array_equal(self.gait.alpha["rts"], self.gait.segment_alpha["rts_rhl"][rts])

    def test_only_an_optimized_gait_has_nodes(self):
        from hzd_drake.controllers.gait import human_data_gait

        self.assertTrue(has_nodes(self.gait))
        self.assertFalse(has_nodes(human_data_gait(self.subject, hd.subject_data(1))))

    def test_closed_loop_starts_on_the_first_rhs_node(self):
        from hzd_drake.closed_loop import gait_state

        q, v = gait_state(Model(self.subject), self.gait)
        np.testing.assert_array_equal(q, self.gait.states["rhs"]["q"][0])
        np.testing.assert_array_equal(v, self.gait.states["rhs"]["v"][0])


class RoundTripTest(GaitTestCase):
    def test_save_load_keeps_every_field(self):
        loaded = Gait.load(self.saved(), subject=self.subject)
        for field in ("subject", "model_sha256", "human_data", "options", "solver", "status", "success",
                      "iterations", "solve_time_s", "cost", "max_constraint_violation", "coordinates",
                      "actuators", "cycle"):
            self.assertEqual(getattr(loaded, field), getattr(self.gait, field), field)
        for name, alpha in self.gait.segment_alpha.items():
            np.testing.assert_array_equal(loaded.segment_alpha[name], alpha)
        for name, d in self.gait.domains.items():
            e = loaded.domains[name]
            for key in ARRAYS:
                np.testing.assert_array_equal(getattr(e, key), getattr(d, key), f"{name}.{key}")
            for key in ("duration", "start", "phase_range", "tau_range", "v_hip", "contacts", "lambda_rows",
                        "impulse_into", "impulse_rows", "segment"):
                self.assertEqual(getattr(e, key), getattr(d, key), f"{name}.{key}")
            if d.impulse is not None:
                np.testing.assert_array_equal(e.impulse, d.impulse)

    def test_loaded_gait_recomputes_its_violation(self):
        loaded = Gait.load(self.saved())
        self.assertEqual(loaded.reevaluate(self.program), self.gait.max_constraint_violation)
        expected = max_violation(self.program, self.x)
        self.assertAlmostEqual(loaded.reevaluate(self.program), expected, delta=1e-9 * expected)

    def test_program_is_rebuilt_from_the_file(self):
        loaded = Gait.load(self.saved())
        program = loaded.program()
        self.assertEqual(program.options, self.program.options)
        self.assertEqual(program.prog.num_vars(), self.program.prog.num_vars())
        self.assertEqual(loaded.reevaluate(program), self.gait.max_constraint_violation)

    def test_program_of_another_mesh_is_refused(self):
        other = GaitProgram(self.subject, hd.subject_data(1), GaitOptions(intervals=2))
        with self.assertRaisesRegex(ValueError, "5 nodes per domain, the gait has 3"):
            self.gait.reevaluate(other)


class SampleTest(GaitTestCase):
    def test_node_times_give_the_node_states(self):
        for name, d in self.gait.domains.items():
            for k in range(len(d.t) - 1):  # the last node's time is the next domain's entry
                q, v, u, domain = self.gait.sample(d.start + d.t[k])
                self.assertEqual(domain, name)
                np.testing.assert_allclose(q, d.q[k], atol=1e-12)
                np.testing.assert_allclose(v, d.v[k], atol=1e-12)
                np.testing.assert_allclose(u, d.u[k], atol=1e-9)
            q, v, _, domain = self.gait.sample(d.start + d.duration * (1 - 1e-12))
            self.assertEqual(domain, name)
            np.testing.assert_allclose(q, d.q[-1], atol=1e-9)
            np.testing.assert_allclose(v, d.v[-1], atol=1e-8)

    def test_q_is_continuous_inside_domains(self):
        eps = 1e-7
        for d in self.gait.domains.values():
            speed = np.abs(d.v).max() + np.abs(d.a).max() * d.duration
            for t in np.linspace(d.start + 2 * eps, d.start + d.duration - 2 * eps, 41):
                gap = self.gait.sample(t + eps)[0] - self.gait.sample(t - eps)[0]
                self.assertLess(np.abs(gap).max(), 10 * speed * eps, f"{d.name} at {t}")

    def test_interpolation_is_the_cubic_hermite(self):
        d = self.gait.domains["rts"]
        h = d.t[1] - d.t[0]
        q = self.gait.sample(d.start + d.t[0] + h / 2)[0]
        np.testing.assert_allclose(q, (d.q[0] + d.q[1]) / 2 + h / 8 * (d.v[0] - d.v[1]), atol=1e-12)

    def test_periodic_beyond_the_cycle(self):
        gait, x = self.gait, self.gait.coordinates.index("q_x")
        self.assertAlmostEqual(gait.period, sum(gait.duration.values()))
        self.assertEqual(gait.stride_length, gait.domains["lhl"].q[-1, x] - gait.domains["rhs"].q[0, x])
        for t in (0.0, 0.3 * gait.period, 0.77 * gait.period):
            q0, v0, u0, d0 = gait.sample(t)
            q2, v2, u2, d2 = gait.sample(t + 2 * gait.period)
            self.assertEqual(d0, d2)
            np.testing.assert_allclose(q2[x], q0[x] + 2 * gait.stride_length, atol=1e-9)
            np.testing.assert_allclose(np.delete(q2, x), np.delete(q0, x), atol=1e-9)
            np.testing.assert_allclose(v2, v0, atol=1e-8)
            np.testing.assert_allclose(u2, u0, atol=1e-6)
        q, _, _, domain = gait.sample(gait.period)
        self.assertEqual(domain, "rhs")
        np.testing.assert_allclose(q[x], gait.domains["rhs"].q[0, x] + gait.stride_length, atol=1e-12)

    def test_a_replaced_gait_samples_its_own_domains(self):
        """``sample``'s tables are built once per gait: a copy with other domains has its own."""
        self.gait.sample(0.0)  # the original's tables exist
        last = self.gait.domains["lhl"]
        longer = replace(self.gait, domains={**self.gait.domains, "lhl": replace(
            last, duration=2 * last.duration, t=2 * last.t, q=last.q + 1.0)})
        self.assertAlmostEqual(longer.period, self.gait.period + last.duration)
        self.assertEqual(longer.domain_at(self.gait.period + 1e-9), "lhl")
        self.assertEqual(self.gait.domain_at(self.gait.period + 1e-9), "rhs")
        np.testing.assert_allclose(longer.sample(last.start + 2 * last.t[1])[0], last.q[1] + 1.0, atol=1e-12)

    def test_domain_at_follows_the_durations(self):
        for name, d in self.gait.domains.items():
            self.assertEqual(self.gait.domain_at(d.start + 0.5 * d.duration), name)
            self.assertEqual(self.gait.domain_at(d.start + 0.5 * d.duration - self.gait.period), name)
        with self.assertRaisesRegex(ValueError, "finite"):
            self.gait.sample(float("nan"))


class CorruptFileTest(GaitTestCase):
    def document(self) -> dict:
        return json.loads(self.saved().read_text())

    def write(self, document) -> Path:
        path = self.folder / "bad.json"
        path.write_text(json.dumps(document))
        return path

    def assertRefused(self, path, pattern, subject=None):
        with self.assertRaisesRegex(GaitFileError, pattern):
            Gait.load(path, subject=subject)

    def test_truncated_json(self):
        path = self.saved()
        path.write_text(path.read_text()[:5000])
        self.assertRefused(path, "is not valid JSON")

    def test_missing_file(self):
        self.assertRefused(self.folder / "absent.json", "cannot read gait file")

    def test_missing_key(self):
        doc = self.document()
        del doc["domains"]["rts"]["q"]
        self.assertRefused(self.write(doc), r"missing key 'domains\.rts\.q'")
        doc = self.document()
        del doc["model_sha256"]
        self.assertRefused(self.write(doc), "missing key 'model_sha256'")

    def test_wrong_version_or_format(self):
        doc = self.document()
        doc["version"] = 2
        self.assertRefused(self.write(doc), "version 2 is not supported; this hzd-drake reads version 1")
        doc["version"], doc["format"] = 1, "something-else"
        self.assertRefused(self.write(doc), "format is 'something-else'")

    def test_wrong_shape(self):
        doc = self.document()
        doc["domains"]["lhs"]["u_nm"].pop()
        self.assertRefused(self.write(doc), r"'domains\.lhs\.u_nm' has shape \(2, 6\), expected \(3, 6\)")
        doc = self.document()
        doc["alpha"]["rhs"].pop()
        self.assertRefused(self.write(doc), r"'alpha\.rhs' has shape")
        doc = self.document()
        doc["domains"]["rhs"]["q"][1] = doc["domains"]["rhs"]["q"][1][:5]
        self.assertRefused(self.write(doc), r"'domains\.rhs\.q' is not a numeric array")

    def test_non_finite_numbers(self):
        doc = self.document()
        doc["domains"]["lhs"]["v"][1][2] = float("nan")
        self.assertRefused(self.write(doc), r"'domains\.lhs\.v' has a non-finite value .* at index \[1, 2\]")
        doc = self.document()
        doc["domains"]["rts"]["duration_s"] = float("inf")
        self.assertRefused(self.write(doc), r"'domains\.rts\.duration_s' is not finite")

    def test_inconsistent_node_times(self):
        doc = self.document()
        doc["domains"]["rhl"]["t_s"][1] *= 1.01
        self.assertRefused(self.write(doc), r"'domains\.rhl\.t_s' are not the 3 evenly spaced node times")

    def test_gait_of_another_subject(self):
        self.assertRefused(self.saved(), r"is for subject 'subject1' .*not for subject 'subject2'",
                           subject=reference_subject(2))

    def test_gait_of_an_older_model(self):
        doc = self.document()
        doc["model_sha256"] = "0" * 64
        self.assertRefused(self.write(doc), "older model of subject 'subject1'", subject=self.subject)

    def test_changed_user_csv(self):
        csv = self.folder / "my_walk.csv"
        shutil.copy(resources.files("hzd_drake") / "data" / hd.SHIPPED_FILES["winter_average"], csv)
        program = GaitProgram(self.subject, hd.load_human_data(csv), GaitOptions(intervals=1))
        gait = Gait.from_solution(program, seeded(program)[1], human_data_path=csv)
        loaded = Gait.load(gait.save(self.folder / "user.json"))
        self.assertEqual((loaded.human_data.kind, loaded.human_data.path), ("file", str(csv.resolve())))
        self.assertEqual(loaded.program().prog.num_vars(), program.prog.num_vars())
        csv.write_text(csv.read_text() + "# edited\n")
        with self.assertRaisesRegex(GaitFileError, "human-data file .*my_walk.csv has changed since"):
            loaded.program()
        csv.unlink()
        with self.assertRaisesRegex(GaitFileError, "cannot read the gait's human-data file"):
            loaded.program()


class AtomicSaveTest(GaitTestCase):
    def test_failed_serialization_leaves_nothing_behind(self):
        with mock.patch.object(gait_module.json, "dump", side_effect=RuntimeError("disk full")):
            with self.assertRaisesRegex(RuntimeError, "disk full"):
                self.gait.save(self.folder / "gait.json")
        self.assertEqual(list(self.folder.iterdir()), [])

    def test_failed_save_keeps_the_previous_file(self):
        path = self.saved()
        before = path.read_text()
        with mock.patch.object(gait_module.json, "dump", side_effect=RuntimeError("disk full")):
            with self.assertRaises(RuntimeError):
                self.gait.save(path)
        self.assertEqual(path.read_text(), before)
        self.assertEqual(list(self.folder.iterdir()), [path])


class ShippedGaitTest(unittest.TestCase):
    def test_path_and_missing_file(self):
        path = shipped_gait_path(1)
        self.assertEqual(path.parts[-4:], ("hzd_drake", "data", "gaits", "subject1.json"))
        with self.assertRaises(SubjectError):
            shipped_gait_path(3)
        if not path.exists():
            with self.assertRaisesRegex(GaitFileError, "no shipped gait for subject 1 yet"):
                load_shipped_gait(1)

    def test_both_satisfy_their_program_on_today_s_model(self):
        """The gaits every walk and the certificate use, re-evaluated constraint by constraint
        (issue 4's criterion: ≤ 10⁻⁶; they were saved at 1.0·10⁻⁸ and 5.0·10⁻⁸)."""
        for number in (1, 2):
            with self.subTest(subject=number):
                gait = load_shipped_gait(number)
                self.assertEqual(gait.options.intervals, 16)
                self.assertLess(gait.reevaluate(gait.program()), 1e-6)


class CoarseMeshExampleGaitsTest(unittest.TestCase):
    """``examples/gaits``: both subjects on 8 intervals, the gaits shipped until session 16 (every
    closed-loop result before it walked them; docs/findings.md §3 compares the meshes). They must
    still be gaits of today's model."""

    def test_they_load_for_today_s_model_and_satisfy_their_program(self):
        folder = Path(__file__).parents[1] / "examples" / "gaits"
        for number in (1, 2):
            with self.subTest(subject=number):
                gait = Gait.load(folder / f"subject{number}_8_intervals.json", reference_subject(number))
                self.assertEqual(gait.options.intervals, 8)
                self.assertLess(gait.reevaluate(gait.program()), 1e-6)


if __name__ == "__main__":
    unittest.main()
