"""Human walking data and its per-domain Bézier fits α^H (paper §III, "Human Walking Data").

File format (DESIGN.md §6): CSV with ``#`` header lines, then the columns
``gait_cycle_percent, hip_flexion_deg, knee_flexion_deg, ankle_dorsiflexion_deg`` for the
prosthesis-side (right) leg, 0 % at its heel strike, and optionally
``contra_hip_flexion_deg, contra_knee_flexion_deg, contra_ankle_dorsiflexion_deg`` for the other
leg at the same instants. Without them the left leg is the right leg half a cycle later. Extra
columns are ignored. Angles are degrees in the file and radians everywhere after loading.

Mapping onto the model's paper-named joint coordinates (:data:`JOINT_MAP`)::

    model coordinate        data column                      sign
    theta_lh  left hip      contra_hip_flexion_deg           +1
    theta_lk  left knee     contra_knee_flexion_deg          +1
    theta_la  left ankle    contra_ankle_dorsiflexion_deg    +1
    theta_rh  right hip     hip_flexion_deg                  +1
    theta_pk  prosth. knee  knee_flexion_deg                 +1
    theta_pa  prosth. ankle ankle_dorsiflexion_deg           +1

All signs are +1 because the model's joint axes make hip flexion, knee flexion and ankle
dorsiflexion positive (DESIGN.md §7); the sign stays in the table so a model that differs
changes one number.

Domain split (paper §III, after Perry & Burnfield 2010): 12/19/19/12/19/19 % of the cycle for
rhs, rts, rhl, lhs, lts, lhl. There is no impact between ts and hl, so rts+rhl share one Bézier
and lts+lhl share one: four fit segments. The first sample is appended again at 100 % so the
fits close the cycle ("we included the first data point again at the end").
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from hzd_drake.atomic import save_figure
from hzd_drake.bezier import Bezier, fit


class HumanDataError(ValueError):
    """A human-data file is missing, malformed or implausible."""


JOINTS = ("theta_lh", "theta_lk", "theta_la", "theta_rh", "theta_pk", "theta_pa")

JOINT_MAP = {
    "theta_lh": ("contra_hip_flexion_deg", +1.0),
    "theta_lk": ("contra_knee_flexion_deg", +1.0),
    "theta_la": ("contra_ankle_dorsiflexion_deg", +1.0),
    "theta_rh": ("hip_flexion_deg", +1.0),
    "theta_pk": ("knee_flexion_deg", +1.0),
    "theta_pa": ("ankle_dorsiflexion_deg", +1.0),
}

PERCENT_COLUMN = "gait_cycle_percent"
IPSI_COLUMNS = ("hip_flexion_deg", "knee_flexion_deg", "ankle_dorsiflexion_deg")
CONTRA_COLUMNS = tuple("contra_" + c for c in IPSI_COLUMNS)

# A cycle sampled coarser than 5 % cannot resolve the 12 % double-support domains.
MIN_SAMPLES = 21
# Largest |angle| of a real sagittal joint angle in degrees; all |values| below ~π means radians.
MAX_ABS_DEG = 180.0
RADIANS_SUSPECT_DEG = 3.2
_PERCENT_TOL = 1e-6

SHIPPED_FILES = {
    "winter_average": "gait_winter_average.csv",
    "opensim_subject01": "gait_opensim_subject01_right.csv",
    "opensim_subject01_left": "gait_opensim_subject01_left.csv",  # the same trial's left-leg stride
}
# "For each of our subjects, we selected a data set obtained with subjects with similar height
# and mass" (paper §III); see shared/data/README.md.
SUBJECT_DATASETS = {1: "winter_average", 2: "opensim_subject01"}


@dataclass(frozen=True)
class HumanData:
    """One gait cycle: ``percent`` (N,) from right heel strike and joint angles in radians."""

    name: str
    percent: np.ndarray
    angles: dict[str, np.ndarray]
    measured_left_leg: bool  # False: left leg = right leg shifted by 50 %

    def matrix(self) -> np.ndarray:
        """Angles as a (6, N) array, rows in :data:`JOINTS` order."""
        return np.vstack([self.angles[j] for j in JOINTS])


# --------------------------------------------------------------------------- loading


def load_human_data(path: str | os.PathLike) -> HumanData:
    """Load and validate a human-data CSV file."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise HumanDataError(f"cannot read human-data file {path}: {error}") from error
    return parse_human_data(text, name=path.stem)


def shipped_data(name: str) -> HumanData:
    """A data set shipped in ``hzd_drake/data`` (keys of :data:`SHIPPED_FILES`)."""
    if name not in SHIPPED_FILES:
        raise HumanDataError(f"unknown data set {name!r}; shipped: {sorted(SHIPPED_FILES)}")
    text = resources.files("hzd_drake").joinpath("data").joinpath(SHIPPED_FILES[name]).read_text()
    return parse_human_data(text, name=name)


