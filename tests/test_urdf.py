"""The URDF files, read as XML: independent of Drake and of the code that computed them."""

import csv
import unittest
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path

from hzd_drake.subject import REFERENCE_SUBJECTS, Subject
from hzd_drake.urdf import model_files, write_model

REPO = Path(__file__).resolve().parents[1]


def de_leva(sex):
    """segment -> (mass fraction, length fraction), read straight from the shipped table."""
    text = resources.files("hzd_drake.data").joinpath("anthropometrics.csv").read_text()
    rows = csv.DictReader(line for line in text.splitlines() if not line.startswith("#"))
    table = {}
    for row in rows:
        if row["source"] == "deLeva1996" and row["sex"] == sex:
            table.setdefault(row["segment"], (float(row["mass_fraction"]), float(row["length_fraction_of_height"])))
        if row["source"] == "deLeva1996_derived" and row["sex"] == sex:
            table["HAT"] = (float(row["mass_fraction"]), None)
    return table


def joint_origin_z(root, name):
    joint = root.find(f"joint[@name='{name}']")
    return float(joint.find("origin").get("xyz").split()[2])


def link_mass(root, name):
    return float(root.find(f"link[@name='{name}']/inertial/mass").get("value"))


class CommittedFilesTest(unittest.TestCase):
    def test_committed_urdfs_are_current(self):
        for subject in REFERENCE_SUBJECTS.values():
            for name, text in model_files(subject).items():
                with self.subTest(file=name):
                    committed = (REPO / "urdf" / name).read_text()
                    self.assertEqual(committed, text, f"urdf/{name} is stale: run `hzd-drake model --subject N`")

    def test_write_model_writes_both_files_and_nothing_else(self):
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            paths = write_model(Subject(1.65, 60.0, "female", name="s3"), Path(tmp))
            self.assertEqual(sorted(p.name for p in Path(tmp).iterdir()), ["s3.urdf", "s3_prosthesis.urdf"])
            for p in paths:
                ET.parse(p)  # well-formed


class SegmentParametersTest(unittest.TestCase):
    def check(self, subject):
        root = ET.fromstring(model_files(subject)[f"{subject.name}.urdf"])
        f = de_leva(subject.sex)
        m, h = subject.mass_kg, subject.height_m
        self.assertAlmostEqual(link_mass(root, "torso"), f["HAT"][0] * m, places=5)
        self.assertAlmostEqual(link_mass(root, "left_thigh"), f["thigh"][0] * m, places=5)
        self.assertAlmostEqual(link_mass(root, "left_shank"), f["shank"][0] * m, places=5)
        self.assertAlmostEqual(link_mass(root, "left_foot"), f["foot"][0] * m, places=5)
        self.assertAlmostEqual(-joint_origin_z(root, "left_knee"), f["thigh"][1] * h, places=6)
        # de Leva lists two shanks (to the lateral malleolus and to the ankle joint centre);
        # the model's shank ends at the ankle joint centre.
        shank_to_ajc = 0.2528 if subject.sex == "female" else 0.2529
        self.assertAlmostEqual(-joint_origin_z(root, "left_ankle"), shank_to_ajc * h, places=6)
        # The right thigh link's hip-to-knee length is the same thigh; its mass adds the folded
        # shank and foot and the 4.59 kg adapter system.
        right = link_mass(root, "right_thigh")
        folded = (f["thigh"][0] + f["shank"][0] + f["foot"][0]) * m
        self.assertAlmostEqual(right, folded + 10.54 - 5.95, places=5)
        prosthesis = sum(link_mass(root, n) for n in ("prosthesis_socket", "prosthesis_shank", "prosthesis_foot"))
        self.assertAlmostEqual(prosthesis, 5.95, places=9)

    def test_reference_subjects(self):
        for subject in REFERENCE_SUBJECTS.values():
            with self.subTest(subject=subject.name):
                self.check(subject)

    def test_a_new_subject(self):
        self.check(Subject(1.93, 102.0, "male", name="tall"))


class StructureTest(unittest.TestCase):
    def setUp(self):
        files = model_files(REFERENCE_SUBJECTS[1])
        self.full = ET.fromstring(files["subject1.urdf"])
        self.sub = ET.fromstring(files["subject1_prosthesis.urdf"])

    def test_eight_links_plus_two_soles(self):
        links = {l.get("name") for l in self.full.findall("link")} - {"world"}
        self.assertEqual(len(links), 10)
        self.assertEqual({n for n in links if n.endswith("_sole")}, {"left_sole", "right_sole"})

    def test_joints_socket_weld_and_ground_springs(self):
        kinds = {j.get("name"): j.get("type") for j in self.full.findall("joint")}
        self.assertEqual(kinds["socket"], "fixed")
        self.assertEqual(kinds["base"], "planar")
        self.assertEqual(kinds["left_ground_spring"], "prismatic")
        self.assertEqual(kinds["right_ground_spring"], "prismatic")
        self.assertEqual(sum(k == "revolute" for k in kinds.values()), 6)
        for spring in ("left_ground_spring", "right_ground_spring"):
            joint = self.full.find(f"joint[@name='{spring}']")
            self.assertEqual(float(joint.find("dynamics").get("damping")), 600.0)
        ns = "{https://github.com/hzd-drake/hzd-drake/urdf}"
        stiffness = {e.get("joint"): float(e.get("stiffness")) for e in self.full.iter(ns + "ground_spring")}
        self.assertEqual(stiffness, {"left_ground_spring": 60000.0, "right_ground_spring": 60000.0})

    def test_six_actuators_with_effort_limits(self):
        actuated = [t.find("joint").get("name") for t in self.full.findall("transmission")]
        self.assertEqual(len(actuated), 6)
        for name in actuated:
            effort = float(self.full.find(f"joint[@name='{name}']/limit").get("effort"))
            self.assertGreater(effort, 50.0)

    def test_contact_frames_and_collision_spheres(self):
        frames = {f.get("name"): f.get("link") for f in self.full.findall("frame")}
        self.assertEqual(frames, {"rh": "right_sole", "rt": "right_sole", "lh": "left_sole", "lt": "left_sole"})
        self.assertEqual(len(self.full.findall("link/collision")), 4)

    def test_subsystem_is_the_prosthesis_on_a_floating_socket(self):
        links = {l.get("name") for l in self.sub.findall("link")} - {"world"}
        self.assertEqual(links, {"prosthesis_socket", "prosthesis_shank", "prosthesis_foot"})
        kinds = {j.get("name"): j.get("type") for j in self.sub.findall("joint")}
        self.assertEqual(kinds, {"socket_base": "planar", "prosthesis_knee": "revolute", "prosthesis_ankle": "revolute"})
        self.assertEqual({f.get("name") for f in self.sub.findall("frame")}, {"rh", "rt"})
        self.assertEqual(self.sub.findall("link/collision"), [])
