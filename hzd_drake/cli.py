"""The ``hzd-drake`` command line (DESIGN §6). Each subcommand takes ``--json`` and then prints one
JSON object as the last line of standard output; bad input exits non-zero with a clear message."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from hzd_drake.anthropometrics import SOURCES
from hzd_drake.subject import SEXES, Subject, SubjectError, reference_subject


class CliError(Exception):
    """A user error: printed without a traceback, exit status 2."""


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

    paths = write_model(subject_from_args(args), Path(args.out))
    _print_result(args, {"files": [str(p) for p in paths]}, [f"wrote {p}" for p in paths])


def cmd_experiment(args) -> None:
    """The main job. Until closed-loop walking exists it builds, describes and draws both
    reference subjects' models."""
    from hzd_drake.describe import describe
    from hzd_drake.render import render_standing
    from hzd_drake.subject import REFERENCE_SUBJECTS
    from hzd_drake.urdf import write_atomically, write_model

    out = Path(args.out)
    files, figures, subjects = [], [], []
    start = time.perf_counter()
    for number, subject in REFERENCE_SUBJECTS.items():
        print(f"[{time.perf_counter() - start:5.1f} s] subject {number}: model, description, picture", flush=True)
        files += [str(p) for p in write_model(subject, out / "urdf")]
        figures.append(str(render_standing(subject, out / "figures" / f"{subject.name}_model.png")))
        subjects.append(describe(subject))
    summary = out / "subjects.json"
    write_atomically(summary, json.dumps(subjects, indent=2) + "\n")
    lines = [f"  {s['subject']['name']}: {s['total_mass_kg']:.2f} kg, lift {100 * s['dimensions_m']['shoe_lift_m']:.1f} cm"
             for s in subjects]
    lines.append(f"wrote {len(files)} URDF files, {len(figures)} figures and {summary} under {out}/")
    _print_result(args, {"files": files, "figures": figures, "subjects": str(summary)}, lines)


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
    command("experiment", cmd_experiment, "the main job on the shipped defaults", subject=False).add_argument(
        "--out", default="results", help="output folder (default: results)"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (CliError, SubjectError, ValueError) as error:
        print(f"hzd-drake {args.command}: error: {error}", file=sys.stderr)
        return 2
    return 0
