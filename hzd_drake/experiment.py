"""The experiment of paper §V: each reference subject walks with each of the three prosthesis
controllers ("sensor", "no-sensor", "pd") in closed loop; every run is split into step cycles,
and the cycles after the settling ones give the tracking RMSE of Table I and Figs. 5–6.

Step cycle: from one entry of the *true* domain (contact-based, ``logs["true_domain"]``) into
rhs — the prosthesis heel strike, 0 % of the human data — to the next after a left heel strike
(§II, Fig. 2; :func:`cycle_starts`); a run that starts in rhs counts its first sample as an entry.
A run that falls is reported as fallen with its reason and time; whatever it walked before the
fall is analysed as it is, never dropped or averaged with the runs that walked.
"""

from __future__ import annotations

import csv
import io
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hzd_drake import human_data as hd
from hzd_drake import ports
from hzd_drake.atomic import write_text
from hzd_drake.closed_loop import (PROSTHESIS_JOINTS, WalkResult, build_closed_loop, condition_label, prosthesis_errors,
                                   simulate, windowed_rmse)
from hzd_drake.controllers.safety import Status
from hzd_drake.gait import load_shipped_gait
from hzd_drake.subject import REFERENCE_SUBJECTS

CONTROLLERS = ("sensor", "no-sensor", "pd")
"""The paper's three, the experiment's default."""
LABELS = {"sensor": "Sensor", "no-sensor": "No Sensor", "pd": "PD Control", "impedance": "Impedance (not the paper's)"}
"""Every controller mode's name in tables and figures, in their row order."""
PAPER_SENSOR_RMSE = {1: (0.0228, 0.0179), 2: (0.0230, 0.0150)}
"""Paper Table I, "Sensor" row (AMPRO3 hardware): subject → (knee, ankle) RMSE in rad."""
MARGIN_PERIODS = 0.3
"""Simulated beyond (settle + cycles) gait periods, so that the last analysed cycle's closing
rhs entry is seen when the walk is a little slower than the gait."""


@dataclass(frozen=True)
class Cycle:
    """One step cycle [start, end): ``complete`` when ``end`` is the next rhs entry, otherwise the
    run stopped (fall, or the end of the simulation) at ``end``."""

    start: float
    end: float
    complete: bool


def cycle_starts(t: np.ndarray, true_domain: np.ndarray) -> np.ndarray:
    """Times at which a step cycle starts: entries of the true domain into rhs (module
    docstring), each after a left heel strike (lhs or lts visited) since the previous start —
    a right heel that bounces (rhs → lhl → rhs) does not start a new cycle."""
    rhs, left = ports.DOMAIN_NAMES.index("rhs"), [ports.DOMAIN_NAMES.index(d) for d in ("lhs", "lts")]
    d = np.asarray(true_domain).astype(int)
    starts, stepped = ([0], False) if d[0] == rhs else ([], True)
    for k in range(1, d.size):
        stepped |= d[k] in left
        if d[k] == rhs and d[k - 1] != rhs and stepped:
            starts.append(k)
            stepped = False
    return np.asarray(t)[starts]


def analysed_cycles(starts: np.ndarray, end: float, settle: int, cycles: int) -> list[Cycle]:
    """The up to ``cycles`` cycles after the first ``settle`` ones, given the cycle start times and
    the time the run ended."""
    bounds = list(starts) + [end]
    return [Cycle(float(bounds[k]), float(bounds[k + 1]), k + 1 < len(starts))
            for k in range(settle, min(settle + cycles, len(starts)))]


def stride_fraction(t: np.ndarray, cycles: list[Cycle], period: float) -> np.ndarray:
    """Per sample, the fraction s ∈ [0, 1) of its step cycle: s = (t − start)/(end − start) in a
    complete cycle, (t − start)/``period`` (the gait's stride time) in one the run cut short;
    NaN outside the cycles and where the cut-short cycle outlasts ``period``."""
    s = np.full(np.shape(t), np.nan)
    for c in cycles:
        inside = (t >= c.start) & (t < c.end)
        s[inside] = (t[inside] - c.start) / ((c.end - c.start) if c.complete else period)
    s[s >= 1.0] = np.nan
    return s


