"""Controller gains and weights (paper §IV–§V), one YAML file for every subject.

(No ``from __future__ import annotations``: ``yaml_config.load_strict`` reads the real field types.)

``hzd_drake/config/controller.yaml`` is read strictly (``yaml_config.load_strict``) into
:class:`ControllerConfig`; every key must be present (the fields have no defaults).
"""

import contextlib
import dataclasses
import math
from importlib import resources

from hzd_drake.yaml_config import load_strict

POSITIVE = ("rate_hz", "clf_epsilon", "clf_q")

SOLVERS = ("osqp", "clarabel")


@dataclasses.dataclass
class ControllerConfig:
    """The fields are documented in ``controller.yaml``."""

    rate_hz: float
    clf_epsilon: float
    clf_q: float
    k_p: float
    k_d: float
    k_ya: float
    k_v: float
    sigma: float
    w_qdd: float
    w_u: float
    w_lambda: float
    w_zeta: float
    rho: float
    holonomic_weight: float
    solver: str
    pd_kp: float
    pd_kd: float
    pd_kv: float
    impedance_kp: float
    impedance_kd: float
    impedance_kv: float
    damping: float
    max_abs_angle: float
    max_abs_rate: float
    max_abs_velocity: float
    max_abs_force: float
    max_abs_moment: float
    stuck_encoder_ticks: int
    stuck_thigh_rate: float

    def __post_init__(self):
        numbers = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.type is float}
        bad = [f"{name} = {x}" for name, x in numbers.items()
               if not (math.isfinite(x) and (x > 0 if name in POSITIVE else x >= 0))]
        if bad:
            raise ValueError(f"controller config: {', '.join(bad)}: gains, weights and limits must be finite "
                             f"and ≥ 0, and {', '.join(POSITIVE)} > 0")
        if isinstance(self.stuck_encoder_ticks, bool) or self.stuck_encoder_ticks < 0:
            raise ValueError(f"controller config: stuck_encoder_ticks must be an integer ≥ 0, got {self.stuck_encoder_ticks}")
        if self.solver not in SOLVERS:
            raise ValueError(f"controller config: solver must be one of {SOLVERS}, got {self.solver!r}")

    @property
    def pd_gains(self) -> tuple[float, float, float]:
        """(k_v, k_p, k_d) of the PD baseline and the QP modes' fallback."""
        return self.pd_kv, self.pd_kp, self.pd_kd

    @property
    def impedance_gains(self) -> tuple[float, float, float]:
        """(k_v, k_p, k_d) of the "impedance" mode."""
        return self.impedance_kv, self.impedance_kp, self.impedance_kd

    def replace(self, **changes) -> "ControllerConfig":
        return dataclasses.replace(self, **changes)


def default_config_path():
    return resources.files("hzd_drake").joinpath("config").joinpath("controller.yaml")


def load_config(path=None) -> "ControllerConfig":
    """The shipped ``controller.yaml`` (or ``path``), every key required (``ConfigError`` else)."""
    with resources.as_file(default_config_path()) if path is None else contextlib.nullcontext(path) as file:
        return load_strict(ControllerConfig, file)
