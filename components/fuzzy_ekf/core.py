"""FuzzyEKF model core: the thesis's intelligent EKF (thesis §3.3, §3.4), or a bias-augmented filter.

``filter = fuzzy_ekf`` (default):
Per sample, with the inputs held over [t, t + dt] (so the held measurement is also the one at
t + dt, the thesis's loop: read the gyro, predict, read the FK attitude, update):
    z      = att_meas delayed by meas_delay samples (the Ethernet link, §3.4)
    x⁻     = x + T·E(x)·u                      (ekf.predict_state)
    y      = wrap(z − x⁻) ∈ (−π, π]            (innovation)
    f      = fuzzy_weight(y/e_scale, y_prev/e_scale) per axis (fuzzy.py, table 3-1)
    α, β   = (0, 0) fixed | (f, f) thesis | (f, −f) ratio
    P⁻     = F P Fᵀ + Q·max(1 + β, floor)
    x, P   = update with R·max(1 + α, floor)   (Joseph form)
Before ``running`` first rises the filter waits (the gyro computer waits for the trigger, §3.4):
x = x0, P = P0, α = β = 0, and the innovation z − x0 is reported; it starts at the rise and
then ignores ``running``.
``filter = bias_kf | adaptive_bias_kf`` (ours): bias_kf.py on the same z, the same waiting; its Q
from the gyro's arw, bias_instability, bias_corr_time, rrw (and scale_error), its R from fk_error.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from ..common.core import Core
from ..common.ports import ANGLE_LIMIT, EULER, EULER_MAX, EULER_MIN, Port
from ..common.rotation import wrap_angle
from ..common.state import StateError
from . import ekf
from .bias_kf import BiasKF
from .fuzzy import fuzzy_weight

FILTERS = ("fuzzy_ekf", "bias_kf", "adaptive_bias_kf")
MODES = ("thesis", "full")
WEIGHTINGS = ("fixed", "thesis", "ratio")
A3 = dict(shape=(3,), labels=EULER)
V3 = dict(shape=(3,), labels=("x", "y", "z"))
DEG = math.pi / 180.0
Q_DEFAULT = (5e-7, 2e-7, 5e-7)  # rad² per step: Q/R = 0.05, 0.02, 0.05, tuned by benchmarks/tune_ekf.py


def _wrap(a: float) -> float:
    """a wrapped to (−π, π] (scalar fast path of rotation.wrap_angle)."""
    return a if -math.pi < a <= math.pi else wrap_angle(a)


class FuzzyEKF(Core):
    """Attitude EKF fusing gyro rates (process) and the FK attitude (measurement), fuzzy-weighted Q, R."""

    PORTS = (
        Port("filter", "parameter", "fuzzy_ekf (the thesis's, Euler state), bias_kf (Euler + gyro biases, noise from "
             "the gyro and FK parameters) or adaptive_bias_kf (bias_kf with R by covariance matching)",
             type="Enumeration", unit="", start="fuzzy_ekf", choices=FILTERS),
        Port("mode", "parameter", "F = I (thesis, eq. 3.14) or linearised (full)", type="Enumeration", unit="",
             start="thesis", choices=MODES),
        Port("weighting", "parameter", "Q/R weights: fixed (alpha = beta = 0), thesis (alpha = beta = fuzzy) "
             "or ratio (alpha = fuzzy, beta = -fuzzy)", type="Enumeration", unit="", start="thesis",
             choices=WEIGHTINGS),
        Port("Q", "parameter", "Process noise variance per step (diagonal)", unit="rad2", start=Q_DEFAULT,
             min=0.0, max=1.0, **A3),
        Port("R", "parameter", "Measurement noise variance (diagonal)", unit="rad2", start=(1e-5,) * 3, min=1e-15,
             max=1.0, **A3),
        Port("x0", "parameter", "Initial attitude estimate (eq. 3.21)", unit="rad", start=(0.0,) * 3,
             display_unit="deg", min=EULER_MIN, max=EULER_MAX, **A3),
        Port("P0", "parameter", "Initial covariance diagonal (eq. 3.22)", unit="rad2", start=(0.0,) * 3,
             min=0.0, max=10.0, **A3),
        Port("e_scale", "parameter", "Innovation that maps to 1 on the fuzzy universe", unit="rad",
             start=(DEG,) * 3, display_unit="deg", min=1e-6, max=1.0, **A3),
        Port("weight_floor", "parameter", "Lower limit of 1 + alpha and 1 + beta", start=0.05, min=1e-3,
             max=1.0),
        Port("theta_max", "parameter", "Pitch beyond which the Euler state is flagged singular", unit="rad",
             start=85.0 * DEG, display_unit="deg", min=0.01, max=89.9 * DEG),
        Port("meas_delay", "parameter", "Delay of att_meas (Ethernet), samples", type="Integer", unit="", start=0,
             min=0, max=1000),
        Port("arw", "parameter", "bias filters: gyro angle random walk N", unit="rad/s0.5", start=(0.05 * DEG,) * 3,
             display_unit="deg/s0.5", min=0.0, max=1.0, **V3),
        Port("bias_instability", "parameter", "bias filters: gyro bias instability B", unit="rad/s",
             start=(50.0 * DEG / 3600.0,) * 3, display_unit="deg/h", min=0.0, max=1.0, **V3),
        Port("bias_corr_time", "parameter", "bias filters: correlation time of the bias instability", unit="s",
             start=(20.0,) * 3, min=1e-3, max=1e6, **V3),
        Port("rrw", "parameter", "bias filters: gyro rate random walk K", unit="rad/s1.5", start=(3e-4 * DEG,) * 3,
             display_unit="deg/s1.5", min=0.0, max=1.0, **V3),
        Port("bias_sigma0", "parameter", "bias filters: initial bias uncertainty (1 sigma)", unit="rad/s",
             start=(50.0 * DEG / 3600.0,) * 3, display_unit="deg/s", min=0.0, max=1.0, **V3),
        Port("fk_error", "parameter", "bias filters: white FK attitude error (1 sigma), R = fk_error^2", unit="rad",
             start=(0.1 * DEG,) * 3, display_unit="deg", min=1e-9, max=1.0, **A3),
        Port("fk_colour", "parameter", "bias filters: SD of the FK's coloured (band-pass) error in motion, the "
             "resonant shaping state's", unit="rad", start=(0.0,) * 3, display_unit="deg", min=0.0, max=1.0, **A3),
        Port("fk_colour_frequency", "parameter", "bias filters: centre frequency of the FK shaping state per axis "
             "(0: no shaping state on that axis, else 0.5-45 Hz: below the 50 Hz Nyquist frequency of the 10 ms "
             "step)", unit="Hz", start=(0.0,) * 3, min=0.0, max=45.0, **A3),
        Port("fk_colour_damping", "parameter", "bias filters: damping ratio (relative width) of the FK shaping state "
             "per axis", start=(0.15,) * 3, min=0.01, max=10.0, **A3),
        Port("fk_colour_order", "parameter", "bias filters: resonators in series in the FK shaping state, 1 or 2 "
             "(with two the band-pass skirts fall as f^2 instead of f; a third's Q is singular in double precision)",
             type="Integer", unit="", start=1, min=1, max=2),
        Port("fk_ring_frequency", "parameter", "bias filters: frequency of the ringing line on attitude axis i (row: "
             "roll, pitch, yaw) driven by the motion about body axis j (column: x, y, z), a lightly damped "
             "transmission mode (0: none, else 0.5-45 Hz)", unit="Hz", shape=(3, 3), start=((0.0,) * 3,) * 3,
             min=0.0, max=45.0),
        Port("fk_ring_damping", "parameter", "bias filters: damping ratio of each ringing line (rows and columns "
             "as fk_ring_frequency)", shape=(3, 3), start=((0.02,) * 3,) * 3, min=0.001, max=10.0),
        Port("fk_ring_gain", "parameter", "bias filters: SD of each ringing line per unit of the body rate about "
             "its driving axis (rows and columns as fk_ring_frequency): the line's SD is gain·m_j, m_j^2 = "
             "rate_j^2 low-passed over motion_time less its ARW part", unit="s", shape=(3, 3),
             start=((0.0,) * 3,) * 3, min=0.0, max=1.0),
        Port("scale_error", "parameter", "bias filters: gyro scale-factor and misalignment uncertainty (1 sigma), "
             "process noise (scale_error·rate·dt)^2", start=(0.0,) * 3, min=0.0, max=1.0, **V3),
        Port("fk_lead", "parameter", "bias filters: time by which the FK attitude leads the true one "
             "(measurement a + fk_lead·da/dt)", unit="s", start=(0.0,) * 3, min=-0.1, max=0.1, **A3),
        Port("fk_lead_threshold", "parameter", "bias filters: body rate m below which the FK lead fades out, "
             "scaled by m^2/(m^2 + fk_lead_threshold^2) (0: never; at rest the lead adds only fk_lead times the "
             "gyro's noise)", unit="rad/s", start=0.0, display_unit="deg/s", min=0.0, max=10.0),
        Port("fk_delay", "parameter", "bias filters: time by which the FK attitude leads the true one, taken out "
             "of the FK's own samples: the update compares the state with att_meas(t - fk_delay), linearly "
             "interpolated (fk_lead takes it out through the gyro rate instead)", unit="s", start=(0.0,) * 3,
             min=0.0, max=0.1, **A3),
        Port("fk_error_rest", "parameter", "bias filters: white FK attitude error at rest (1 sigma); R moves from "
             "fk_error_rest^2 at rest to fk_error^2 in motion as m^2/(m^2 + motion_threshold^2)", unit="rad",
             start=(0.1 * DEG,) * 3, display_unit="deg", min=1e-9, max=1.0, **A3),
        Port("fk_error_rate", "parameter", "bias filters: FK attitude error per unit of the body rate about its "
             "axis (1 sigma): R_ii grows by (fk_error_rate_i·m_i)^2, m_i^2 = rate_i^2 low-passed over motion_time "
             "less its ARW part", unit="s", start=(0.0,) * 3, min=0.0, max=1.0, **A3),
        Port("motion_threshold", "parameter", "bias filters: body rate m at which R is halfway between rest and "
             "motion; m^2 = |rate|^2 low-passed over motion_time less its ARW part", unit="rad/s", start=DEG,
             display_unit="deg/s", min=1e-6, max=10.0),
        Port("motion_time", "parameter", "bias filters: time constant of the motion's low pass (at least two "
             "10 ms steps)", unit="s", start=1.0, min=0.02, max=1e3),
        Port("adapt_time", "parameter", "adaptive_bias_kf: covariance-matching time constant (at least two "
             "10 ms steps)", unit="s", start=(10.0,) * 3, min=0.02, max=1e6, **A3),
        Port("rate", "input", "Compensated gyro rate", unit="rad/s", start=(0.0,) * 3, shape=(3,),
             labels=("x", "y", "z"), min=-50.0, max=50.0),
        Port("att_meas", "input", "Forward-kinematics attitude", unit="rad", start=(0.0,) * 3, display_unit="deg",
             min=-ANGLE_LIMIT, max=ANGLE_LIMIT, **A3),
        Port("running", "input", "Motion has started (Ethernet trigger)", type="Boolean", unit="", start=False),
        Port("att_est", "output", "Estimated attitude", unit="rad", start=(0.0,) * 3, display_unit="deg", **A3),
        Port("alpha", "output", "R weight alpha", start=(0.0,) * 3, **A3),
        Port("beta", "output", "Q weight beta", start=(0.0,) * 3, **A3),
        Port("innovation", "output", "Innovation z - x⁻, wrapped (bias filters: z(t - fk_delay) - h)", unit="rad",
             start=(0.0,) * 3, display_unit="deg", **A3),
        Port("P_diag", "output", "Covariance diagonal", unit="rad2", start=(0.0,) * 3, **A3),
        Port("bias_est", "output", "Estimated gyro bias (bias filters; 0 for fuzzy_ekf)", unit="rad/s",
             start=(0.0,) * 3, **V3),
        Port("singular", "output", "|pitch| > theta_max: Euler kinematics limited", type="Boolean", unit="",
             start=False),
    )

    def _configure(self) -> None:
        p = self.p
        f_c = p["fk_colour_frequency"]
        self.require("fk_colour_frequency", bool(np.all((f_c == 0.0) | (f_c >= 0.5))),
                     "each must be 0 (no shaping state on that axis) or >= 0.5 Hz")
        f_r = p["fk_ring_frequency"]
        self.require("fk_ring_frequency", bool(np.all((f_r == 0.0) | (f_r >= 0.5))),
                     "each must be 0 (no ringing line there) or >= 0.5 Hz")
        # ranges of single values: the ports' min/max (checked by Core)
        self._q = [float(v) for v in p["Q"]]
        self._r = [float(v) for v in p["R"]]
        self._inv_scale = [1.0 / float(v) for v in p["e_scale"]]
        self._cos_min = math.cos(p["theta_max"])

    def reset(self) -> None:
        p = self.p
        self.x = [float(v) for v in p["x0"]]
        self.P = [[float(p["P0"][i]) if i == j else 0.0 for j in range(3)] for i in range(3)]  # nested lists (ekf.py)
        self.e_prev = [0.0, 0.0, 0.0]
        self.started = False
        self.z_buffer = deque(maxlen=p["meas_delay"] + 1)
        self.kf = None  # the bias filter, made at the rise of running (its Q is per step of the given dt)
        self.y = self._outputs(self._innovation(self.input_starts()[3:6]), [0.0] * 3, [0.0] * 3, False)

    def _innovation(self, z) -> list[float]:
        x = self.x
        return [_wrap(z[0] - x[0]), _wrap(z[1] - x[1]), _wrap(z[2] - x[2])]

    def _outputs(self, innov, alpha, beta, singular: bool) -> np.ndarray:
        if self.kf is None:
            P, bias = [self.P[0][0], self.P[1][1], self.P[2][2]], [0.0] * 3
        else:
            P, bias = self.kf.P.diagonal()[:3].tolist(), self.kf.x[3:6].tolist()
        return np.array(self.x + alpha + beta + innov + P + bias + [float(singular)])

    def _bias_kf(self, dt: float) -> BiasKF:
        """The bias filter of the parameters, Q per step of dt (bias_kf.py)."""
        p = self.p
        q_bias = (p["rrw"] ** 2 + 2.0 * p["bias_instability"] ** 2 / p["bias_corr_time"]) * dt
        return BiasKF(p["x0"], p["P0"], p["bias_sigma0"] ** 2, p["arw"] ** 2 * dt, q_bias, p["fk_error"] ** 2,
                      p["fk_colour"] ** 2, p["fk_colour_frequency"], p["fk_colour_damping"], p["scale_error"],
                      p["adapt_time"] if p["filter"] == "adaptive_bias_kf" else None, dt, self._cos_min,
                      p["fk_lead"], p["fk_error_rest"] ** 2, p["motion_threshold"], p["motion_time"],
                      p["fk_error_rate"] ** 2, p["fk_lead_threshold"], p["fk_delay"], p["fk_colour_order"],
                      p["fk_ring_frequency"], p["fk_ring_damping"], p["fk_ring_gain"])

    def check_state(self) -> None:
        """The covariances are symmetric (to 1e-9 of their largest element) with a non-negative
        diagonal; the delayed measurements are attitude triples."""
        for name, P in (("P", np.array(self.P)), ("kf.P", None if self.kf is None else self.kf.P)):
            if P is None:
                continue
            scale = float(np.abs(P).max()) if P.size else 0.0
            if not (np.all(np.diag(P) >= 0) and np.all(np.abs(P - P.T) <= 1e-9 * scale)):
                raise StateError(f"state: covariance {name} is not symmetric with a non-negative diagonal")
        if not all(type(z) is list and len(z) == 3 and all(type(v) is float for v in z) for z in self.z_buffer):
            raise StateError("state: z_buffer holds something other than attitude triples")

    def step(self, t: float, dt: float, u) -> np.ndarray:
        """One predict/update cycle with rate, att_meas and running held over [t, t + dt]."""
        u = u.tolist() if isinstance(u, np.ndarray) else list(u)
        self.check_inputs(u)
        self.z_buffer.append(u[3:6])
        z = self.z_buffer[0]
        if u[6] > 0.5:
            self.started = True
        if not self.started:
            self.y = self._outputs(self._innovation(z), [0.0] * 3, [0.0] * 3, False)
            return self.y
        if self.p["filter"] != "fuzzy_ekf":
            return self._step_bias_kf(dt, u[0:3], z)
        rate, x = u[0:3], self.x
        x_pred, singular = ekf.predict_state(x, rate, dt, self._cos_min)
        F = ekf.process_jacobian(x, rate, dt, self._cos_min) if self.p["mode"] == "full" else None
        self.x = x_pred
        innov = self._innovation(z)
        alpha, beta = self._weights(innov)
        floor = self.p["weight_floor"]
        q = [qi * max(1.0 + b, floor) for qi, b in zip(self._q, beta)]
        r = [ri * max(1.0 + a, floor) for ri, a in zip(self._r, alpha)]
        x_new, self.P, _ = ekf.update(x_pred, ekf.covariance_predict(self.P, F, q), innov, r)
        self.x = [_wrap(v) for v in x_new]
        self.y = self._outputs(innov, alpha, beta, singular)
        return self.y

    def _step_bias_kf(self, dt: float, rate, z) -> np.ndarray:
        if self.kf is None:
            self.kf = self._bias_kf(dt)
        singular = self.kf.predict(rate, dt)
        innov = self.kf.update(np.asarray(z), _wrap).tolist()
        self.x = self.kf.x[:3].tolist()
        self.y = self._outputs(innov, [0.0] * 3, [0.0] * 3, singular)
        return self.y

    def _weights(self, innov) -> tuple[list[float], list[float]]:
        """(α, β) per axis from the fuzzy controller on e(k), e(k−1) (normalised innovations)."""
        weighting = self.p["weighting"]
        if weighting == "fixed":
            return [0.0] * 3, [0.0] * 3
        e = [innov[k] * self._inv_scale[k] for k in range(3)]
        f = [fuzzy_weight(e[k], self.e_prev[k]) for k in range(3)]
        self.e_prev = e
        return f, (f if weighting == "thesis" else [-v for v in f])
