"""Bad input everywhere a user can give it (DESIGN §6): subject parameters, human-data CSVs, gait
files, configuration files and command-line values. Each case gets a specific message naming the
offending field, column or file, the command line exits with status 2 without a traceback, and
nothing is written. No case solves an optimization or runs a simulation."""

import copy
import json
import math
import os
import re
import subprocess
import sys
from importlib import resources
from pathlib import Path
from unittest import mock

import pytest

from hzd_drake import atomic, sensors
from hzd_drake import human_data as hd
from hzd_drake.cli import main
from hzd_drake.collocation import GaitOptions, GaitProgram
from hzd_drake.controllers import config as controller_config
from hzd_drake.gait import Gait, GaitFileError
from hzd_drake.gait_optimization import SolveReport, max_violation, seed, set_initial_guess
from hzd_drake.subject import Subject, SubjectError, reference_subject
from hzd_drake.yaml_config import ConfigError


def cli(capsys, *args) -> tuple[int, str]:
    """``hzd-drake ARGS`` in-process: (exit status, standard error). argparse exits by SystemExit."""
    try:
        status = main([str(a) for a in args])
    except SystemExit as exit_:
        status = exit_.code
    return status, capsys.readouterr().err


def assert_refused(capsys, message: str, *args) -> str:
    status, err = cli(capsys, *args)
    assert status == 2, err
    assert message in err
    assert "Traceback" not in err
    return err


