"""Gait figures and the gait-vs-human RMSE, on the shipped gaits."""

import tempfile
import unittest
from pathlib import Path

import numpy as np

from hzd_drake import human_data as hd
from hzd_drake.figures import gait_joint_curves, joint_rmse, plot_gait
from hzd_drake.gait import load_shipped_gait


class GaitFigureTest(unittest.TestCase):
    def test_rmse_is_zero_against_the_gait_itself_and_small_against_the_data(self):
        gait = load_shipped_gait(1)
        percent, q = gait_joint_curves(gait, samples=201)
        own = hd.HumanData("itself", percent, dict(zip(hd.JOINTS, q)), measured_left_leg=True)
        self.assertLess(max(joint_rmse(gait, own).values()), 1e-9)
        rmse = joint_rmse(gait, hd.subject_data(1))
        self.assertLess(max(rmse.values()), np.deg2rad(10.0))  # human-like
        self.assertGreater(min(rmse.values()), 0.0)

    def test_plot_writes_a_png(self):
        with tempfile.TemporaryDirectory() as tmp:
            path = plot_gait(load_shipped_gait(2), hd.subject_data(2), Path(tmp) / "g.png")
            self.assertEqual(path.read_bytes()[:8], b"\x89PNG\r\n\x1a\n")
