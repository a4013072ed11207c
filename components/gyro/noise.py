"""Random rate errors of one gyro triad: angle random walk, bias instability, rate random walk.

Per axis, in rate units (rad/s), held over the step k (zero-order hold), from
the step's standard normal draws z = [z_N(3), z_B(3), z_K(3)]:

    n_k     = N/√dt · z_N,k  +  b_k  +  r_k                            (the rate noise of step k)
    b_k+1   = φ·b_k + σ_B·√(1 − φ²) · z_B,k,   φ = exp(−dt/τ_B)        (first-order Gauss–Markov, exact)
    r_k+1   = r_k + K·√dt · z_K,k                                      (rate random walk)

with b_0 ~ N(0, σ_B²) (stationary at switch-on) and r_0 = 0.

- N (rad/√s), angle random walk: white rate noise of two-sided PSD N²; its
  Allan deviation is N/√τ (σ(1 s) = N). A datasheet "rate noise density" in
  °/s/√Hz is entered as N in °/√s with the same number.
- B (rad/s), bias instability, defined here as the peak of the Allan deviation
  of the Gauss–Markov term, i.e. the floor of the total Allan curve where that
  term dominates (the "in-run bias stability" read off an Allan plot). For a
  first-order Gauss–Markov of standard deviation σ_B and correlation time τ_B,

      σ²_A(T) = (2σ_B²τ_B/T)·[1 − (τ_B/2T)(3 − 4e^(−T/τ_B) + e^(−2T/τ_B))],

  whose maximum over T is at T = 1.8926 τ_B and equals (C_GM·σ_B)², C_GM =
  0.617364. Hence σ_B = B / C_GM. (IEEE Std 952's flicker coefficient B' has
  floor 0.664 B'; enter 0.664 B' here for a datasheet that quotes B'.)
- K (rad/s/√s), rate random walk: Allan deviation K·√(T/3).
"""
from __future__ import annotations

import math

import numpy as np

C_GM = 0.6173642831444414
"""max_T σ_A(T)/σ_B of a first-order Gauss–Markov process (at T = 1.8926178605 τ_B)."""

N_DRAWS = 9
"""Standard normal numbers drawn per step: 3 white, 3 Gauss–Markov, 3 random walk."""


class RateNoise:
    """ARW + Gauss–Markov bias instability + rate random walk of three axes (module docstring)."""

    def __init__(self, arw, bias_instability, bias_corr_time, rrw):
        self.arw = np.asarray(arw, dtype=float)
        self.sigma_b = np.asarray(bias_instability, dtype=float) / C_GM
        self.tau_b = np.asarray(bias_corr_time, dtype=float)
        self.rrw = np.asarray(rrw, dtype=float)
        self.discretise(0.01)

    def discretise(self, dt: float) -> None:
        """Per-step constants for step dt (per axis, plain floats): N/√dt, φ, σ_B√(1 − φ²), K√dt."""
        self.dt = dt
        phi = np.exp(-dt / self.tau_b)
        self.sigma_w = (self.arw / math.sqrt(dt)).tolist()
        self.phi = phi.tolist()
        self.sigma_gm = (self.sigma_b * np.sqrt(1.0 - phi * phi)).tolist()
        self.sigma_rw = (self.rrw * math.sqrt(dt)).tolist()

    def start(self, z0: np.ndarray) -> None:
        """Switch-on state from 3 standard normals: b_0 = σ_B·z0 (stationary), r_0 = 0."""
        self.b = (self.sigma_b * z0).tolist()
        self.r = [0.0] * 3

    def held(self) -> list[float]:
        """The slowly varying part b + r (no white noise), rad/s."""
        return [b + r for b, r in zip(self.b, self.r)]

    def step(self, z) -> list[float]:
        """Rate noise n_k of this step from its 9 normals z; advance b and r."""
        b, r = self.b, self.r
        n = [self.sigma_w[i] * z[i] + b[i] + r[i] for i in range(3)]
        self.b = [self.phi[i] * b[i] + self.sigma_gm[i] * z[3 + i] for i in range(3)]
        self.r = [r[i] + self.sigma_rw[i] * z[6 + i] for i in range(3)]
        return n

    def record(self, Z: np.ndarray) -> np.ndarray:
        """n_k of len(Z) steps at once from Z (len(Z), 9): bit-identical to calling ``step``
        on each row (same operations in the same order), and advances the state the same way."""
        m = len(Z)
        w = np.array(self.sigma_gm) * Z[:, 3:6]
        b = np.empty((m + 1, 3))
        b[0] = self.b
        for i in range(3):  # the Gauss–Markov recursion, in plain floats (IEEE, like numpy's elementwise ops)
            bi, p, col = self.b[i], self.phi[i], w[:, i].tolist()
            out = b[1:, i]
            for k in range(m):
                bi = p * bi + col[k]
                out[k] = bi
        r = np.add.accumulate(np.vstack([self.r, np.array(self.sigma_rw) * Z[:, 6:9]]), axis=0)  # sequential sums
        n = np.array(self.sigma_w) * Z[:, 0:3] + b[:-1] + r[:-1]
        self.b, self.r = b[-1].tolist(), r[-1].tolist()
        return n
