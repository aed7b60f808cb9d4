"""The ``hzd-drake`` command line (DESIGN §6). Each subcommand takes ``--json`` and then prints one
JSON object as the last line of standard output; bad input exits non-zero with a clear message."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from hzd_drake.anthropometrics import SOURCES
from hzd_drake.subject import SEXES, Subject, SubjectError, reference_subject

CONTROLLER_MODES = ("sensor", "no-sensor", "pd", "impedance")
"""``controllers.prosthesis_controller.CONTROLLER_MODES``, spelled out so that the parser does not
import Drake (a test keeps the two equal)."""


WALKING_COMMAND = ("a device law that is not the paper's walks both subjects: "
                   "hzd-drake experiment --controller impedance --thigh-phase")
"""What the main job points to when every run falls (README, "A device law that walks")."""


class CliError(Exception):
    """A user error: printed without a traceback, exit status 2."""


def _positive_int(text: str) -> int:
    """argparse type: an integer ≥ 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def _positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _support_bounds(text: str) -> tuple[float, float]:
    """argparse type of ``--support``: "FX[,FZ]", the fore-aft bound > 0 and the vertical one ≥ 0
    (default 0: off), newtons."""
    parts = text.split(",")
    try:
        values = [float(part) for part in parts]
    except ValueError:
        values = []
    if not (len(values) in (1, 2) and all(math.isfinite(v) for v in values) and values[0] > 0
            and (len(values) == 1 or values[1] >= 0)):
        raise argparse.ArgumentTypeError(f"must be FX[,FZ] newtons, FX > 0 and FZ ≥ 0, got {text!r}")
    return values[0], values[1] if len(values) == 2 else 0.0


