"""Platform: the 3-leg 6-DOF motion platform as a model core.

Per 10 ms step: commanded pose → joint commands by the closed-form IK of the
NOMINAL geometry, clamped to the strokes; six servo loops (different
bandwidths) sub-stepped to the motor-side joint values; each actuator's
transmission (backlash, then a compliance mode with its own frequency,
transmission.py) gives the load-side joint values; the REAL mechanism (seeded
geometry error) gives the mechanism pose from those (Newton, analytic
Jacobian); a lightly damped structural mode deflects the plate from it
(driven by the mechanism's angular acceleration). The motor-side joints are
quantised (encoders, linear scales) and the forward kinematics of the nominal
geometry (Newton with the numerical Jacobian, warm-started) gives the
measured pose: it sees the servos' asynchrony, not what happens after them
unless it takes the play (fk_backlash) and the quasi-static deflection
(fk_compliance) of the transmissions out of the encoder values and puts the
structural modes' quasi-static deflection (fk_mode) on its attitude. The true body rate is the
step mean from the true attitude's increment (rotation_rate), so it integrates to the true attitude. The
step runs in plain Python floats (see kinematics.py).
"""
from __future__ import annotations

import math

import numpy as np

from ..common.core import Core, InputError, ParameterError
from ..common.ports import EULER, PLATE_POSITION_MAX, PLATE_POSITION_MIN, Port
from . import kinematics as kin
from .geometry import perturbed, three_rail
from .servo import ServoBank, second_order
from .transmission import Transmission

JOINTS = ("l1", "l2", "l3", "s1", "s2", "s3")
DEG = math.pi / 180.0
TRUTH_TOL = 1e-12  # estimated remaining error at which the real mechanism's pose counts as solved (m, rad)
MAX_CONDITION = 1e6  # a home-pose joint Jacobian worse than this is a singular geometry
BACKLASH = (0.3e-3,) * 6  # m: play of screw, nut, couplings and joints of a lab machine
TRANSMISSION_FREQUENCY = (4.0, 4.6, 5.3, 3.0, 3.5, 4.1)  # Hz: all different, so the load sides are not in sync
MODE_FREQUENCY = (9.0, 5.0, 12.0)  # Hz: the plate and payload's structural modes (along MODE_AXES)
MIN_FREQUENCY = 0.5  # Hz: the lowest transmission and mode frequency (and fk_compliance, fk_mode other than 0)
FK_SOURCES = ("encoders", "command")
MODE_AXES = (math.pi / 6, 0.0, math.pi / 6)  # rad: plate + payload principal axes turned 30° (roll), 30° (yaw)