def human_prosthesis_angles(fits: dict[str, hd.SegmentFit], percent: np.ndarray) -> np.ndarray:
    """(2, n): θ_pk, θ_pa of the human-data Bézier fits α^H (§III) at the cycle ``percent``
    (NaN where percent is NaN)."""
    percent = np.asarray(percent, float)
    rows = [hd.JOINTS.index(name) for name in PROSTHESIS_JOINTS]
    out = np.full((len(rows), percent.size), np.nan)
    for fit in fits.values():
        inside = (percent >= fit.segment.start_pct) & (percent <= fit.segment.end_pct)
        if inside.any():
            out[:, inside] = fit.at_percent(percent[inside])[rows]
    return out


def controller_ticks_not_ok(t: np.ndarray, status: np.ndarray, period: float) -> int:
    """Controller ticks (every ``period`` s from 0) whose ``qp_status`` is not OK: fallbacks to PD
    or damping. The status is held between ticks, so it is read half a period after each."""
    ticks = np.arange(0.0, t[-1] - period / 2, period) + period / 2
    index = np.searchsorted(t, ticks)
    return int(np.sum(np.asarray(status)[index] != Status.OK))


@dataclass
class Tracking:
    """Prosthesis joints θ_pk, θ_pa (rows) at every logged time ``t``: actual (from the state),
    desired y^d (NaN where not an output, ``closed_loop.prosthesis_errors``), their rates, the
    stride fraction (:func:`stride_fraction`) and the human-data fits at it."""

    t: np.ndarray
    actual: np.ndarray
    actual_rate: np.ndarray
    desired: np.ndarray
    desired_rate: np.ndarray
    fraction: np.ndarray
    human: np.ndarray


@dataclass
class CaseResult:
    """One subject × controller run (paper §V) and its metrics over the analysed cycles."""

    subject: int
    controller: str
    gait_label: str
    period: float
    cycles_requested: int
    settle_cycles: int
    walk: WalkResult
    cycles: list[Cycle]
    tracking: Tracking
    knee_rmse_rad: float
    ankle_rmse_rad: float
    knee_human_rmse_rad: float
    ankle_human_rmse_rad: float
    qp_fallbacks: int
    peak_torque_nm: float
    condition: str = ""  # "" for the paper's; else what the diagnostics changed (:func:`condition_label`)

    @property
    def completed_cycles(self) -> int:
        return sum(c.complete for c in self.cycles)

    @property
    def fell(self) -> bool:
        return self.walk.fell

    @property
    def fall_note(self) -> str:
        """'' when the run did not fall, else "fell at t = … s" (+ "before the analysed cycles")."""
        if not self.fell:
            return ""
        return f"fell at t = {self.walk.sim_time:.2f} s" + ("" if self.cycles else ", before the analysed cycles")

    def _support(self) -> dict:
        """The handrail's RMS force per axis over the whole run (N; None without one)."""
        rms = self.walk.extra.get("support", {}).get("rms", [None, None])
        return {"support_rms_x_n": rms[0], "support_rms_z_n": rms[1]}

    def row(self) -> dict:
        """The run as one flat record (runs.csv, ``hzd-drake experiment --json``); None for a value
        that does not exist (NaN RMSE, no fall time)."""
        record = {
            "subject": self.subject, "controller": self.controller, "gait": self.gait_label,
            "cycles": self.completed_cycles, "cycles_requested": self.cycles_requested,
            "settle_cycles": self.settle_cycles, "fell": self.fell, "fall_time_s": self.walk.sim_time if self.fell else None,
            "fall_reason": self.walk.fall_reason, "knee_rmse_rad": self.knee_rmse_rad,
            "ankle_rmse_rad": self.ankle_rmse_rad, "knee_human_rmse_rad": self.knee_human_rmse_rad,
            "ankle_human_rmse_rad": self.ankle_human_rmse_rad, "run_knee_rmse_rad": self.walk.knee_rmse_rad,
            "run_ankle_rmse_rad": self.walk.ankle_rmse_rad, "qp_fallbacks": self.qp_fallbacks,
            "peak_torque_nm": self.peak_torque_nm, "sim_time_s": self.walk.sim_time,
            "realtime_factor": self.walk.realtime_factor, "condition": self.condition or "paper",
            **self._support(),
        }
        return {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in record.items()}


