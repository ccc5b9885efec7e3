"""Relative-orbit geometry: HCW dynamics, passive relative orbits (PROs), LVLH <-> ECI.

Frames: LVLH / Hill frame of a circular chief, x radial (outward), y along-track, z cross-track
(orbit normal). State vectors are ``[x, y, z, vx, vy, vz]`` in metres and metres per second.
"""

from __future__ import annotations

from dataclasses import dataclass

MU_EARTH_M3_S2 = 3.986004418e14
R_EARTH_M = 6378137.0
J2_EARTH = 1.08262668e-3


@dataclass(frozen=True, kw_only=True)
class Pro:
    """A drift-free passive relative orbit in the LVLH frame (DESIGN.md §4).

    ``x = rho_x sin(n t + alpha)``, ``y = rho_y + 2 rho_x cos(n t + alpha)``,
    ``z = rho_z sin(n t + beta)``.
    """

    rho_x_m: float
    rho_y_m: float
    rho_z_m: float
    alpha_rad: float
    beta_rad: float
