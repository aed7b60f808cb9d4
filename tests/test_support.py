"""The handrail diagnostic (``hzd_drake.support``): its force law, and that the closed loop applies
exactly the force it logs, as an external force on the walker."""

import dataclasses
import json
import unittest
from pathlib import Path
from unittest import mock

import numpy as np
import pytest

from hzd_drake import cli, ports, sensors
from hzd_drake.closed_loop import build_closed_loop, simulate
from hzd_drake.controllers import config as controller_config
from hzd_drake.controllers.impedance_human import GaitReference
from hzd_drake.gait import load_shipped_gait
from hzd_drake.model import Model
from hzd_drake.subject import REFERENCE_SUBJECTS
from hzd_drake.support import BaseSupport, SupportConfig
from momentum import external_impulse


class ForceLaw(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.model, cls.gait = Model(REFERENCE_SUBJECTS[1]), load_shipped_gait(1)

    def support(self, **config):
        return BaseSupport(self.model, self.gait, SupportConfig(**config))

    def offset_state(self, tau, dq, dv):
        """The gait's state at τ (second cycle: x advanced one stride) moved by dq, dv on the base."""
        q, v, _, _, x_d = GaitReference(self.model, self.gait).at(tau)
        q, v = q.copy(), v.copy()
        q[self.model.index("q_x")] = x_d
        rows = [self.model.index(n) for n in ports.SUPPORT_COORDINATES]
        q[rows] += dq
        v[rows] += dv
        return np.concatenate([q, v])

    def test_spring_and_damper_toward_the_gait_on_each_base_coordinate(self):
        tau = self.gait.period + 0.3
        support = self.support(stiffness=(2000.0, 5000.0, 500.0), damping=(400.0, 500.0, 50.0), bound=(1e4, 1e4, 1e4))
        dq, dv = np.array([0.01, -0.004, 0.02]), np.array([-0.1, 0.05, 0.3])
        f = support.force(self.offset_state(tau, dq, dv), tau)
        np.testing.assert_allclose(f, -np.array([2000.0, 5000.0, 500.0]) * dq - np.array([400.0, 500.0, 50.0]) * dv,
                                   atol=1e-9)

    def test_bounded_per_axis_and_zero_on_bad_input(self):
        tau = 0.5
        x = self.offset_state(tau, np.array([0.5, 0.5, 0.5]), np.zeros(3))
        np.testing.assert_allclose(self.support().force(x, tau), [-50.0, 0.0, 0.0])  # the default: fore-aft only
        np.testing.assert_array_equal(self.support().force(np.full_like(x, np.nan), tau), np.zeros(3))
        np.testing.assert_array_equal(self.support().force(x, float("nan")), np.zeros(3))

    def test_config_is_checked(self):
        for bad in ({"bound": (1.0, -1.0, 0.0)}, {"stiffness": (1.0, 2.0)}, {"damping": (np.nan, 0.0, 0.0)}):
            with self.assertRaises(ValueError, msg=bad):
                SupportConfig(**bad)


class InTheClosedLoop(unittest.TestCase):
    def test_the_logged_support_is_the_external_impulse_of_the_momentum_balance(self):
        """M Δv_com − ∫ Σ f_x,ground dt (``momentum.external_impulse``) = ∫ f_x,support dt. The
        support's sample k is computed from x(t_k) and acts over the next step, so samples
        k0 … k1−1 acted from x(t_k0) to x(t_k1)."""
        gait = load_shipped_gait(1)
        loop = build_closed_loop(REFERENCE_SUBJECTS[1], gait, "pd",
                                 support=SupportConfig((2000.0, 0.0, 0.0), (400.0, 0.0, 0.0), (200.0, 0.0, 0.0)))
        logs = simulate(loop, 0.3).logs
        external, k0, k1 = external_impulse(loop, logs, 0.05, 0.25)
        support = logs[ports.SUPPORT_FORCE][1][0, k0:k1].sum() * loop.station.model.plant.time_step()
        self.assertGreater(abs(support), 1.0)  # N·s: the support acted
        self.assertLess(abs(external - support), 0.01)
        np.testing.assert_array_equal(logs[ports.SUPPORT_FORCE][1][1:], 0.0)  # z and pitch are off

    def test_needs_the_wearers_clock_and_the_simulated_plant(self):
        gait = load_shipped_gait(1)
        with self.assertRaisesRegex(ValueError, "gait clock"):
            build_closed_loop(REFERENCE_SUBJECTS[1], gait, "pd", human="inverse-dynamics", support=SupportConfig())
        with self.assertRaisesRegex(ValueError, "hardware stub"):
            build_closed_loop(REFERENCE_SUBJECTS[1], gait, "pd", hardware_stub=True, support=SupportConfig())


def test_simulate_passes_the_bound_and_reports_the_support(capsys):
    result = mock.Mock(extra={"support": {"rms": [31.0, 0.0, 0.0], "peak": [50.0, 0.0, 0.0]}})
    result.summary.return_value = {"steps_completed": 9, "fell": False, "fall_reason": "", "knee_rmse_rad": 0.1,
                                   "ankle_rmse_rad": 0.2, "realtime_factor": 1.0, "qp_failures": 0, "sim_time": 11.0}
    with mock.patch("hzd_drake.closed_loop.build_closed_loop") as build, \
            mock.patch("hzd_drake.closed_loop.simulate", return_value=result), \
            mock.patch("hzd_drake.closed_loop.gait_state", return_value=(None, None)):
        assert cli.main(["simulate", "--subject", "1", "--support", "50", "--json"]) in (0, None)
    assert build.call_args.kwargs["support"] == SupportConfig(bound=(50.0, 0.0, 0.0))
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (out["support_n"], out["support_rms_n"], out["support_peak_n"]) == ([50.0, 0.0], [31.0, 0.0], [50.0, 0.0])


DIAGNOSED = {"simulate": "hzd_drake.closed_loop.build_closed_loop", "experiment": "hzd_drake.experiment.run_experiment",
             "robustness": "hzd_drake.robustness.run_campaign"}
"""The commands that take the diagnostics, and what each hands them to."""


@pytest.mark.parametrize("command", DIAGNOSED)
def test_the_diagnostics_reach_the_closed_loop(tmp_path, command):
    out = ["--out", str(tmp_path / "results")] if command != "simulate" else []
    for flags, expected in ((["--wearer-clock", "--support", "50"], (True, False, SupportConfig(bound=(50.0, 0.0, 0.0)))),
                            (["--thigh-phase", "--support", "100,80"],
                             (False, True, SupportConfig(bound=(100.0, 80.0, 0.0)))),
                            ([], (False, False, None))):
        with mock.patch(DIAGNOSED[command], side_effect=RuntimeError("stop")) as walk, \
                pytest.raises(RuntimeError, match="stop"):
            cli.main([command, *flags, *out])
        assert tuple(walk.call_args.kwargs[k] for k in ("wearer_clock", "thigh_phase", "support")) == expected


@pytest.mark.parametrize("command", DIAGNOSED)
@pytest.mark.parametrize("value", ["0", "-5", "nan", "x", "50,-1", "50,inf", "1,2,3", "50,"])
def test_a_bad_bound_is_refused_before_any_work(capsys, tmp_path, command, value):
    with mock.patch(DIAGNOSED[command]) as walk, pytest.raises(SystemExit) as exit_:
        cli.main([command, "--support", value, "--out", str(tmp_path / "results")] if command != "simulate"
                 else [command, "--support", value])
    assert exit_.value.code == 2
    assert "--support" in capsys.readouterr().err
    walk.assert_not_called()
    assert list(tmp_path.iterdir()) == []


EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_the_example_configs_load_and_change_only_what_they_say():
    """examples/ holds the edited configs the findings' diagnostic runs use; the strict loaders
    read them, so a key added to the shipped files without them fails here."""
    shipped, stiff = controller_config.load_config(), controller_config.load_config(EXAMPLES / "stiff_controller.yaml")
    assert (stiff.k_p, stiff.k_d) == (1500.0, 100.0)
    assert dataclasses.replace(stiff, k_p=shipped.k_p, k_d=shipped.k_d) == shipped
    shipped, unaveraged = sensors.load_config(), sensors.load_config(EXAMPLES / "unaveraged_insole.yaml")
    assert unaveraged.insole.average_scans == 1
    assert dataclasses.replace(unaveraged, insole=shipped.insole) == shipped
    assert dataclasses.replace(unaveraged.insole, average_scans=shipped.insole.average_scans) == shipped.insole
