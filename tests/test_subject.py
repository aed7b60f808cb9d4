import math
import unittest

from hzd_drake.subject import REFERENCE_SUBJECTS, Subject, SubjectError, reference_subject


class SubjectValidationTest(unittest.TestCase):
    def test_reference_subjects_are_the_papers(self):
        self.assertEqual(REFERENCE_SUBJECTS[1], Subject(1.70, 66.0, "female", name="subject1"))
        self.assertEqual(REFERENCE_SUBJECTS[2], Subject(1.80, 75.0, "male", name="subject2"))

    def test_out_of_range_values_are_refused_with_the_bound_in_the_message(self):
        cases = [
            (dict(height_m=-1.0), "height must be between 1.2 and 2.2 m"),
            (dict(height_m=2.3), "height must be between"),
            (dict(mass_kg=29.9), "mass must be between 30.0 and 200.0 kg"),
            (dict(mass_kg=-3.0), "mass must be between"),
            (dict(height_m=math.nan), "height must be finite"),
            (dict(mass_kg=math.inf), "mass must be finite"),
            (dict(sex="f"), "sex must be one of female, male"),
            (dict(anthropometry="Dempster"), "anthropometry must be one of"),
        ]
        for change, message in cases:
            args = dict(height_m=1.7, mass_kg=66.0, sex="female") | change
            with self.subTest(change=change), self.assertRaisesRegex(SubjectError, message):
                Subject(**args)

    def test_wrong_types_are_refused(self):
        for change in (dict(height_m="1.7"), dict(mass_kg=None), dict(height_m=True), dict(sex=1)):
            args = dict(height_m=1.7, mass_kg=66.0, sex="female") | change
            with self.subTest(change=change), self.assertRaises(SubjectError):
                Subject(**args)

    def test_integers_are_accepted_as_floats(self):
        self.assertEqual(Subject(2, 70, "male").height_m, 2.0)

    def test_unknown_reference_subject(self):
        with self.assertRaisesRegex(SubjectError, "must be one of \\[1, 2\\]"):
            reference_subject(3)
