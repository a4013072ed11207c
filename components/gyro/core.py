"""Gyro: three single-axis MEMS vibrating gyros with voltage outputs behind an A/D card.

Per axis, in signal order (vectors are the three axes; ∘ is elementwise):

    ω_ib  = ω_true + R(φ,θ,ψ)ᵀ ω_ie                              true inertial rate (earth.py)
    ω_m   = (I + M) ω_ib                                          misalignment / cross-axis coupling
    ω_s   = (1 + ε)∘ω_m + b_run + k_T∘(T(t) − T_ref) + n_k        scale-factor error, turn-on bias,
                                                                  thermal drift, random noise (noise.py)
    ω_c   = clip(ω_s, −ω_max, ω_max)                               sensor range
    y     = H(s)[ω_c] + a_EMI·|H(j2πf_EMI)|·sin(2πf_EMI t + ∠H)    analogue bandwidth, EMI (analog.py)
    v     = V_null + S∘y                                           sensor output voltage
    v_amp = V_ref + G∘(v − V_ref)                                  amplifier
    volts = V_lo + Δ·clip(round((v_amp − V_lo)/Δ), 0, 2ⁿ − 1),  Δ = (V_hi − V_lo)/2ⁿ     A/D card
    T(t)  = T_amb + ΔT_self·(1 − exp(−t/τ_warm))                   temperature (warm-up self-heating)
    b_run = b_0 + σ_rep∘z,  z ~ N(0, I) once per switch-on          turn-on bias (its own stream of the seed)

Inputs are held over the step [t, t + dt] (zero-order hold: ω_s uses T(t) and
the noise state at t); the outputs are the samples at t + dt. ``ideal`` turns
every error off (ε = 0, M = 0, b_0 = 0, Earth rate, noise, drift, EMI and the
filter off); the sensor range, V_null, S, the amplifier and the A/D remain, so
ideal volts convert back by ω = (volts − V_ref − G∘(V_null − V_ref)) / (G∘S).
"""
from __future__ import annotations

import math

import numpy as np

from ..common.core import Core, ParameterError
from ..common.ports import ANGLE_LIMIT, AXES, EULER, Port
from . import analog
from .earth import earth_rate_body, earth_rate_level
from .noise import N_DRAWS, RateNoise

DEG = math.pi / 180.0
SF_ADXRS150 = 0.0125 / DEG  # 12.5 mV/(°/s) in V/(rad/s)


def _vec(name, description, unit, start, display_unit=None, min=None, max=None):
    return Port(name, "parameter", description, unit=unit, start=tuple(start), shape=(3,),
                display_unit=display_unit, labels=AXES, min=min, max=max)


