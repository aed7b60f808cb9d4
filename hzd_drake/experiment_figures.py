"""Figures of the experiment (paper §V), each as PNG and PDF (matplotlib ``Figure`` objects, no
pyplot or GUI backend; PNG rendered by Agg; atomic writes): Fig. 5, phase portraits of the prosthesis knee and ankle over the analysed step cycles;
Fig. 6a, the ground forces on the prosthesis over one step of the force-sensing controller; Fig. 6b,
the mean knee and ankle over the stride against the desired trajectory and the human data.

A run that fell is drawn as far as it went, with "fell at t = …" in its panel titles; one that
fell before its first analysed cycle is drawn whole, as far as it walked.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure

from hzd_drake import human_data as hd
from hzd_drake import ports
from hzd_drake.atomic import save_figure
from hzd_drake.experiment import LABELS, CaseResult, Cycle, human_prosthesis_angles, stride_fraction
from hzd_drake.model import CONTACT_POINTS

JOINT_LABELS = {0: ("knee", r"\theta_{pk}"), 1: ("ankle", r"\theta_{pa}")}
ANGLE_BOUND_RAD, RATE_BOUND_RAD_S = np.pi, 25.0
"""Axis ranges stop here: a falling walker (or a desired y^d far outside its phase range) would
otherwise squash the walking part of the plot into a corner."""
STRIDE_GRID = np.linspace(0.0, 100.0, 201)


def shown_cycles(case: CaseResult) -> list[Cycle]:
    """The analysed cycles, or the whole run when it fell before the first of them."""
    t = case.tracking.t
    return case.cycles or [Cycle(float(t[0]), float(t[-1]) + 1e-9, False)]


def _title(case: CaseResult, text: str) -> str:
    note = case.fall_note + ("\nthe whole run is shown" if not case.cycles else "")  # one line is too wide
    return f"{text}\n{note}" if note else text


def _width(per_column: float, columns: int) -> float:
    """A figure's width in inches: at least two columns' worth, so that a one-controller figure's
    title and shared legend fit."""
    return per_column * max(columns, 2)


def _save(fig: Figure, out_dir: Path, stem: str, shared_legend: bool = False) -> list[Path]:
    """PNG and PDF; ``shared_legend``: one legend of all panels' labelled lines below them."""
    if shared_legend:
        entries = {}
        for ax in fig.axes:
            for handle, label in zip(*ax.get_legend_handles_labels()):
                entries.setdefault(label, handle)
        fig.legend(list(entries.values()), list(entries), loc="lower center", ncol=len(entries), fontsize=8,
                   frameon=False)
        fig.tight_layout(rect=(0.0, 0.05, 1.0, 1.0))
    else:
        fig.tight_layout()
    return [save_figure(fig, out_dir / f"{stem}.{ext}") for ext in ("png", "pdf")]


