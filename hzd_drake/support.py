"""A handrail for the simulated walker: a diagnostic of what the wearer model lacks, not part of
the paper's experiment (docs/findings.md §6, session 11).

The force is a generalized force on the floating base's three coordinates (q_x, q_z, q_pitch),

    f = clip(−K (q_b − q_b,d(τ)) − D (q̇_b − q̇_b,d(τ)), ±bound),

toward the gait's base trajectory at the wearer's gait clock τ (the impedance human's
``gait_time``; x_d advanced by one stride per cycle, ``GaitReference``). It is the most any
wearer could do for the walker's balance and pace: a person's hips and sound leg act through the
ground, this acts on the trunk directly. So it answers one question the fall times cannot: how
much help does the wearer model need before a given prosthesis controller walks? A bound of 50 N
fore-aft is a light touch on a handrail (~6–7 % of body weight). Measured (findings §6): with
≤ 50 N fore-aft the paper's force-sensing QP walks both subjects on the wearer's clock; with
≤ 100 N fore-aft and vertical and the stiff gains of ``examples/`` it tracks at the paper's
hardware RMSE. On the device's own phase no controller walks, whatever the support.

Written on the base's generalized coordinates, f is sign-safe: whatever the planar joint's axis
convention, each component opposes its own coordinate's deviation. It is an external force, so
the walker's momentum balance includes its impulse (``tests/test_support.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import LeafSystem

from hzd_drake.controllers.impedance_human import GAIT_TIME, GaitReference
from hzd_drake.model import Model
from hzd_drake.ports import SUPPORT_COORDINATES as BASE
from hzd_drake.ports import STATE, SUPPORT_FORCE


@dataclass(frozen=True)
class SupportConfig:
    """Per base coordinate (x, z, pitch): stiffness (N/m, N/m, N·m/rad), damping (N·s/m,
    N·s/m, N·m·s/rad) and bound (N, N, N·m; 0 switches that axis off). The default is the
    fore-aft handrail of the findings, at most 50 N; a vertical bound > 0 adds their vertical
    spring (5000 N/m, 500 N·s/m), a pitch bound their 500 N·m/rad, 50 N·m·s/rad."""

    stiffness: tuple[float, float, float] = (2000.0, 5000.0, 500.0)
    damping: tuple[float, float, float] = (400.0, 500.0, 50.0)
    bound: tuple[float, float, float] = (50.0, 0.0, 0.0)

    def __post_init__(self):
        for name in ("stiffness", "damping", "bound"):
            values = np.asarray(getattr(self, name), float)
            if values.shape != (3,) or not np.all(np.isfinite(values)) or np.any(values < 0):
                raise ValueError(f"support {name} must be three finite values ≥ 0 (x, z, pitch), got {getattr(self, name)}")


class BaseSupport(LeafSystem):
    """The handrail (module docstring). Inputs: ``state`` (the full model's [q; v]) and
    ``gait_time`` (τ, s). Output: ``support_force`` (3), a function of both (no state of its own)."""

    def __init__(self, model: Model, gait, config: SupportConfig | None = None):
        super().__init__()
        self.config = SupportConfig() if config is None else config
        self.reference = GaitReference(model, gait)
        self.rows = [model.index(name) for name in BASE]
        self.nq = model.num_positions
        self._state = self.DeclareVectorInputPort(STATE, 2 * self.nq)
        self._clock = self.DeclareVectorInputPort(GAIT_TIME, 1)
        self.DeclareVectorOutputPort(SUPPORT_FORCE, len(BASE), self._calc)

    def force(self, x, tau: float) -> np.ndarray:
        """f for the state ``x`` and clock ``tau``; zero for a non-finite input."""
        x = np.asarray(x, float)
        if not (np.all(np.isfinite(x)) and np.isfinite(tau)):
            return np.zeros(len(BASE))
        q_d, v_d, _, _, x_d = self.reference.at(tau)
        q_d = q_d.copy()
        q_d[self.rows[0]] = x_d
        c = self.config
        f = (-np.asarray(c.stiffness) * (x[self.rows] - q_d[self.rows])
             - np.asarray(c.damping) * (x[self.nq:][self.rows] - v_d[self.rows]))
        return np.clip(f, -np.asarray(c.bound), np.asarray(c.bound))

    def _calc(self, context, output):
        output.SetFromVector(self.force(self._state.Eval(context), float(self._clock.Eval(context)[0])))