class Platform(Core):
    """3-leg 6-DOF platform: servos, real mechanism, structural mode, encoders, FK."""

    PORTS = (
        Port("rail_radius", "parameter", "distance of each rail's centre from the base centre", "m", 0.40,
             min=0.05, max=5.0),
        Port("rail_direction", "parameter", "angle from the radial direction to the rail (pi/2 = tangential)",
             "rad", math.pi / 2, display_unit="deg", min=-math.pi, max=math.pi),
        Port("rail_half_length", "parameter", "half length of each rail (slider stroke is twice this)", "m", 0.20,
             min=0.01, max=2.0),
        Port("joint_radius", "parameter", "radius of the top-plate joint circle", "m", 0.25, min=0.05, max=5.0),
        Port("home_height", "parameter", "plate height at the home (work) pose", "m", 0.50, min=0.05, max=5.0),
        Port("leg_min", "parameter", "shortest leg length (stroke limit)", "m", 0.42, min=0.01, max=10.0),
        Port("leg_max", "parameter", "longest leg length (stroke limit)", "m", 0.62, min=0.01, max=10.0),
        Port("servo_bandwidth", "parameter", "closed-loop natural frequency of each actuator servo", "Hz",
             (8.0, 9.0, 10.0, 15.0, 17.0, 19.0), shape=(6,), labels=JOINTS, min=0.1, max=200.0),
        Port("servo_damping", "parameter", "damping ratio of each actuator servo", "1",
             (0.8,) * 6, shape=(6,), labels=JOINTS, min=0.05, max=10.0),
        Port("n_substeps", "parameter", "servo sub-steps per step", "", 10, type="Integer", min=1, max=1000),
        Port("resolution", "parameter", "encoder (legs) and linear-scale (sliders) resolution", "m",
             (2e-6,) * 3 + (5e-6,) * 3, shape=(6,), display_unit="mm", labels=JOINTS, min=1e-9, max=1e-3),
        Port("backlash", "parameter", "dead band (play) of each actuator's transmission after its encoder", "m",
             BACKLASH, shape=(6,), display_unit="mm", labels=JOINTS, min=0.0, max=5e-3),
        Port("transmission_frequency", "parameter", "natural frequency of each actuator's transmission "
             "compliance (load against motor side)", "Hz", TRANSMISSION_FREQUENCY, shape=(6,), labels=JOINTS,
             min=MIN_FREQUENCY, max=5000.0),
        Port("transmission_damping", "parameter", "damping ratio of each actuator's transmission compliance", "1",
             (0.02,) * 6, shape=(6,), labels=JOINTS, min=1e-3, max=10.0),
        Port("transmission_travel", "parameter", "largest deflection of a transmission compliance (it bottoms out)",
             "m", 2e-3, display_unit="mm", min=1e-6, max=0.05),
        Port("geometry_error", "parameter", "standard deviation of each real rail end and joint coordinate "
             "from the nominal", "m", 0.05e-3, display_unit="mm", min=0.0, max=5e-3),
        Port("mode_frequency", "parameter", "natural frequency of each structural mode (along mode_axes)", "Hz",
             MODE_FREQUENCY, shape=(3,), labels=EULER, min=MIN_FREQUENCY, max=5000.0),
        Port("mode_damping", "parameter", "damping ratio of the structural mode", "1",
             (0.03, 0.03, 0.03), shape=(3,), labels=EULER, min=1e-3, max=10.0),
        Port("mode_axes", "parameter", "Z-Y-X angles of the structural modes' axes from the body axes", "rad",
             MODE_AXES, shape=(3,), display_unit="deg", labels=EULER, min=-math.pi, max=math.pi),
        Port("fk_tol", "parameter", "FK Newton tolerance: the largest element of the estimated remaining error, "
             "theta/(1 - theta) times the last step with theta the contraction of the last two, in SI units "
             "(metres for x, y, z, radians for the angles)", "1", 1e-10, min=1e-15, max=1e-3),
        Port("fk_max_iter", "parameter", "FK Newton iteration limit", "", 20, type="Integer", min=1, max=1000),
        Port("fk_jacobian_step", "parameter", "FK forward-difference step of the numerical Jacobian", "1", 1e-7,
             min=1e-12, max=1e-3),
        Port("fk_source", "parameter", "joint values the FK reads: encoders (the measured motor side) or "
             "command (the commanded joints, the theoretical value)", "", "encoders", type="Enumeration",
             choices=FK_SOURCES),
        Port("fk_backlash", "parameter", "play the FK takes out of the encoder values (backlash compensation, "
             "fk_source = encoders): it reads the play operator of this width on q_meas, q_B = clip(q_B, q_meas - "
             "fk_backlash/2, q_meas + fk_backlash/2), centred at home; 0: none", "m", (0.0,) * 6, shape=(6,),
             display_unit="mm", labels=JOINTS, min=0.0, max=5e-3),
        Port("fk_compliance", "parameter", "natural frequency f of each transmission compliance the FK takes out of "
             "its joint values quasi-statically (fk_source = encoders, after fk_backlash): it reads q - a/(2 pi f)^2, "
             "a their acceleration (second difference, low-passed at fk_compliance_cutoff); 0: none, else >= 0.5 Hz",
             "Hz", (0.0,) * 6, shape=(6,), labels=JOINTS, min=0.0, max=5000.0),
        Port("fk_mode", "parameter", "natural frequency f of each structural mode (along mode_axes) whose quasi-static "
             "deflection the FK puts on its attitude: R_fk R(V d), d = -V^T alpha/(2 pi f)^2, alpha the FK attitude's "
             "angular acceleration (second difference of its step-mean body rate, low-passed at fk_compliance_cutoff); "
             "0: none, else >= 0.5 Hz", "Hz", (0.0,) * 3, shape=(3,), labels=EULER, min=0.0, max=5000.0),
        Port("fk_compliance_cutoff", "parameter", "cut-off of the first-order low-pass on the accelerations of "
             "fk_compliance and fk_mode", "Hz", 5.0, min=0.01, max=1000.0),
        Port("seed", "parameter", "seed of the real mechanism's geometry error", "", 0, type="Integer",
             min=0, max=2**31 - 1),
        Port("pos_cmd", "input", "commanded plate position (the plate above the base: z > 0)", "m",
             (0.0, 0.0, 0.50), shape=(3,), display_unit="mm", labels=("x", "y", "z"),
             min=PLATE_POSITION_MIN, max=PLATE_POSITION_MAX),
        Port("att_cmd", "input", "commanded plate attitude", "rad", (0.0, 0.0, 0.0), shape=(3,),
             display_unit="deg", labels=EULER, min=(-math.pi / 2, -math.pi / 2, -math.pi),
             max=(math.pi / 2, math.pi / 2, math.pi)),
        Port("pos_true", "output", "true plate position", "m", (0.0, 0.0, 0.50), shape=(3,),
             display_unit="mm", labels=("x", "y", "z")),
        Port("att_true", "output", "true plate attitude", "rad", (0.0, 0.0, 0.0), shape=(3,),
             display_unit="deg", labels=EULER),
        Port("rate_true", "output", "true body rate, the mean over the step (it integrates to att_true)",
             "rad/s", (0.0, 0.0, 0.0), shape=(3,),
             display_unit="deg/s", labels=("p", "q", "r")),
        Port("pos_fk", "output", "plate position by forward kinematics of the joints fk_source names", "m",
             (0.0, 0.0, 0.50), shape=(3,), display_unit="mm", labels=("x", "y", "z")),
        Port("att_fk", "output", "plate attitude by forward kinematics of the joints fk_source names", "rad",
             (0.0, 0.0, 0.0), shape=(3,), display_unit="deg", labels=EULER),
        Port("q_meas", "output", "measured (quantised) joint values", "m", (0.0,) * 6, shape=(6,),
             display_unit="mm", labels=JOINTS),
        Port("fk_iterations", "output", "Newton iterations of this step's FK", "", 0, type="Integer"),
        Port("fk_converged", "output", "FK converged (else pos_fk/att_fk hold the last good pose)", "", True,
             type="Boolean"),
        Port("saturated", "output", "a joint command or position hit a stroke limit in this step", "", False,
             type="Boolean"),
    )

    def _configure(self) -> None:
        p = self.p
        # ranges of single values: the ports' min/max (checked by Core)
        self.require("leg_max", p["leg_max"] > p["leg_min"], f"must be > leg_min={p['leg_min']!r}")
        self.nominal = three_rail(p["rail_radius"], p["rail_direction"], p["rail_half_length"], p["joint_radius"])
        self.home = [0.0, 0.0, p["home_height"], 0.0, 0.0, 0.0]
        q_home = kin.inverse_kinematics(self.nominal, self.home)
        cond = kin.condition_number(self.nominal, self.home, q_home, p["joint_radius"])
        if not cond < MAX_CONDITION:
            names = ("rail_radius", "rail_direction", "joint_radius", "home_height")
            raise ParameterError(f"geometry ({', '.join(names)})", tuple(p[n] for n in names),
                                 f"singular at the home pose: joint Jacobian condition number {cond:.3g}")
        self.lo = [p["leg_min"]] * 3 + [0.0] * 3
        self.hi = [p["leg_max"]] * 3 + self.nominal.rail_length.tolist()
        for i, name in enumerate(JOINTS):
            if not self.lo[i] < q_home[i] < self.hi[i]:
                raise ParameterError("leg_min, leg_max" if i < 3 else "rail_half_length",
                                     (self.lo[i], self.hi[i]), f"home {name}={q_home[i]:.6g} m is outside the stroke "
                                     "(the home pose's joints follow from rail_radius, rail_direction, joint_radius "
                                     "and home_height)")
        self.real = perturbed(self.nominal, np.random.default_rng(p["seed"]), p["geometry_error"])
        self.wn_mode = 2.0 * math.pi * p["mode_frequency"]
        self.mode_axes = kin.rotation(*p["mode_axes"].tolist())
        self.resolution = p["resolution"].tolist()
        self.fk_args = (p["fk_tol"], p["fk_max_iter"], p["fk_jacobian_step"])
        self.require("fk_compliance", all(f == 0.0 or f >= MIN_FREQUENCY for f in p["fk_compliance"].tolist()),
                     f"each must be 0 (none) or a transmission frequency, >= {MIN_FREQUENCY:g} Hz")
        self.require("fk_mode", all(f == 0.0 or f >= MIN_FREQUENCY for f in p["fk_mode"].tolist()),
                     f"each must be 0 (none) or a structural mode's frequency, >= {MIN_FREQUENCY:g} Hz")
        self.fk_flex_mode = ([1.0 / (2.0 * math.pi * f) ** 2 if f > 0.0 else 0.0 for f in p["fk_mode"].tolist()]
                             if p["fk_mode"].any() else None)  # 1/ω² per structural mode
        self.fk_encoders = p["fk_source"] == "encoders"  # the command's FK has no play and no compliance
        self.fk_half = ([0.5 * b for b in p["fk_backlash"].tolist()]
                        if self.fk_encoders and p["fk_backlash"].any() else None)
        self.fk_flex = ([1.0 / (2.0 * math.pi * f) ** 2 if f > 0.0 else 0.0 for f in p["fk_compliance"].tolist()]
                        if self.fk_encoders and p["fk_compliance"].any() else None)  # 1/ω² per actuator
        self.transmission = Transmission(p["backlash"], p["transmission_frequency"], p["transmission_damping"],
                                         p["transmission_travel"])
        self._discretise(0.01)

    def _discretise(self, dt: float) -> None:
        """Servo, transmission and mode matrices for the step dt (recomputed only if dt changes)."""
        p = self.p
        self.servo = ServoBank(2.0 * math.pi * p["servo_bandwidth"], p["servo_damping"], dt, p["n_substeps"],
                               self.lo, self.hi)
        self.transmission.discretise(dt)
        Ad, Bd = second_order(self.wn_mode, p["mode_damping"], -np.ones(3), dt)
        self.mode = [tuple(a.ravel().tolist()) + tuple(b.tolist()) for a, b in zip(Ad, Bd)]

    def reset(self) -> None:
        """Homed: joints at the IK of the home pose, at rest, the transmissions centred in their play; the
        modes at rest."""
        self.q = kin.inverse_kinematics(self.nominal, self.home)
        self.qdot = [0.0] * 6
        self.transmission.reset(self.q)
        self.q_load = list(self.q)
        self.q_play = [round(v / r) * r for v, r in zip(self.q, self.resolution)]  # fk_backlash's driven ends
        self.fk_q, self.fk_v, self.fk_a = list(self.q_play), [0.0] * 6, [0.0] * 6  # fk_compliance's q, q̇, low-passed q̈
        self.fk_dt = 0.0  # the step that gave fk_v
        self.fm_R, self.fm_w, self.fm_a, self.fm_dt = None, [0.0] * 3, [0.0] * 3, 0.0  # fk_mode's R_fk, ω, low-passed α
        self.fm_gap = 0.0  # time since the last good FK pose, beyond the step
        self.att_fk = [float(v) for v in self.home[3:6]]
        self.truth = kin.ForwardKinematics(self.real, TRUTH_TOL, 50)
        self.fk = kin.ForwardKinematics(self.nominal, *self.fk_args)
        X, _, ok = self.truth.solve(self.q, self.home)
        assert ok, "real mechanism has no pose at home"
        self.truth.linearise(X, self.q)
        self.truth.start(X, self.q)
        self.fk.start(self.home, self.q)
        self.Xdot_mech = [0.0] * 6
        self.omega_mech = [0.0] * 3
        self.delta = [0.0] * 3
        self.eta, self.eta_dot = [0.0] * 3, [0.0] * 3
        self.R_prev = self._true_rotation()
        self.y = self._outputs(*self._measure(self.q, 0.0), saturated=False, dt=0.0)

    def step(self, t: float, dt: float, u: np.ndarray) -> np.ndarray:
        u = u.tolist() if isinstance(u, np.ndarray) else list(u)
        self.check_inputs(u)
        if dt != self.servo.dt:
            self._discretise(dt)
        q_cmd = kin.inverse_kinematics(self.nominal, u)
        q_sat = [min(max(v, lo), hi) for v, lo, hi in zip(q_cmd, self.lo, self.hi)]
        self.q, self.qdot, stopped = self.servo.advance(self.q, self.qdot, q_sat)
        self.q_load, qdot_load = self.transmission.advance(self.q, self.qdot)
        self._mechanism(u, qdot_load, dt)
        self.y = self._outputs(*self._measure(q_sat, dt), saturated=q_sat != q_cmd or stopped, dt=dt)
        return self.y

    def _mechanism(self, u: list, qdot_load: list, dt: float) -> None:
        """Real mechanism pose (tracked from the last one) and rate from the load-side joints; the
        structural mode driven by the mechanism's mean angular acceleration over the step, α = Δω/dt
        (zero-order hold)."""
        X, _, ok = self.truth.track(self.q_load)
        if not ok:
            raise InputError("pos_cmd, att_cmd", np.array(u), "drives the real mechanism out of its assembly")
        self.truth.linearise(X, self.q_load)  # analytic Φ_X at the solution: eq. 2.8 and the next step's solve
        self.Xdot_mech = kin.rate(self.truth.J_inv, self.q_load, qdot_load)
        omega = kin.body_rates(X[3], X[4], self.Xdot_mech[3:])
        alpha = [(w - w0) / dt for w, w0 in zip(omega, self.omega_mech)]
        self.omega_mech = omega
        V = self.mode_axes
        alpha = _times3_transposed(V, alpha)
        new = [(a00 * d + a01 * v + b0 * a, a10 * d + a11 * v + b1 * a)
               for (a00, a01, a10, a11, b0, b1), d, v, a in zip(self.mode, self.eta, self.eta_dot, alpha)]
        self.eta, self.eta_dot = [n[0] for n in new], [n[1] for n in new]
        self.delta = _times3(V, self.eta)

    def _measure(self, q_cmd, dt: float):
        """Quantised motor-side joints (the encoders) and the nominal FK of them (fk_source = encoders; through
        the play operator of fk_backlash and the quasi-static compliance of fk_compliance, if any) or of the
        commanded joints q_cmd (command), tracked from the last good FK pose (kinematics.ForwardKinematics.track)."""
        q_meas = [round(v / r) * r for v, r in zip(self.q, self.resolution)]
        q_fk = q_meas if self.fk_encoders else q_cmd
        if self.fk_half:
            self.q_play = [min(max(b, q - h), q + h) for b, q, h in zip(self.q_play, q_meas, self.fk_half)]
            q_fk = self.q_play
        if self.fk_flex and dt > 0.0:
            q_fk = self._quasi_static(q_fk, dt)
        _, it, ok = self.fk.track(q_fk)
        if not self.fk_flex_mode:
            self.att_fk = list(self.fk.X[3:6])  # the last good pose when this solve did not converge
        elif ok:
            self.att_fk = self._mode_deflected(self.fk.X[3:6], self.fm_gap + dt)
            self.fm_gap = 0.0
        else:  # the last good attitude held; the time to the next good pose is one step of its rate
            self.fm_gap += dt
        return q_meas, it, ok

    def _low_passed_difference(self, a_bar: list, v: list, v_prev: list, dt: float, dt_prev: float) -> list[float]:
        """ā + c(a − ā), a = (v − v_prev)/(½(dt + dt_prev)) (dt alone on the first), c = 1 − exp(−2π f_c dt),
        f_c = fk_compliance_cutoff: the low-passed second difference of both quasi-static compensations."""
        c = 1.0 - math.exp(-2.0 * math.pi * self.p["fk_compliance_cutoff"] * dt)
        span = 0.5 * (dt + dt_prev) if dt_prev else dt
        return [m + c * ((w - w0) / span - m) for m, w, w0 in zip(a_bar, v, v_prev)]

    def _quasi_static(self, q: list, dt: float) -> list[float]:
        """The load side of a compliance driven quasi-statically, q_L ≈ q − ā/ω² (ë + 2ζωė + ω²e = −q̈ well
        below ω): v = Δq/dt, ā the low-passed Δv/dt (_low_passed_difference)."""
        v = [(a - b) / dt for a, b in zip(q, self.fk_q)]
        self.fk_a = self._low_passed_difference(self.fk_a, v, self.fk_v, dt, self.fk_dt)
        self.fk_q, self.fk_v, self.fk_dt = list(q), v, dt
        return [x - m * k for x, m, k in zip(q, self.fk_a, self.fk_flex)]

    def _mode_deflected(self, att: list, dt: float) -> list[float]:
        """The FK attitude with the structural modes' quasi-static deflection (η̈ + 2ζωη̇ + ω²η = −Vᵀα, η ≈
        −Vᵀα/ω² well below ω): ω_k = rotation_rate(R_k−1, R_k, dt), ᾱ the low-passed Δω/dt
        (_low_passed_difference), R = R_fk·R(V·η)."""
        R = kin.rotation(*att)
        if self.fm_R is not None and dt > 0.0:
            w = rotation_rate(self.fm_R, R, dt)
            self.fm_a = self._low_passed_difference(self.fm_a, w, self.fm_w, dt, self.fm_dt)
            self.fm_w, self.fm_dt = w, dt
        self.fm_R = R
        V = self.mode_axes  # η = −Vᵀᾱ/ω², δ = V·η
        eta = [-k * a for k, a in zip(self.fk_flex_mode, _times3_transposed(V, self.fm_a))]
        return kin.euler_angles(kin.product(R, kin.rotation(*_times3(V, eta))))

    @property
    def X_mech(self) -> list[float]:
        """The real mechanism's pose: the last solution of its tracked solve."""
        return self.truth.X

    def _true_rotation(self) -> tuple[float, ...]:
        """R_true = R(mechanism attitude)·R(δ): the plate deflected by the structural modes, δ = V·η."""
        return kin.product(kin.rotation(*self.X_mech[3:]), kin.rotation(*self.delta))

    def true_rotation(self) -> np.ndarray:
        """R_true as a 3×3 array."""
        return np.array(self._true_rotation()).reshape(3, 3)

    def _outputs(self, q_meas, it, ok, saturated, dt: float) -> np.ndarray:
        """The outputs; the body rate is the step mean ω = log(R_prevᵀ R_true)/dt (rotation_rate), so a
        rate held over the step rotates R_prev exactly into R_true."""
        R = self._true_rotation()
        rate = rotation_rate(self.R_prev, R, dt)
        self.R_prev = R
        return np.array(self.X_mech[:3] + kin.euler_angles(R) + rate + self.fk.X[:3] + self.att_fk + q_meas
                        + [float(it), float(ok), float(saturated)])


