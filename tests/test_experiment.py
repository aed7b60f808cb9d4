"""The experiment layer (``experiment``, ``experiment_figures``, paper §V): step cycles from the
true domain, windowed RMSE, the stride fraction and the human data at it, Table I with falls
reported, and the figure files — on synthetic logs and on one short real run."""

import csv
import dataclasses
import io
import tempfile
import unittest
from pathlib import Path

import numpy as np

from hzd_drake import human_data as hd
from hzd_drake import ports
from hzd_drake.bezier import Bezier
from hzd_drake.closed_loop import build_closed_loop, condition_label, prosthesis_errors, simulate, windowed_rmse
from hzd_drake.controllers.gait import controller_outputs, human_data_gait
from hzd_drake.experiment import (
    Cycle,
    analysed_cycles,
    controller_ticks_not_ok,
    cycle_starts,
    human_prosthesis_angles,
    run_experiment,
    stride_fraction,
    table_csv,
    table_markdown,
)
from hzd_drake.experiment_figures import mean_and_sd, shown_cycles
from hzd_drake.subject import REFERENCE_SUBJECTS
from hzd_drake.support import SupportConfig

SUBJECT = REFERENCE_SUBJECTS[1]
SHORT_GAIT = human_data_gait(SUBJECT, hd.subject_data(1), stride_s=0.3)  # keeps the real runs ~0.3 s
PNG, PDF = b"\x89PNG\r\n\x1a\n", b"%PDF"


def domains_over(t, segments):
    """True-domain log: ``segments`` = [(start time, domain name), ...]."""
    d = np.zeros(t.size)
    for start, name in segments:
        d[t >= start - 1e-12] = ports.DOMAIN_NAMES.index(name)
    return d


CYCLE = ("rhs", "rts", "rhl", "lhs", "lts", "lhl")
SPLIT = (0.0, 0.12, 0.31, 0.50, 0.62, 0.81)


class Cycles(unittest.TestCase):
    t = np.round(np.arange(0.0, 2.75, 0.001), 6)

    def walk(self, first=0.0):
        """Two 1.1 s strides and a quarter, a right-heel bounce (rhs → lhl → rhs) in the first."""
        segments = [(first + 1.1 * k + 1.1 * f, d) for k in range(3) for f, d in zip(SPLIT, CYCLE)]
        segments.insert(1, (first + 0.02, "lhl"))
        segments.insert(2, (first + 0.03, "rhs"))
        return domains_over(self.t, [s for s in segments if s[0] < self.t[-1]])

    def test_cycles_start_at_rhs_entries_after_a_left_heel_strike(self):
        np.testing.assert_allclose(cycle_starts(self.t, self.walk()), [0.0, 1.1, 2.2])

    def test_a_run_that_starts_elsewhere_begins_at_its_first_rhs_entry(self):
        d = self.walk(first=0.3)
        d[self.t < 0.3] = ports.DOMAIN_NAMES.index("lhl")
        np.testing.assert_allclose(cycle_starts(self.t, d), [0.3, 1.4, 2.5])

    def test_settling_cycles_are_skipped_and_a_cut_short_cycle_is_marked(self):
        starts = np.array([0.0, 1.1, 2.2])
        self.assertEqual(analysed_cycles(starts, 2.5, settle=1, cycles=8),
                         [Cycle(1.1, 2.2, True), Cycle(2.2, 2.5, False)])
        self.assertEqual(analysed_cycles(starts, 2.5, settle=0, cycles=1), [Cycle(0.0, 1.1, True)])
        self.assertEqual(analysed_cycles(starts[:1], 0.4, settle=1, cycles=8), [])  # fell while settling

    def test_windowed_rmse_against_a_direct_sum(self):
        rng = np.random.default_rng(3)
        t = np.arange(0.0, 2.0, 0.01)
        error = rng.normal(size=(2, t.size))
        error[1, 50:120] = np.nan  # θ_pa is not an output in rts
        got = windowed_rmse(t, error, (0.4, 1.5))
        for row in (0, 1):
            values = [error[row, k] for k in range(t.size) if 0.4 <= t[k] < 1.5 and not np.isnan(error[row, k])]
            self.assertAlmostEqual(got[row], (sum(v * v for v in values) / len(values)) ** 0.5, places=12)
        self.assertTrue(all(np.isnan(windowed_rmse(t, error, (5.0, 6.0)))))

    def test_fallback_ticks_are_counted_once_per_controller_tick(self):
        t = np.round(np.arange(0.0, 1.0, 0.001), 6)
        status = np.where((t >= 0.1) & (t < 0.2), 1.0, 0.0)  # held over ticks 0.10, 0.11, …, 0.19
        self.assertEqual(controller_ticks_not_ok(t, status, 0.01), 10)


