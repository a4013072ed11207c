"""Geometry of the 3-leg 6-DOF platform (thesis fig. 2-4).

Rail i runs from B_i1 to B_i3 in the base plane, unit direction
d_i = (B_i3 − B_i1)/|B_i3 − B_i1|; its slider (leg foot) sits at
B_i = B_i1 + s_i·d_i. Leg i ends at the top-plate joint ᴾp_i (plate
coordinates). Arrays hold one row per leg.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Geometry:
    """B1, B3: rail start and end points (3, 3), base frame, m; pp: plate joints ᴾp_i (3, 3), m.
    Derived: d, the unit rail directions (3, 3); rail_length |B_i3 − B_i1| (3,), the slider stroke;
    legs, the per-leg (B_i1, d_i, ᴾp_i) as tuples of floats for the scalar kinematics."""

    B1: np.ndarray
    B3: np.ndarray
    pp: np.ndarray
    d: np.ndarray = field(init=False)
    rail_length: np.ndarray = field(init=False)
    legs: tuple = field(init=False)

    def __post_init__(self):
        v = self.B3 - self.B1
        length = np.linalg.norm(v, axis=1)
        object.__setattr__(self, "rail_length", length)
        object.__setattr__(self, "d", v / length[:, None])
        object.__setattr__(self, "legs", tuple((tuple(b), tuple(d), tuple(p))
                                               for b, d, p in zip(self.B1.tolist(), self.d.tolist(), self.pp.tolist())))


def three_rail(rail_radius: float, rail_direction: float, rail_half_length: float, joint_radius: float) -> Geometry:
    """Symmetric geometry: rail i (i = 0, 1, 2) centred at rail_radius on the base at azimuth α_i = 120°·i,
    turned by rail_direction from the radial direction (π/2 = tangential); plate joint i on joint_radius
    at the same azimuth, in the plate plane."""
    alpha = np.array([0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0])
    radial = np.stack([np.cos(alpha), np.sin(alpha), np.zeros(3)], axis=1)
    tangential = np.stack([-np.sin(alpha), np.cos(alpha), np.zeros(3)], axis=1)
    d = math.cos(rail_direction) * radial + math.sin(rail_direction) * tangential
    centre = rail_radius * radial
    return Geometry(
        B1=centre - rail_half_length * d,
        B3=centre + rail_half_length * d,
        pp=joint_radius * radial,
    )


def perturbed(geom: Geometry, rng: np.random.Generator, std: float) -> Geometry:
    """The real mechanism: every rail end point and plate joint displaced by N(0, std²) per coordinate."""
    return Geometry(
        B1=geom.B1 + rng.normal(0.0, std, (3, 3)),
        B3=geom.B3 + rng.normal(0.0, std, (3, 3)),
        pp=geom.pp + rng.normal(0.0, std, (3, 3)),
    )
