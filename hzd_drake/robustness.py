"""The robustness campaign (issue 8): faults (``hzd_drake.faults``, at their documented levels) ×
prosthesis controllers × reference subjects, each one run of ``experiment.run_case`` (the shipped
gait, 1 settling + N analysed step cycles) with that single fault inserted, plus each subject ×
controller without a fault: the baseline every fault is read against.

Every run is reported on its own — a fall with its time and reason, never averaged with the runs
that walked. The RMSE over the analysed cycles does not exist ("—") for a run that fell before
them, so the whole-run RMSE is given beside it; a fault's effect is only seen for as long as the
run lasted. Fallbacks are controller ticks whose status was not OK (the controller's fault count);
the peak torque is the controller's command (``LOGGED["prosthesis_torque"]``) on the joint closest
to its bound, beside that bound.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hzd_drake.atomic import write_text
from hzd_drake.experiment import CONTROLLERS, LABELS, CaseResult, records_csv, run_case
from hzd_drake.faults import FAULTS, JOINTS, Fault, default_faults, parse_fault
from hzd_drake.model import Model
from hzd_drake.subject import REFERENCE_SUBJECTS

BASELINE = "none"


@dataclass(frozen=True)
class Campaign:
    """What to run: each fault (and the baseline) × controller × subject, ``cycles`` analysed cycles."""

    faults: tuple[Fault, ...] = field(default_factory=default_faults)
    controllers: tuple[str, ...] = CONTROLLERS
    subjects: tuple[int, ...] = tuple(REFERENCE_SUBJECTS)
    cycles: int = 8


QUICK = Campaign(tuple(parse_fault(name) for name in ("load_cell_dropout", "missed_tick", "push")),
                 ("sensor",), (1,), 1)
"""A smoke test: one sensor, one actuation and one plant fault on subject 1, "sensor" controller."""


@dataclass
class Run:
    """One campaign run: the fault (None: baseline), the case and the controller's torque bound."""

    fault: Fault | None
    case: CaseResult
    bound: np.ndarray  # N·m, [knee, ankle]

    def row(self) -> dict:
        """``CaseResult.row`` with the fault, its level, ``fallbacks`` and the peak torque of the
        joint closest to its bound (``peak_torque_nm`` ≤ ``torque_bound_nm`` ⇔ both within)."""
        record = self.case.row()
        peak = np.abs(self.case.walk.logs["prosthesis_torque"][1]).max(axis=1)
        joint = int(np.argmax(peak / self.bound))
        record |= {"fallbacks": record.pop("qp_fallbacks"), "peak_torque_nm": float(peak[joint]),
                   "torque_bound_nm": float(self.bound[joint]), "peak_torque_joint": JOINTS[joint]}
        if not math.isfinite(record["peak_torque_nm"]):
            record["peak_torque_nm"] = None
        fault = {"fault": self.fault.name, "level": self.fault.level_text} if self.fault else {"fault": BASELINE, "level": ""}
        return fault | record


def run_campaign(campaign: Campaign, progress=print, **configs) -> list[Run]:
    """Every run of ``campaign`` (module docstring), the baseline first in each subject × controller;
    ``configs``: :func:`experiment.run_case`'s ``prosthesis_config``, ``station_config`` and its
    diagnostics ``wearer_clock`` and ``support``, and ``thigh_phase``."""
    start, runs = time.perf_counter(), []
    total = len(campaign.subjects) * len(campaign.controllers) * (1 + len(campaign.faults))
    for subject in campaign.subjects:
        bound = Model(REFERENCE_SUBJECTS[subject], subsystem=True).effort_limits()
        for controller in campaign.controllers:
            for fault in (None, *campaign.faults):
                progress(f"[{time.perf_counter() - start:6.1f} s] run {len(runs) + 1}/{total}: fault "
                         f"{fault or BASELINE}")
                case = run_case(subject, controller, cycles=campaign.cycles, progress=progress,
                                faults=() if fault is None else (fault,), **configs)
                runs.append(Run(fault, case, bound))
    return runs


def _number(value, digits: int) -> str:
    return "—" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _line(row: dict) -> str:
    fell = f"yes, t = {row['fall_time_s']:.2f} s: {row['fall_reason']}" if row["fell"] else "no"
    return (f"| {row['fault']} | {row['level']} | {row['subject']} | {LABELS[row['controller']]} "
            f"| {row['cycles']}/{row['cycles_requested']} | {fell} "
            f"| {_number(row['knee_rmse_rad'], 4)} / {_number(row['ankle_rmse_rad'], 4)} "
            f"| {_number(row['run_knee_rmse_rad'], 4)} / {_number(row['run_ankle_rmse_rad'], 4)} "
            f"| {row['fallbacks']} | {_number(row['peak_torque_nm'], 1)} / {row['torque_bound_nm']:.0f} "
            f"({row['peak_torque_joint']}) |")


def table_markdown(runs: list[Run]) -> str:
    """robustness.md: the falls counted (not averaged), one line per run, the faults used."""
    rows = [r.row() for r in runs]
    baseline = [r for r in rows if r["fault"] == BASELINE]
    faults = {str(r.fault): r.fault for r in runs if r.fault}
    onsets = sorted({f.onset_s for f in faults.values()})
    lines = ["# Robustness: faults × controllers × subjects (simulation, issue 8)", "",
             f"{sum(r['fell'] for r in rows)} of {len(rows)} runs fell; without a fault "
             f"{sum(r['fell'] for r in baseline)} of {len(baseline)}. Each run is listed; none is averaged.", ""]
    conditions = sorted({r["condition"] for r in rows if r["condition"] != "paper"})
    if conditions:
        lines += [f"**Diagnostic runs, not the paper's conditions:** {'; '.join(conditions)}.", ""]
    if baseline and all(r["fell"] for r in baseline):
        lines += ["Every baseline run fell too: a fault is seen only for as long as its run lasted.", ""]
    lines += ["Fallback ticks: controller ticks whose status was not OK (QP failed or a sensor rejected: the gait's "
              "torque plus PD, or damping). Peak torque: the controller's command on the joint closest to its bound (a torque fault "
              "applies a held or saturated copy of it).", ""]
    lines += ["| fault | level | subject | controller | cycles | fell | knee / ankle RMSE vs y^d, analysed cycles "
              "(rad) | knee / ankle RMSE, whole run (rad) | fallback ticks | peak \\|commanded τ\\| / bound (N·m) |",
              "|---|---|---|---|---|---|---|---|---|---|", *map(_line, rows), "",
              f"## Faults (onset t = {', '.join(f'{t:g}' for t in onsets)} s where there is one; "
              "`hzd-drake simulate --fault NAME=VALUE`)", "",
              *(f"- `{text}`: {FAULTS[fault.name].effect}" for text, fault in faults.items())]
    return "\n".join(lines) + "\n"


def write_tables(runs: list[Run], out_dir: str | Path) -> list[Path]:
    """robustness.md and robustness.csv (every :meth:`Run.row`) in ``out_dir``, atomically."""
    out = Path(out_dir)
    return [write_text(out / "robustness.md", table_markdown(runs)),
            write_text(out / "robustness.csv", records_csv([r.row() for r in runs]))]
