"""Segment inertial parameters as fractions of body mass and stature (paper §II, refs [HumanParam,
HumanInertia]).

The table ``data/anthropometrics.csv`` is the project's copy of ``shared/data`` with its source
header: de Leva 1996 (the primary table) and Plagenhoef 1983 (the paper's alternative).
Plagenhoef's table, as available, gives mass fractions and some CoM locations but no segment
lengths and no radii of gyration: with ``source="Plagenhoef1983"`` the masses (and the CoM
locations it has) come from Plagenhoef and the rest from de Leva.
"""

from __future__ import annotations

import csv
import functools
import io
from dataclasses import dataclass
from importlib import resources

DE_LEVA = "deLeva1996"
PLAGENHOEF = "Plagenhoef1983"
SOURCES = (DE_LEVA, PLAGENHOEF)

# de Leva's segment definitions used by the model (the table lists several for the trunk and
# the shank); the shank runs knee joint centre to ankle joint centre, like the model's link.
_DE_LEVA_DEFINITIONS = {
    "head_neck": "VERT-CERV",
    "trunk": "CERV-MIDH",
    "upper_arm": "SJC-EJC",
    "forearm": "EJC-WJC",
    "hand": "WJC-MET3",
    "thigh": "HJC-KJC",
    "shank": "KJC-AJC",
    "foot": "HEEL-TTIP",
}
# Plagenhoef's segment names for the model's segments.
_PLAGENHOEF_NAMES = {"trunk": "trunk (thorax+abdomen+pelvis)"}

ANKLE_HEIGHT_FRACTION = 0.039
"""Ankle joint centre above the sole / stature (Winter 2009, Fig. 4.1); de Leva has none."""
HEEL_TO_ANKLE_FRACTION_OF_FOOT = 0.22
"""Horizontal pternion-to-ankle distance / foot length: an estimate (the malleoli sit about a
fifth of the foot length in front of the heel); no table in shared/data gives it."""
HEEL_TO_TOE_CONTACT_FRACTION_OF_FOOT = 0.75
"""The toe contact point is the metatarsal heads, about three quarters of the foot length from
the heel: heel rise pivots there, not at the toe tip (an estimate)."""


@dataclass(frozen=True)
class SegmentFractions:
    """One segment: mass / body mass, length / stature, CoM distance from the proximal (first
    named) end / length, sagittal-plane radius of gyration about the CoM / length."""

    mass: float
    length: float
    com_from_proximal: float
    radius_of_gyration: float


@functools.cache
def _rows() -> tuple[dict[str, str], ...]:
    text = resources.files("hzd_drake.data").joinpath("anthropometrics.csv").read_text()
    lines = [line for line in io.StringIO(text) if not line.startswith("#")]
    return tuple(csv.DictReader(lines))


def _find(source: str, sex: str, segment: str, definition_prefix: str = "") -> dict[str, str]:
    for row in _rows():
        if (row["source"], row["sex"], row["segment"]) == (source, sex, segment) and row[
            "definition"
        ].startswith(definition_prefix):
            return row
    raise KeyError(f"no {source} row for {sex} {segment} {definition_prefix}".rstrip())


def _float_or_none(text: str) -> float | None:
    return float(text) if text.strip() else None


def shoulder_height_fraction(sex: str) -> float:
    """Mid shoulder-joint centre above the mid hip-joint centre / stature (de Leva MIDS-MIDH)."""
    return float(_find(DE_LEVA, sex, "trunk", "MIDS-MIDH")["length_fraction_of_height"])


def segment_fractions(segment: str, sex: str, source: str = DE_LEVA) -> SegmentFractions:
    """Fractions for one of the de Leva segments named in the model (head_neck, trunk,
    upper_arm, forearm, hand, thigh, shank, foot)."""
    if source not in SOURCES:
        raise ValueError(f"anthropometric source must be one of {SOURCES}, got {source!r}")
    base = _find(DE_LEVA, sex, segment, _DE_LEVA_DEFINITIONS[segment])
    fractions = SegmentFractions(
        mass=float(base["mass_fraction"]),
        length=float(base["length_fraction_of_height"]),
        com_from_proximal=float(base["com_fraction_from_proximal"]),
        radius_of_gyration=float(base["rg_cm_sagittal_plane"]),
    )
    if source == DE_LEVA:
        return fractions
    other = _find(PLAGENHOEF, sex, _PLAGENHOEF_NAMES.get(segment, segment))
    com = _float_or_none(other["com_fraction_from_proximal"])
    return SegmentFractions(
        mass=float(other["mass_fraction"]),
        length=fractions.length,
        com_from_proximal=fractions.com_from_proximal if com is None else com,
        radius_of_gyration=fractions.radius_of_gyration,
    )