class StrideFraction(unittest.TestCase):
    def test_complete_and_cut_short_cycles(self):
        cycles = [Cycle(1.0, 2.0, True), Cycle(2.0, 3.5, False)]
        t = np.array([0.5, 1.0, 1.25, 1.999, 2.0, 2.55, 3.2, 3.6])
        s = stride_fraction(t, cycles, period=1.1)
        expected = [np.nan, 0.0, 0.25, 0.999, 0.0, 0.5, np.nan, np.nan]  # 3.2: beyond the 1.1 s period
        np.testing.assert_allclose(s, expected, atol=1e-12)

    def test_human_angles_are_the_segment_fits_at_the_percent(self):
        fits = hd.fit_domains(hd.subject_data(1))
        percent = np.array([5.0, 20.0, 55.0, 90.0, 100.0, np.nan])
        got = human_prosthesis_angles(fits, percent)
        for k, (segment, p) in enumerate(zip(("rhs", "rts_rhl", "lhs", "lts_lhl", "lts_lhl"), percent[:5])):
            start, end = (hd.SEGMENTS[segment].start_pct, hd.SEGMENTS[segment].end_pct)
            alpha = fits[segment].alpha[[hd.JOINTS.index("theta_pk"), hd.JOINTS.index("theta_pa")]]
            np.testing.assert_allclose(got[:, k], Bezier(alpha).value((p - start) / (end - start)), atol=1e-12)
        self.assertTrue(np.all(np.isnan(got[:, 5])))

    def test_fits_follow_the_data(self):
        data = hd.subject_data(1)
        got = human_prosthesis_angles(hd.fit_domains(data), data.percent)
        self.assertLess(np.max(np.abs(got[0] - data.angles["theta_pk"])), np.deg2rad(3.0))