def files_under(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


# --------------------------------------------------------------------------- subject


@pytest.mark.parametrize("change, message", [
    ({"height_m": -1.0}, "height must be between 1.2 and 2.2 m, got -1.0"),
    ({"height_m": 2.5}, "height must be between 1.2 and 2.2 m, got 2.5"),
    ({"height_m": math.nan}, "height must be finite, got nan"),
    ({"height_m": math.inf}, "height must be finite, got inf"),
    ({"mass_kg": -3.0}, "mass must be between 30.0 and 200.0 kg, got -3.0"),
    ({"mass_kg": 350.0}, "mass must be between 30.0 and 200.0 kg, got 350.0"),
    ({"mass_kg": math.nan}, "mass must be finite, got nan"),
    ({"sex": "robot"}, "sex must be one of female, male, got 'robot'"),
    ({"sex": "Female"}, "sex must be one of female, male, got 'Female'"),
    ({"height_m": "1.7"}, "height must be a number in m, got '1.7'"),
])
def test_subject_parameters(change, message):
    with pytest.raises(SubjectError) as error:
        Subject(**({"height_m": 1.7, "mass_kg": 66.0, "sex": "female"} | change))
    assert message in str(error.value)


@pytest.mark.parametrize("args, message", [
    (("--height", "-1", "--mass", "70", "--sex", "male"), "height must be between 1.2 and 2.2 m"),
    (("--height", "nan", "--mass", "70", "--sex", "male"), "height must be finite, got nan"),
    (("--height", "1.7", "--mass", "-3", "--sex", "male"), "mass must be between 30.0 and 200.0 kg, got -3.0"),
    (("--height", "1.7", "--mass", "inf", "--sex", "male"), "mass must be finite, got inf"),
    (("--height", "1.7", "--mass", "70", "--sex", "robot"), "sex must be one of female, male"),
    (("--height", "1.7", "--mass", "70"), "needs all of --height, --mass and --sex"),
    (("--subject", "1", "--mass", "70"), "give either --subject or --height/--mass/--sex"),
    (("--subject", "3"), "reference subject must be one of [1, 2], got 3"),
    (("--height", "1.7", "--mass", "70", "--sex", "male", "--name", "my subject"), "name must be an identifier"),
    (("--height", "tall",), "argument --height: invalid float value: 'tall'"),
])
def test_subject_on_the_command_line(capsys, args, message):
    assert_refused(capsys, message, "describe", *args)


def test_command_line_run_as_a_user_runs_it():
    """One end-to-end check through the interpreter: status 2, message, no traceback."""
    r = subprocess.run([sys.executable, "-m", "hzd_drake", "describe", "--height", "1.7", "--mass", "-3",
                        "--sex", "female"], capture_output=True, text=True, check=False)
    assert r.returncode == 2
    assert "hzd-drake describe: error: mass must be between 30.0 and 200.0 kg, got -3.0" in r.stderr
    assert "Traceback" not in r.stderr


# --------------------------------------------------------------------------- human-data CSV


@pytest.fixture(scope="module")
def csv_columns() -> dict[str, list[str]]:
    """The shipped Winter data set's required columns, as text."""
    text = (resources.files("hzd_drake") / "data" / hd.SHIPPED_FILES["winter_average"]).read_text()
    rows = [line.split(",") for line in text.splitlines() if line.strip() and not line.startswith("#")]
    header = rows[0]
    return {c: [row[header.index(c)] for row in rows[1:]] for c in (hd.PERCENT_COLUMN, *hd.IPSI_COLUMNS)}


def csv_text(columns: dict[str, list[str]]) -> str:
    return "# a test file\n" + ",".join(columns) + "\n" + "\n".join(",".join(r) for r in zip(*columns.values())) + "\n"


def _set(column: str, row: int, value: str):
    def change(columns):
        columns[column][row] = value
    return change


def _scale(column: str, factor: float):
    def change(columns):
        columns[column] = [repr(float(x) * factor) for x in columns[column]]
    return change


CSV_CASES = {
    "missing column": (lambda c: c.pop("knee_flexion_deg"), r"missing required column(s) ['knee_flexion_deg']"),
    "NaN": (_set("ankle_dorsiflexion_deg", 40, "nan"),
            "column 'ankle_dorsiflexion_deg' has NaN/inf value(s) at data row(s) [41]"),
    "empty cell": (_set("hip_flexion_deg", 7, ""), "column 'hip_flexion_deg' has a non-numeric value '' at data row 8"),
    "text cell": (_set("knee_flexion_deg", 2, "abc"),
                  "column 'knee_flexion_deg' has a non-numeric value 'abc' at data row 3"),
    "radians": (_scale("knee_flexion_deg", math.pi / 180), "column 'knee_flexion_deg' never exceeds"),
    "implausible degrees": (_scale("hip_flexion_deg", 10.0), "column 'hip_flexion_deg' reaches"),
    "percent as a fraction": (_scale(hd.PERCENT_COLUMN, 0.01),
                              "gait_cycle_percent must run from 0 to 100, got 0.0 to 1.0"),
    "duplicated column": (lambda c: c.update({"hip_flexion_deg ": c["hip_flexion_deg"]}),
                          "column(s) ['hip_flexion_deg'] appear more than once in the header"),
    "partial contra columns": (lambda c: c.update(contra_hip_flexion_deg=c["hip_flexion_deg"]),
                               "is missing column(s) ['contra_knee_flexion_deg', 'contra_ankle_dorsiflexion_deg']"),
    "too few rows": (lambda c: c.update({k: v[::10] for k, v in c.items()}), "too few samples (11); need at least 21"),
}


@pytest.mark.parametrize("case", CSV_CASES)
def test_human_data_columns(tmp_path, csv_columns, case):
    change, message = CSV_CASES[case]
    columns = copy.deepcopy(csv_columns)
    change(columns)
    path = tmp_path / "walk.csv"
    path.write_text(csv_text(columns))
    with pytest.raises(hd.HumanDataError) as error:
        hd.load_human_data(path)
    assert str(error.value).startswith("walk: ") and message in str(error.value)


@pytest.mark.parametrize("text, message", [
    ("", "no header line and no data"),
    ("# only comments\n\n# here\n", "no header line and no data"),
    ("gait_cycle_percent,hip_flexion_deg,knee_flexion_deg,ankle_dorsiflexion_deg\n", "too few samples (0)"),
    ("0,10,5,2\n" * 30, "the first line that is not a '#' comment must be the column header"),
    ("gait_cycle_percent,hip_flexion_deg,knee_flexion_deg\n" + "0,1,2\n" * 30,
     "missing required column(s) ['ankle_dorsiflexion_deg']"),
    ("gait_cycle_percent,hip_flexion_deg,knee_flexion_deg,ankle_dorsiflexion_deg\n" + "0,1,2,3,4\n" * 30,
     "data row 1 has 5 fields, header has 4"),
])
def test_human_data_file_shape(tmp_path, text, message):
    path = tmp_path / "walk.csv"
    path.write_text(text)
    with pytest.raises(hd.HumanDataError) as error:
        hd.load_human_data(path)
    assert message in str(error.value)


def test_human_data_unreadable_files(tmp_path):
    with pytest.raises(hd.HumanDataError, match=r"cannot read human-data file .*absent\.csv: .*No such file"):
        hd.load_human_data(tmp_path / "absent.csv")
    (tmp_path / "binary.csv").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(hd.HumanDataError, match=r"cannot read human-data file .*binary\.csv: .*codec can't decode"):
        hd.load_human_data(tmp_path / "binary.csv")


@pytest.mark.parametrize("case", ["missing column", "NaN", "radians"])
def test_optimize_refuses_bad_human_data_before_solving(capsys, tmp_path, csv_columns, case):
    change, message = CSV_CASES[case]
    columns = copy.deepcopy(csv_columns)
    change(columns)
    (tmp_path / "walk.csv").write_text(csv_text(columns))
    with mock.patch("hzd_drake.optimize.solve") as solve:
        assert_refused(capsys, message, "optimize", "--human-data", tmp_path / "walk.csv", "--out", tmp_path / "g.json")
    solve.assert_not_called()
    assert files_under(tmp_path) == ["walk.csv"]


def test_optimize_refuses_a_missing_human_data_file(capsys, tmp_path):
    assert_refused(capsys, f"cannot read human-data file {tmp_path / 'absent.csv'}",
                   "optimize", "--human-data", tmp_path / "absent.csv", "--out", tmp_path / "g.json")
    assert files_under(tmp_path) == []


# --------------------------------------------------------------------------- gait files


@pytest.fixture(scope="module")
def gait_document(tmp_path_factory) -> dict:
    """A valid gait file of subject 1 (the unsolved human-data seed on one interval: every check
    of the loader holds at any decision vector), as a JSON document."""
    program = GaitProgram(reference_subject(1), hd.subject_data(1), GaitOptions(intervals=1))
    set_initial_guess(program, seed(program))
    x = program.prog.GetInitialGuess(program.prog.decision_variables())
    report = SolveReport("ipopt", False, "seed", None, 0.0, 0.0, max_violation(program, x), x)
    path = Gait.from_solution(program, report).save(tmp_path_factory.mktemp("gait") / "subject1.json")
    return json.loads(path.read_text())


def _put(*keys_and_value):
    *keys, value = keys_and_value

    def change(doc):
        node = doc
        for key in keys[:-1]:
            node = node[key]
        node[keys[-1]] = value(node[keys[-1]]) if callable(value) else value
    return change


def _drop(*keys):
    def change(doc):
        node = doc
        for key in keys[:-1]:
            node = node[key]
        del node[keys[-1]]
    return change


def _degrees(rows):
    return [[x * 180 / math.pi for x in row] for row in rows]


GAIT_CASES = {
    "missing key": (_drop("domains", "rts", "q"), "missing key 'domains.rts.q'"),
    "missing hash": (_drop("model_sha256"), "missing key 'model_sha256'"),
    "wrong array shape": (_put("domains", "lhs", "u_nm", lambda u: u[:-1]),
                          "'domains.lhs.u_nm' has shape (2, 6), expected (3, 6)"),
    "ragged array": (_put("domains", "rhs", "q", lambda q: [q[0][:5], *q[1:]]),
                     "'domains.rhs.q' is not a numeric array"),
    "NaN in an array": (_put("domains", "lhs", "v", lambda v: [v[0], [math.nan, *v[1][1:]], *v[2:]]),
                        "'domains.lhs.v' has a non-finite value (NaN or infinity) at index [1, 0]"),
    "infinite number": (_put("domains", "rts", "duration_s", math.inf), "'domains.rts.duration_s' is not finite"),
    "string for a number": (_put("subject", "mass_kg", "66"), "'subject.mass_kg' must be a number, got '66'"),
    "subject out of range": (_put("subject", "mass_kg", -3.0), "invalid subject: mass must be between"),
    "wrong version": (_put("version", 2), "version 2 is not supported"),
    "malformed hash": (_put("model_sha256", "abc"), "'model_sha256' must be a sha256 digest"),
    "angles in degrees": (_put("domains", "rhs", "q", _degrees), "'domains.rhs.q' has an angle of magnitude"),
    "alpha in degrees": (_put("alpha", "lhs", _degrees), "'alpha.lhs' has an angle of magnitude"),
    "wrong contacts": (_put("domains", "rhs", "contacts", ["rh"]), "'domains.rhs.contacts' is ['rh']"),
    "impulse into another domain": (_put("domains", "rhs", "exit_impulse", "into", "lhl"),
                                    "'domains.rhs.exit_impulse.into' is 'lhl', the walk goes from rhs to 'rts'"),
    "impulse after an identity reset": (_put("domains", "rts", "exit_impulse", lambda _: {"into": "rhl"}),
                                        "'domains.rts.exit_impulse' must be null"),
    "negative iterations": (_put("solver", "iterations", -3), "'solver.iterations' must be a non-negative integer"),
    "negative option": (_put("options", "angle_sigma_rad", -0.1), "'options.angle_sigma_rad' must be ≥ 0, got -0.1"),
    "decreasing duration bounds": (_put("options", "duration_bounds", [2.0, 0.5]),
                                   "'options.duration_bounds' must be increasing"),
    "decreasing period bounds": (_put("options", "period_bounds", [1.1, 0.9]),
                                 "'options.period_bounds' must be increasing"),
    "negative torque jump": (_put("options", "max_torque_jump_nm", -5.0),
                             "'options.max_torque_jump_nm' must be > 0 or null, got -5.0"),
}


@pytest.mark.parametrize("case", GAIT_CASES)
def test_gait_file_contents(tmp_path, gait_document, case):
    change, message = GAIT_CASES[case]
    document = copy.deepcopy(gait_document)
    change(document)
    path = tmp_path / "gait.json"
    path.write_text(json.dumps(document))
    with pytest.raises(GaitFileError) as error:
        Gait.load(path, reference_subject(1))
    assert str(error.value).startswith(f"gait file {path}: ") and message in str(error.value)


@pytest.mark.parametrize("text, message", [
    (None, "is not valid JSON"),  # truncated
    ("", "is not valid JSON"),
    ("[1, 2]", "the document must be a JSON object, got list"),
])
def test_gait_file_not_a_document(tmp_path, gait_document, text, message):
    path = tmp_path / "gait.json"
    path.write_text(json.dumps(gait_document)[:5000] if text is None else text)
    with pytest.raises(GaitFileError, match=message):
        Gait.load(path)


def test_gait_files_written_before_the_torque_jump_option_load_as_free(tmp_path, gait_document):
    document = copy.deepcopy(gait_document)
    assert document["options"]["max_torque_jump_nm"] is None  # written, as null
    path = tmp_path / "gait.json"
    for value, expected in (("absent", None), (20.0, 20.0)):
        if value == "absent":
            del document["options"]["max_torque_jump_nm"]
        else:
            document["options"]["max_torque_jump_nm"] = value
        path.write_text(json.dumps(document))
        assert Gait.load(path, reference_subject(1)).options.max_torque_jump_nm == expected


def test_gait_file_of_another_subject_or_model(tmp_path, gait_document):
    path = tmp_path / "gait.json"
    path.write_text(json.dumps(gait_document))
    with pytest.raises(GaitFileError, match=r"is for subject 'subject1' .*not for subject 'subject2'"):
        Gait.load(path, reference_subject(2))
    path.write_text(json.dumps(gait_document | {"model_sha256": "0" * 64}))
    with pytest.raises(GaitFileError, match=r"optimized on an older model of subject 'subject1'.*re-run"):
        Gait.load(path, reference_subject(1))


@pytest.fixture
def bad_gait(tmp_path, gait_document):
    """Writes a gait file of subject 1, truncated or for another model."""
    def write(kind: str) -> Path:
        path = tmp_path / f"{kind}.json"
        text = json.dumps(gait_document if kind != "old_model" else gait_document | {"model_sha256": "0" * 64})
        path.write_text(text[:3000] if kind == "truncated" else text)
        return path
    return write


@pytest.mark.parametrize("command", ["simulate", "stability"])
@pytest.mark.parametrize("subject, kind, message", [
    ("1", "truncated", "truncated.json is not valid JSON"),
    ("2", "subject1", "is for subject 'subject1'"),
    ("1", "old_model", "was optimized on an older model of subject 'subject1'"),
])
def test_commands_refuse_bad_gait_files(capsys, bad_gait, command, subject, kind, message):
    with mock.patch("hzd_drake.closed_loop.build_closed_loop") as build, \
            mock.patch("hzd_drake.stability.certify") as certify:
        assert_refused(capsys, message, command, "--subject", subject, "--gait", bad_gait(kind))
    build.assert_not_called()
    certify.assert_not_called()


@pytest.mark.parametrize("option, value", [("--fd-step", "0"), ("--accuracy", "-1e-8"), ("--epsilon", "nan"),
                                           ("--newton-steps", "11"), ("--workers", "0")])
def test_stability_refuses_bad_settings_before_certifying(capsys, option, value):
    with mock.patch("hzd_drake.stability.certify") as certify:
        assert_refused(capsys, option, "stability", option, value)
    certify.assert_not_called()


def test_stability_passes_its_settings_to_certify(capsys):
    with mock.patch("hzd_drake.stability.certify", side_effect=RuntimeError("stop")) as certify, \
            pytest.raises(RuntimeError, match="stop"):
        main(["stability", "--epsilon", "0.04", "--fd-step", "2e-4", "--newton-steps", "0", "--fd-check",
              "--workers", "3", "--free-swing-springs"])
    settings = certify.call_args.kwargs
    assert (settings["epsilon"], settings["fd_step"], settings["newton_steps"], settings["check_fd_step"],
            settings["workers"], settings["lock_swing_springs"]) == (0.04, 2e-4, 0, True, 3, False)
    assert settings["accuracy"] == 1e-8


def test_stability_certifies_on_the_nlp_s_locked_springs_by_default(capsys):
    with mock.patch("hzd_drake.stability.certify", side_effect=RuntimeError("stop")) as certify, \
            pytest.raises(RuntimeError, match="stop"):
        main(["stability"])
    assert certify.call_args.kwargs["lock_swing_springs"] is True


def test_bench_reports_the_best_of_its_repeats(capsys):
    """The realtime factor of each controller is the best of ``--repeats`` runs, all of them listed."""
    runs = iter(mock.Mock(realtime_factor=f) for f in (0.9, 1.3, 1.1, 0.7, 1.2, 1.0))
    with mock.patch("hzd_drake.controllers.bench.tick_benchmark",
                    return_value={"rhs": {"median": 0.3, "p99": 0.7, "rebuilt_median": 2.0}}), \
            mock.patch("hzd_drake.closed_loop.build_closed_loop"), \
            mock.patch("hzd_drake.closed_loop.simulate", side_effect=lambda loop, duration: next(runs)) as simulate:
        assert main(["bench", "--skip-trajopt", "--repeats", "2", "--duration", "0.5", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["realtime_factor"] == {"sensor": 1.3, "no-sensor": 1.1, "pd": 1.2}
    assert result["realtime_factor_runs"] == {"sensor": [0.9, 1.3], "no-sensor": [1.1, 0.7], "pd": [1.2, 1.0]}
    assert [c.args[1] for c in simulate.call_args_list] == [0.5] * 6


def test_bench_solves_both_subjects_cold_with_both_solvers_and_a_new_subject_from_the_library(capsys):
    stage = mock.Mock(intervals=8, report=mock.Mock(success=True, status="Success", solve_time_s=1.0, iterations=3))
    solved = (mock.Mock(solve_time_s=2.0, max_constraint_violation=1e-8), [stage])
    with mock.patch("hzd_drake.controllers.bench.tick_benchmark",
                    return_value={"rhs": {"median": 0.3, "p99": 0.7, "rebuilt_median": 2.0}}), \
            mock.patch("hzd_drake.closed_loop.build_closed_loop"), \
            mock.patch("hzd_drake.closed_loop.simulate", return_value=mock.Mock(realtime_factor=1.0)), \
            mock.patch("hzd_drake.optimize.optimize", return_value=solved) as optimize:
        assert main(["bench", "--repeats", "1", "--duration", "0.1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["trajopt"]
    calls = optimize.call_args_list
    assert [(c.args[0].name, c.args[3], c.kwargs.get("warm_start")) for c in calls[:4]] == [
        ("subject1", "ipopt", None), ("subject1", "snopt", None), ("subject2", "ipopt", None), ("subject2", "snopt", None)]
    new, warm = calls[4].args[0], calls[4].kwargs["warm_start"]
    assert (new.height_m, new.mass_kg, new.sex, warm.subject.name) == (1.65, 60.0, "female", "subject1")
    assert result["library_start"]["from"] == "subject1"
    assert result["subject2"]["snopt"]["iterations"] == 3


def test_commands_refuse_a_missing_gait_file(capsys, tmp_path):
    absent = tmp_path / "absent.json"
    assert_refused(capsys, f"cannot read gait file {absent}", "simulate", "--gait", absent)
    assert_refused(capsys, "a custom subject needs --gait FILE", "simulate", "--height", "1.7", "--mass", "60",
                   "--sex", "female")


@pytest.mark.parametrize("bounds, message", [(("1.1", "0.9"), "--period-bounds must be increasing"),
                                             (("0", "1.1"), "--period-bounds")])
def test_optimize_refuses_bad_period_bounds_before_solving(capsys, bounds, message):
    with mock.patch("hzd_drake.optimize.solve") as solve:
        assert_refused(capsys, message, "optimize", "--period-bounds", *bounds, "--intervals", "1")
    solve.assert_not_called()


def test_optimize_passes_the_period_bounds_and_the_torque_jump_on(capsys, tmp_path):
    with mock.patch("hzd_drake.optimize.optimize", side_effect=RuntimeError("stop")) as optimize, \
            pytest.raises(RuntimeError, match="stop"):
        main(["optimize", "--period-bounds", "0.9", "1.1", "--max-torque-jump", "20", "--out", str(tmp_path / "g.json")])
    options = optimize.call_args.args[2]
    assert (options.period_bounds, options.max_torque_jump_nm) == ((0.9, 1.1), 20.0)


def test_optimize_refuses_an_orbit_start_without_a_warm_start(capsys, tmp_path):
    with mock.patch("hzd_drake.optimize.optimize") as optimize:
        assert_refused(capsys, "--orbit-start needs --warm-start", "optimize", "--orbit-start",
                       "--out", str(tmp_path / "g.json"))
    optimize.assert_not_called()
    assert not (tmp_path / "g.json").exists()


def test_optimize_reports_a_closed_loop_that_does_not_cycle_from_the_warm_start(capsys, tmp_path):
    """A coarse gait's closed loop can fail (subject 2's 4-interval gait: lhl was left at once)."""
    from hzd_drake.gait import shipped_gait_path
    from hzd_drake.stability import CycleError

    failed = CycleError("the closed loop of the gait did not pass lts → lhl: lhl was left in zero time")
    with mock.patch("hzd_drake.optimize.guess_from_orbit", side_effect=failed), \
            mock.patch("hzd_drake.optimize.solve") as solve:
        assert_refused(capsys, "--orbit-start: the closed loop of the gait did not pass lts → lhl", "optimize",
                       "--warm-start", str(shipped_gait_path(1)), "--orbit-start", "--intervals", "2",
                       "--out", str(tmp_path / "g.json"))
    solve.assert_not_called()
    assert not (tmp_path / "g.json").exists()


def test_optimize_passes_the_orbit_start_on(capsys, tmp_path):
    from hzd_drake.gait import shipped_gait_path

    with mock.patch("hzd_drake.optimize.optimize", side_effect=RuntimeError("stop")) as optimize, \
            pytest.raises(RuntimeError, match="stop"):
        main(["optimize", "--warm-start", str(shipped_gait_path(1)), "--orbit-start", "--intervals", "16",
              "--out", str(tmp_path / "g.json")])
    assert optimize.call_args.kwargs["orbit_start"] is True


@pytest.mark.parametrize("height, nearest", [("1.65", "subject1"), ("1.86", "subject2")])
def test_optimize_library_start_is_the_shipped_gait_of_the_subject_nearest_in_stature(capsys, tmp_path, height,
                                                                                       nearest):
    with mock.patch("hzd_drake.optimize.optimize", side_effect=RuntimeError("stop")) as optimize, \
            pytest.raises(RuntimeError, match="stop"):
        main(["optimize", "--height", height, "--mass", "60", "--sex", "female", "--library-start",
              "--out", str(tmp_path / "g.json")])
    assert optimize.call_args.kwargs["warm_start"].subject.name == nearest


def test_optimize_takes_an_older_models_gait_as_a_warm_start(capsys, tmp_path):
    """A warm start is only a guess: a gait of an older model of the subject is loaded as it is."""
    from hzd_drake.gait import shipped_gait_path

    document = json.loads(shipped_gait_path(1).read_text())
    document["model_sha256"] = "0" * 64
    older = tmp_path / "older.json"
    older.write_text(json.dumps(document))
    with mock.patch("hzd_drake.optimize.optimize", side_effect=RuntimeError("stop")) as optimize, \
            pytest.raises(RuntimeError, match="stop"):
        main(["optimize", "--warm-start", str(older), "--out", str(tmp_path / "g.json")])
    assert optimize.call_args.kwargs["warm_start"].model_sha256 == "0" * 64


def test_optimize_refuses_a_library_start_with_a_warm_start(capsys, tmp_path):
    from hzd_drake.gait import shipped_gait_path

    with mock.patch("hzd_drake.optimize.optimize") as optimize:
        assert_refused(capsys, "--library-start picks the warm start itself", "optimize", "--library-start",
                       "--warm-start", str(shipped_gait_path(1)), "--out", str(tmp_path / "g.json"))
    optimize.assert_not_called()


def test_optimize_refuses_an_orbit_start_from_another_subjects_gait(capsys, tmp_path):
    from hzd_drake.gait import shipped_gait_path

    with mock.patch("hzd_drake.optimize.optimize") as optimize:
        assert_refused(capsys, "--orbit-start needs a warm start of this subject", "optimize", "--subject", "2",
                       "--warm-start", str(shipped_gait_path(1)), "--orbit-start", "--out", str(tmp_path / "g.json"))
    optimize.assert_not_called()
    assert not (tmp_path / "g.json").exists()


def test_optimize_refuses_a_bad_torque_jump_before_solving(capsys):
    with mock.patch("hzd_drake.optimize.solve") as solve:
        assert_refused(capsys, "--max-torque-jump", "optimize", "--max-torque-jump", "-1", "--intervals", "1")
    solve.assert_not_called()


def test_optimize_passes_solver_options_on_with_their_types(capsys, tmp_path):
    with mock.patch("hzd_drake.optimize.optimize", side_effect=RuntimeError("stop")) as optimize, \
            pytest.raises(RuntimeError, match="stop"):
        main(["optimize", "--solver-option", "limited_memory_max_history=20", "--solver-option", "bound_push=1e-3",
              "--solver-option", "mu_strategy=monotone", "--out", str(tmp_path / "g.json")])
    assert optimize.call_args.kwargs["solver_options"] == {
        "limited_memory_max_history": 20, "bound_push": 1e-3, "mu_strategy": "monotone"}


@pytest.mark.parametrize("text", ["tol", "=3", "tol="])
def test_optimize_refuses_a_malformed_solver_option(capsys, tmp_path, text):
    with mock.patch("hzd_drake.optimize.solve") as solve:
        assert_refused(capsys, "must be NAME=VALUE", "optimize", "--solver-option", text, "--out", tmp_path / "g.json")
    solve.assert_not_called()


def test_optimize_refuses_an_option_the_solver_does_not_know_and_writes_nothing(capsys, tmp_path):
    assert_refused(capsys, "ipopt refused a solver option", "optimize", "--intervals", "1", "--solver-option",
                   "no_such_option=3", "--out", tmp_path / "g.json")
    assert files_under(tmp_path) == []


def test_optimize_refuses_a_bad_warm_start_before_solving(capsys, tmp_path, bad_gait):
    out = tmp_path / "out" / "gait.json"
    with mock.patch("hzd_drake.optimize.solve") as solve:
        assert_refused(capsys, "truncated.json is not valid JSON", "optimize", "--warm-start", bad_gait("truncated"),
                       "--intervals", "1", "--out", out)
    solve.assert_not_called()
    assert not out.parent.exists()


# --------------------------------------------------------------------------- configuration files


def _yaml_edit(old: str, new: str):
    def change(text):
        assert old in text
        return text.replace(old, new, 1)
    return change


CONTROLLER_CASES = {
    "unknown key": (lambda t: t + "k_q: 1.0\n", "unknown key(s) ['k_q']"),
    "missing key": (_yaml_edit("k_d: 20.0\n", ""), "missing key(s) ['k_d']"),
    "wrong type": (_yaml_edit("k_p: 100.0", "k_p: high"), "k_p must be a number, got 'high'"),
    "list for a number": (_yaml_edit("k_p: 100.0", "k_p: [100.0]"), "k_p must be a number, got [100.0]"),
    "negative gain": (_yaml_edit("k_p: 100.0", "k_p: -100.0"), "k_p = -100.0: gains, weights and limits must be"),
    "negative limit": (_yaml_edit("max_abs_force: 5000.0", "max_abs_force: -1"), "max_abs_force = -1.0"),
    "zero rate": (_yaml_edit("rate_hz: 111.0", "rate_hz: 0"), "rate_hz = 0.0"),
    "NaN": (_yaml_edit("k_d: 20.0", "k_d: .nan"), "k_d must be finite, got nan"),
    "infinity": (_yaml_edit("sigma: 1.0e-6", "sigma: .inf"), "sigma must be finite, got inf"),
    "unknown solver": (_yaml_edit("solver: osqp", "solver: gurobi"), "solver must be one of ('osqp', 'clarabel')"),
    "bool for a number": (_yaml_edit("k_p: 100.0", "k_p: true"), "k_p must be a number, got True"),
    "not YAML": (lambda t: t + "k_v: [1\n", "is not valid YAML"),
    "empty": (lambda t: "", "the file must be a mapping of keys to values, got NoneType"),
}


@pytest.mark.parametrize("case", CONTROLLER_CASES)
def test_controller_config(tmp_path, case):
    change, message = CONTROLLER_CASES[case]
    path = tmp_path / "controller.yaml"
    path.write_text(change(Path(controller_config.default_config_path()).read_text()))
    with pytest.raises(ConfigError) as error:
        controller_config.load_config(path)
    assert str(error.value).startswith(f"config file {path}") and message in str(error.value)


SENSOR_CASES = {
    "unknown key": (_yaml_edit("  seed: 11\n", "  seed: 11\n  gain: 2\n"), "unknown key(s) ['imu.gain']"),
    "unknown section": (lambda t: t + "camera:\n  period_s: 0.1\n", "unknown key(s) ['camera']"),
    "missing key": (_yaml_edit("  counts_per_rev: 400000\n", ""), "missing key(s) ['encoders.counts_per_rev']"),
    "wrong type": (_yaml_edit("counts_per_rev: 400000", "counts_per_rev: many"),
                   "encoders.counts_per_rev must be a number, got 'many'"),
    "float for an integer": (_yaml_edit("average_scans: 32", "average_scans: 2.5"),
                             "insole.average_scans must be an integer, got 2.5"),
    "section not a mapping": (lambda t: re.sub(r"load_cell:\n(  .*\n)+", "load_cell: 3\n", t),
                              "load_cell must be a mapping of keys to values, got int"),
    "negative noise": (_yaml_edit("force_noise_n: 1.0", "force_noise_n: -1.0"),
                       "load_cell.force_noise_n must be ≥ 0, got -1.0"),
    "zero period": (_yaml_edit("scan_period_s: 0.002", "scan_period_s: 0"),
                    "insole.scan_period_s must be > 0, got 0.0"),
    "negative torque limit": (_yaml_edit("torque_limit_nm: [140.0, 160.0]", "torque_limit_nm: [-140.0, 160.0]"),
                              "safety.torque_limit_nm must be two limits > 0 (knee, ankle), got [-140.0, 160.0]"),
    "one torque limit": (_yaml_edit("torque_limit_nm: [140.0, 160.0]", "torque_limit_nm: [140.0]"),
                         "safety.torque_limit_nm must be two limits > 0"),
    "bad list item": (_yaml_edit("torque_limit_nm: [140.0, 160.0]", "torque_limit_nm: [140.0, high]"),
                      "safety.torque_limit_nm[1] must be a number, got 'high'"),
    "no plausible rate": (_yaml_edit("max_abs_rate_rad_s: 40.0", "max_abs_rate_rad_s: 0"),
                          "safety.max_abs_rate_rad_s must be > 0, got 0.0"),
    "NaN": (_yaml_edit("slew_nm_per_s: 5000.0", "slew_nm_per_s: .nan"), "safety.slew_nm_per_s must be finite, got nan"),
    "fraction above 1": (_yaml_edit("lts_fraction: 0.19", "lts_fraction: 19"),
                         "prosthesis_tracker.lts_fraction must be between 0 and 1, got 19.0"),
    "no hysteresis": (_yaml_edit("off_n: 2.0", "off_n: 20.0"),
                      "true_tracker.off_n (20.0) must be below true_tracker.on_n (10.0)"),
    "no scans": (_yaml_edit("average_scans: 32", "average_scans: 0"), "insole.average_scans must be at least 1, got 0"),
    "negative seed": (_yaml_edit("seed: 12", "seed: -12"), "load_cell.seed must be ≥ 0, got -12"),
}


def test_an_exponent_without_a_decimal_point_is_a_number(tmp_path):
    """YAML 1.1 (Drake's loader) reads 1e-6 as the string '1e-6'; the schema's float takes it."""
    path = tmp_path / "controller.yaml"
    text = Path(controller_config.default_config_path()).read_text()
    assert "sigma: 1.0e-6" in text
    path.write_text(text.replace("sigma: 1.0e-6", "sigma: 1e-6"))
    assert controller_config.load_config(path).sigma == 1e-6


@pytest.mark.parametrize("case", SENSOR_CASES)
def test_sensor_config(tmp_path, case):
    change, message = SENSOR_CASES[case]
    path = tmp_path / "sensors.yaml"
    path.write_text(change(sensors.CONFIG_PATH.read_text()))
    with pytest.raises(ConfigError) as error:
        sensors.load_config(path)
    assert str(error.value).startswith(f"config file {path}") and message in str(error.value)


def test_config_files_that_cannot_be_read(tmp_path):
    for load in (controller_config.load_config, sensors.load_config):
        with pytest.raises(ConfigError, match=r"cannot read config file .*absent\.yaml: .*No such file"):
            load(tmp_path / "absent.yaml")


def test_shipped_configs_pass_the_checks():
    assert controller_config.load_config().k_p > 0
    sensors.check_config(sensors.load_config())


WALKING_COMMANDS = {"simulate": "hzd_drake.closed_loop.build_closed_loop",
                    "experiment": "hzd_drake.experiment.run_experiment",
                    "robustness": "hzd_drake.robustness.run_campaign"}
"""The commands that walk, and what each hands the configurations to."""


@pytest.mark.parametrize("command", WALKING_COMMANDS)
@pytest.mark.parametrize("flag, shipped, edit, message", [
    ("--controller-config", controller_config.default_config_path(), _yaml_edit("k_p: 100.0", "k_p: -1"), "k_p = -1.0"),
    ("--station-config", sensors.CONFIG_PATH, _yaml_edit("average_scans: 32", "average_scans: 0"),
     "insole.average_scans"),
])
def test_walking_commands_refuse_a_bad_config_before_any_work(capsys, tmp_path, command, flag, shipped, edit,
                                                               message):
    path = tmp_path / "config.yaml"
    path.write_text(edit(Path(shipped).read_text()))
    out = ["--out", tmp_path / "results"] if command != "simulate" else []
    with mock.patch(WALKING_COMMANDS[command]) as walk:
        err = assert_refused(capsys, message, command, flag, path, *out)
    assert f"config file {path}" in err
    walk.assert_not_called()
    assert files_under(tmp_path) == ["config.yaml"]


@pytest.mark.parametrize("command", WALKING_COMMANDS)
def test_walking_commands_pass_the_configs_on(tmp_path, command):
    """An edited gain and an edited sensor setting reach the closed loop; absent, both are the
    shipped files (None)."""
    controller = tmp_path / "controller.yaml"
    controller.write_text(_yaml_edit("k_p: 100.0", "k_p: 1500.0")(Path(controller_config.default_config_path()).read_text()))
    station = tmp_path / "sensors.yaml"
    station.write_text(_yaml_edit("average_scans: 32", "average_scans: 1")(sensors.CONFIG_PATH.read_text()))
    out = ["--out", tmp_path / "results"] if command != "simulate" else []
    for flags, expected in ((["--controller-config", controller, "--station-config", station], (1500.0, 1)),
                            ([], (None, None))):
        with mock.patch(WALKING_COMMANDS[command], side_effect=RuntimeError("stop")) as walk, \
                pytest.raises(RuntimeError, match="stop"):
            main([str(a) for a in (command, *flags, *out)])
        given = walk.call_args.kwargs
        got = tuple(None if given[key] is None else value(given[key]) for key, value in (
            ("prosthesis_config", lambda c: c.k_p), ("station_config", lambda c: c.insole.average_scans)))
        assert got == expected


# --------------------------------------------------------------------------- command-line values


@pytest.mark.parametrize("args, message", [
    (("optimize", "--intervals", "-1"), "argument --intervals: must be a positive integer, got -1"),
    (("optimize", "--intervals", "0"), "argument --intervals: must be a positive integer, got 0"),
    (("optimize", "--intervals", "two"), "argument --intervals: must be a positive integer, got 'two'"),
    (("optimize", "--max-iterations", "0"), "argument --max-iterations: must be a positive integer, got 0"),
    (("optimize", "--tolerance=-1e-6"), "argument --tolerance: must be a finite number > 0, got -1e-6"),
    (("optimize", "--tolerance", "0"), "argument --tolerance: must be a finite number > 0, got 0"),
    (("optimize", "--tolerance", "nan"), "argument --tolerance: must be a finite number > 0, got nan"),
    (("optimize", "--solver", "gurobi"), "argument --solver: invalid choice: 'gurobi'"),
    (("simulate", "--steps", "0"), "argument --steps: must be a positive integer, got 0"),
    (("simulate", "--steps", "-2"), "argument --steps: must be a positive integer, got -2"),
    (("simulate", "--steps", "2.5"), "argument --steps: must be a positive integer, got '2.5'"),
    (("simulate", "--controller", "mpc"), "argument --controller: invalid choice: 'mpc'"),
    (("simulate", "--true-domain", "--wearer-clock"), "argument --wearer-clock: not allowed with argument --true-domain"),
    (("simulate", "--true-domain", "--thigh-phase"), "argument --thigh-phase: not allowed with argument --true-domain"),
    (("experiment", "--wearer-clock", "--thigh-phase"),
     "argument --thigh-phase: not allowed with argument --wearer-clock"),
    (("bench", "--duration", "0"), "argument --duration: must be a finite number > 0, got 0"),
    (("bench", "--duration", "inf"), "argument --duration: must be a finite number > 0, got inf"),
    (("bench", "--repeats", "0"), "argument --repeats: must be a positive integer, got 0"),
])
def test_numeric_arguments(capsys, tmp_path, args, message):
    out = ["--out", tmp_path / "g.json"] if args[0] == "optimize" else []
    with mock.patch("hzd_drake.optimize.solve") as solve:
        assert_refused(capsys, message, *args, *out, "--json")
    solve.assert_not_called()
    assert files_under(tmp_path) == []


@pytest.fixture
def a_file(tmp_path) -> Path:
    path = tmp_path / "a_file"
    path.write_text("not a folder\n")
    return path


@pytest.mark.parametrize("command, flag, target, message", [
    ("model", "--out", "{file}/urdf", "{file} is not a folder"),
    ("model", "--out", "{file}", "is a file, expected a folder"),
    ("experiment", "--out", "{file}/results", "{file} is not a folder"),
    ("optimize", "--out", "{file}/gait.json", "{file} is not a folder"),
    ("optimize", "--out", "{tmp}", "is a folder, expected a file"),
    ("simulate", "--meshcat-html", "{file}/walk.html", "{file} is not a folder"),
])
def test_unwritable_output_is_refused_before_any_work(capsys, tmp_path, a_file, command, flag, target, message):
    names = {"file": a_file, "tmp": tmp_path}
    with mock.patch("hzd_drake.optimize.solve") as solve, \
            mock.patch("hzd_drake.closed_loop.build_closed_loop") as build:
        err = assert_refused(capsys, message.format(**names), command, flag, target.format(**names))
    assert f"{flag} {target.format(**names)}" in err
    solve.assert_not_called()
    build.assert_not_called()
    assert files_under(tmp_path) == ["a_file"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_output_folder(capsys, tmp_path):
    folder = tmp_path / "locked"
    folder.mkdir(mode=0o500)
    try:
        assert_refused(capsys, f"folder {folder} is not writable", "model", "--out", folder / "urdf")
        assert list(folder.iterdir()) == []
    finally:
        folder.chmod(0o700)


def test_a_failed_write_leaves_nothing_and_exits_2(capsys, tmp_path):
    """An OS error while writing (disk full) is reported like bad input; the atomic write leaves
    neither the target nor its temporary file."""
    out = tmp_path / "urdf"
    with mock.patch.object(atomic.Path, "write_text", side_effect=OSError(28, "No space left on device")):
        assert_refused(capsys, "No space left on device", "model", "--subject", "1", "--out", out)
    assert files_under(tmp_path) == ["urdf"]
    assert list(out.iterdir()) == []


def test_an_atomic_write_gets_the_umask_s_permissions(tmp_path):
    """The temporary file is created 0600 (mkstemp); what lands has the mode a plain open() would
    give it, so results stay readable by the group and others as the user's umask allows."""
    old = os.umask(0o022)
    try:
        target = atomic.write_text(tmp_path / "table.md", "x")
    finally:
        os.umask(old)
    assert target.read_text() == "x"
    assert target.stat().st_mode & 0o777 == 0o644
