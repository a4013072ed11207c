"""Compensator model core: volts → rates → low pass → static/dynamic compensation → attitude.

Per sample, in the thesis's order (§3.2.2 steps 2-5, §4.1):
    p_raw = (V − V_null + C_comp)/S                       (per axis, the thesis's code: V_null = Gyro_Vref, S = SFg)
    p_filt: ÿ + 2ζω_n ẏ + ω_n² y = ω_n² p_raw, one RK4 step (filter.py); p_filt = p_raw if not lowpass
    x      = A·(p_filt − b_static)                        (static compensation, then the alignment A)
    p_comp = x − b_dyn1 − s_dyn2·(t − t̄)                  (compensation.py)
    e ← e ⊗ exp(½ p_comp dt), renormalised; att_gyro = Z-Y-X Euler of e (eq. 2.21-2.26)

``running`` is latched at its first rise (the Ethernet trigger of §3.4): before it the
online static calibration accumulates; at it the calibration freezes, the dynamic windows start
and the attitude restarts from att0 (the gyro computer starts its attitude at the trigger);
before it the attitude integrates from att0 too, so a record at rest shows the raw drift.
"""
from __future__ import annotations

import math

import numpy as np

from ..common.core import Core
from ..common.ports import AXES, EULER, EULER_MAX, EULER_MIN, Port
from ..common.rotation import euler_from_quat, quat_from_euler, quat_step
from .compensation import DYN2_METHODS, STATIC_MODES, DynamicCompensation, StaticCompensation
from .filter import lowpass_rk4, rk4_stable

SF_ADXRS150 = 0.0125 / (math.pi / 180.0)  # 12.5 mV/(°/s) in V/(rad/s)
RATE_RANGE = 150.0 * math.pi / 180.0  # rad/s: the ADXRS150's range, the largest static bias it can have
V3 = dict(shape=(3,), labels=AXES)