class RealRun(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        cls.result = run_experiment(cls.tmp.name, subjects=(1,), controllers=("sensor", "pd"), cycles=1,
                                    progress=lambda line: None, gaits={1: SHORT_GAIT})

    @classmethod
    def tearDownClass(cls):
        cls.tmp.cleanup()

    def test_errors_match_the_bezier_evaluated_directly(self):
        loop = build_closed_loop(SUBJECT, SHORT_GAIT, "pd")
        logs = simulate(loop, 0.1).logs
        t, error, _ = prosthesis_errors(loop, logs)
        x, model = logs["state"][1], loop.model
        checked = 0
        for k in range(0, t.size, 7):
            index = int(logs["prosthesis_domain"][1][0, k])
            if index < 0:  # the controller's phase before its first tick
                self.assertTrue(np.all(np.isnan(error[:, k])))
                continue
            domain = ports.DOMAIN_NAMES[index]
            out = controller_outputs(model, loop.prosthesis_gait, domain)
            q = x[:model.num_positions, k]
            tau = out.phase.tau(q, t[k] - logs["prosthesis_domain_time"][1][0, k])
            if not 0.0 <= tau <= 1.0:  # inside the phase range, where y^d is the plain Bézier
                continue
            desired = dict(zip(out.names[1], out.desired(tau)))
            for row, name in enumerate(("theta_pk", "theta_pa")):
                if name in desired:
                    self.assertAlmostEqual(error[row, k], q[model.index(name)] - desired[name], places=9)
                    checked += 1
                else:
                    self.assertTrue(np.isnan(error[row, k]))
        self.assertGreater(checked, 5)

    def test_every_run_is_reported(self):
        cases = self.result.cases
        self.assertEqual([(c.subject, c.controller) for c in cases], [(1, "sensor"), (1, "pd")])
        for case in cases:
            row = case.row()
            self.assertEqual(row["fell"], case.walk.fell)
            self.assertLessEqual(row["cycles"], 1)
            self.assertGreater(row["peak_torque_nm"], 0.0)
            if case.fell:
                self.assertIn("fell at t =", table_markdown([case]))

    def test_figures_and_tables_are_written(self):
        names = sorted(p.name for p in self.result.files)
        for stem in ("fig5_phase_portraits_subject1", "fig6a_forces_one_step", "fig6b_mean_tracking_subject1"):
            for ext, magic in (("png", PNG), ("pdf", PDF)):
                path = Path(self.tmp.name, "figures", f"{stem}.{ext}")
                self.assertIn(path.name, names)
                self.assertTrue(path.read_bytes().startswith(magic))
                self.assertGreater(path.stat().st_size, 10_000)
        for name in ("table_I.md", "table_I.csv", "runs.csv"):
            self.assertTrue(Path(self.tmp.name, name).read_text())
        self.assertEqual([p.name for p in Path(self.tmp.name).rglob(".*")], [])  # no temporaries left

    def variants(self):
        """The sensor run as a walker that fell at 0.123 s and as one that walked, RMSE 0.0123."""
        case = self.result.cases[0]
        walked = dataclasses.replace(case.walk, fell=False, fall_reason="")
        fell = dataclasses.replace(case.walk, fell=True, fall_reason="test fall", sim_time=0.123)
        return (dataclasses.replace(case, walk=fell, cycles=[], knee_rmse_rad=float("nan")),
                dataclasses.replace(case, subject=2, walk=walked, knee_rmse_rad=0.0123, ankle_rmse_rad=0.0456))

    def test_table_reports_the_fall_and_the_papers_numbers(self):
        fell, walked = self.variants()
        text = table_markdown([fell, walked])
        sensor = next(line for line in text.splitlines() if line.startswith("| Sensor |"))
        self.assertIn("— (fell at t = 0.12 s, before the analysed cycles)", sensor)
        self.assertIn("| 0.0123 |", sensor)
        self.assertIn("| 0.0456 |", sensor)
        paper = next(line for line in text.splitlines() if "paper" in line and line.startswith("|"))
        self.assertEqual(paper.split("|")[2:6], [" 0.0228 ", " 0.0230 ", " 0.0179 ", " 0.0150 "])
        self.assertIn("test fall", text)

    def test_a_diagnostic_run_says_so(self):
        fell, walked = self.variants()
        label = condition_label(wearer_clock=True, support=SupportConfig(bound=(50.0, 0.0, 0.0)))
        self.assertEqual(label, "the wearer's clock as the prosthesis's phase, fore-aft support ≤ 50 N")
        diagnostic = dataclasses.replace(walked, condition=label)
        self.assertIn(f"**Diagnostic runs, not the paper's experiment:** {label}.", table_markdown([fell, diagnostic]))
        self.assertNotIn("Diagnostic", table_markdown([fell, walked]))
        self.assertEqual((fell.row()["condition"], diagnostic.row()["condition"]), ("paper", label))
        supported = dataclasses.replace(diagnostic, walk=dataclasses.replace(
            diagnostic.walk, extra={"support": {"rms": [31.0, 12.0, 0.0], "peak": [50.0, 50.0, 0.0]}}))
        self.assertEqual([supported.row()[k] for k in ("support_rms_x_n", "support_rms_z_n")], [31.0, 12.0])
        self.assertEqual([fell.row()[k] for k in ("support_rms_x_n", "support_rms_z_n")], [None, None])
        rows = list(csv.DictReader(io.StringIO(table_csv([fell, diagnostic]))))
        self.assertEqual([r["condition"] for r in rows], [f"paper; {label}", "paper"])
        self.assertEqual(condition_label(), "")
        self.assertEqual(condition_label(thigh_phase=True), "the prosthesis's phase from its thigh IMU")
        self.assertEqual(condition_label(support=SupportConfig(bound=(100.0, 80.0, 0.0))),
                         "fore-aft support ≤ 100 N, vertical support ≤ 80 N")

    def test_csv_has_the_table_shape(self):
        fell, walked = self.variants()
        rows = list(csv.DictReader(io.StringIO(table_csv([fell, walked]))))
        self.assertEqual([r["controller"] for r in rows], ["sensor", "sensor (paper, hardware)"])
        self.assertEqual(rows[0]["knee_rmse_rad_subject1"], "")  # NaN: nothing analysed
        self.assertEqual(float(rows[0]["knee_rmse_rad_subject2"]), 0.0123)
        self.assertEqual(float(rows[0]["fall_time_s_subject1"]), 0.123)
        self.assertEqual(rows[0]["fall_time_s_subject2"], "")
        self.assertEqual(float(rows[1]["ankle_rmse_rad_subject2"]), 0.0150)

    def test_a_run_that_fell_before_its_analysed_cycles_is_drawn_whole(self):
        fell, _ = self.variants()
        (cycle,) = shown_cycles(fell)
        self.assertEqual(cycle.start, fell.tracking.t[0])
        self.assertGreaterEqual(cycle.end, fell.tracking.t[-1])


class Means(unittest.TestCase):
    def test_mean_and_sd_over_the_finite_cycles(self):
        profiles = np.array([[1.0, 2.0, np.nan], [3.0, np.nan, np.nan], [2.0, 2.0, np.nan]])
        mean, sd = mean_and_sd(profiles)
        np.testing.assert_allclose(mean[:2], [2.0, 2.0])
        np.testing.assert_allclose(sd[:2], [np.sqrt(2.0 / 3.0), 0.0])
        self.assertTrue(np.isnan(mean[2]) and np.isnan(sd[2]))


if __name__ == "__main__":
    unittest.main()
