"""Write cueing.csv: a recorded-style flight-simulator cueing manoeuvre for the MotionProfile's csv scenario.

Not a recording: a synthetic take-off, climb through turbulence, coordinated turn and landing, its
aircraft specific force f = [f_x f_y f_z] and body rates ω = [p q r] scripted below, then passed
through the classical washout algorithm (Reid and Nahon, 1985) to the platform's reach:
    translation   x_p = ∬ HP₂(s)·HP₁(s)·k_f·f_aircraft      HP₂ = s²/(s² + 2ζω_f s + ω_f²), HP₁ = s/(s + ω_b)
    tilt          φ_t = −asin(LP₂(s)·k_t·f_y/g), θ_t = asin(LP₂(s)·k_t·f_x/g), |dθ_t/dt| ≤ tilt rate limit
                  LP₂ = ω_t²/(s² + 2ζω_t s + ω_t²)   (tilt coordination: sustained acceleration as a tilt)
    rotation      [φ θ ψ]_r = ∫ HP₂(s)·k_ω·ω              (yaw: a ramp that washes out slowly)
    rumble        band-limited noise, 6–12 Hz, on z, roll and pitch (runway, engine)
Output rows t, x, y, z, roll, pitch, yaw (s, m, rad), offsets from the work point, every 10 ms.

    python components/motion_profile/profiles/make_cueing.py
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy import signal

DT = 0.01  # s
DURATION = 55.0  # s: the 60 s experiments after the 5 s rest
G = 9.81
SEED = 2005
OUT = Path(__file__).with_name("cueing.csv")

K_F = (0.1, 0.4, 0.4)  # scaling of specific force in translation (x, y, z)
K_T, K_W = 0.3, 0.4  # scaling of the tilt-coordinated force and of the rates
W_F, W_B, W_T, ZETA = 2.5, 1.0, 2.0, 1.0  # rad/s: translational and tilt break frequencies, damping
W_R = (0.4, 0.4, 0.15)  # rad/s: rotational washout per axis (yaw slow: a ramp that washes out)
TILT_RATE = math.radians(3.0)  # rad/s, tilt-coordination rate limit (below the vestibular threshold)


def pulse(t, t0, t1, rise=1.0):
    """1 on [t0, t1] with raised-cosine edges of ``rise`` seconds."""
    up = np.clip((t - t0) / rise + 0.5, 0.0, 1.0)
    down = np.clip((t1 - t) / rise + 0.5, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(math.pi * np.minimum(up, down))


def band_noise(rng, n, lo, hi, rms):
    """Gaussian noise band-passed to [lo, hi] Hz (4th-order Butterworth), scaled to ``rms``."""
    sos = signal.butter(2, [lo, hi], btype="bandpass", fs=1.0 / DT, output="sos")
    x = signal.sosfiltfilt(sos, rng.standard_normal(n))
    return rms * x / np.sqrt(np.mean(x**2))


def aircraft(t, rng):
    """The scripted manoeuvre: specific force (m/s², gravity removed) and body rates (rad/s)."""
    n = t.size
    fx = 2.5 * pulse(t, 3.0, 12.0) - 3.0 * pulse(t, 47.0, 53.0)  # take-off roll, braking after touchdown
    fy = 0.6 * pulse(t, 22.0, 24.0, 0.5) - 0.6 * pulse(t, 37.0, 39.0, 0.5)  # slight slip at turn entry/exit
    turb = pulse(t, 13.0, 44.0, 2.0)
    fz = turb * band_noise(rng, n, 0.2, 2.0, 0.8)
    for tb, a in ((46.0, 3.0), (46.6, -1.5), (47.4, 1.0)):  # touchdown bumps
        fz += a * np.exp(-(((t - tb) / 0.08) ** 2))
    q = math.radians(3.0) * (pulse(t, 10.0, 12.5, 0.6) - pulse(t, 43.0, 45.0, 0.6)) \
        + turb * band_noise(rng, n, 0.2, 2.0, math.radians(1.0))
    p = math.radians(8.0) * (pulse(t, 20.0, 23.0, 0.6) - pulse(t, 35.0, 38.0, 0.6)) \
        + turb * band_noise(rng, n, 0.2, 2.0, math.radians(1.5))
    r = math.radians(3.0) * pulse(t, 22.0, 37.0, 1.5) + turb * band_noise(rng, n, 0.2, 1.0, math.radians(0.3))
    return np.column_stack([fx, fy, fz]), np.column_stack([p, q, r])


def lsim(num, den, u, t):
    return signal.lsim((num, den), u, t)[1]


def washout(t, f, w):
    """Classical washout: platform offsets [x y z φ θ ψ] from aircraft specific force and rates."""
    hp2 = ([1.0, 0.0, 0.0], [1.0, 2.0 * ZETA * W_F, W_F**2])
    hp21 = (np.polymul(hp2[0], [1.0, 0.0]), np.polymul(hp2[1], [1.0, W_B]))
    acc = np.column_stack([lsim(*hp21, K_F[i] * f[:, i], t) for i in range(3)])
    pos = np.cumsum(np.cumsum(acc, axis=0) * DT, axis=0) * DT
    lp = ([W_T**2], [1.0, 2.0 * ZETA * W_T, W_T**2])
    tilt_f = np.column_stack([lsim(*lp, K_T * f[:, i], t) for i in range(2)])
    tilt = np.column_stack([-np.arcsin(np.clip(tilt_f[:, 1] / G, -1, 1)), np.arcsin(np.clip(tilt_f[:, 0] / G, -1, 1))])
    for i in range(2):  # rate limit
        for k in range(1, t.size):
            tilt[k, i] = tilt[k - 1, i] + np.clip(tilt[k, i] - tilt[k - 1, i], -TILT_RATE * DT, TILT_RATE * DT)
    rot = np.column_stack([np.cumsum(lsim([1.0, 0.0, 0.0], [1.0, 2.0 * ZETA * W_R[i], W_R[i] ** 2], K_W * w[:, i], t))
                           * DT for i in range(3)])
    att = rot + np.column_stack([tilt, np.zeros(t.size)])
    return np.column_stack([pos, att])


def profile() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(SEED)
    t = np.arange(round(DURATION / DT) + 1) * DT
    m = washout(t, *aircraft(t, rng))
    rumble = pulse(t, 1.0, 12.0) + pulse(t, 45.5, 54.0)
    m[:, 2] += rumble * band_noise(rng, t.size, 6.0, 12.0, 0.3e-3)
    m[:, 3] += rumble * band_noise(rng, t.size, 6.0, 12.0, math.radians(0.05))
    m[:, 4] += rumble * band_noise(rng, t.size, 6.0, 12.0, math.radians(0.05))
    m -= m[0]
    return t, m


def main() -> None:
    t, m = profile()
    header = "t,x,y,z,roll,pitch,yaw  # s, m, rad; synthetic washout-filtered cueing manoeuvre (make_cueing.py)"
    np.savetxt(OUT, np.column_stack([t, m]), delimiter=",", fmt="%.7g", header=header, comments="")
    peak = np.max(np.abs(m), axis=0)
    print(f"{OUT.name}: {t.size} rows; peak |x y z| = {np.round(peak[:3] * 1e3, 1)} mm, "
          f"|roll pitch yaw| = {np.round(np.degrees(peak[3:]), 2)} deg")


if __name__ == "__main__":
    main()