def _limits(ax, axis: str, values: np.ndarray, bound: float) -> None:
    """Fit ``axis`` to the finite ``values`` with |value| ≤ ``bound`` (5 % padding)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v) & (np.abs(v) <= bound)]
    if v.size:
        pad = 0.05 * max(v.max() - v.min(), 1e-3)
        getattr(ax, f"set_{axis}lim")(v.min() - pad, v.max() + pad)


# -- Fig. 5 ----------------------------------------------------------------------------------------
def plot_phase_portraits(cases: list[CaseResult], out_dir: str | os.PathLike) -> list[Path]:
    """Fig. 5: θ vs θ̇ of the prosthesis knee (top) and ankle (bottom) over each analysed cycle,
    actual against desired y^d; one column per controller, all of one subject."""
    fig = Figure(figsize=(_width(4.2, len(cases)), 7.5), dpi=120)
    axes = fig.subplots(2, len(cases), squeeze=False)
    for column, case in enumerate(cases):
        for joint in (0, 1):
            _phase_panel(axes[joint, column], case, joint)
    fig.suptitle(f"Fig. 5: phase portraits of the prosthesis knee and ankle, subject {cases[0].subject}, "
                 f"over the analysed step cycles (simulation){_diagnostics(cases)}", fontsize=11)
    return _save(fig, Path(out_dir), f"fig5_phase_portraits_subject{cases[0].subject}", shared_legend=True)


def _phase_panel(ax, case: CaseResult, joint: int) -> None:
    tr, cycles = case.tracking, shown_cycles(case)
    colors = _cycle_colors(len(cycles))
    shown = np.zeros(tr.t.size, bool)
    for k, (cycle, color) in enumerate(zip(cycles, colors)):
        inside = (tr.t >= cycle.start) & (tr.t < cycle.end)
        shown |= inside
        label = "actual, first cycle" if k == 0 else "actual, last cycle" if k == len(cycles) - 1 else None
        ax.plot(tr.actual[joint, inside], tr.actual_rate[joint, inside], color=color, lw=1.2, label=label)
        ax.plot(tr.desired[joint, inside], tr.desired_rate[joint, inside], "k--", lw=0.9,
                label="desired $y^d$" if k == 0 else None)
    if case.fell and shown[-1]:
        ax.plot(tr.actual[joint, -1], tr.actual_rate[joint, -1], "x", color="tab:red", ms=9, mew=2, label="fall")
    _limits(ax, "x", np.r_[tr.actual[joint, shown], tr.desired[joint, shown]], ANGLE_BOUND_RAD)
    _limits(ax, "y", np.r_[tr.actual_rate[joint, shown], tr.desired_rate[joint, shown]], RATE_BOUND_RAD_S)
    name, symbol = JOINT_LABELS[joint]
    ax.set_xlabel(f"${symbol}$ (rad)")
    ax.set_ylabel(rf"$\dot{symbol}$ (rad/s)")
    ax.set_title(_title(case, f"{LABELS[case.controller]}: {name}, {_cycles_text(case)}"), fontsize=9)
    ax.grid(alpha=0.3)


def _cycles_text(case: CaseResult) -> str:
    return f"{case.completed_cycles} of {case.cycles_requested} cycles completed"


def _cycle_colors(n: int):
    return colormaps["viridis"](np.linspace(0.0, 0.85, max(n, 1)))


# -- Fig. 6a ---------------------------------------------------------------------------------------
DEVICE, TRUTH = dict(color="tab:red", lw=1.4), dict(color="0.35", lw=1.1, ls="--")
FORCE_ROWS = (
    ("vertical GRF (N)", (("insole", 0, r"insole $F_{g,z}$: measured", DEVICE),
                          ("ground", 1, r"$F_{g,z}$: ground on the prosthesis foot (truth)", TRUTH))),
    ("pitch moment (N·m)", (("insole", 1, r"insole $M_{g,y}$: measured", DEVICE),)),
    ("horizontal GRF (N)", (("qp_ground_force_x", 0, r"$\bar\lambda_{g,x}$: the ID-CLF-QP's", DEVICE),
                            ("ground", 0, r"$F_{g,x}$: ground on the prosthesis foot (truth)", TRUTH))),
)
"""Paper Fig. 6a's rows: y label and its curves (log, row, label, style). "insole" is the reading
the controller gets (``ports.INSOLE``: F_g,z along the insole normal, M_g,y about its point);
"qp_ground_force_x" the QP's horizontal ground force, which the insole does not measure (NaN
where the tick solved no QP: none for the PD and impedance laws); "ground" the plant's contact
forces on the prosthesis heel and toe, summed."""


def plot_forces(cases: list[CaseResult], out_dir: str | os.PathLike) -> list[Path]:
    """Fig. 6a: the vertical GRF and pitch moment the insole measures and the QP's horizontal GRF
    over one step (the first shown cycle), with the plant's ground force; one column per case
    (the "sensor" runs)."""
    fig = Figure(figsize=(_width(5.5, len(cases)), 7.5), dpi=120)
    axes = fig.subplots(3, len(cases), squeeze=False, sharex="col")
    for column, case in enumerate(cases):
        for row, spec in enumerate(FORCE_ROWS):
            _force_panel(axes[row, column], case, spec, name=row == 0)
        axes[0, column].set_title(_title(case, f"subject {case.subject}, {LABELS[case.controller]} controller"),
                                  fontsize=9, pad=16)
        axes[-1, column].set_xlabel("time since the step's start, the prosthesis heel strike (s)")
    fig.suptitle("Fig. 6a: ground forces on the prosthesis during one step (simulation): what the insole "
                 f"measures, the QP's horizontal force, and the truth{_diagnostics(cases)}", fontsize=10)
    return _save(fig, Path(out_dir), "fig6a_forces_one_step")


def _force_series(case: CaseResult, log: str) -> tuple[np.ndarray, np.ndarray]:
    """(t, rows) of a ``FORCE_ROWS`` log; "ground" sums the heel's and toe's contact forces."""
    if log != "ground":
        return case.walk.logs[log]
    t, forces = case.walk.logs["contact_forces"]
    return t, np.array([sum(forces[2 * CONTACT_POINTS.index(p) + axis] for p in ("rh", "rt")) for axis in (0, 1)])


def _force_panel(ax, case: CaseResult, spec, name: bool) -> None:
    """One row of Fig. 6a. The axis spans each curve's 1st–99th percentile: a swinging toe that
    scuffs the ground, or the fall, gives millisecond spikes of several kN that would flatten
    the step; a curve cut off there says so in its label."""
    label, curves = spec
    cycle = shown_cycles(case)[0]
    drawn, missing = [], []
    for log, row, curve_label, style in curves:
        t, values = _force_series(case, log)
        inside = (t >= cycle.start) & (t < cycle.end)
        v = values[row, inside]
        if np.isfinite(v).any():
            drawn.append((t[inside] - cycle.start, v, curve_label, style, np.nanpercentile(v, (1, 99))))
        else:  # no QP solved in the step (always so for the PD and impedance laws): no λ̄_g,x
            missing.append(curve_label.split(":")[0])
    if missing:
        ax.text(0.01, 0.97, f"no {', '.join(missing)}: no QP solved in this step", transform=ax.transAxes,
                fontsize=7, va="top", bbox=dict(facecolor="white", alpha=0.8, lw=0))
    if drawn:
        low, high = min(d[4][0] for d in drawn), max(d[4][1] for d in drawn)
        pad = 0.08 * max(high - low, 1.0)
        low, high = low - pad, high + pad
        for t, v, curve_label, style, _ in drawn:
            clipped = np.nanmin(v) < low or np.nanmax(v) > high
            ax.plot(t, v, label=curve_label + (" (peaks cut off)" if clipped else ""), **style)
        ax.set_ylim(low, high)
    _shade_domains(ax, case, cycle, name)
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_ylabel(label)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")


def _diagnostics(cases: list[CaseResult]) -> str:
    """A title's second line naming the diagnostics the runs used (``CaseResult.condition``); ""
    for the paper's experiment."""
    conditions = sorted({c.condition for c in cases if c.condition})
    return f"\ndiagnostic runs, not the paper's experiment:\n{'; '.join(conditions)}" if conditions else ""