PORTS = (
    Port("ideal", "parameter", "turn every sensor error off (range, null, scale factor and A/D remain)",
         type="Boolean", unit="", start=False),
    Port("seed", "parameter", "seed of the noise generator", type="Integer", unit="", start=1, min=0, max=2**31 - 1),
    _vec("v_null", "null voltage (output at zero rate)", "V", (2.5, 2.5, 2.5), min=0.0, max=5.0),
    _vec("scale_factor", "nominal scale factor S", "V/(rad/s)", (SF_ADXRS150,) * 3, min=1e-4, max=10.0),
    _vec("scale_factor_error", "relative scale-factor error ε", "1", (0.02, -0.015, 0.01), min=-0.5, max=0.5),
    _vec("bias", "fixed (turn-on) bias b_0, rate equivalent", "rad/s", (0.5 * DEG, -0.3 * DEG, 0.2 * DEG), "deg/s",
         min=-20.0 * DEG, max=20.0 * DEG),
    Port("bias_repeatability", "parameter", "turn-on to turn-on bias repeatability σ_rep (SD of the per-run bias "
         "about b_0, drawn from the seed at switch-on)", unit="rad/s", shape=(3,), start=(0.1 * DEG,) * 3,
         display_unit="deg/s", labels=AXES, min=0.0, max=150.0 * DEG),
    Port("misalignment", "parameter", "misalignment / cross-axis matrix M (zero diagonal)", unit="1",
         shape=(3, 3), start=((0.0, 0.005, -0.003), (-0.004, 0.0, 0.006), (0.002, -0.005, 0.0)), min=-0.2, max=0.2),
    Port("latitude", "parameter", "geographic latitude L (Earth-rate projection)", unit="rad",
         start=24.18 * DEG, display_unit="deg", min=-math.pi / 2, max=math.pi / 2),
    Port("heading", "parameter", "azimuth H of the base x axis, clockwise from north (yaw reference)",
         unit="rad", start=0.0, display_unit="deg", min=-2 * math.pi, max=2 * math.pi),
    _vec("arw", "angle random walk N (white rate noise)", "rad/s0.5", (0.05 * DEG,) * 3, "deg/s0.5", min=0.0, max=0.2),
    _vec("bias_instability", "bias instability B (peak of its Allan deviation)", "rad/s",
         (50.0 * DEG / 3600.0,) * 3, "deg/h", min=0.0, max=0.1),
    _vec("bias_corr_time", "bias-instability (Gauss-Markov) correlation time τ_B", "s", (20.0,) * 3, min=0.01, max=1e5),
    _vec("rrw", "rate random walk K", "rad/s1.5", (3e-4 * DEG,) * 3, "deg/s1.5", min=0.0, max=0.1),
    Port("temp_ambient", "parameter", "ambient temperature T_amb", unit="K", start=298.15, display_unit="degC",
         min=233.15, max=358.15),
    Port("self_heating", "parameter", "warm-up temperature rise ΔT_self", unit="K", start=6.0, min=0.0, max=50.0),
    Port("warmup_time", "parameter", "warm-up time constant τ_warm", unit="s", start=300.0, min=1e-3, max=1e5),
    Port("temp_ref", "parameter", "temperature T_ref of the calibrated bias", unit="K", start=298.15,
         display_unit="degC", min=233.15, max=358.15),
    _vec("temp_coeff", "bias temperature coefficient k_T", "rad/(s.K)",
         (0.01 * DEG, -0.008 * DEG, 0.006 * DEG), "deg/(s.K)", min=-0.01, max=0.01),
    _vec("emi_amplitude", "EMI tone amplitude a_EMI, rate equivalent", "rad/s", (0.02 * DEG,) * 3, "deg/s",
         min=0.0, max=0.5),
    _vec("emi_frequency", "EMI tone frequency f_EMI", "Hz", (60.0,) * 3, min=0.0, max=1e4),
    Port("filter_order", "parameter", "order of the analogue low-pass (0 none, 1, 2)", type="Integer", unit="",
         start=1, min=0, max=2),
    _vec("bandwidth", "analogue bandwidth f_c", "Hz", (40.0,) * 3, min=0.1, max=1e4),
    _vec("damping", "damping ζ of the second-order low-pass", "1", (1.0 / math.sqrt(2.0),) * 3, min=0.05, max=10.0),
    _vec("rate_range", "sensor range ω_max", "rad/s", (150.0 * DEG,) * 3, "deg/s", min=0.1, max=50.0),
    Port("amp_ref", "parameter", "amplifier reference voltage V_ref", unit="V", start=2.5, min=-10.0, max=10.0),
    _vec("gain", "amplifier gain G", "1", (1.0, 1.0, 1.0), min=0.01, max=100.0),
    Port("adc_bits", "parameter", "A/D resolution n", type="Integer", unit="", start=16, min=1, max=32),
    Port("adc_min", "parameter", "A/D range low end V_lo", unit="V", start=0.0, min=-10.0, max=10.0),
    Port("adc_max", "parameter", "A/D range high end V_hi", unit="V", start=5.0, min=-10.0, max=10.0),
    Port("rate_true", "input", "true body rate (p q r)", unit="rad/s", shape=(3,), start=(0.0, 0.0, 0.0),
         display_unit="deg/s", labels=AXES, min=-50.0, max=50.0),
    Port("att_true", "input", "true attitude (Z-Y-X)", unit="rad", shape=(3,), start=(0.0, 0.0, 0.0),
         display_unit="deg", labels=EULER, min=-ANGLE_LIMIT, max=ANGLE_LIMIT),
    Port("volts", "output", "gyro voltage after the A/D", unit="V", shape=(3,), start=(2.5, 2.5, 2.5), labels=AXES),
    Port("temperature", "output", "gyro temperature T", unit="K", start=298.15, display_unit="degC"),
)


