"""A test subject: stature, body mass and sex (paper §II, §V).

>>> Subject(1.70, 66.0, "female")
Subject(height_m=1.7, mass_kg=66.0, sex='female', anthropometry='deLeva1996', name='custom')
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hzd_drake.anthropometrics import DE_LEVA, SOURCES

HEIGHT_RANGE_M = (1.2, 2.2)
MASS_RANGE_KG = (30.0, 200.0)
SEXES = ("female", "male")


class SubjectError(ValueError):
    """A subject parameter is missing, of the wrong type or out of range."""


def _number(name: str, value, bounds: tuple[float, float], unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SubjectError(f"{name} must be a number in {unit}, got {value!r}")
    if not math.isfinite(value):
        raise SubjectError(f"{name} must be finite, got {value}")
    low, high = bounds
    if not low <= value <= high:
        raise SubjectError(f"{name} must be between {low} and {high} {unit}, got {value}")
    return float(value)


@dataclass(frozen=True)
class Subject:
    """Validated subject parameters; ``anthropometry`` picks the segment table."""

    height_m: float
    mass_kg: float
    sex: str
    anthropometry: str = DE_LEVA
    name: str = "custom"

    def __post_init__(self):
        object.__setattr__(self, "height_m", _number("height", self.height_m, HEIGHT_RANGE_M, "m"))
        object.__setattr__(self, "mass_kg", _number("mass", self.mass_kg, MASS_RANGE_KG, "kg"))
        if self.sex not in SEXES:
            raise SubjectError(f"sex must be one of {', '.join(SEXES)}, got {self.sex!r}")
        if self.anthropometry not in SOURCES:
            raise SubjectError(
                f"anthropometry must be one of {', '.join(SOURCES)}, got {self.anthropometry!r}"
            )
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise SubjectError(f"name must be an identifier-like string, got {self.name!r}")


REFERENCE_SUBJECTS = {
    1: Subject(1.70, 66.0, "female", name="subject1"),
    2: Subject(1.80, 75.0, "male", name="subject2"),
}
"""The paper's two subjects (§V)."""


def reference_subject(number: int) -> Subject:
    """Subject 1 or 2 of the paper."""
    try:
        return REFERENCE_SUBJECTS[number]
    except KeyError:
        raise SubjectError(
            f"reference subject must be one of {sorted(REFERENCE_SUBJECTS)}, got {number!r}"
        ) from None