def _shade_domains(ax, case: CaseResult, cycle: Cycle, name: bool) -> None:
    """The true domains of ``cycle`` as alternating bands, with ``name`` named along the top."""
    t, domain = case.walk.logs["true_domain"]
    inside = (t >= cycle.start) & (t < cycle.end)
    t, domain = t[inside] - cycle.start, domain[0, inside].astype(int)
    if not t.size:
        return
    change = np.r_[0, np.flatnonzero(np.diff(domain)) + 1]
    ends = np.r_[t[change[1:]], t[-1]]
    for k, (i, end) in enumerate(zip(change, ends)):
        if k % 2 == 0:
            ax.axvspan(t[i], end, color="0.93", zorder=0)
        if name and end - t[i] > 0.04 * t[-1]:  # only bands wide enough to read
            ax.text((t[i] + end) / 2, 1.01, ports.DOMAIN_NAMES[domain[i]], transform=ax.get_xaxis_transform(),
                    ha="center", va="bottom", fontsize=7)


# -- Fig. 6b ---------------------------------------------------------------------------------------
def stride_profiles(case: CaseResult, values: np.ndarray, grid: np.ndarray = STRIDE_GRID) -> np.ndarray:
    """(cycles, len(grid)): ``values`` (one per logged sample) of each shown cycle against its
    stride percent (``experiment.stride_fraction``), linearly interpolated onto ``grid``; NaN
    where the cycle has no finite samples (a cut-short cycle's end, θ_pa^d in rts)."""
    t, cycles = case.tracking.t, shown_cycles(case)
    fraction = stride_fraction(t, cycles, case.period)
    rows = []
    for cycle in cycles:
        inside = (t >= cycle.start) & (t < cycle.end) & np.isfinite(fraction)
        p, v = 100.0 * fraction[inside], values[inside]
        ok = np.isfinite(v)
        row = np.full(grid.size, np.nan)
        if ok.sum() >= 2:
            row = np.interp(grid, p[ok], v[ok], left=np.nan, right=np.nan)
            row[np.interp(grid, p, ok.astype(float)) < 0.999] = np.nan
        rows.append(row)
    return np.array(rows)