def run_case(subject_number: int, controller: str, gait=None, cycles: int = 8, settle_cycles: int = 1,
             progress=print, faults=(), prosthesis_config=None, station_config=None, wearer_clock: bool = False,
             thigh_phase: bool = False, support=None) -> CaseResult:
    """Walk reference subject ``subject_number`` with ``controller`` for (settle_cycles + cycles)
    gait periods + a margin (``gait``: default the shipped gait) and analyse the ``cycles`` cycles
    after the settling ones (module docstring), with ``faults`` (``faults.Fault``) inserted and
    the controller and station configurations given (default: the shipped files).
    ``wearer_clock`` and ``support`` (a ``support.SupportConfig``) are the diagnostics of
    ``build_closed_loop``, ``thigh_phase`` its device phase from the thigh IMU; the result names
    them (``CaseResult.condition``).

    Over those cycles: knee/ankle RMSE (rad) of actual vs desired y^d (paper Table I) and vs the
    subject's human-data fits α^H at each sample's stride fraction (:func:`stride_fraction`: time
    from the cycle's rhs entry over the cycle's duration). Over the whole run, settling included:
    QP fallback ticks and peak |prosthesis torque|. NaN RMSE when no cycle was analysed."""
    gait, label = (load_shipped_gait(subject_number), "shipped gait") if gait is None else (gait, "given gait")
    period = float(sum(gait.duration.values()))
    loop = build_closed_loop(REFERENCE_SUBJECTS[subject_number], gait, controller, faults=faults,
                             prosthesis_config=prosthesis_config, station_config=station_config,
                             wearer_clock=wearer_clock, thigh_phase=thigh_phase, support=support)
    duration = (settle_cycles + cycles + MARGIN_PERIODS) * period
    progress(f"  subject {subject_number}, {LABELS[controller]}: simulating {duration:.2f} s "
             f"({settle_cycles} settling + {cycles} analysed cycles of {period:.3f} s)")
    walk = simulate(loop, duration)
    t_domain, domain = walk.logs["true_domain"]
    chosen = analysed_cycles(cycle_starts(t_domain, domain[0]), walk.sim_time, settle_cycles, cycles)
    tracking = _tracking(loop, walk.logs, chosen, period, hd.fit_domains(hd.subject_data(subject_number)))
    window = (chosen[0].start, chosen[-1].end) if chosen else (0.0, 0.0)
    knee, ankle = windowed_rmse(tracking.t, tracking.actual - tracking.desired, window)
    knee_h, ankle_h = windowed_rmse(tracking.t, tracking.actual - tracking.human, window)
    t_status, status = walk.logs["qp_status"]
    result = CaseResult(
        subject_number, controller, label, period, cycles, settle_cycles, walk, chosen, tracking, knee, ankle,
        knee_h, ankle_h, controller_ticks_not_ok(t_status, status[0], loop.prosthesis.period),
        float(np.abs(walk.logs["prosthesis_torque"][1]).max()), condition_label(wearer_clock, support, thigh_phase))
    progress(f"    {result.completed_cycles}/{cycles} cycles"
             + (f", FELL at t = {walk.sim_time:.2f} s: {walk.fall_reason}" if walk.fell else ", no fall")
             + f"; RMSE knee {knee:.4f}, ankle {ankle:.4f} rad; realtime factor {walk.realtime_factor:.2f}")
    return result