def rotation_rate(A, B, dt: float) -> list[float]:
    """The constant body rate ω that turns A into B in dt: [ω dt]× = log(Aᵀ B) (nine floats row-major
    each). With D = AᵀB, v = ½(D₂₁ − D₁₂, D₀₂ − D₂₀, D₁₀ − D₀₁) = n sin a and cos a = ½(tr D − 1):
    ω = n·atan2(|v|, cos a)/dt (0 when dt = 0, the start)."""
    if dt == 0.0:
        return [0.0, 0.0, 0.0]
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = A
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = B
    d01 = a00 * b01 + a10 * b11 + a20 * b21
    d02 = a00 * b02 + a10 * b12 + a20 * b22
    d10 = a01 * b00 + a11 * b10 + a21 * b20
    d12 = a01 * b02 + a11 * b12 + a21 * b22
    d20 = a02 * b00 + a12 * b10 + a22 * b20
    d21 = a02 * b01 + a12 * b11 + a22 * b21
    trace = (a00 * b00 + a10 * b10 + a20 * b20) + (a01 * b01 + a11 * b11 + a21 * b21) \
        + (a02 * b02 + a12 * b12 + a22 * b22)
    v = (0.5 * (d21 - d12), 0.5 * (d02 - d20), 0.5 * (d10 - d01))
    s = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    k = (math.atan2(s, 0.5 * (trace - 1.0)) / s if s > 0.0 else 1.0) / dt
    return [k * v[0], k * v[1], k * v[2]]


def _times3(V, x) -> list[float]:
    """V·x for a 3×3 V (nine floats row-major) and a 3-vector x."""
    return [V[0] * x[0] + V[1] * x[1] + V[2] * x[2], V[3] * x[0] + V[4] * x[1] + V[5] * x[2],
            V[6] * x[0] + V[7] * x[1] + V[8] * x[2]]


def _times3_transposed(V, x) -> list[float]:
    """Vᵀ·x for a 3×3 V (nine floats row-major) and a 3-vector x."""
    return [V[0] * x[0] + V[3] * x[1] + V[6] * x[2], V[1] * x[0] + V[4] * x[1] + V[7] * x[2],
            V[2] * x[0] + V[5] * x[1] + V[8] * x[2]]
