"""Worn hardware: the AMPRO3 prosthesis, the iWalk bent-knee adapter, the shoes, the ground model.

Every number the paper does not give is a reasoned estimate and lives here, nowhere else.
Facts from the paper (§II, §V): the prosthesis alone weighs 5.95 kg and the whole worn
system 10.54 kg; a 6-axis load cell joins the iWalk adapter to the proximal end of the
prosthesis; the IMU is mounted on the iWalk; the subjects wore a shoe lift on the left leg;
the ground model is a 60 000 N/m, 600 N·s/m spring–damper under each foot.

Estimates (each reasoned where it is defined):

* Mass split. The 4.59 kg the worn system adds to the prosthesis (iWalk adapter, IMU,
  battery, electronics) is taken to sit *above* the load cell, on the right thigh, so the
  load cell carries exactly the 5.95 kg prosthesis plus the ground reaction — which is what
  the prosthesis subsystem model (eq. (2)) assumes.
* Geometry. The iWalk platform holds the knee flexed 90° with the shank folded backwards;
  its pylon is telescopic, so the load cell sits ``adapter`` below the knee centre, at least
  ``ADAPTER_MIN_M``. AMPRO3 has a fixed build height below the load cell
  (r̄_B + r_pk + ankle height); it is chosen so that, at the shortest adapter setting, the
  prosthesis side is longer than the sound leg for both reference subjects — the paper says
  both wore a lift — and the lift makes up the difference.
* Torque limits. The paper gives none; AMPRO3 (BN23 motors, pulleys and harmonic drives)
  is taken to match the Open-Source Leg's scale (142 N·m knee, 168 N·m ankle peak):
  140 N·m knee, 160 N·m ankle — above the ≈1.5 N·m/kg ankle push-off of an 85 kg walker.
* Reflected inertia of the drives. Each joint is a BN23-class brushless motor (rotor
  ≈ 1.5·10⁻⁵ kg·m², datasheet class) through a pulley and a harmonic drive, ≈ 115:1 together
  (estimate): N² J_rotor ≈ 0.2 kg·m² on the joint, more than the shank's own inertia about the
  knee (≈ 0.1 kg·m²). It is in the URDF (``drake:rotor_inertia``), so every plant has it. Why
  it matters beyond realism: in flat-foot stance the socket–shank–foot chain is closed, and
  without it the force-sensing QP reaches the commanded knee acceleration at zero torque by
  spinning the light subsystem under the measured socket wrench (docs/findings.md §5).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PROSTHESIS_MASS_KG = 5.95
"""AMPRO3 on its own (paper §V)."""
WORN_SYSTEM_MASS_KG = 10.54
"""Prosthesis, iWalk adapter, load cell, IMU, battery and electronics (paper §V)."""
ADAPTER_SYSTEM_MASS_KG = WORN_SYSTEM_MASS_KG - PROSTHESIS_MASS_KG
"""Mass above the load cell, carried by the right thigh (4.59 kg)."""

GROUND_SPRING_STIFFNESS_N_PER_M = 60_000.0
"""Shoe/ground compliance (paper §II)."""
GROUND_SPRING_DAMPING_NS_PER_M = 600.0
"""Shoe/ground damping (paper §II)."""

ADAPTER_MIN_M = 0.05
"""Knee centre to load cell at the iWalk's shortest pylon setting (platform + clamp)."""
ADAPTER_MAX_M = 0.30
"""Knee centre to load cell at the iWalk's longest pylon setting."""
ADAPTER_COM_BELOW_KNEE_FRACTION = 0.5
"""The adapter's mass centre lies halfway down the pylon (uniform pylon)."""
ADAPTER_RADIUS_OF_GYRATION_M = 0.12
"""About its CoM: a 4.6 kg assembly spread over the folded shank and the pylon."""

HUMAN_TORQUE_LIMIT_NM_PER_KG = 2.5
"""Simulated human joint torque bound per kg of body mass: above walking peaks
(≈1.5 N·m/kg at the ankle), below maximal isometric strength (≈3 N·m/kg)."""

SOLE_MASS_KG = 0.25
"""Each shoe's sole: the moving body of the ground-spring joint (a massless one would make
the swing-phase dynamics singular)."""
SOLE_THICKNESS_M = 0.025
"""Each shoe's sole thickness, under the insole."""
LIFT_DENSITY_KG_PER_M3 = 200.0
"""EVA foam, the usual shoe-lift material."""
FOOT_WIDTH_FRACTION_OF_HEIGHT = 0.055
"""Foot width / stature (Winter 2009, Fig. 4.1); sizes the lift's footprint."""
GROUND_SPRING_TRAVEL_M = (-0.02, 0.05)
"""Ground-spring joint range: extension 2 cm, compression 5 cm (60 000 N/m × 5 cm = 3 kN)."""


@dataclass(frozen=True)
class ProsthesisLink:
    """A rigid link of AMPRO3 in its own frame at the proximal joint (z up when standing)."""

    mass_kg: float
    com_below_joint_m: float
    radius_of_gyration_m: float


@dataclass(frozen=True)
class Ampro3:
    """AMPRO3 build dimensions and limits (estimates, see the module docstring).

    ``r_b`` is the paper's r̄_B (load cell / base frame to knee axis), ``r_pk`` the knee to
    ankle axis and ``ankle_height`` the ankle axis to the insole (§III uses r_pa for it).
    """

    r_b: float = 0.06
    r_pk: float = 0.35
    ankle_height: float = 0.08
    upper: ProsthesisLink = ProsthesisLink(0.80, 0.03, 0.03)
    shank: ProsthesisLink = ProsthesisLink(3.70, 0.14, 0.11)
    foot: ProsthesisLink = ProsthesisLink(1.45, 0.05, 0.07)
    knee_torque_limit_nm: float = 140.0
    ankle_torque_limit_nm: float = 160.0
    knee_range_rad: tuple[float, float] = (np.deg2rad(-2.0), np.deg2rad(110.0))
    ankle_range_rad: tuple[float, float] = (np.deg2rad(-30.0), np.deg2rad(25.0))
    reflected_inertia_kgm2: float = 0.2  # per joint, N² J_rotor (module docstring)

    def __post_init__(self):
        total = self.upper.mass_kg + self.shank.mass_kg + self.foot.mass_kg
        if not np.isclose(total, PROSTHESIS_MASS_KG):
            raise ValueError(f"AMPRO3 link masses sum to {total} kg, not {PROSTHESIS_MASS_KG} kg")

    @property
    def build_height_m(self) -> float:
        """Load cell to insole, legs straight."""
        return self.r_b + self.r_pk + self.ankle_height


AMPRO3 = Ampro3()