def _tracking(loop, logs, cycles: list[Cycle], period: float, fits) -> Tracking:
    t, error, error_rate = prosthesis_errors(loop, logs)
    x = logs["state"][1]
    joints = [loop.model.index(name) for name in PROSTHESIS_JOINTS]
    actual, rate = x[joints], x[[loop.model.num_positions + j for j in joints]]
    fraction = stride_fraction(t, cycles, period)
    return Tracking(t, actual, rate, actual - error, rate - error_rate, fraction,
                    human_prosthesis_angles(fits, 100.0 * fraction))


# -- Table I ---------------------------------------------------------------------------------------
def _rad(value: float) -> str:
    return f"{value:.4f}" if math.isfinite(value) else "—"


def _cell(value: float, case: CaseResult) -> str:
    return _rad(value) + (f" ({case.fall_note})" if case.fell else "")


def _controllers(cases: list[CaseResult]) -> list[str]:
    """The controllers that ran, in ``LABELS`` order: the rows of Table I."""
    ran = {c.controller for c in cases}
    return [c for c in LABELS if c in ran]


def table_markdown(cases: list[CaseResult]) -> str:
    """Paper Table I (rows: controllers; columns: knee, ankle RMSE per subject) from the runs,
    the paper's hardware "Sensor" row for reference, then one line per run."""
    subjects = sorted({c.subject for c in cases})
    by = {(c.subject, c.controller): c for c in cases}
    head = [f"Knee RMSE (rad), subject {s}" for s in subjects] + [f"Ankle RMSE (rad), subject {s}" for s in subjects]
    controllers = _controllers(cases)
    count = lambda n, noun: f"{n} {noun}" + ("s" if n != 1 else "")
    lines = [f"# Table I: tracking RMSE of {count(len(controllers), 'controller')} for {count(len(subjects), 'subject')} "
             "(simulation, paper §V)", ""]
    conditions = sorted({c.condition for c in cases if c.condition})
    if conditions:
        lines += [f"**Diagnostic runs, not the paper's experiment:** {'; '.join(conditions)}.", ""]
    lines += ["| controller | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    for controller in controllers:
        runs = [by.get((s, controller)) for s in subjects]
        cells = [_cell(r.knee_rmse_rad, r) if r else "" for r in runs] + [_cell(r.ankle_rmse_rad, r) if r else "" for r in runs]
        lines.append(f"| {LABELS[controller]} | " + " | ".join(cells) + " |")
    paper = [f"{PAPER_SENSOR_RMSE[s][j]:.4f}" if s in PAPER_SENSOR_RMSE else "" for j in (0, 1) for s in subjects]
    lines += ["| Sensor, paper (AMPRO3 hardware) | " + " | ".join(paper) + " |", "",
              "RMSE of the prosthesis joints against the desired trajectory y^d, over the analysed step cycles "
              "(after the settling ones). \"fell\": the run fell; its RMSE covers what it walked.", "",
              "## Runs", "",
              "| subject | controller | gait | cycles | fell | knee / ankle RMSE vs human data (rad) "
              "| whole run, settling included: knee / ankle RMSE vs y^d (rad) | QP fallback ticks "
              "| peak torque (N·m) | realtime factor |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for c in cases:
        fell = f"yes, t = {c.walk.sim_time:.2f} s: {c.walk.fall_reason}" if c.fell else "no"
        lines.append(f"| {c.subject} | {LABELS[c.controller]} | {c.gait_label} | {c.completed_cycles}/{c.cycles_requested} "
                     f"| {fell} | {_rad(c.knee_human_rmse_rad)} / {_rad(c.ankle_human_rmse_rad)} "
                     f"| {_rad(c.walk.knee_rmse_rad)} / {_rad(c.walk.ankle_rmse_rad)} | {c.qp_fallbacks} "
                     f"| {c.peak_torque_nm:.1f} | {c.walk.realtime_factor:.2f} |")
    return "\n".join(lines) + "\n"


def table_csv(cases: list[CaseResult]) -> str:
    """Table I as CSV: one row per controller (and the paper's reference row), columns the
    runs' condition ("paper", or the diagnostics, ``CaseResult.condition``), knee/ankle RMSE,
    completed cycles and fall time per subject (empty: none)."""
    subjects = sorted({c.subject for c in cases})
    by = {(c.subject, c.controller): c for c in cases}
    fields = [f"{m}_subject{s}" for m in ("knee_rmse_rad", "ankle_rmse_rad", "cycles", "fall_time_s") for s in subjects]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, ["controller", "condition", *fields], lineterminator="\n")
    writer.writeheader()
    for controller in _controllers(cases):
        row = {"controller": controller,
               "condition": "; ".join(sorted({c.condition or "paper" for c in cases if c.controller == controller}))}
        for s in subjects:
            case = by.get((s, controller))
            if case:
                record = case.row()
                row |= {f"{m}_subject{s}": record[m] for m in ("knee_rmse_rad", "ankle_rmse_rad", "cycles", "fall_time_s")}
        writer.writerow(row)
    writer.writerow({"controller": "sensor (paper, hardware)", "condition": "paper",
                     **{f"knee_rmse_rad_subject{s}": PAPER_SENSOR_RMSE[s][0] for s in subjects if s in PAPER_SENSOR_RMSE},
                     **{f"ankle_rmse_rad_subject{s}": PAPER_SENSOR_RMSE[s][1] for s in subjects if s in PAPER_SENSOR_RMSE}})
    return buffer.getvalue()


def runs_csv(cases: list[CaseResult]) -> str:
    """Every run's :meth:`CaseResult.row` as CSV."""
    return records_csv([c.row() for c in cases])


def records_csv(records: list[dict]) -> str:
    """Flat records with the same keys as CSV, one row each (None: an empty cell)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, list(records[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(records)
    return buffer.getvalue()


def write_tables(cases: list[CaseResult], out_dir: str | Path) -> list[Path]:
    """table_I.md, table_I.csv and runs.csv in ``out_dir`` (atomic writes)."""
    out = Path(out_dir)
    return [write_text(out / "table_I.md", table_markdown(cases)), write_text(out / "table_I.csv", table_csv(cases)),
            write_text(out / "runs.csv", runs_csv(cases))]


@dataclass
class ExperimentResult:
    cases: list[CaseResult]
    files: list[Path]

    def rows(self) -> list[dict]:
        return [c.row() for c in self.cases]


def run_experiment(out_dir: str | Path, subjects=(1, 2), controllers=CONTROLLERS, cycles: int = 8,
                   progress=print, gaits: dict | None = None, **configs) -> ExperimentResult:
    """The six runs of paper §V (:func:`run_case`; ``gaits``: subject → gait, default each
    subject's shipped gait; ``configs``: its ``prosthesis_config`` and ``station_config``), then
    Table I (:func:`write_tables`) and Figs. 5–6 (``experiment_figures``) in ``out_dir``."""
    from hzd_drake.experiment_figures import write_figures

    start = time.perf_counter()
    cases = []
    for subject in subjects:
        for controller in controllers:
            progress(f"[{time.perf_counter() - start:6.1f} s] run {len(cases) + 1}/{len(subjects) * len(controllers)}")
            cases.append(run_case(subject, controller, (gaits or {}).get(subject), cycles=cycles, progress=progress,
                                  **configs))
    progress(f"[{time.perf_counter() - start:6.1f} s] Table I and figures")
    return ExperimentResult(cases, write_tables(cases, out_dir) + write_figures(cases, out_dir))