def _fault(text: str):
    """argparse type: a fault ``NAME[=VALUE]`` (``faults.parse_fault``)."""
    from hzd_drake.faults import parse_fault

    try:
        return parse_fault(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _solver_option(text: str) -> tuple[str, int | float | str]:
    """argparse type: a solver option ``NAME=VALUE``; VALUE an int, else a float, else a string."""
    name, sep, value = text.partition("=")
    if not (sep and name.strip() and value.strip()):
        raise argparse.ArgumentTypeError(f"must be NAME=VALUE, got {text!r}")
    for kind in (int, float):
        try:
            return name.strip(), kind(value)
        except ValueError:
            pass
    return name.strip(), value.strip()


def _output(path: str, flag: str, directory: bool = False) -> Path:
    """``path`` of an output file (or folder), refused before any work is done if it cannot be
    written: it exists as the other kind, or its nearest existing ancestor is not a writable
    folder."""
    path = Path(path)
    if path.exists() and path.is_dir() != directory:
        kinds = ("file", "folder") if directory else ("folder", "file")
        raise CliError(f"{flag} {path}: is a {kinds[0]}, expected a {kinds[1]}")
    ancestor = next(p for p in (path if directory else path.parent, *path.parents) if p.exists())
    if not ancestor.is_dir():
        raise CliError(f"{flag} {path}: {ancestor} is not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise CliError(f"{flag} {path}: folder {ancestor} is not writable")
    return path


def _add_subject_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("subject (a reference subject, or height, mass and sex)")
    group.add_argument("--subject", type=int, help="reference subject of the paper: 1 or 2 (default 1)")
    group.add_argument("--height", type=float, help="stature in m")
    group.add_argument("--mass", type=float, help="body mass in kg")
    group.add_argument("--sex", help=f"one of {', '.join(SEXES)}")
    group.add_argument("--anthropometry", choices=SOURCES, default=SOURCES[0], help="segment table")
    group.add_argument("--name", default="custom", help="name of a custom subject (file names)")


def subject_from_args(args: argparse.Namespace) -> Subject:
    custom = [args.height, args.mass, args.sex]
    if args.subject is not None and any(v is not None for v in custom):
        raise CliError("give either --subject or --height/--mass/--sex, not both")
    if all(v is None for v in custom):
        subject = reference_subject(1 if args.subject is None else args.subject)
        return Subject(subject.height_m, subject.mass_kg, subject.sex, args.anthropometry, subject.name)
    if any(v is None for v in custom):
        raise CliError("a custom subject needs all of --height, --mass and --sex")
    return Subject(args.height, args.mass, args.sex, args.anthropometry, args.name)


def _print_result(args, result: dict, lines: list[str]) -> None:
    for line in lines:
        print(line)
    if args.json:
        print(json.dumps(result))


def cmd_describe(args) -> None:
    from hzd_drake.describe import describe

    d = describe(subject_from_args(args))
    b = d["mass_budget_kg"]
    lines = [
        f"{d['subject']['name']}: {d['subject']['sex']}, {d['subject']['height_m']} m, {d['subject']['mass_kg']} kg",
        f"total mass {d['total_mass_kg']:.2f} kg = body {b['body_segments']:.2f} + prosthesis {b['prosthesis']:.2f}"
        f" + adapter system {b['adapter_system_above_load_cell']:.2f} + shoes {b['shoes_and_lift']:.2f}",
        f"coordinates: {d['coordinates']['paper_count']} in the paper's sense "
        f"({d['coordinates']['paper_count_without_ground_springs']} + 2 ground springs), "
        f"{d['num_positions']} in Drake's (socket weld)",
        "actuators: " + ", ".join(f"{a['name']} ±{a['effort_limit_nm']:.0f} N·m" for a in d["actuators"]),
    ]
    _print_result(args, d, lines)


def cmd_model(args) -> None:
    from hzd_drake.urdf import write_model

    paths = write_model(subject_from_args(args), _output(args.out, "--out", directory=True))
    _print_result(args, {"files": [str(p) for p in paths]}, [f"wrote {p}" for p in paths])


def cmd_experiment(args) -> None:
    """The main job (DESIGN §6): both reference subjects' models, human-data fits and shipped
    gaits, described and drawn; then the experiment of paper §V — both subjects × three
    controllers in closed loop, Table I and Figs. 5–6 (``hzd_drake.experiment``)."""
    from hzd_drake import human_data as hd
    from hzd_drake.closed_loop import condition_label
    from hzd_drake.describe import describe
    from hzd_drake.experiment import run_experiment, table_markdown
    from hzd_drake.figures import joint_rmse, plot_gait
    from hzd_drake.gait import load_shipped_gait
    from hzd_drake.render import render_standing
    from hzd_drake.subject import REFERENCE_SUBJECTS
    from hzd_drake.atomic import write_text
    from hzd_drake.urdf import write_model

    configs = _configs(args)
    out = _output(args.out, "--out", directory=True)
    files, figures, subjects = [], [], []
    start = time.perf_counter()
    for number, subject in REFERENCE_SUBJECTS.items():
        print(f"[{time.perf_counter() - start:5.1f} s] subject {number}: model, description, picture", flush=True)
        files += [str(p) for p in write_model(subject, out / "urdf")]
        figures.append(str(render_standing(subject, out / "figures" / f"{subject.name}_model.png")))
        data = hd.subject_data(number)
        figures += [str(p) for p in hd.plot_fits(data, hd.fit_domains(data), out / "figures" / f"{subject.name}_human_fits.png")]
        gait = load_shipped_gait(number)
        figures.append(str(plot_gait(gait, data, out / "figures" / f"{subject.name}_gait.png")))
        description = describe(subject)
        description["shipped_gait"] = {
            "status": gait.status, "max_constraint_violation": gait.max_constraint_violation,
            "period_s": gait.period, "stride_m": gait.stride_length,
            "joint_rmse_vs_human_rad": joint_rmse(gait, data),
        }
        subjects.append(description)
    summary = out / "subjects.json"
    write_text(summary, json.dumps(subjects, indent=2) + "\n")
    lines = [f"  {s['subject']['name']}: {s['total_mass_kg']:.2f} kg, lift {100 * s['dimensions_m']['shoe_lift_m']:.1f} cm"
             for s in subjects]
    cycles = args.cycles or (1 if args.quick else 8)  # --cycles wins over --quick
    diagnostics = _diagnostics(args)
    condition = condition_label(**diagnostics)
    print(f"[{time.perf_counter() - start:5.1f} s] experiment: {cycles} analysed step cycle(s) per run"
          + (f"; DIAGNOSTIC: {condition}" if condition else "") + _config_note(args), flush=True)
    chosen = {"controllers": tuple(args.controller)} if args.controller else {}  # default: the paper's three
    experiment = run_experiment(out, cycles=cycles, progress=lambda line: print(line, flush=True), **configs, **chosen,
                                **diagnostics)
    tables = [str(p) for p in experiment.files if p.suffix in (".md", ".csv")]
    figures += [str(p) for p in experiment.files if str(p) not in tables]
    lines += table_markdown(experiment.cases).splitlines()
    lines.append(f"wrote {len(files)} URDF files, {len(figures)} figures, {summary} and {', '.join(tables)} under {out}/")
    if all(case.fell for case in experiment.cases) and "impedance" not in (args.controller or ()):
        lines.append(f"every run fell (docs/findings.md §5–6 say why); {WALKING_COMMAND}")
    _print_result(args, {"files": files, "figures": figures, "subjects": str(summary), "tables": tables,
                         "table": experiment.rows(), **_config_sources(args), "condition": condition or "paper"}, lines)


def _diagnostics(args) -> dict:
    """``build_closed_loop``'s diagnostics from ``--wearer-clock`` and ``--support FX[,FZ]`` (the
    handrail bounded at FX newtons fore-aft and FZ vertically, ``support.SupportConfig``), and
    its device phase from the thigh IMU (``--thigh-phase``)."""
    from hzd_drake.support import SupportConfig

    support = SupportConfig(bound=(*args.support, 0.0)) if args.support else None
    return {"wearer_clock": args.wearer_clock, "thigh_phase": args.thigh_phase, "support": support}


def _add_diagnostic_arguments(p, phase=None) -> None:
    """``--wearer-clock`` and ``--thigh-phase`` (in the mutually exclusive ``phase`` group, a new
    one if not given) and ``--support``: what a run may change from the paper's experiment to tell
    the wearer model's share of a fall."""
    phase = phase or p.add_mutually_exclusive_group()
    phase.add_argument("--wearer-clock", action="store_true",
                       help="diagnostic: give the prosthesis the gait's domain on the wearer's clock (an oracle)")
    phase.add_argument("--thigh-phase", action="store_true",
                       help="the prosthesis's domain from its thigh IMU's phase (hzd_drake.thigh_phase), "
                            "not the paper's foot contacts")
    p.add_argument("--support", type=_support_bounds, metavar="FX[,FZ]",
                   help="diagnostic: a handrail toward the gait on the wearer's clock, at most FX newtons "
                        "fore-aft and FZ (default 0) vertically (hzd_drake.support)")


def _data_set_number(subject: Subject) -> int:
    """The shipped human-data set of the reference subject nearest in stature (the paper picks
    "a data set obtained with subjects with similar height and mass")."""
    from hzd_drake.subject import REFERENCE_SUBJECTS

    return min(REFERENCE_SUBJECTS, key=lambda n: abs(REFERENCE_SUBJECTS[n].height_m - subject.height_m))


def cmd_optimize(args) -> None:
    """Six-domain HZD gait optimization from the human-data seed (paper §III)."""
    from hzd_drake import human_data as hd
    from hzd_drake.collocation import GaitOptions
    from hzd_drake.gait import Gait, shipped_gait_path
    from hzd_drake.optimize import optimize
    from hzd_drake.stability import CycleError

    subject = subject_from_args(args)
    out = _output(args.out or f"{subject.name}_gait.json", "--out")
    data = hd.load_human_data(args.human_data) if args.human_data else hd.subject_data(_data_set_number(subject))
    if args.library_start and args.warm_start:
        raise CliError("--library-start picks the warm start itself; give it or --warm-start, not both")
    # The warm start is a guess: an older model's gait will do, and another subject's is scaled to this one.
    start = shipped_gait_path(_data_set_number(subject)) if args.library_start else args.warm_start
    warm = Gait.load(start) if start else None
    if args.orbit_start and warm is None:
        raise CliError("--orbit-start needs --warm-start: the warm start's closed loop is the start")
    if args.orbit_start and warm.subject != subject:
        raise CliError(f"--orbit-start needs a warm start of this subject; {start} is {warm.subject.name}'s "
                       "(without --orbit-start it is scaled to this subject)")
    low, high = args.period_bounds or GaitOptions.period_bounds
    if not low < high:
        raise CliError(f"--period-bounds must be increasing, got {low:g} {high:g}")
    options = GaitOptions(intervals=args.intervals, period_bounds=(low, high), max_torque_jump_nm=args.max_torque_jump)
    try:
        gait, stages = optimize(subject, data, options, args.solver, warm_start=warm, orbit_start=args.orbit_start,
                                human_data_path=args.human_data, progress=lambda line: print(line, flush=True),
                                tolerance=args.tolerance, verbose=not args.quiet,
                                solver_options=dict(args.solver_option),
                                **({} if args.max_iterations is None else {"max_iterations": args.max_iterations}))
    except CycleError as error:  # only the orbit start runs the closed loop
        raise CliError(f"--orbit-start: {error}; refine without --orbit-start, or from a finer gait") from error
    gait.save(out)
    report = stages[-1].report
    result = {
        "status": report.status,
        "success": report.success,
        "solver": report.solver,
        "solve_time_s": gait.solve_time_s,
        "iterations": report.iterations,
        "stages": [{"intervals": st.intervals, "status": st.report.status, "solve_time_s": st.report.solve_time_s,
                    "iterations": st.report.iterations} for st in stages],
        "max_constraint_violation": gait.max_constraint_violation,
        "cost": report.cost,
        "out": str(out),
    }
    lines = [f"{report.solver}: {report.status} (success={report.success}) in {gait.solve_time_s:.1f} s, "
             f"cost {report.cost:.4g}, max constraint violation {gait.max_constraint_violation:.2e}",
             f"wrote {out}"]
    _print_result(args, result, lines)


def _configs(args) -> dict:
    """``build_closed_loop``'s ``prosthesis_config`` and ``station_config`` from
    ``--controller-config`` and ``--station-config`` (None: the shipped file), read strictly
    (``yaml_config``) before anything runs or is written."""
    from hzd_drake.controllers.config import load_config as load_controller_config
    from hzd_drake.sensors import load_config as load_station_config

    return {"prosthesis_config": load_controller_config(args.controller_config) if args.controller_config else None,
            "station_config": load_station_config(args.station_config) if args.station_config else None}


def _config_sources(args) -> dict:
    """Which configuration files a run used, for its JSON and its progress output."""
    return {"controller_config": args.controller_config or "shipped", "station_config": args.station_config or "shipped"}


def _config_note(args) -> str:
    return "".join(f", {key.replace('_', ' ')} {value}" for key, value in _config_sources(args).items()
                   if value != "shipped")


def _gait_for(args, subject: Subject):
    """``--gait FILE``, else the shipped gait of ``--subject``; a clear error if neither exists."""
    from hzd_drake.gait import Gait, load_shipped_gait

    if args.gait:
        return Gait.load(args.gait, subject)
    if args.height is not None:
        raise CliError("a custom subject needs --gait FILE (run `hzd-drake optimize` for it first)")
    return load_shipped_gait(args.subject or 1)


def cmd_simulate(args) -> None:
    """One closed-loop walk (DESIGN §6): station, sensors, trackers, prosthesis and human
    controllers, optionally through the LCM hardware stub."""
    from hzd_drake.closed_loop import build_closed_loop, condition_label, gait_state, simulate

    subject = subject_from_args(args)
    configs = _configs(args)
    if args.meshcat_html:
        _output(args.meshcat_html, "--meshcat-html")
    gait = _gait_for(args, subject)
    meshcat = None
    if args.meshcat_html:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    diagnostics = _diagnostics(args)
    loop = build_closed_loop(subject, gait, args.controller, meshcat=meshcat, hardware_stub=args.hardware_stub,
                             faults=args.fault, true_domain=args.true_domain, **diagnostics, **configs)
    duration = args.steps * gait.period
    print(f"{subject.name}: {args.controller} controller, {args.steps} steps ({duration:.2f} s)"
          + (" through the LCM hardware stub" if args.hardware_stub else "")
          + "".join(f", fault {fault}" for fault in args.fault)
          + (f" (DIAGNOSTIC: {condition})" if (condition := condition_label(**diagnostics)) else "")
          + _config_note(args), flush=True)
    if meshcat is not None:
        meshcat.StartRecording()
    result = simulate(loop, duration, initial_state=gait_state(loop.model, gait))
    if meshcat is not None:
        from hzd_drake.atomic import write_text

        meshcat.StopRecording()
        meshcat.PublishRecording()
        write_text(args.meshcat_html, meshcat.StaticHtml())
    summary = result.summary()
    out = {"steps_completed": summary["steps_completed"], "fell": summary["fell"],
           "fall_reason": summary["fall_reason"], "knee_rmse_rad": summary["knee_rmse_rad"],
           "ankle_rmse_rad": summary["ankle_rmse_rad"], "realtime_factor": summary["realtime_factor"],
           "qp_failures": summary["qp_failures"], "sim_time_s": summary["sim_time"],
           "faults": [str(fault) for fault in args.fault], **_config_sources(args),
           "support_n": list(args.support) if args.support else None}
    lines = [f"simulated {summary['sim_time']:.2f} s: {summary['steps_completed']} steps, "
             + (f"FELL ({summary['fall_reason']})" if summary["fell"] else "no fall"),
             f"knee RMSE {summary['knee_rmse_rad']:.4f} rad, ankle RMSE {summary['ankle_rmse_rad']:.4f} rad, "
             f"realtime factor {summary['realtime_factor']:.2f}"]
    if "support" in result.extra:
        rms, peak = (result.extra["support"][key][:2] for key in ("rms", "peak"))
        out.update(support_rms_n=rms, support_peak_n=peak)
        lines.append(f"support: rms {rms[0]:.1f} N fore-aft, {rms[1]:.1f} N vertical; "
                     f"peak {peak[0]:.1f} N, {peak[1]:.1f} N")
    if "thigh_phase" in result.extra:
        phase = result.extra["thigh_phase"]
        out.update(thigh_phase_median_ms=phase["median_ms"], thigh_phase_p95_abs_ms=phase["p95_abs_ms"],
                   thigh_phase_lock_s=phase["lock_s"])
        lines.append(f"thigh phase against the wearer's clock: median {phase['median_ms']:+.1f} ms (+: device ahead), "
                     f"95 % within {phase['p95_abs_ms']:.1f} ms; "
                     + (f"locked at {phase['lock_s']:.3f} s" if math.isfinite(phase["lock_s"]) else "never locked"))
    _print_result(args, out, lines)


def cmd_robustness(args) -> None:
    """The fault campaign (issue 8, ``hzd_drake.robustness``): faults × controllers × subjects;
    ``--quick`` is the smoke-test campaign, the other options override the campaign's lists."""
    from dataclasses import replace

    from hzd_drake.closed_loop import condition_label
    from hzd_drake.robustness import QUICK, Campaign, run_campaign, table_markdown, write_tables

    configs = _configs(args)
    out = _output(args.out, "--out", directory=True)
    chosen = {"faults": args.fault, "controllers": args.controller, "subjects": args.subject, "cycles": args.cycles}
    campaign = replace(QUICK if args.quick else Campaign(),
                       **{key: tuple(value) if isinstance(value, list) else value
                          for key, value in chosen.items() if value})
    diagnostics = _diagnostics(args)
    runs = run_campaign(campaign, progress=lambda line: print(line, flush=True), **configs, **diagnostics)
    files = write_tables(runs, out)
    lines = table_markdown(runs).splitlines() + [f"wrote {', '.join(map(str, files))}"]
    _print_result(args, {"rows": [run.row() for run in runs], "files": [str(f) for f in files],
                         **_config_sources(args), "condition": condition_label(**diagnostics) or "paper"}, lines)


def _total_iterations(stages) -> int | None:
    """Solver iterations over all mesh stages (None if a solver did not report them)."""
    counts = [st.report.iterations for st in stages]
    return None if None in counts else sum(counts)


def _describe(subject: Subject) -> str:
    return f"{subject.height_m:g} m, {subject.mass_kg:g} kg, {subject.sex}"


def _solve_record(gait, stages) -> dict:
    """What the benchmark reports of one ``optimize`` run."""
    return {"solve_time_s": gait.solve_time_s, "success": stages[-1].report.success,
            "status": stages[-1].report.status, "iterations": _total_iterations(stages),
            "stages": [{"intervals": st.intervals, "solve_time_s": st.report.solve_time_s,
                        "iterations": st.report.iterations} for st in stages],
            "max_constraint_violation": gait.max_constraint_violation}


def cmd_bench(args) -> None:
    """The benchmarks side by side (DESIGN §6): cold gait solves, controller tick times, the
    closed loop's realtime factor. Measured here, never in timed unit tests."""
    import numpy as np

    from hzd_drake import human_data as hd
    from hzd_drake.closed_loop import build_closed_loop, simulate
    from hzd_drake.collocation import GaitOptions
    from hzd_drake.controllers.bench import tick_benchmark
    from hzd_drake.gait import load_shipped_gait
    from hzd_drake.optimize import DEFAULT_INTERVALS, optimize
    from hzd_drake.subject import REFERENCE_SUBJECTS

    result = {"trajopt": {}, "controller_tick_ms": {}, "realtime_factor": {}}
    # The closed loop first: run after the four solves, in the same process, it measured ~30 %
    # slower (realtime 0.93-1.02 against 1.34-1.46 in a fresh one; session 7).
    print("controller ticks ...", flush=True)
    ticks = tick_benchmark()
    result["controller_tick_ms"] = {
        "median": float(np.median([d["median"] for d in ticks.values()])),
        "p99": float(np.max([d["p99"] for d in ticks.values()])),
        "rebuilt_median": float(np.median([d["rebuilt_median"] for d in ticks.values()])),
        "per_domain": ticks,
    }
    subject, gait = REFERENCE_SUBJECTS[1], load_shipped_gait(1)
    result["realtime_factor_runs"] = {}
    for mode in ("sensor", "no-sensor", "pd"):
        print(f"closed loop, {mode} ...", flush=True)
        loop = build_closed_loop(subject, gait, mode)
        # The best of the repeats, as timeit reports: this machine's speed drifts by ±30 % from one
        # run to the next (docs/findings.md §6), and the slow runs measure the neighbours.
        factors = [simulate(loop, args.duration).realtime_factor for _ in range(args.repeats)]
        result["realtime_factor"][mode] = max(factors)
        result["realtime_factor_runs"][mode] = factors
    if not args.skip_trajopt:
        for number, subject in REFERENCE_SUBJECTS.items():
            for solver in ("ipopt", "snopt"):
                print(f"trajopt: subject {number}, {solver} ...", flush=True)
                run = result["trajopt"].setdefault(subject.name, {})[solver] = _solve_record(*optimize(
                    subject, hd.subject_data(number), GaitOptions(intervals=DEFAULT_INTERVALS), solver,
                    progress=lambda line: None))
                print(f"  {json.dumps(run)}", flush=True)  # each solve as it ends: they take minutes
        # Issue 4's new subject, started from the library (``optimize --library-start``).
        new = Subject(1.65, 60.0, "female", name="new_subject")
        number = _data_set_number(new)
        print(f"trajopt: {_describe(new)}, ipopt from subject {number}'s shipped gait ...", flush=True)
        run = result["trajopt"]["library_start"] = {"subject": _describe(new), "from": f"subject{number}", **_solve_record(
            *optimize(new, hd.subject_data(number), GaitOptions(intervals=DEFAULT_INTERVALS), "ipopt",
                      warm_start=load_shipped_gait(number), progress=lambda line: None))}
        print(f"  {json.dumps(run)}", flush=True)
    lines = [f"{name}: {json.dumps(value)}" for name, value in result.items() if name != "controller_tick_ms"]
    lines.append("controller tick (ms): median {median:.3f}, p99 {p99:.3f}, rebuilt median {rebuilt_median:.3f}"
                 .format(**result["controller_tick_ms"]))
    _print_result(args, result, lines)


def cmd_stability(args) -> None:
    """Periodic orbit of the gait on the exact hybrid model (Poincaré map, finite differences)."""
    from hzd_drake.stability import certify

    subject = subject_from_args(args)
    report = certify(subject, _gait_for(args, subject), epsilon=args.epsilon, accuracy=args.accuracy,
                     fd_step=args.fd_step, newton_steps=args.newton_steps, check_fd_step=args.fd_check,
                     workers=args.workers, lock_swing_springs=not args.free_swing_springs)
    result = report.to_json()
    lines = [f"fixed-point error at the gait's state {report.fixed_point_error}, after refinement "
             f"{report.refined_fixed_point_error}",
             "Poincaré |eigenvalues|: " + ", ".join(f"{x:.3g}" for x in report.poincare_eigenvalues_abs[:6]),
             f"stable: {result['stable']}" + (f" — {report.failure}" if report.failure else ""),
             "peak |u| N·m: " + ", ".join(f"{k} {v:.1f}" for k, v in report.peak_torque_nm.items())]
    residual = report.checks.get("fixed_point_residual")
    if residual:
        largest = sorted(residual.items(), key=lambda item: -abs(item[1]))[:4]
        lines.insert(1, "largest components of P(z) − z: " + ", ".join(f"{k} {v:.2g}" for k, v in largest))
    _print_result(args, result, lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hzd-drake", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    def command(name: str, func, help_text: str, subject: bool = True) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        if subject:
            _add_subject_arguments(p)
        p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
        p.set_defaults(func=func)
        return p

    command("describe", cmd_describe, "print the model's structure")
    command("model", cmd_model, "write the subject's URDF files").add_argument(
        "--out", default="urdf", help="output folder (default: urdf)"
    )
    p = command("optimize", cmd_optimize, "six-domain HZD gait optimization")
    p.add_argument("--human-data", help="gait CSV (default: the subject's shipped data set)")
    p.add_argument("--solver", choices=("ipopt", "snopt"), default="ipopt")
    p.add_argument("--out", help="gait file to write (default: SUBJECT_gait.json)")
    p.add_argument("--intervals", type=_positive_int, default=8,  # optimize.DEFAULT_INTERVALS
                   help="Hermite-Simpson intervals per domain (default 8; the shipped gaits have 16; "
                        "solved through 2, 4, ... from the seed)")
    p.add_argument("--warm-start", help="start from this gait file (e.g. a coarser mesh's solution; another "
                                        "subject's gait is scaled to this subject)")
    p.add_argument("--library-start", action="store_true",
                   help="start from the shipped gait of the reference subject nearest in stature, scaled to this "
                        "subject: one solve on the final mesh instead of the seed's mesh continuation")
    p.add_argument("--orbit-start", action="store_true",
                   help="with --warm-start: start from its exact closed loop's cycle, not its resample "
                        "(how the shipped gaits were refined to 16 intervals)")
    p.add_argument("--period-bounds", nargs=2, type=_positive_float, metavar=("LOW", "HIGH"),
                   help="stride period × the scaled stride time (default 0.5 2: free; 0.9 1.1 paces it)")
    p.add_argument("--max-torque-jump", type=_positive_float, metavar="NM",
                   help="bound every torque's jump at a domain switch, N·m (default: free)")
    p.add_argument("--max-iterations", type=_positive_int,
                   help="per stage (default 3000; a coarse IPOPT stage tries its long L-BFGS memory for 400 first)")
    p.add_argument("--tolerance", type=_positive_float, default=1e-6)
    p.add_argument("--solver-option", action="append", type=_solver_option, default=[], metavar="NAME=VALUE",
                   help="an option of the solver, by its own name (repeatable; e.g. limited_memory_max_history=20)")
    p.add_argument("--quiet", action="store_true", help="no solver progress output")
    p = command("stability", cmd_stability, "periodic-orbit certificate of a gait")
    p.add_argument("--gait", help="gait file (default: the shipped gait of --subject)")
    p.add_argument("--epsilon", type=_positive_float, help="output-zeroing gain scale ε, s (default: the gait's)")
    p.add_argument("--accuracy", type=_positive_float, default=1e-8, help="integrator accuracy (default 1e-8)")
    p.add_argument("--fd-step", type=_positive_float, default=1e-4, help="central-difference step (default 1e-4)")
    p.add_argument("--newton-steps", type=int, choices=range(0, 11), default=2, metavar="0..10",
                   help="chord-Newton refinement steps of the fixed point (default 2)")
    p.add_argument("--fd-check", action="store_true", help="also a 10x larger step (doubles the cost)")
    p.add_argument("--workers", type=_positive_int, default=os.cpu_count() or 1,
                   help="processes for the Jacobian's cycles (default: one per CPU)")
    p.add_argument("--free-swing-springs", action="store_true",
                   help="leave an unloaded sole's ground spring free (default: held at rest, as the gait NLP holds it)")
    p = command("simulate", cmd_simulate, "closed-loop walking of one subject and controller")
    p.add_argument("--controller", choices=CONTROLLER_MODES, default="sensor",
                   help="the paper's sensor, no-sensor or pd, or impedance (not the paper's: the gait's torque plus PD)")
    p.add_argument("--steps", type=_positive_int, default=8, help="step cycles to walk")
    p.add_argument("--gait", help="gait file (default: the shipped gait of --subject)")
    p.add_argument("--hardware-stub", action="store_true", help="run the controller over LCM")
    phase = p.add_mutually_exclusive_group()
    phase.add_argument("--true-domain", action="store_true",
                       help="diagnostic: give the prosthesis the station's contact-force domain, not its insole tracker's")
    _add_diagnostic_arguments(p, phase)
    p.add_argument("--meshcat-html", help="write a Meshcat animation of the walk to this HTML file")
    p.add_argument("--fault", action="append", type=_fault, default=[], metavar="NAME[=VALUE]",
                   help="inject a fault (repeatable; hzd_drake.faults.FAULTS, e.g. sensor_latency=0.02)")
    _add_config_arguments(p)
    p = command("bench", cmd_bench, "benchmarks: gait solves, controller ticks, realtime factor", subject=False)
    p.add_argument("--skip-trajopt", action="store_true", help="skip the four cold gait solves")
    p.add_argument("--duration", type=_positive_float, default=1.0, help="simulated seconds per closed-loop run")
    p.add_argument("--repeats", type=_positive_int, default=3,
                   help="closed-loop runs per controller; the realtime factor is the best (default 3)")
    p = command("experiment", cmd_experiment, "the main job: both subjects x three controllers, Table I and figures",
                subject=False)
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--cycles", type=_positive_int, help="analysed step cycles per run (default 8, the paper's; --quick: 1)")
    p.add_argument("--quick", action="store_true", help="1 analysed step cycle per run unless --cycles (a smoke test)")
    p.add_argument("--controller", action="append", choices=CONTROLLER_MODES,
                   help="a controller to run (repeatable; default: the paper's three)")
    _add_diagnostic_arguments(p)
    _add_config_arguments(p)
    p = command("robustness", cmd_robustness, "the fault campaign: faults x controllers x subjects", subject=False)
    p.add_argument("--out", default="results", help="output folder for robustness.md/.csv (default: results)")
    p.add_argument("--cycles", type=_positive_int, help="analysed step cycles per run (default 8; --quick: 1)")
    p.add_argument("--fault", action="append", type=_fault, metavar="NAME[=VALUE]",
                   help="a fault to run (repeatable; default: every fault at its documented level)")
    p.add_argument("--controller", action="append", choices=CONTROLLER_MODES,
                   help="a controller to run (repeatable; default: the paper's three)")
    p.add_argument("--subject", action="append", type=int, choices=(1, 2),
                   help="a reference subject to run (repeatable; default: both)")
    p.add_argument("--quick", action="store_true",
                   help="smoke test: subject 1, sensor controller, 3 faults, 1 cycle (plus the baseline)")
    _add_diagnostic_arguments(p)
    _add_config_arguments(p)
    return parser


def _add_config_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller-config", metavar="FILE",
                   help="prosthesis controller gains and weights: an edited copy of hzd_drake/config/controller.yaml "
                        "(default: that file)")
    p.add_argument("--station-config", metavar="FILE",
                   help="sensors, domain trackers and safety layer: an edited copy of hzd_drake/config/sensors.yaml "
                        "(default: that file)")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (CliError, SubjectError, ValueError, OSError) as error:
        print(f"hzd-drake {args.command}: error: {error}", file=sys.stderr)
        return 2
    return 0
