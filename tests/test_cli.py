"""The command line, run as a user runs it: `python -m hzd_drake ...` in a subprocess."""

import json
import subprocess
import sys
import tempfile
import unittest
from pathlib import Path


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "hzd_drake", *args], capture_output=True, text=True, cwd=cwd)


def last_json(stdout):
    return json.loads(stdout.strip().splitlines()[-1])


class DescribeTest(unittest.TestCase):
    def test_describe_subject_2(self):
        r = run("describe", "--subject", "2", "--json")
        self.assertEqual(r.returncode, 0, r.stderr)
        d = last_json(r.stdout)
        budget = d["mass_budget_kg"]
        parts = budget["body_segments"] + budget["prosthesis"] + budget["adapter_system_above_load_cell"]
        self.assertAlmostEqual(d["total_mass_kg"], parts + budget["shoes_and_lift"], places=6)
        self.assertAlmostEqual(budget["body_segments"], 75.0, places=6)
        self.assertAlmostEqual(budget["prosthesis"] + budget["adapter_system_above_load_cell"], 10.54, places=9)
        self.assertEqual(d["coordinates"]["paper_count_without_ground_springs"], 12)
        self.assertEqual(d["coordinates"]["paper_count"], 14)
        self.assertEqual(d["num_positions"], 11)
        self.assertEqual(len(d["actuators"]), 6)
        self.assertTrue(all(a["effort_limit_nm"] > 0 for a in d["actuators"]))
        for key in ("bodies", "joints"):
            self.assertIn(key, d)

    def test_describe_lists_the_six_domains_and_edges(self):
        d = last_json(run("describe", "--subject", "1", "--json").stdout)
        contacts = {x["name"]: x["contacts"] for x in d["domains"]}
        self.assertEqual(contacts, {"rhs": ["rh", "lt"], "rts": ["rh", "rt"], "rhl": ["rt"],
                                    "lhs": ["rt", "lh"], "lts": ["lh", "lt"], "lhl": ["lt"]})
        edges = [(e["from"], e["to"], e["guard"]["kind"], e["reset"]) for e in d["edges"]]
        self.assertEqual(edges, [("rhs", "rts", "height", "impact"), ("rts", "rhl", "normal_force", "identity"),
                                 ("rhl", "lhs", "height", "impact"), ("lhs", "lts", "height", "impact"),
                                 ("lts", "lhl", "normal_force", "identity"), ("lhl", "rhs", "height", "impact")])

    def test_custom_subject(self):
        r = run("describe", "--height", "1.65", "--mass", "60", "--sex", "female", "--json")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertEqual(last_json(r.stdout)["subject"]["height_m"], 1.65)

    def test_bad_input_exits_non_zero_with_a_clear_message(self):
        cases = [
            (("--height", "-1", "--mass", "70", "--sex", "male"), "height must be between 1.2 and 2.2 m"),
            (("--height", "1.7", "--mass", "70", "--sex", "robot"), "sex must be one of female, male"),
            (("--height", "1.7", "--mass", "70"), "needs all of --height, --mass and --sex"),
            (("--subject", "1", "--height", "1.7"), "either --subject or"),
            (("--subject", "3"), "reference subject must be one of"),
        ]
        for args, message in cases:
            with self.subTest(args=args):
                r = run("describe", *args)
                self.assertEqual(r.returncode, 2)
                self.assertIn(message, r.stderr)
                self.assertNotIn("Traceback", r.stderr)


class ModelAndExperimentTest(unittest.TestCase):
    def test_model_writes_the_files(self):
        with tempfile.TemporaryDirectory() as tmp:
            r = run("model", "--subject", "1", "--out", tmp, "--json")
            self.assertEqual(r.returncode, 0, r.stderr)
            files = last_json(r.stdout)["files"]
            self.assertEqual(sorted(Path(f).name for f in files), ["subject1.urdf", "subject1_prosthesis.urdf"])
            self.assertEqual(Path(files[0]).read_text(), (Path(__file__).parents[1] / "urdf" / Path(files[0]).name).read_text())

    def test_experiment_writes_models_pictures_and_summary(self):
        with tempfile.TemporaryDirectory() as tmp:
            r = run("experiment", "--out", tmp, "--quick", "--json")
            self.assertEqual(r.returncode, 0, r.stderr)
            result = last_json(r.stdout)
            self.assertEqual(len(result["files"]), 4)
            magic = {".png": b"\x89PNG\r\n\x1a\n", ".pdf": b"%PDF"}
            for figure in result["figures"]:
                self.assertTrue(Path(figure).read_bytes().startswith(magic[Path(figure).suffix]), figure)
            subjects = json.loads(Path(result["subjects"]).read_text())
            self.assertEqual([s["subject"]["name"] for s in subjects], ["subject1", "subject2"])
            self.assertEqual(sorted((r["subject"], r["controller"]) for r in result["table"]),
                             sorted((s, c) for s in (1, 2) for c in ("sensor", "no-sensor", "pd")))
            self.assertIn("Table I", Path(tmp, "table_I.md").read_text())
            self.assertEqual([p.name for p in Path(tmp).iterdir() if p.name.startswith(".")], [])
            # On the paper's conditions every run falls, and the job says where a walk is.
            self.assertTrue(all(row["fell"] for row in result["table"]), result["table"])
            self.assertIn("--controller impedance --thigh-phase", r.stdout)


class OptimizeTest(unittest.TestCase):
    def test_snopt_runs_with_its_output_on_a_pipe(self):
        """SNOPT's print file on /dev/stdout made its Fortran open seek, and on a pipe or a
        terminal the process died ("Fortran runtime error: Illegal seek")."""
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp, "gait.json")
            r = run("optimize", "--subject", "1", "--intervals", "1", "--solver", "snopt", "--max-iterations", "2",
                    "--out", str(out), "--json")
            self.assertNotIn("Fortran runtime error", r.stderr)
            self.assertNotIn("None iterations", r.stdout)  # SNOPT does not report its count
            result = last_json(r.stdout)
            self.assertEqual(result["solver"], "snopt")
            self.assertEqual(result["stages"][0]["intervals"], 1)
            self.assertTrue(out.exists())


class SimulateTest(unittest.TestCase):
    def test_a_walk_prints_no_drake_warning(self):
        """Drake 1.51 warned at every walk's first contact query that the ground half space has
        no deformable-contact representation; the model has no deformable bodies, so the model
        filters that one message (``model._not_the_half_space_notice``), and only that one."""
        r = run("simulate", "--subject", "1", "--controller", "pd", "--steps", "1", "--json")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertNotIn("WARNING:drake", r.stderr)

    def test_the_parser_offers_every_controller_mode_and_each_has_a_label(self):
        from hzd_drake import cli
        from hzd_drake.controllers.prosthesis_controller import CONTROLLER_MODES
        from hzd_drake.experiment import LABELS

        self.assertEqual(cli.CONTROLLER_MODES, CONTROLLER_MODES)
        self.assertEqual(tuple(LABELS), CONTROLLER_MODES)

    def test_the_filter_drops_that_notice_only(self):
        import logging

        from hzd_drake.model import _not_the_half_space_notice

        record = lambda message: logging.LogRecord("drake", logging.WARNING, "", 0, message, None, None)
        self.assertFalse(_not_the_half_space_notice(record(
            "Rigid (non-deformable) half spaces are not currently supported for deformable contact; "
            "registration is allowed, but no contact data will be reported.")))
        self.assertTrue(_not_the_half_space_notice(record("Rigid bodies collide")))
