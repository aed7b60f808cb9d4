import csv
import tempfile
import unittest
from importlib import resources
from pathlib import Path

import numpy as np

from hzd_drake import human_data as hd

# Measured with degree 5: worst per-joint pooled RMSE 0.18° (Winter), 0.30° (OpenSim).
RMSE_LIMIT_DEG = 0.5
# Measured: worst |B(1) − first sample| 0.58° (Winter), 0.94° (OpenSim prosthesis knee).
CLOSING_LIMIT_DEG = 1.2


def shipped_columns(filename):
    """Columns of a shipped file read independently of the module under test."""
    text = (resources.files("hzd_drake") / "data" / filename).read_text()
    lines = [line for line in text.splitlines() if not line.startswith("#")]
    table = np.genfromtxt(lines, delimiter=",", names=True)
    return {name: table[name] for name in table.dtype.names}


class ShippedDataTest(unittest.TestCase):
    def test_both_subjects_load_six_joints_on_a_full_cycle(self):
        for subject, measured in ((1, False), (2, True)):
            data = hd.subject_data(subject)
            self.assertEqual(tuple(data.angles), hd.JOINTS)
            self.assertEqual(data.matrix().shape, (6, 101))
            self.assertEqual((data.percent[0], data.percent[-1]), (0.0, 100.0))
            self.assertIs(data.measured_left_leg, measured)

    def test_mapping_converts_the_named_columns_to_radians(self):
        raw = shipped_columns("gait_opensim_subject01_right.csv")
        data = hd.subject_data(2)
        expected = {
            "theta_lh": "contra_hip_flexion_deg", "theta_lk": "contra_knee_flexion_deg",
            "theta_la": "contra_ankle_dorsiflexion_deg", "theta_rh": "hip_flexion_deg",
            "theta_pk": "knee_flexion_deg", "theta_pa": "ankle_dorsiflexion_deg",
        }
        for joint, column in expected.items():
            np.testing.assert_allclose(data.angles[joint], raw[column] * np.pi / 180, atol=1e-12)
        self.assertTrue(all(sign == 1.0 for _, sign in hd.JOINT_MAP.values()))
        self.assertLess(np.abs(data.matrix()).max(), 1.3)  # knee ≈ 70° ≈ 1.22 rad

    def test_winter_left_leg_is_right_leg_half_a_cycle_later(self):
        data = hd.subject_data(1)
        for left, right in (("theta_lh", "theta_rh"), ("theta_lk", "theta_pk"),
                            ("theta_la", "theta_pa")):
            r = data.angles[right]
            np.testing.assert_allclose(data.angles[left], np.concatenate([r[50:100], r[0:51]]),
                                       atol=1e-12)

    def test_domain_split_matches_perry_phase_table(self):
        text = (resources.files("hzd_drake") / "data" / "gait_phases_perry.csv").read_text()
        rows = [r for r in csv.reader(text.splitlines()) if r and not r[0].startswith("#")]
        phases = {r[0]: (float(r[2]), float(r[3])) for r in rows[1:]}
        right = {"rhs": "loading_response", "rts": "mid_stance", "rhl": "terminal_stance",
                 "lhs": "pre_swing"}
        for domain, phase in right.items():
            self.assertEqual(hd.DOMAIN_PERCENT[domain], phases[phase])
        # The left leg repeats the right leg's stance split half a cycle later.
        for left, mirrored in (("lhs", "rhs"), ("lts", "rts"), ("lhl", "rhl")):
            start, end = hd.DOMAIN_PERCENT[mirrored]
            self.assertEqual(hd.DOMAIN_PERCENT[left], (start + 50, end + 50))

    def test_domain_tau_ranges(self):
        expected = {"rhs": ("rhs", (0.0, 1.0)), "rts": ("rts_rhl", (0.0, 0.5)),
                    "rhl": ("rts_rhl", (0.5, 1.0)), "lhs": ("lhs", (0.0, 1.0)),
                    "lts": ("lts_lhl", (0.0, 0.5)), "lhl": ("lts_lhl", (0.5, 1.0))}
        for domain, (segment, tau_range) in expected.items():
            got_segment, got_range = hd.domain_segment(domain)
            self.assertEqual(got_segment.name, segment)
            np.testing.assert_allclose(got_range, tau_range, atol=1e-15)
        with self.assertRaises(KeyError):
            hd.domain_segment("rtl")


class FitTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.data = {s: hd.subject_data(s) for s in (1, 2)}
        cls.fits = {s: hd.fit_domains(d) for s, d in cls.data.items()}

    def test_four_segments_of_six_joints(self):
        for fits in self.fits.values():
            self.assertEqual(list(fits), ["rhs", "rts_rhl", "lhs", "lts_lhl"])
            for f in fits.values():
                self.assertEqual(f.alpha.shape, (6, 6))
        self.assertEqual(hd.fit_domains(self.data[1], degree=3)["rhs"].alpha.shape, (6, 4))

    def test_segments_take_samples_from_start_to_end_inclusive(self):
        fits = self.fits[2]
        np.testing.assert_array_equal(fits["rhs"].percent, np.arange(0, 13))
        np.testing.assert_array_equal(fits["rts_rhl"].percent, np.arange(12, 51))

    def test_rmse_per_joint_is_small(self):
        for subject, fits in self.fits.items():
            rmse = np.degrees(hd.pooled_rmse(fits))
            self.assertEqual(rmse.shape, (6,))
            self.assertTrue(np.all(rmse < RMSE_LIMIT_DEG), f"subject {subject}: {rmse}")
            # Independent recomputation on the raw samples of one segment.
            f = fits["rts_rhl"]
            data = self.data[subject]
            inside = (data.percent >= 12) & (data.percent <= 50)
            error = f.bezier.value((data.percent[inside] - 12) / 38) - data.matrix()[:, inside]
            np.testing.assert_allclose(f.rmse, np.sqrt(np.mean(error**2, axis=1)), atol=1e-12)

    def test_ts_and_hl_share_one_continuous_bezier(self):
        for fits in self.fits.values():
            for ts, hl in (("rts", "rhl"), ("lts", "lhl")):
                ts_fit, (_, ts_end) = hd.domain_fit(fits, ts)
                hl_fit, (hl_start, _) = hd.domain_fit(fits, hl)
                self.assertIs(ts_fit, hl_fit)
                self.assertEqual(ts_end, hl_start)
                np.testing.assert_allclose(ts_fit.bezier.value(ts_end),
                                           hl_fit.bezier.value(hl_start), atol=0)
                np.testing.assert_allclose(ts_fit.bezier.dtau(ts_end),
                                           hl_fit.bezier.dtau(hl_start), atol=0)

    def test_last_segment_closes_the_cycle_on_the_first_sample(self):
        for subject, fits in self.fits.items():
            first = self.data[subject].matrix()[:, 0]
            last = fits["lts_lhl"]
            self.assertEqual(last.percent[-1], 100.0)
            np.testing.assert_array_equal(last.targets[:, -1], first)
            self.assertEqual(np.count_nonzero(last.percent == 100.0), 1)
            gap = np.degrees(np.abs(last.bezier.value(1.0) - first))
            self.assertTrue(np.all(gap < CLOSING_LIMIT_DEG), f"subject {subject}: {gap}")

    def test_opensim_closing_replaces_the_measured_end_sample(self):
        # The stride's own 100 % sample differs from its 0 % sample (left ankle by 2.4°).
        data = self.data[2]
        self.assertGreater(np.degrees(abs(data.angles["theta_la"][-1] - data.angles["theta_la"][0])),
                           2.0)
        self.assertNotIn(data.angles["theta_la"][-1], self.fits[2]["lts_lhl"].targets[2])

    def test_too_few_samples_for_degree_is_an_error(self):
        with self.assertRaisesRegex(hd.HumanDataError, "segment rhs .* too few for a degree-15"):
            hd.fit_domains(self.data[1], degree=15)

    def test_plot_fits_writes_png_and_pdf(self):
        with tempfile.TemporaryDirectory() as tmp:
            written = hd.plot_fits(self.data[2], self.fits[2], Path(tmp) / "fits.pdf")
            self.assertEqual([p.name for p in written], ["fits.pdf", "fits.png"])
            png = (Path(tmp) / "fits.png").read_bytes()
            self.assertTrue(png.startswith(b"\x89PNG"))
            self.assertGreater(len(png), 20_000)
            self.assertTrue((Path(tmp) / "fits.pdf").read_bytes().startswith(b"%PDF"))
            self.assertEqual(sorted(p.name for p in Path(tmp).iterdir()), ["fits.pdf", "fits.png"])


