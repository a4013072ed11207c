"""Condition number of the platform's joint Jacobian over the workspace the scenarios use.

Prints, for every MotionProfile scenario at its default amplitudes (csv excluded: no default file) and
for a 6-D grid over the box ±30 mm, ±10° about home, the largest condition number of
∂q/∂[x y z, L·φ, L·θ, L·ψ] (L = joint radius, dimensionless) and of the Newton matrix Φ_X, and where;
the joints' peak-to-peak travel after the first 10 s (the IK of the commanded poses); and, from 60 s
of each scenario through the Platform core, the largest transmission deflection |q_load − q_motor|
(backlash + compliance after the encoders) against the compliance travel.

    python benchmarks/platform_workspace.py
"""
import itertools
import math

import numpy as np

from gyroalign_components.motion_profile.core import SCENARIOS, MotionProfile
from gyroalign_components.platform import kinematics as kin
from gyroalign_components.platform.core import Platform


def worst(plat, poses):
    """(max cond of ∂q/∂X scaled, its pose, max cond of Φ_X, joints within strokes everywhere)."""
    L = plat.p["joint_radius"]
    Q = np.array([kin.inverse_kinematics(plat.nominal, X) for X in poses])
    c = np.array([kin.condition_number(plat.nominal, X, q, L) for X, q in zip(poses, Q)])
    c_phi = max(np.linalg.cond(kin.jacobian_analytic(plat.nominal, X, q)) for X, q in zip(poses, Q))
    inside = bool(np.all(Q >= plat.lo) and np.all(Q <= plat.hi))
    return c.max(), poses[np.argmax(c)], c_phi, inside, c.min()


def show(name, result):
    cmax, X, c_phi, inside, cmin = result
    where = f"x y z = {np.round(X[:3] * 1e3, 1)} mm, φ θ ψ = {np.round(np.degrees(X[3:]), 2)} deg"
    print(f"{name:10s} cond ∂q/∂X {cmin:6.3f} .. {cmax:6.3f} at {where}; cond Φ_X max {c_phi:6.2f}; "
          f"within strokes: {inside}")


def main():
    plat = Platform()
    print("default geometry: tangential rails at 0.40 m, half length 0.20 m, joints on 0.25 m, home 0.50 m")
    t = np.arange(0.0, 120.0, 0.01)
    allposes = []
    for name in SCENARIOS[:-1]:
        poses = MotionProfile(scenario=name).pose(t)
        allposes.append(poses)
        show(name, worst(plat, poses[::5]))
        q = np.array([kin.inverse_kinematics(plat.nominal, X) for X in poses[1000::5]])  # after the ramp
        print(f"{'':10s} joint travel peak to peak (legs l1 l2 l3, sliders s1 s2 s3): "
              f"{' '.join(f'{x:.2f}' for x in np.ptp(q, axis=0) * 1e3)} mm")
        print(f"{'':10s} largest |q_load - q_motor| {deflection(name) * 1e3:.3f} mm "
              f"(compliance travel {plat.p['transmission_travel'] * 1e3:.1f} mm)")
    half = np.array([0.03, 0.03, 0.03] + [math.radians(10.0)] * 3)
    grid = np.array([plat.home + half * np.array(c) for c in itertools.product((-1, -0.5, 0, 0.5, 1), repeat=6)])
    show("grid 5^6", worst(plat, grid))
    print(f"radial rails (rail_direction = 0) at home: cond ∂q/∂X = "
          f"{kin.condition_number(*_radial(), plat.p['joint_radius']):.3g} (singular in yaw)")


def deflection(scenario: str, seconds: float = 60.0, dt: float = 0.01) -> float:
    """Largest |q_load − q_motor| over the joints and the steps of a scenario run (m)."""
    prof, plat = MotionProfile(scenario=scenario), Platform()
    worst_d = 0.0
    for k in range(int(round(seconds / dt))):
        plat.step(k * dt, dt, prof.pose((k + 1) * dt)[0])
        worst_d = max(worst_d, max(abs(a - b) for a, b in zip(plat.q_load, plat.q)))
    return worst_d


def _radial():
    from gyroalign_components.platform.geometry import three_rail

    g = three_rail(0.40, 0.0, 0.20, 0.25)
    X = np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    return g, X, kin.inverse_kinematics(g, X)


if __name__ == "__main__":
    main()
