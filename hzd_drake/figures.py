"""Figures of optimized gaits: the six joint trajectories of one cycle against the human data
they were optimized towards (paper §III), with the domains marked."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from hzd_drake import human_data as hd
from hzd_drake.atomic import save_figure

TITLES = {
    "theta_lh": "left hip flexion",
    "theta_lk": "left knee flexion",
    "theta_la": "left ankle dorsiflexion",
    "theta_rh": "right hip flexion",
    "theta_pk": "prosthesis knee flexion",
    "theta_pa": "prosthesis ankle dorsiflexion",
}


def gait_joint_curves(gait, samples: int = 400, percent=None) -> tuple[np.ndarray, np.ndarray]:
    """(cycle percent (n,), joint angles (6, n) in radians) of one cycle of ``gait``, at
    ``samples`` even steps or at the given ``percent`` points."""
    percent = np.linspace(0.0, 100.0, samples, endpoint=False) if percent is None else np.asarray(percent)
    index = [gait.coordinates.index(name) for name in hd.JOINTS]
    t = np.minimum(percent / 100.0, 1.0 - 1e-12) * gait.period
    return percent, np.array([gait.sample(ti)[0][index] for ti in t]).T


def joint_rmse(gait, data: hd.HumanData) -> dict[str, float]:
    """Per-joint RMSE (rad) of the gait against the human data, at the data's own samples
    (gait time scaled to the cycle percent)."""
    _, q = gait_joint_curves(gait, percent=data.percent)
    return {name: float(np.sqrt(np.mean((q[i] - data.angles[name]) ** 2))) for i, name in enumerate(hd.JOINTS)}


def plot_gait(gait, data: hd.HumanData, path: str | os.PathLike) -> Path:
    """Joint angles of the optimized gait (solid) over the human data (dots), domains shaded."""
    percent, q = gait_joint_curves(gait)
    rmse = joint_rmse(gait, data)
    fig = Figure(figsize=(11, 6), dpi=130)
    axes = fig.subplots(2, 3, sharex=True)
    starts = np.cumsum([0.0] + [gait.duration[d] for d in gait.cycle]) / gait.period * 100.0
    for ax, (i, name) in zip(axes.ravel(), enumerate(hd.JOINTS)):
        for k, domain in enumerate(gait.cycle):
            if k % 2 == 0:
                ax.axvspan(starts[k], starts[k + 1], color="0.93", zorder=0)
            ax.text((starts[k] + starts[k + 1]) / 2, 1.01, domain, transform=ax.get_xaxis_transform(),
                    ha="center", va="bottom", fontsize=7)
        ax.plot(data.percent, np.rad2deg(data.angles[name]), ".", ms=3, color="0.45", label="human data")
        ax.plot(percent, np.rad2deg(q[i]), color="tab:red" if "p" in name[-2] else "tab:blue", lw=1.8,
                label="optimized HZD gait")
        ax.set_title(f"{TITLES[name]}  (RMSE {np.rad2deg(rmse[name]):.1f}°)", fontsize=9, pad=14)
        ax.set_ylabel("deg", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("gait cycle (%)  — 0 % = prosthesis heel strike", fontsize=8)
    axes[0, 0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"{gait.subject.name}: optimized six-domain gait, period {gait.period:.3f} s, "
                 f"stride {gait.stride_length:.2f} m ({gait.solver}: {gait.status}) vs '{data.name}'", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)