class BadInputTest(unittest.TestCase):
    """Each malformed file raises HumanDataError naming the problem."""

    def setUp(self):
        raw = shipped_columns("gait_winter_average.csv")
        names = ["gait_cycle_percent", *hd.IPSI_COLUMNS]
        self.columns = {n: raw[n].copy() for n in names}
        self.tmp = tempfile.TemporaryDirectory()
        self.addCleanup(self.tmp.cleanup)

    def load(self, columns=None, header_comment="# test file\n"):
        columns = self.columns if columns is None else columns
        path = Path(self.tmp.name) / "gait.csv"
        rows = zip(*columns.values())
        body = "\n".join(",".join(str(v) for v in row) for row in rows)
        path.write_text(header_comment + ",".join(columns) + "\n" + body + "\n")
        return hd.load_human_data(path)

    def assertRejected(self, pattern, columns=None):
        with self.assertRaisesRegex(hd.HumanDataError, pattern):
            self.load(columns)

    def test_valid_file_with_extra_text_column_loads(self):
        self.columns["note"] = np.array(["x"] * 101)
        data = self.load()
        np.testing.assert_allclose(data.angles["theta_pk"],
                                   np.radians(self.columns["knee_flexion_deg"]))

    def test_missing_required_column(self):
        del self.columns["knee_flexion_deg"]
        self.assertRejected(r"missing required column.*knee_flexion_deg")

    def test_partial_contra_columns(self):
        self.columns["contra_hip_flexion_deg"] = self.columns["hip_flexion_deg"]
        self.assertRejected(r"missing column.*contra_knee_flexion_deg")

    def test_nan_value(self):
        self.columns["ankle_dorsiflexion_deg"][40] = np.nan
        self.assertRejected(r"'ankle_dorsiflexion_deg' has NaN/inf value\(s\) at data row\(s\) \[41\]")

    def test_inf_value(self):
        self.columns["hip_flexion_deg"][3] = np.inf
        self.assertRejected(r"'hip_flexion_deg' has NaN/inf")

    def test_non_numeric_value(self):
        self.columns["hip_flexion_deg"] = self.columns["hip_flexion_deg"].astype(object)
        self.columns["hip_flexion_deg"][5] = "abc"
        self.assertRejected(r"'hip_flexion_deg' has a non-numeric value")

    def test_radians(self):
        self.columns["knee_flexion_deg"] = np.radians(self.columns["knee_flexion_deg"])
        self.assertRejected(r"'knee_flexion_deg'.*looks like radians")

    def test_implausible_degrees(self):
        self.columns["hip_flexion_deg"][10] = 250.0
        self.assertRejected(r"'hip_flexion_deg' reaches 250.0, implausible")

    def test_percent_not_monotone(self):
        self.columns["gait_cycle_percent"][[20, 21]] = self.columns["gait_cycle_percent"][[21, 20]]
        self.assertRejected(r"gait_cycle_percent is not strictly increasing \(data row 22")

    def test_percent_as_fraction(self):
        self.columns["gait_cycle_percent"] /= 100.0
        self.assertRejected(r"must run from 0 to 100, got 0.0 to 1.0")

    def test_too_few_samples(self):
        self.assertRejected(r"too few samples \(11\)",
                            {k: v[::10] for k, v in self.columns.items()})

    def test_ragged_row(self):
        path = Path(self.tmp.name) / "ragged.csv"
        path.write_text("gait_cycle_percent,hip_flexion_deg,knee_flexion_deg,ankle_dorsiflexion_deg\n"
                        + "\n".join(f"{p},10,20" for p in range(25)))
        with self.assertRaisesRegex(hd.HumanDataError, "data row 1 has 3 fields, header has 4"):
            hd.load_human_data(path)

    def test_missing_file(self):
        with self.assertRaisesRegex(hd.HumanDataError, "cannot read human-data file"):
            hd.load_human_data(Path(self.tmp.name) / "absent.csv")

    def test_unknown_subject_and_data_set(self):
        with self.assertRaisesRegex(hd.HumanDataError, "no data set for subject 3"):
            hd.subject_data(3)
        with self.assertRaisesRegex(hd.HumanDataError, "unknown data set 'x'"):
            hd.shipped_data("x")


if __name__ == "__main__":
    unittest.main()
