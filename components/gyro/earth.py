"""Earth rotation seen by the gyros.

Base (local-level) frame of the platform: z up, x horizontal at azimuth
``heading`` (clockwise from true north), y = z × x. In it the Earth rate is

    ω_ie = Ω·[cos L cos H,  cos L sin H,  sin L]ᵀ      (north part Ω cos L, up part Ω sin L)

and on the body (plate) axes, with R = R_z(ψ) R_y(θ) R_x(φ) body → base,

    ω_ie,b = R(φ, θ, ψ)ᵀ · ω_ie.

So the body x axis points at azimuth H − ψ when the plate is level.
"""
from __future__ import annotations

import math

import numpy as np

EARTH_RATE = 7.292115e-5
"""Ω, sidereal rotation rate of the Earth, rad/s (WGS 84; = 15.041 °/h)."""


def earth_rate_level(latitude: float, heading: float) -> np.ndarray:
    """ω_ie in the base frame (z up, x at azimuth ``heading``), rad/s."""
    cl = math.cos(latitude)
    return EARTH_RATE * np.array([cl * math.cos(heading), cl * math.sin(heading), math.sin(latitude)])


def earth_rate_body(w_level, phi: float, theta: float, psi: float) -> list[float]:
    """ω_ie,b = R(φ, θ, ψ)ᵀ ω_ie: the Earth rate on the body axes, rad/s.

    Written out (R as in common.rotation.rot_zyx; the tests check the two agree):
    with a = R_z(ψ)ᵀ ω_ie and c = R_y(θ)ᵀ a, ω_ie,b = R_x(φ)ᵀ c."""
    wx, wy, wz = w_level
    cp, sp = math.cos(psi), math.sin(psi)
    ax, ay = cp * wx + sp * wy, cp * wy - sp * wx
    ct, st = math.cos(theta), math.sin(theta)
    cx, cz = ct * ax - st * wz, st * ax + ct * wz
    cf, sf = math.cos(phi), math.sin(phi)
    return [cx, cf * ay + sf * cz, cf * cz - sf * ay]