def subject_data(subject: int) -> HumanData:
    """The data set the paper's reference subject 1 or 2 is fitted to."""
    if subject not in SUBJECT_DATASETS:
        raise HumanDataError(f"no data set for subject {subject}; known: {sorted(SUBJECT_DATASETS)}")
    return shipped_data(SUBJECT_DATASETS[subject])


def parse_human_data(text: str, name: str) -> HumanData:
    """Parse the CSV text of a human-data file; ``name`` labels errors and plots."""
    columns = _read_columns(text, name)
    percent = columns[PERCENT_COLUMN]
    _check_percent(percent, name)
    for column, values in columns.items():
        if column != PERCENT_COLUMN:
            _check_degrees(values, column, name)
    measured_left = CONTRA_COLUMNS[0] in columns
    if not measured_left:
        for contra, ipsi in zip(CONTRA_COLUMNS, IPSI_COLUMNS):
            columns[contra] = _shift_half_cycle(percent, columns[ipsi])
    angles = {j: sign * np.radians(columns[col]) for j, (col, sign) in JOINT_MAP.items()}
    return HumanData(name, percent, angles, measured_left)


def _read_columns(text: str, name: str) -> dict[str, np.ndarray]:
    """The percent and angle columns as float arrays; other columns are ignored unparsed."""
    lines = [line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise HumanDataError(f"{name}: no header line and no data")
    rows = list(csv.reader(io.StringIO("\n".join(lines))))
    header = [h.strip() for h in rows[0]]
    missing = [c for c in (PERCENT_COLUMN, *IPSI_COLUMNS) if c not in header]
    if missing and all(_is_number(h) for h in header):
        raise HumanDataError(f"{name}: the first line that is not a '#' comment must be the column header "
                             f"({', '.join((PERCENT_COLUMN, *IPSI_COLUMNS))}), got numbers {rows[0]}")
    if missing:
        raise HumanDataError(f"{name}: missing required column(s) {missing}")
    duplicated = sorted({c for c in header if header.count(c) > 1} & {PERCENT_COLUMN, *IPSI_COLUMNS, *CONTRA_COLUMNS})
    if duplicated:
        raise HumanDataError(f"{name}: column(s) {duplicated} appear more than once in the header")
    present_contra = [c for c in CONTRA_COLUMNS if c in header]
    if present_contra and len(present_contra) != len(CONTRA_COLUMNS):
        absent = [c for c in CONTRA_COLUMNS if c not in header]
        raise HumanDataError(f"{name}: has {present_contra} but is missing column(s) {absent}")
    wanted = (PERCENT_COLUMN, *IPSI_COLUMNS, *present_contra)
    data = rows[1:]
    if len(data) < MIN_SAMPLES:
        raise HumanDataError(f"{name}: too few samples ({len(data)}); need at least {MIN_SAMPLES}")
    for number, row in enumerate(data, start=1):
        if len(row) != len(header):
            raise HumanDataError(
                f"{name}: data row {number} has {len(row)} fields, header has {len(header)}"
            )
    return {c: _parse_column(data, header.index(c), c, name) for c in wanted}


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _parse_column(rows: list[list[str]], index: int, column: str, name: str) -> np.ndarray:
    for number, row in enumerate(rows, start=1):
        if not _is_number(row[index]):
            raise HumanDataError(f"{name}: column {column!r} has a non-numeric value {row[index]!r} "
                                 f"at data row {number}")
    values = np.array([float(row[index]) for row in rows])
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise HumanDataError(
            f"{name}: column {column!r} has NaN/inf value(s) at data row(s) {(bad + 1).tolist()}"
        )
    return values


def _check_percent(percent: np.ndarray, name: str) -> None:
    steps = np.diff(percent)
    if np.any(steps <= 0):
        row = int(np.argmax(steps <= 0)) + 2
        raise HumanDataError(
            f"{name}: {PERCENT_COLUMN} is not strictly increasing "
            f"(data row {row}: {percent[row - 1]} after {percent[row - 2]})"
        )
    if abs(percent[0]) > _PERCENT_TOL or abs(percent[-1] - 100.0) > _PERCENT_TOL:
        raise HumanDataError(
            f"{name}: {PERCENT_COLUMN} must run from 0 to 100, got {percent[0]} to {percent[-1]}"
        )


def _check_degrees(values: np.ndarray, column: str, name: str) -> None:
    peak = np.max(np.abs(values))
    if peak > MAX_ABS_DEG:
        raise HumanDataError(
            f"{name}: column {column!r} reaches {peak:.1f}, implausible for an angle in degrees"
        )
    if peak < RADIANS_SUSPECT_DEG:
        raise HumanDataError(
            f"{name}: column {column!r} never exceeds {peak:.3f} in magnitude; it looks like "
            f"radians, but the file format requires degrees"
        )


def _shift_half_cycle(percent: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The same curve 50 % later: left(p) = right(p − 50), periodic in 100 %."""
    return np.interp(np.mod(percent - 50.0, 100.0), percent, values)


# --------------------------------------------------------------------------- domains


DOMAIN_PERCENT = {
    "rhs": (0.0, 12.0),
    "rts": (12.0, 31.0),
    "rhl": (31.0, 50.0),
    "lhs": (50.0, 62.0),
    "lts": (62.0, 81.0),
    "lhl": (81.0, 100.0),
}


@dataclass(frozen=True)
class Segment:
    """A stretch of the cycle fitted by one Bézier; τ = (percent − start)/(end − start)."""

    name: str
    domains: tuple[str, ...]

    @property
    def start_pct(self) -> float:
        return DOMAIN_PERCENT[self.domains[0]][0]

    @property
    def end_pct(self) -> float:
        return DOMAIN_PERCENT[self.domains[-1]][1]

    def tau(self, percent):
        return (np.asarray(percent, dtype=float) - self.start_pct) / (self.end_pct - self.start_pct)

    def percent(self, tau):
        return self.start_pct + np.asarray(tau, dtype=float) * (self.end_pct - self.start_pct)


SEGMENTS = {
    s.name: s
    for s in (
        Segment("rhs", ("rhs",)),
        Segment("rts_rhl", ("rts", "rhl")),
        Segment("lhs", ("lhs",)),
        Segment("lts_lhl", ("lts", "lhl")),
    )
}


def domain_segment(domain: str) -> tuple[Segment, tuple[float, float]]:
    """The segment whose Bézier covers ``domain`` and the τ sub-range it covers."""
    for segment in SEGMENTS.values():
        if domain in segment.domains:
            start, end = DOMAIN_PERCENT[domain]
            return segment, (float(segment.tau(start)), float(segment.tau(end)))
    raise KeyError(f"unknown domain {domain!r}; domains: {list(DOMAIN_PERCENT)}")


# --------------------------------------------------------------------------- fitting


@dataclass(frozen=True)
class SegmentFit:
    """α^H of one segment (rows in :data:`JOINTS` order, radians) and the samples it fits."""

    segment: Segment
    bezier: Bezier
    percent: np.ndarray  # (n,) sample percents, including the appended closing sample
    targets: np.ndarray  # (6, n) radians

    @property
    def alpha(self) -> np.ndarray:
        return self.bezier.alpha

    def at_percent(self, percent) -> np.ndarray:
        return self.bezier.value(self.segment.tau(percent))

    @property
    def residuals(self) -> np.ndarray:
        return self.at_percent(self.percent) - self.targets

    @property
    def rmse(self) -> np.ndarray:
        """Per-joint RMSE over the segment's samples, radians, shape (6,)."""
        return np.sqrt(np.mean(self.residuals**2, axis=1))


def segment_samples(data: HumanData, segment: Segment) -> tuple[np.ndarray, np.ndarray]:
    """Samples (percent (n,), angles (6, n)) inside the segment, both ends included.

    The last segment ends on the first sample repeated at 100 % (paper §III); a measured 100 %
    sample is replaced by it, since the stride's own end value does not close the cycle.
    """
    p, angles = data.percent, data.matrix()
    inside = (p >= segment.start_pct - _PERCENT_TOL) & (p <= segment.end_pct + _PERCENT_TOL)
    if segment.end_pct < 100.0:
        return p[inside], angles[:, inside]
    inside &= p < 100.0 - _PERCENT_TOL
    return np.append(p[inside], 100.0), np.column_stack([angles[:, inside], angles[:, 0]])


def fit_domains(data: HumanData, degree: int = 5) -> dict[str, SegmentFit]:
    """Least-squares Bézier fit of all six joints per segment, keyed by segment name in cycle
    order (paper §III: MATLAB ``fit`` per domain, one Bézier across ts+hl)."""
    fits = {}
    for segment in SEGMENTS.values():
        percent, targets = segment_samples(data, segment)
        if percent.size < degree + 1:
            raise HumanDataError(
                f"{data.name}: segment {segment.name} ({segment.start_pct:g}-{segment.end_pct:g} %) "
                f"has {percent.size} samples, too few for a degree-{degree} Bézier"
            )
        alpha = fit(segment.tau(percent), targets, degree)
        fits[segment.name] = SegmentFit(segment, Bezier(alpha), percent, targets)
    return fits


def domain_fit(fits: dict[str, SegmentFit], domain: str) -> tuple[SegmentFit, tuple[float, float]]:
    """The fit whose Bézier covers ``domain`` and the τ sub-range of it the domain uses."""
    segment, tau_range = domain_segment(domain)
    return fits[segment.name], tau_range


def pooled_rmse(fits: dict[str, SegmentFit]) -> np.ndarray:
    """Per-joint RMSE over all fitted samples of the cycle, radians, shape (6,)."""
    residuals = np.hstack([f.residuals for f in fits.values()])
    return np.sqrt(np.mean(residuals**2, axis=1))


# --------------------------------------------------------------------------- plotting

_PANEL_TITLES = {
    "theta_lh": "left hip flexion θ_lh",
    "theta_lk": "left knee flexion θ_lk",
    "theta_la": "left ankle dorsiflexion θ_la",
    "theta_rh": "right hip flexion θ_rh",
    "theta_pk": "prosthesis knee flexion θ_pk",
    "theta_pa": "prosthesis ankle dorsiflexion θ_pa",
}
_SEGMENT_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")


def plot_fits(data: HumanData, fits: dict[str, SegmentFit], path: str | os.PathLike) -> list[Path]:
    """Data vs per-segment Bézier fits, one panel per joint, domains shaded and labelled.

    Writes ``path`` (format from its suffix); a ``.pdf`` also gets a ``.png`` beside it.
    Returns the written paths.
    """
    path = Path(path)
    figure = _fits_figure(data, fits)
    targets = [path] + ([path.with_suffix(".png")] if path.suffix.lower() == ".pdf" else [])
    for target in targets:
        save_figure(figure, target, dpi=130)
    return targets


def _fits_figure(data: HumanData, fits: dict[str, SegmentFit]) -> Figure:
    figure = Figure(figsize=(14, 7.5), layout="constrained")
    axes = figure.subplots(2, 3, sharex=True)
    degree = next(iter(fits.values())).bezier.degree
    rmse_deg = np.degrees(pooled_rmse(fits))
    for index, (ax, joint) in enumerate(zip(axes.flat, JOINTS)):
        _shade_domains(ax, label=index < 3)
        ax.plot(data.percent, np.degrees(data.angles[joint]), ".", color="0.35", ms=3.5,
                label="data")
        for color, fit_ in zip(_SEGMENT_COLORS, fits.values()):
            s = fit_.segment
            p = np.linspace(s.start_pct, s.end_pct, 200)
            ax.plot(p, np.degrees(fit_.at_percent(p)[index]), color=color, lw=2,
                    label=f"Bézier {s.name} ({s.start_pct:g}–{s.end_pct:g} %)")
        ax.plot(100.0, np.degrees(data.angles[joint][0]), "k*", ms=9,
                label="first sample repeated at 100 %")
        ax.set_title(f"{_PANEL_TITLES[joint]}   (RMSE {rmse_deg[index]:.2f}°)", fontsize=10,
                     pad=16 if index < 3 else 6)  # room for the domain labels above row 1
        ax.set_xlim(0, 100)
        ax.grid(alpha=0.3)
        if index % 3 == 0:
            ax.set_ylabel("angle [deg]")
        if index >= 3:
            ax.set_xlabel("gait cycle [%]  (0 % = right / prosthesis heel strike)")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    handles += [Line2D([], [], color="0.5", lw=1), Line2D([], [], color="0.5", lw=1, ls="--")]
    labels += ["new Bézier (impact)", "domain boundary, same Bézier"]
    figure.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=9)
    source = "measured left leg" if data.measured_left_leg else "left leg = right leg shifted 50 %"
    figure.suptitle(f"Human walking data '{data.name}' ({source}): degree-{degree} Bézier fits "
                    "per domain (paper §III)")
    return figure


def _shade_domains(ax, label: bool) -> None:
    """Alternate shading per domain; solid lines at Bézier breaks, dashed at ts→hl (no break)."""
    breaks = {s.start_pct for s in SEGMENTS.values()} | {100.0}
    for number, (domain, (start, end)) in enumerate(DOMAIN_PERCENT.items()):
        ax.axvspan(start, end, color="0.93" if number % 2 else "white", zorder=0)
        if start > 0:
            ax.axvline(start, color="0.5", lw=1, ls="-" if start in breaks else "--", zorder=1)
        if label:
            ax.text((start + end) / 2, 1.01, domain, transform=ax.get_xaxis_transform(),
                    ha="center", va="bottom", fontsize=9, fontweight="bold")