class Compensator(Core):
    """Gyro volts → compensated body rates and the gyro-only attitude."""

    PORTS = (
        Port("v_null", "parameter", "Null (zero-rate) voltage V_null (the thesis's Gyro_Vref)", unit="V",
             start=(2.5, 2.5, 2.5),
             min=-10.0, max=10.0, **V3),
        Port("scale_factor", "parameter", "Scale factor S (the thesis's SFg)", unit="V/(rad/s)",
             start=(SF_ADXRS150,) * 3,
             min=1e-4, max=10.0, **V3),
        Port("C_comp", "parameter", "Basic compensation voltage Gyro_Comp_g", unit="V", start=(0.0, 0.0, 0.0),
             min=-1.0, max=1.0, **V3),
        Port("omega_n", "parameter", "Low-pass natural frequency", unit="rad/s",
             start=(2 * math.pi * 20.0,) * 3, min=0.1, max=2 * math.pi * 200.0, **V3),
        Port("zeta", "parameter", "Low-pass damping ratio", start=(math.sqrt(0.5),) * 3, min=0.05, max=10.0, **V3),
        Port("lowpass", "parameter", "Low-pass filter on (off: the raw rate goes on, figs 4-1/4-2)", type="Boolean",
             unit="", start=True),
        Port("static_mode", "parameter", "Static compensation: off, offline (bias_offline, from many rest runs) "
             "or online (this run's rest-window mean)", type="Enumeration", unit="", start="online",
             choices=STATIC_MODES),
        Port("bias_offline", "parameter", "Static bias of the offline calibration (static_mode = offline)",
             unit="rad/s", start=(0.0, 0.0, 0.0), min=-RATE_RANGE, max=RATE_RANGE, display_unit="deg/s", **V3),
        Port("align_matrix", "parameter", "Alignment correction A applied to the statically compensated rate "
             "(the inverse of the identified scale-factor and misalignment matrix; I = none)", unit="1",
             shape=(3, 3), start=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)), min=-2.0, max=2.0),
        Port("dyn1", "parameter", "Dynamic compensation 1 (moving-window mean) on", type="Boolean", unit="",
             start=False),
        Port("dyn2", "parameter", "Dynamic compensation 2 (window slope, non-primary axes) on", type="Boolean",
             unit="", start=False),
        Port("dyn2_method", "parameter", "Dynamic-2 slope: endpoints (thesis: start/end samples) or window_means "
             "(difference of consecutive window means)", type="Enumeration", unit="", start="endpoints",
             choices=DYN2_METHODS),
        Port("window", "parameter", "Dynamic compensation window (one motion period)", type="Integer", unit="",
             start=300, min=1, max=1_000_000),
        Port("dyn_skip", "parameter", "Windows after the rise whose mean/slope is not used (the smooth start and "
             "the mechanism's ringing after it are not periods of the steady motion; 0 = literal thesis)",
             type="Integer", unit="", start=2, min=0, max=1_000_000),
        Port("primary_axis", "parameter", "Primary sensing axis of the motion (1 = x, 2 = y, 3 = z)",
             type="Integer", unit="", start=2, min=1, max=3),
        Port("att0", "parameter", "Initial attitude", unit="rad", start=(0.0, 0.0, 0.0),
             shape=(3,), labels=EULER, display_unit="deg", min=EULER_MIN,
             max=EULER_MAX),
        Port("volts", "input", "Gyro output voltage", unit="V", start=(2.5, 2.5, 2.5), min=-10.0, max=10.0, **V3),
        Port("running", "input", "Motion has started (Ethernet trigger)", type="Boolean", unit="", start=False),
        Port("rate_raw", "output", "Rate from volts", unit="rad/s", start=(0.0, 0.0, 0.0), **V3),
        Port("rate_filt", "output", "Low-pass filtered rate", unit="rad/s", start=(0.0, 0.0, 0.0), **V3),
        Port("rate_comp", "output", "Compensated rate", unit="rad/s", start=(0.0, 0.0, 0.0), **V3),
        Port("att_gyro", "output", "Gyro-only attitude (quaternion integration)", unit="rad", start=(0.0, 0.0, 0.0),
             shape=(3,), labels=EULER, display_unit="deg"),
        Port("bias_static", "output", "Static bias applied", unit="rad/s", start=(0.0, 0.0, 0.0), **V3),
        Port("bias_dyn1", "output", "Dynamic-1 bias applied", unit="rad/s", start=(0.0, 0.0, 0.0), **V3),
        Port("slope_dyn2", "output", "Dynamic-2 slope applied", unit="rad/s2", start=(0.0, 0.0, 0.0), **V3),
    )

    def _configure(self) -> None:
        p = self.p
        # ranges of single values: the ports' min/max (checked by Core)
        self._offset = [float(c - v) for c, v in zip(p["C_comp"], p["v_null"])]
        self._sf = [float(s) for s in p["scale_factor"]]
        self._wn = [float(w) for w in p["omega_n"]]
        self._zeta = [float(z) for z in p["zeta"]]
        self._e0 = tuple(float(v) for v in quat_from_euler(*p["att0"]))
        self._align = None if np.array_equal(p["align_matrix"], np.eye(3)) else p["align_matrix"].tolist()
        self._dt_checked = None

    def reset(self) -> None:
        p = self.p
        self.static = StaticCompensation(p["static_mode"], p["bias_offline"])
        self.dynamic = DynamicCompensation(p["window"], p["primary_axis"], p["dyn1"], p["dyn2"], p["dyn2_method"],
                                            p["dyn_skip"])
        self.started = False
        self.yf = None  # filter state (y, ẏ) per axis; set from the first sample
        self.e = self._e0
        raw = self._rate(self.input_starts())
        b = self.static.bias
        comp = self._aligned([raw[k] - b[k] for k in range(3)])
        self.y = np.array(raw + raw + comp + [float(a) for a in p["att0"]] + b + [0.0] * 6)

    def _rate(self, u) -> list[float]:
        """p = (V − V_null + C_comp)/S per axis."""
        off, sf = self._offset, self._sf
        return [(u[0] + off[0]) / sf[0], (u[1] + off[1]) / sf[1], (u[2] + off[2]) / sf[2]]

    def _check_dt(self, dt: float) -> None:
        for k in range(3):
            if not rk4_stable(self._wn[k], self._zeta[k], dt):
                self.require("omega_n", False, f"RK4 unstable at dt = {dt} s with zeta = {self._zeta[k]}")
        self._dt_checked = dt

    def _lowpass(self, raw, dt: float) -> list[float]:
        """One RK4 step of each axis's second-order low pass; returns p_filt."""
        if dt != self._dt_checked:
            self._check_dt(dt)
        if self.yf is None:  # start the filter at rest on the first sample: no start transient
            self.yf = [(r, 0.0) for r in raw]
        wn, zeta = self._wn, self._zeta
        self.yf = [lowpass_rk4(y, v, raw[k], wn[k], zeta[k], dt) for k, (y, v) in enumerate(self.yf)]
        return [yv[0] for yv in self.yf]

    def _aligned(self, x) -> list[float]:
        """A·x: the alignment correction (skipped for A = I, which leaves x bit for bit)."""
        A = self._align
        if A is None:
            return x
        return [A[0][0] * x[0] + A[0][1] * x[1] + A[0][2] * x[2], A[1][0] * x[0] + A[1][1] * x[1] + A[1][2] * x[2],
                A[2][0] * x[0] + A[2][1] * x[1] + A[2][2] * x[2]]

    def step(self, t: float, dt: float, u) -> np.ndarray:
        """Advance one sample with volts and running held over [t, t + dt]."""
        u = u.tolist() if isinstance(u, np.ndarray) else list(u)
        self.check_inputs(u)
        raw = self._rate(u)
        filt = self._lowpass(raw, dt) if self.p["lowpass"] else raw
        if u[3] > 0.5 and not self.started:
            self.started = True
            self.e = self._e0
        x = self._aligned(self.static.apply(filt, calibrating=not self.started))
        if self.started:
            comp, b1, s2 = self.dynamic.apply(x, dt)
        else:
            comp, b1, s2 = x, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        self.e = quat_step(self.e, comp[0], comp[1], comp[2], dt)
        self.y = np.array(raw + filt + comp + list(euler_from_quat(self.e)) + self.static.bias + b1 + s2)
        return self.y
