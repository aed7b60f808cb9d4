"""Controller gains and weights (paper §IV–§V), one YAML file for every subject.

(No ``from __future__ import annotations``: ``yaml_config.load_strict`` reads the real field types.)

``hzd_drake/config/controller.yaml`` is read strictly (``yaml_config.load_strict``) into
:class:`ControllerConfig`; every key must be present (the NaN placeholders below are never used).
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

    rate_hz: float = math.nan
    clf_epsilon: float = math.nan
    clf_q: float = math.nan
    k_p: float = math.nan
    k_d: float = math.nan
    k_ya: float = math.nan
    k_v: float = math.nan
    sigma: float = math.nan
    w_qdd: float = math.nan
    w_u: float = math.nan
    w_lambda: float = math.nan
    w_zeta: float = math.nan
    rho: float = math.nan
    holonomic_weight: float = math.nan
    solver: str = ""
    pd_kp: float = math.nan
    pd_kd: float = math.nan
    pd_kv: float = math.nan
    damping: float = math.nan
    max_abs_angle: float = math.nan
    max_abs_rate: float = math.nan
    max_abs_velocity: float = math.nan
    max_abs_force: float = math.nan
    max_abs_moment: float = math.nan

    def __post_init__(self):
        # Placeholders are NaN; only a loaded (or replaced) config is checked.
        numbers = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.type is float}
        if all(math.isnan(x) for x in numbers.values()):
            return
        bad = [f"{name} = {x}" for name, x in numbers.items()
               if not (math.isfinite(x) and (x > 0 if name in POSITIVE else x >= 0))]
        if bad:
            raise ValueError(f"controller config: {', '.join(bad)}: gains, weights and limits must be finite "
                             f"and ≥ 0, and {', '.join(POSITIVE)} > 0")
        if self.solver not in SOLVERS:
            raise ValueError(f"controller config: solver must be one of {SOLVERS}, got {self.solver!r}")

    def replace(self, **changes) -> "ControllerConfig":
        return dataclasses.replace(self, **changes)


def default_config_path():
    return resources.files("hzd_drake").joinpath("config").joinpath("controller.yaml")


def load_config(path=None) -> "ControllerConfig":
    """The shipped ``controller.yaml`` (or ``path``), every key required (``ConfigError`` else)."""
    with resources.as_file(default_config_path()) if path is None else contextlib.nullcontext(path) as file:
        return load_strict(ControllerConfig, file)