class Gyro(Core):
    """Three single-axis MEMS rate gyros (ADXRS150 class) with voltage outputs and a 100 Hz A/D card."""

    PORTS = PORTS

    def _configure(self) -> None:
        p = self.p
        # ranges of single values: the ports' min/max (checked by Core)
        self.require("misalignment", bool(np.all(np.diag(p["misalignment"]) == 0.0)),
                     "diagonal must be zero (the scale-factor error is scale_factor_error)")
        self.require("adc_max", p["adc_max"] > p["adc_min"], f"must exceed adc_min={p['adc_min']!r}")
        # the zero-rate output V_ref + G(V_null − V_ref) must lie inside the A/D range, with room both ways
        v_zero = p["amp_ref"] + p["gain"] * (p["v_null"] - p["amp_ref"])
        inside = (v_zero > p["adc_min"]) & (v_zero < p["adc_max"])
        if not inside.all():
            i = int(np.argmin(inside))
            raise ParameterError(f"v_null[{i + 1}]", float(p["v_null"][i]),
                                 f"with amp_ref={p['amp_ref']!r} and gain[{i + 1}]={float(p['gain'][i])!r} the "
                                 f"zero-rate output {float(v_zero[i])!r} V is outside the A/D range "
                                 f"(adc_min={p['adc_min']!r}, adc_max={p['adc_max']!r}) V")
        ideal, zero = p["ideal"], np.zeros(3)
        # Effective error terms: with ``ideal`` every error is zero and the filter is off. The per-axis
        # constants of the step are plain float lists (one sample: cheaper than 3-element arrays).
        # (1 + ε)∘((I + M) ω) = SM·ω with SM = diag(1 + ε)(I + M)
        SM = np.eye(3) if ideal else (1.0 + p["scale_factor_error"])[:, None] * (np.eye(3) + p["misalignment"])
        self.SM = [tuple(row) for row in SM.tolist()]  # rows, plain floats
        self.bias0 = zero if ideal else p["bias"]
        self.sigma_rep = zero if ideal else p["bias_repeatability"]
        self.k_T = (zero if ideal else p["temp_coeff"]).tolist()
        self.w_earth = [0.0] * 3 if ideal else earth_rate_level(p["latitude"], p["heading"]).tolist()
        emi_a = zero if ideal else p["emi_amplitude"]
        self.order = 0 if ideal else p["filter_order"]
        self.noise = RateNoise(*((zero,) * 2 if ideal else (p["arw"], p["bias_instability"])),
                               p["bias_corr_time"], zero if ideal else p["rrw"])
        H = analog.frequency_response(self.order, p["bandwidth"], p["damping"], p["emi_frequency"])
        self.emi_gain, self.emi_phase = (emi_a * np.abs(H)).tolist(), np.angle(H).tolist()
        self.emi_w = (2.0 * math.pi * p["emi_frequency"]).tolist()
        self.rate_range = p["rate_range"].tolist()
        # Voltage chain: volts_amp = v0 + sv·y.
        self.v0 = p["amp_ref"] + p["gain"] * (p["v_null"] - p["amp_ref"])
        self.sv = p["gain"] * p["scale_factor"]
        self.lsb = (p["adc_max"] - p["adc_min"]) / 2.0 ** p["adc_bits"]
        self.code_max = 2.0 ** p["adc_bits"] - 1.0
        # A/D code before clipping: floor((v0 + sv·y − V_lo)/Δ + ½) = floor(c0 + c1·y)
        self.c0 = ((self.v0 - p["adc_min"]) / self.lsb + 0.5).tolist()
        self.c1 = (self.sv / self.lsb).tolist()
        self._discretise(0.01)

    def _discretise(self, dt: float) -> None:
        """Per-step constants for step dt (noise and filter); redone if the step changes."""
        self.dt = dt
        self.noise.discretise(dt)
        self.Phi, self.Gam = analog.discretise(self.order, self.p["bandwidth"], self.p["damping"], dt)
        # order 1: Φ and Γ are diagonal (the axes decouple), so Φx + Γw is per axis, in the same floats
        self.phi1, self.gam1 = np.diag(self.Phi).tolist(), np.diag(self.Gam).tolist()

    # -- model pieces ----------------------------------------------------------
    def temperature(self, t: float) -> float:
        """T(t) = T_amb + ΔT_self (1 − exp(−t/τ_warm)), K."""
        p = self.p
        return p["temp_ambient"] + p["self_heating"] * (1.0 - math.exp(-t / p["warmup_time"]))

    def _sensed(self, t: float, u: list, n: list) -> list[float]:
        """ω_c: the rate the sensing element outputs over [t, t + dt] with rate noise n."""
        e = earth_rate_body(self.w_earth, u[3], u[4], u[5])
        w0, w1, w2 = u[0] + e[0], u[1] + e[1], u[2] + e[2]
        w_m = [a * w0 + b * w1 + c * w2 for a, b, c in self.SM]  # SM·ω
        dT = self.temperature(t) - self.p["temp_ref"]
        return [min(max(w + b + k * dT + ni, -r), r)
                for w, b, k, ni, r in zip(w_m, self.bias_run, self.k_T, n, self.rate_range)]

    def _output(self, t: float, y: list) -> np.ndarray:
        """[volts, temperature] at t from the filtered rate y (adds EMI, amplifier, A/D)."""
        lo, lsb, top = self.p["adc_min"], self.lsb, self.code_max
        out = []
        for yi, g, w, ph, c0, c1 in zip(y, self.emi_gain, self.emi_w, self.emi_phase, self.c0, self.c1):
            code = math.floor(c0 + c1 * (yi + g * math.sin(w * t + ph)))
            out.append(lo + lsb * min(max(code, 0.0), top))
        out.append(self.temperature(t))
        return np.array(out)

    # -- the contract ----------------------------------------------------------
    def reset(self) -> None:
        """Switch-on: RNG reseeded, bias-instability state stationary, filter at rest on the t = 0 input."""
        self.rng = np.random.default_rng(self.p["seed"])
        self.bias_run = turn_on_bias(self.bias0, self.sigma_rep, self.p["seed"])
        self.noise.start(self.rng.standard_normal(3))
        w0 = self._sensed(0.0, self.input_starts().tolist(), self.noise.held())
        self.x = (w0 + [0.0] * 3 * (self.order - 1)) if self.order else []
        self.y = self._output(0.0, w0)

    def step(self, t: float, dt: float, u: np.ndarray) -> np.ndarray:
        """Advance from t to t + dt with u = [rate_true, att_true] held; return [volts, temperature] at t + dt."""
        ul = u.tolist() if isinstance(u, np.ndarray) else list(u)
        self.check_inputs(ul)
        if dt != self.dt:
            if not dt > 0:
                raise ValueError(f"step dt={dt!r}: must be > 0")
            self._discretise(dt)
        w_c = self._sensed(t, ul, self.noise.step(self.rng.standard_normal(N_DRAWS).tolist()))
        if self.order == 1:
            self.x = w_c = [p * x + g * w for p, x, g, w in zip(self.phi1, self.x, self.gam1, w_c)]
        elif self.order == 2:
            self.x = (self.Phi @ np.array(self.x) + self.Gam @ np.array(w_c)).tolist()
            w_c = self.x[0:3]
        self.y = self._output(t + dt, w_c)
        return self.y


def turn_on_bias(bias: np.ndarray, repeatability: np.ndarray, seed: int) -> list[float]:
    """b_run = b_0 + σ_rep∘z, z ~ N(0, I) from the seed's own stream (SeedSequence([seed, 1])), so the
    noise stream of the seed is the same whatever σ_rep is."""
    z = np.random.default_rng([seed, 1]).standard_normal(3)
    return (bias + repeatability * z).tolist()