def mean_and_sd(profiles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column mean and (population) standard deviation over the finite entries; NaN where none."""
    finite = np.isfinite(profiles)
    n = finite.sum(axis=0)
    values = np.where(finite, profiles, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = values.sum(axis=0) / n
        sd = np.sqrt(np.where(finite, (values - mean) ** 2, 0.0).sum(axis=0) / n)
    return mean, sd


def plot_stride_means(cases: list[CaseResult], out_dir: str | os.PathLike) -> list[Path]:
    """Fig. 6b: mean (± 1 sd band) of the actual knee (top) and ankle (bottom) over the analysed
    cycles, 0–100 % of the stride, against the mean desired y^d and the subject's human data;
    one column per controller, all of one subject."""
    data = hd.subject_data(cases[0].subject)
    human = human_prosthesis_angles(hd.fit_domains(data), STRIDE_GRID)
    fig = Figure(figsize=(_width(4.2, len(cases)), 7.0), dpi=120)
    axes = fig.subplots(2, len(cases), squeeze=False, sharex=True)
    for column, case in enumerate(cases):
        for joint in (0, 1):
            ax = axes[joint, column]
            _stride_panel(ax, case, joint, human[joint])
            ax.plot(data.percent, data.angles[("theta_pk", "theta_pa")[joint]], ".", ms=2.5, color="0.55",
                    label=f"human data samples ({data.name})")
        axes[1, column].set_xlabel("stride (%), 0 % = prosthesis heel strike")
    fig.suptitle(f"Fig. 6b: mean prosthesis knee and ankle over the analysed step cycles, subject {cases[0].subject} "
                 f"(simulation){_diagnostics(cases)}", fontsize=11)
    return _save(fig, Path(out_dir), f"fig6b_mean_tracking_subject{cases[0].subject}", shared_legend=True)


def _stride_panel(ax, case: CaseResult, joint: int, human: np.ndarray) -> None:
    tr = case.tracking
    actual = stride_profiles(case, tr.actual[joint])
    mean, sd = mean_and_sd(actual)
    desired, _ = mean_and_sd(stride_profiles(case, tr.desired[joint]))
    ax.fill_between(STRIDE_GRID, mean - sd, mean + sd, color="tab:red", alpha=0.25, lw=0, label="actual ± 1 sd")
    ax.plot(STRIDE_GRID, mean, color="tab:red", lw=1.6, label="actual, mean")
    ax.plot(STRIDE_GRID, desired, "k--", lw=1.2, label="desired $y^d$, mean")
    ax.plot(STRIDE_GRID, human, color="tab:blue", lw=1.2, label=r"human data fit $\alpha^H$")
    for start, _ in hd.DOMAIN_PERCENT.values():
        ax.axvline(start, color="0.8", lw=0.6, zorder=0)
    name, symbol = JOINT_LABELS[joint]
    _limits(ax, "y", np.r_[mean - sd, mean + sd, desired, human], ANGLE_BOUND_RAD)
    ax.set_xlim(0.0, 100.0)
    ax.set_ylabel(f"${symbol}$ (rad)")
    ax.set_title(_title(case, f"{LABELS[case.controller]}: {name}, {_cycles_text(case)}"), fontsize=9)
    ax.grid(alpha=0.3)


def write_figures(cases: list[CaseResult], out_dir: str | os.PathLike) -> list[Path]:
    """Figs. 5 and 6b per subject, Fig. 6a of the "sensor" runs (or the first run of each subject
    when there is none), under ``out_dir``/figures."""
    out = Path(out_dir) / "figures"
    subjects = sorted({c.subject for c in cases})
    files = []
    for subject in subjects:
        mine = [c for c in cases if c.subject == subject]
        files += plot_phase_portraits(mine, out) + plot_stride_means(mine, out)
    sensor = [c for c in cases if c.controller == "sensor"] or [next(c for c in cases if c.subject == s) for s in subjects]
    return files + plot_forces(sensor, out)
