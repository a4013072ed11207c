"""Platform: IK/FK identities, Jacobians, servo discretisation, truth vs FK, rates, errors, state."""
import math

import numpy as np
import pytest
from scipy import signal
from scipy.linalg import expm as scipy_expm

from gyroalign_components.common.core import ParameterError
from gyroalign_components.common.linear import expm
from gyroalign_components.common.ports import EULER
from gyroalign_components.common.rotation import euler_from_quat, quat_from_euler, quat_step, rot_zyx
from gyroalign_components.motion_profile.core import MotionProfile
from gyroalign_components.platform import kinematics as kin
from gyroalign_components.platform.core import MODE_FREQUENCY, TRANSMISSION_FREQUENCY, Platform
from gyroalign_components.platform.geometry import three_rail
from gyroalign_components.platform.servo import ServoBank, second_order
from gyroalign_components.platform.transmission import Transmission

T = 0.01
GEOM = three_rail(0.40, math.pi / 2, 0.20, 0.25)
HOME = np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.0])


def random_poses(n, seed=0):
    """Uniform in the scenario workspace box: ±30 mm, ±10° about home."""
    rng = np.random.default_rng(seed)
    half = np.array([0.03, 0.03, 0.03] + [math.radians(10)] * 3)
    return HOME + rng.uniform(-1, 1, (n, 6)) * half


def test_ik_then_fk_returns_the_pose():
    poses = random_poses(1000)
    Q = [kin.inverse_kinematics(GEOM, X) for X in poses]
    np.testing.assert_allclose(kin.residual(GEOM, poses[0], Q[0]), 0, atol=1e-15)
    errs, iters = [], []
    for X, q in zip(poses, Q):
        Xs, it, ok = kin.forward_kinematics(GEOM, q, HOME, 1e-10, 20, 1e-7)  # cold start from home
        assert ok
        errs.append(np.max(np.abs(Xs - X)))
        iters.append(it)
    iters = np.array(iters)
    print(f"\nIK→FK over 1000 poses from home: max error {max(errs):.2e}, iterations "
          f"min {iters.min()} median {np.median(iters):.0f} mean {iters.mean():.2f} max {iters.max()}")
    assert max(errs) <= 1e-9


def test_warm_start_iterations():
    """Consecutive 10 ms samples of a 10° pitch sine: warm-started FK needs few iterations."""
    t = np.arange(0, 3, T)
    poses = np.tile(HOME, (t.size, 1))
    poses[:, 4] = math.radians(10) * np.sin(2 * math.pi * t / 3)
    X, iters = HOME, []
    for P in poses:
        q = kin.inverse_kinematics(GEOM, P)
        X, it, ok = kin.forward_kinematics(GEOM, q, X, 1e-10, 20, 1e-7)
        assert ok and np.max(np.abs(X - P)) <= 1e-9
        iters.append(it)
    print(f"\nwarm-started FK along pitch_sin: iterations {np.bincount(iters)} (index = count)")
    assert max(iters) <= 4


def test_tracking_predicts_a_smooth_motion():
    """ForwardKinematics.track along a 10° pitch sine (joints from the IK, analytic Jacobian evaluated at
    each solution, as the core does for the real mechanism): every pose equals the IK's to the tolerance,
    and the prediction (the linear map of the joints' change plus what it missed on the last step) starts
    Newton over 10⁴ times closer than the last pose does."""
    t = np.arange(0, 3, T)
    poses = np.tile(HOME, (t.size, 1))
    poses[:, 4] = math.radians(10) * np.sin(2 * math.pi * t / 3)
    fk = kin.ForwardKinematics(GEOM, 1e-12, 20)
    q = kin.inverse_kinematics(GEOM, HOME)
    fk.linearise(HOME, q)
    fk.start(HOME, q)
    start, last, iters = [], [], []
    for k, P in enumerate(poses[1:]):
        q = kin.inverse_kinematics(GEOM, P)
        X0 = fk.predict(q)
        if k >= 2:
            start.append(np.max(np.abs(np.array(X0) - P)))
            last.append(np.max(np.abs(poses[k] - P)))
        X, it, ok = fk.track(q)
        assert ok and np.max(np.abs(np.array(X) - P)) <= 2e-12  # the remaining error is an estimate
        fk.linearise(X, q)
        iters.append(it)
    print(f"\ntracked FK along pitch_sin: start error max {max(start):.1e} (last pose {max(last):.1e}), "
          f"iterations {np.bincount(iters)} (index = count)")
    assert max(start) <= 1e-4 * max(last) and max(iters) <= 3


def test_numeric_jacobian_matches_eq_2_13():
    for X in random_poses(50, seed=1):
        q = kin.inverse_kinematics(GEOM, X)
        Jn, Ja = kin.jacobian_numeric(GEOM, X, q, 1e-7), kin.jacobian_analytic(GEOM, X, q)
        np.testing.assert_allclose(Jn, Ja, atol=2e-7, rtol=1e-6)  # forward-difference error ~ h


def test_pose_rate_matches_finite_difference_of_ik():
    X = random_poses(1, seed=2)[0]
    q = kin.inverse_kinematics(GEOM, X)
    Xdot = np.array([0.01, -0.02, 0.03, 0.2, -0.1, 0.3])
    h = 1e-6
    qdot = (np.array(kin.inverse_kinematics(GEOM, X + h * Xdot)) - kin.inverse_kinematics(GEOM, X - h * Xdot)) / (2 * h)
    np.testing.assert_allclose(kin.pose_rate(GEOM, X, q, qdot), Xdot, rtol=1e-7, atol=1e-9)


def test_unreachable_joints_are_flagged():
    q = np.array(kin.inverse_kinematics(GEOM, HOME))
    q_short = q.copy()
    q_short[:3] = 0.05  # legs too short for the plate triangle to span the three circles
    X, it, ok = kin.forward_kinematics(GEOM, q_short, HOME, 1e-10, 20, 1e-7)
    assert not ok and it == 20
    q_far = q.copy()
    q_far[3:] = [0.0, 0.4, 0.0]  # sliders at the rail ends, too far apart
    q_far[:3] = 0.42
    assert not kin.forward_kinematics(GEOM, q_far, HOME, 1e-10, 20, 1e-7)[2]


@pytest.mark.parametrize("kw", [{}, {"fk_mode": list(MODE_FREQUENCY)}])
def test_unconverged_fk_holds_last_good_pose(kw):
    plat = Platform(fk_max_iter=1, **kw)
    good = plat.y[9:15].copy()
    y = plat.step(0.0, T, np.array([0.0, 0.0, 0.52, 0.0, math.radians(5), 0.0]))
    assert y[22] == 0.0 and y[21] == 1.0
    assert np.array_equal(y[9:15], good)
    if kw:  # and fk_mode's rate and acceleration wait for the next good pose
        assert plat.fm_gap == T and plat.fm_a == [0.0] * 3


def test_expm_and_servo_discretisation():
    M = np.array([[0.0, 1.0, 0.0], [-(2 * math.pi * 8) ** 2, -2 * 0.8 * 2 * math.pi * 8, (2 * math.pi * 8) ** 2],
                  [0, 0, 0]])
    np.testing.assert_allclose(expm(M * 0.01), scipy_expm(M * 0.01), rtol=1e-12, atol=1e-12)
    wn, zeta = 2 * math.pi * np.array([8.0, 19.0]), np.array([0.8, 0.8])
    bank = ServoBank(wn, zeta, 0.01, 10, [-1, -1], [1, 1])
    x, v, hit = bank.advance(np.zeros(2), np.zeros(2), np.array([0.1, 0.1]))
    # analytic underdamped step response at t = 10 ms
    wd = wn * np.sqrt(1 - zeta**2)
    t = 0.01
    exact = 0.1 * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t)))
    np.testing.assert_allclose(x, exact, rtol=1e-12)
    assert not hit and x[1] > x[0]  # different bandwidths: not in sync
    x2, v2, hit2 = ServoBank(wn, zeta, 0.01, 10, [-1, -1], [0.005, 1]).advance(np.zeros(2), np.zeros(2),
                                                                                np.array([0.1, 0.1]))
    assert hit2 and x2[0] == 0.005 and v2[0] == 0.0 and x2[1] == pytest.approx(x[1], rel=1e-12)


def test_servo_bound_never_skips_a_stop_contact():
    """The stop check by a bound (servo.py) against brute force: every sub-step, clipped at the stops."""
    wn, zeta = 2 * math.pi * np.array([8.0, 9.0, 10.0, 15.0, 17.0, 19.0]), np.full(6, 0.8)
    lo, hi = np.array([0.42] * 3 + [0.0] * 3), np.array([0.62] * 3 + [0.4] * 3)
    bank = ServoBank(wn, zeta, 0.01, 10, lo, hi)
    Ad, Bd = second_order(wn, zeta, wn**2, 0.001)
    rng = np.random.default_rng(5)
    hits = 0
    for _ in range(2000):
        x = np.where(rng.random(6) < 0.5, lo + rng.uniform(0, 0.004, 6), hi - rng.uniform(0, 0.004, 6))  # near a stop
        v = rng.normal(0, 0.3, 6)
        u = rng.uniform(lo - 0.02, hi + 0.02)
        xe, ve, hit = x.copy(), v.copy(), False
        for _ in range(10):
            xe, ve = (Ad[:, 0, 0] * xe + Ad[:, 0, 1] * ve + Bd[:, 0] * u,
                      Ad[:, 1, 0] * xe + Ad[:, 1, 1] * ve + Bd[:, 1] * u)
            stop = (xe < lo) | (xe > hi)
            hit |= bool(stop.any())
            xe, ve = np.clip(xe, lo, hi), np.where(stop, 0.0, ve)
        xa, va, hit_a = bank.advance(x.tolist(), v.tolist(), u.tolist())
        assert hit_a == hit
        np.testing.assert_allclose(xa, xe, rtol=0, atol=1e-12)
        np.testing.assert_allclose(va, ve, rtol=0, atol=1e-9)
        hits += hit
    assert 200 < hits < 1800  # both paths exercised


def pitch_run(seconds, dt=T, scenario="pitch_sin", **kw):
    prof = MotionProfile(scenario=scenario, t_rest=0.5, t_ramp=1.5)
    plat = Platform(**kw)
    n = int(round(seconds / dt))
    Y, R = [], []
    for k in range(n):
        Y.append(plat.step(k * dt, dt, prof.pose((k + 1) * dt)[0]).copy())
        R.append(plat.true_rotation())
    return np.array(Y), np.array(R), plat


@pytest.mark.parametrize("scenario, axis", [("pitch_sin", 1), ("roll_sin", 0), ("yaw_sin", 2)])
def test_rate_true_integrates_to_the_true_attitude(scenario, axis):
    """60 s sine on one axis: the held step rates rotate the start attitude exactly into att_true
    (quaternion steps, every axis, 1e-12 rad), and on the moving axis Σ|ω dt − Δatt| / Σ|Δatt| ≤ 0.1 %
    (the Euler angles' own coupling to the small off-axis motion is all that is left)."""
    Y, _, plat = pitch_run(60.0, scenario=scenario)
    att, w = Y[:, 3:6], Y[:, 6:9]
    plat.reset()  # its outputs at t = 0: the start attitude
    q, err = tuple(quat_from_euler(*plat.y[3:6])), 0.0
    for k in range(len(Y)):
        q = quat_step(q, *w[k], T)
        err = max(err, float(np.max(np.abs(np.array(euler_from_quat(q)) - att[k]))))
    d_att = np.diff(np.vstack([plat.y[3:6], att]), axis=0)[:, axis]
    rel = np.sum(np.abs(w[:, axis] * T - d_att)) / np.sum(np.abs(d_att))
    print(f"\n{scenario}: |∫ω − Δatt| / |Δatt| = {rel:.2e} on {EULER[axis]}, "
          f"quaternion integral vs att_true {err:.1e} rad")
    assert rel <= 1e-3 and err <= 1e-12


def test_fk_of_the_command_is_the_theoretical_pose_and_encoder_fk_carries_the_servo_lag():
    """fk_source = command: FK of the commanded joints returns the commanded pose (IK → FK, 1e-10 rad); the
    encoders' FK lags it by the servos (tenths of a degree in pitch on the 10° sine); the truth is the same."""
    prof = MotionProfile(scenario="pitch_sin", t_rest=0.5, t_ramp=1.5)
    cmd = np.array([prof.pose((k + 1) * T)[0] for k in range(600)])
    enc, _, _ = pitch_run(6.0)
    com, _, _ = pitch_run(6.0, fk_source="command")
    assert np.max(np.abs(com[:, 12:15] - cmd[:, 3:6])) < 1e-10
    lag = np.sqrt(np.mean(np.degrees(enc[100:, 13] - cmd[100:, 4]) ** 2))
    print(f"\nencoder FK − command pitch RMS {lag:.3f}°")
    assert 0.1 < lag < 1.0 and np.array_equal(enc[:, :9], com[:, :9])


STIFF = {"backlash": [0.0] * 6, "transmission_frequency": [1000.0] * 6, "mode_frequency": [200.0] * 3,
         "geometry_error": 0.0}  # a stiff, play-free, perfectly built machine


def truth_minus_fk(**kw):
    """(attitude true − FK in degrees, position true − FK in mm) over the steady pitch sine (6–12 s)."""
    Y, _, _ = pitch_run(12.0, **kw)
    s = slice(600, None)
    return np.degrees(Y[s, 3:6] - Y[s, 12:15]), (Y[s, 0:3] - Y[s, 9:12]) * 1e3, Y


def test_truth_and_fk_differ_by_coupled_motion_the_encoders_do_not_see():
    """Thesis §4.4: during a pure pitch sine the real plate rolls and yaws by a few tenths of a degree
    (peak to peak) that the FK of the encoders does not see; mostly dynamic, the static part is the
    calibrated geometry error."""
    d, dp, Y = truth_minus_fk()
    mean, pp, dyn = d.mean(0), np.ptp(d, 0), d.std(0)
    print(f"\npitch_sin true − FK (roll, pitch, yaw): mean {np.round(mean, 4)} deg, p-p {np.round(pp, 3)} deg, "
          f"dynamic RMS {np.round(dyn, 4)} deg; position mean {np.round(dp.mean(0), 3)} mm, "
          f"p-p {np.round(np.ptp(dp, 0), 3)} mm")
    assert np.all(pp > 0.15) and np.all(pp < 1.0)  # a few tenths of a degree on every axis
    assert np.all(dyn > np.abs(mean))  # mostly dynamic
    assert np.all(Y[:, 22] == 1.0) and np.all(Y[:, 23] == 0.0)
    # the FK pose is the nominal-geometry pose of the quantised joints
    assert np.max(np.abs(kin.residual(GEOM, Y[-1, 9:15], Y[-1, 15:21]))) < 1e-9
    # a stiff, play-free, perfectly built machine: truth and FK agree to the quantisation level
    d0, dp0, _ = truth_minus_fk(**STIFF)
    print(f"stiff machine: |true − FK| max {np.round(np.abs(d0).max(0), 5)} deg, {np.round(np.abs(dp0).max(0), 4)} mm")
    assert np.max(np.abs(d0)) < 0.01 * np.max(np.abs(d)) and np.max(np.abs(d0)) < 3e-3


def test_fk_backlash_takes_the_play_out_of_the_fk():
    """A stiff, perfectly built machine with the default play (0.3 mm per actuator): the encoders' FK is off
    by the play (hundredths of a degree, leading in the direction of motion); with fk_backlash = backlash
    the FK's play operator follows the transmissions' (from the quantised encoders) and truth and FK agree
    to the quantisation level again, below a tenth of that."""
    play = {**STIFF, "backlash": [0.3e-3] * 6}
    d_play, _, _ = truth_minus_fk(**play)
    d_comp, _, _ = truth_minus_fk(**play, fk_backlash=[0.3e-3] * 6)
    print(f"\nstiff machine with play: |true − FK| max {np.round(np.abs(d_play).max(0), 4)} deg, "
          f"with fk_backlash {np.round(np.abs(d_comp).max(0), 5)} deg")
    assert np.abs(d_play).max() > 0.01
    assert np.abs(d_comp).max() < 3e-3 and np.abs(d_comp).max() < 0.1 * np.abs(d_play).max()
    Y, _, _ = pitch_run(3.0, **play, fk_backlash=[0.3e-3] * 6)  # from home: both plays start centred
    assert np.degrees(np.abs(Y[:, 3:6] - Y[:, 12:15])).max() < 3e-3
    _, _, Y = truth_minus_fk(**play, fk_backlash=[0.3e-3] * 6, fk_source="command")
    _, _, Y0 = truth_minus_fk(**play, fk_source="command")
    assert np.array_equal(Y, Y0)  # the FK of the command has no play to take out


def test_fk_compliance_takes_the_quasi_static_deflection_out_of_the_fk():
    """A play-free, perfectly built machine with the default transmission compliances (3–5.3 Hz): the load
    deflects by −q̈/ω² against the encoders, so on the 10° pitch sine the encoders' FK is off by hundredths
    of a degree in pitch; with fk_compliance = transmission_frequency the FK takes that quasi-static part
    out (to a tenth), with 20 % too high frequencies still most of it; at rest the FK is unchanged; the
    command's FK has none to take out."""
    flex = {**STIFF, "transmission_frequency": list(TRANSMISSION_FREQUENCY)}
    rms = {}
    for scale in (None, 1.0, 1.2):
        kw = {} if scale is None else {"fk_compliance": [scale * f for f in TRANSMISSION_FREQUENCY]}
        d, _, _ = truth_minus_fk(**flex, **kw)
        rms[scale] = np.sqrt(np.mean(d**2, axis=0))
    print(f"\ncompliant machine: true − FK RMS {np.round(rms[None], 4)} deg, with fk_compliance "
          f"{np.round(rms[1.0], 4)}, with 1.2 × the frequencies {np.round(rms[1.2], 4)}")
    assert rms[None][1] > 0.02 and rms[1.0][1] < 0.1 * rms[None][1] and rms[1.2][1] < 0.5 * rms[None][1]
    rest = {**flex, "fk_compliance": list(TRANSMISSION_FREQUENCY)}
    Y, _, _ = pitch_run(1.0, scenario="static", **rest)
    Y0, _, _ = pitch_run(1.0, scenario="static", **flex)
    assert np.array_equal(Y, Y0)
    _, _, Y = truth_minus_fk(**rest, fk_source="command")
    _, _, Y0 = truth_minus_fk(**flex, fk_source="command")
    assert np.array_equal(Y, Y0)


def test_fk_mode_puts_the_plates_quasi_static_deflection_on_the_fk():
    """A play-free, perfectly built machine with stiff transmissions and the default structural modes
    (9, 5, 12 Hz along mode_axes): the plate deflects by η = −Vᵀα/ω² from the mechanism, so on the pitch
    sine the FK is off by that in phase with the motion (the 5 Hz mode: about (0.33/5)² of the pitch) plus
    the modes' ringing; with fk_mode = mode_frequency the FK puts the quasi-static part on and its error
    below 2 Hz drops to a fifth, with 20 % too high frequencies to under a half; at rest the FK's attitude
    is unchanged to its rounding (1e-15 rad) and everything else bit for bit, and with fk_mode 0 all of it."""
    modal = {**STIFF, "mode_frequency": list(MODE_FREQUENCY)}
    sos = signal.butter(4, 2.0, fs=1.0 / T, output="sos")
    low = {}
    for scale in (None, 1.0, 1.2):
        kw = {} if scale is None else {"fk_mode": [scale * f for f in MODE_FREQUENCY]}
        d, _, _ = truth_minus_fk(**modal, **kw)
        low[scale] = signal.sosfiltfilt(sos, d - d.mean(0), axis=0).std(0)
    print(f"\nmodal plate: true − FK below 2 Hz, SD {np.round(low[None], 4)} deg, with fk_mode "
          f"{np.round(low[1.0], 4)}, with 1.2 × the frequencies {np.round(low[1.2], 4)}")
    assert low[None][1] > 0.01 and low[1.0][1] < 0.2 * low[None][1] and low[1.2][1] < 0.5 * low[None][1]
    assert np.all(low[1.0] < 0.5 * low[None] + 1e-4)
    Y, _, _ = pitch_run(1.0, scenario="static", **modal, fk_mode=list(MODE_FREQUENCY))
    Y0, _, _ = pitch_run(1.0, scenario="static", **modal)
    assert np.array_equal(np.delete(Y, np.s_[12:15], axis=1), np.delete(Y0, np.s_[12:15], axis=1))
    assert np.max(np.abs(Y[:, 12:15] - Y0[:, 12:15])) < 1e-14
    Y, _, _ = pitch_run(1.0, **modal, fk_mode=[0.0] * 3)
    Y0, _, _ = pitch_run(1.0, **modal)
    assert np.array_equal(Y, Y0)


def test_fk_mode_deflection_is_exact_for_a_constant_angular_acceleration():
    """The FK's attitude turning about its pitch axis at a constant angular acceleration a (the rotation
    R_y(½ a t²) sampled at uneven steps, the low-pass at 1 kHz): the second difference of the step-mean
    rate over the mean of the two steps is a, so with mode_axes 0 the deflection is the pitch mode's
    −a/ω² about y and the rotation is R_y(½ a t² − a/ω²)."""
    plat = Platform(fk_mode=[9.0, 5.0, 12.0], mode_axes=[0.0] * 3, fk_compliance_cutoff=1000.0)
    a, t = 0.3, 0.0
    for dt in (0.01, 0.01, 0.005, 0.02, 0.01, 0.0025, 0.01):
        t += dt
        out = plat._mode_deflected([0.0, 0.5 * a * t * t, 0.0], dt)
    np.testing.assert_allclose(plat.fm_a, [0.0, a, 0.0], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(out, [0.0, 0.5 * a * t * t - a / (2 * math.pi * 5.0) ** 2, 0.0], rtol=1e-6,
                               atol=1e-15)


def test_fk_compliance_acceleration_is_exact_on_a_parabola_through_changes_of_the_step():
    """q = ½ a t² sampled at uneven steps: the second difference over the mean of the two steps is a
    exactly (with the low-pass at 1 kHz, α = 1 at these steps), so the correction is −a/ω²."""
    plat = Platform(fk_compliance=[4.0] * 6, fk_compliance_cutoff=1000.0)
    a, t = 0.3, 0.0
    for dt in (0.01, 0.01, 0.005, 0.02, 0.01, 0.0025, 0.01):
        t += dt
        out = plat._quasi_static([0.5 * a * t * t] * 6, dt)
    assert np.allclose(plat.fk_a, a, rtol=1e-8)
    np.testing.assert_allclose(np.array(out) - 0.5 * a * t * t, -a / (2 * math.pi * 4.0) ** 2, rtol=1e-6)


def test_encoders_see_the_motor_side_truth_moves_with_the_load_side():
    _, _, plat = pitch_run(4.0)
    q_motor, q_load = np.array(plat.q), np.array(plat.q_load)
    res = np.array(plat.p["resolution"])
    q_meas = plat.y[15:21]
    np.testing.assert_array_equal(q_meas, np.round(q_motor / res) * res)  # the encoders: motor side, quantised
    assert np.max(np.abs(q_load - q_motor)) > 1e-5  # the transmissions are deflected
    # FK of q_meas is the nominal pose of the motor side (to its quantisation); the truth is the real
    # mechanism's pose of the load side
    X_motor, _, ok = kin.forward_kinematics(GEOM, q_motor, plat.y[9:15], 1e-13, 20)
    assert ok and np.max(np.abs(np.array(X_motor) - plat.y[9:15])) < 3e-5
    assert np.max(np.abs(kin.residual(plat.real, plat.X_mech, q_load))) < 1e-12
    assert np.max(np.abs(kin.residual(plat.real, plat.X_mech, q_motor))) > 1e-6


def test_transmission_constant_acceleration_gives_the_analytic_deflection():
    """ë + 2ζωė + ω²e = −a from rest: e(t) = −a/ω²·(1 − e^{−ζωt}(cos ω_d t + ζω/ω_d sin ω_d t)); the mean
    acceleration of a constant-acceleration motion is exact, so is the discretisation."""
    f, zeta, a, h = np.array([4.0, 7.5]), np.array([0.02, 0.3]), 0.2, 1e-3
    tr = Transmission([0.0, 0.0], f, zeta)
    tr.discretise(h)
    tr.reset([0.0, 0.0])
    t = h * np.arange(1, 2001)
    e = np.array([tr.advance([0.5 * a * tk**2] * 2, [a * tk] * 2)[0] for tk in t]) - 0.5 * a * t[:, None]**2
    w = 2 * np.pi * f
    wd = w * np.sqrt(1 - zeta**2)
    exact = -a / w**2 * (1 - np.exp(-zeta * w * t[:, None]) * (np.cos(wd * t[:, None])
                                                                 + zeta * w / wd * np.sin(wd * t[:, None])))
    np.testing.assert_allclose(e, exact, rtol=0, atol=1e-13 * a / w.min() ** 2 * 1e3)
    assert e[-1, 1] == pytest.approx(-a / w[1] ** 2, rel=1e-6)  # settled: the quasi-static deflection


def test_transmission_sine_gives_the_frequency_response():
    """q_M = A sin Ωt: the steady deflection is −q̈_M through ω²/(ω² − Ω² + 2jζωΩ): amplitude
    AΩ²/√((ω² − Ω²)² + (2ζωΩ)²); the held mean acceleration costs O((Ωh)²)."""
    f, zeta, A, Om, h = 4.0, 0.2, 0.02, 2 * np.pi * 1.3, 1e-3
    tr = Transmission([0.0], [f], [zeta])
    tr.discretise(h)
    tr.reset([0.0])
    t = h * np.arange(1, 20001)
    e = np.array([tr.advance([A * np.sin(Om * tk)], [A * Om * np.cos(Om * tk)])[0][0] for tk in t]) - A * np.sin(Om * t)
    w = 2 * np.pi * f
    amp = A * Om**2 / np.hypot(w**2 - Om**2, 2 * zeta * w * Om)
    assert np.ptp(e[-5000:]) / 2 == pytest.approx(amp, rel=2e-3)


def test_backlash_is_a_dead_band_of_its_width():
    """The driven end stays while the motor moves inside the gap and follows it b/2 behind at either edge;
    a full stroke cycle traces a parallelogram of width b (q_B against q_M)."""
    b = 0.3e-3
    tr = Transmission([b], [1e4], [0.7])  # a stiff compliance: load side = driven end
    tr.discretise(1e-3)
    tr.reset([0.0])
    qm = 1e-3 * np.concatenate([np.linspace(0, 1, 101), np.linspace(1, -1, 201)[1:], np.linspace(-1, 0, 101)[1:]])
    vm = np.gradient(qm)
    qb, vb = [], []
    for x, v in zip(qm, vm):
        tr.advance([x], [v])
        qb.append(tr.q_B[0])
        vb.append(tr.v_B[0])
    qb, vb = np.array(qb), np.array(vb)
    assert np.all(qb[:101][qm[:101] <= b / 2] == 0.0)  # inside the gap from the centre: the load stays
    np.testing.assert_allclose(np.abs(qm - qb).max(), b / 2, rtol=1e-12)  # never more than b/2 apart
    going_up, going_down = slice(16, 100), slice(135, 295)  # past the first b/2, and b after the reversal
    np.testing.assert_allclose(qb[going_up], qm[going_up] - b / 2, atol=1e-15)
    np.testing.assert_allclose(qb[going_down], qm[going_down] + b / 2, atol=1e-15)
    assert np.all(vb[going_up] == vm[going_up]) and np.all(vb[101:103] == 0.0)  # dragged, then free at reversal
    # after the reversal at +1 mm, the load waits until the motor has come back b
    top = np.argmax(qm)
    waits = np.flatnonzero(qb[top:] == qb[top])
    assert qm[top] - qm[top + waits[-1]] == pytest.approx(b, abs=1e-5 + 1e-12)


def test_platform_fk_equals_thesis_newton():
    """The core keeps the FK Jacobian across steps and starts from a predicted pose; each step's FK pose
    equals a from-scratch Newton solve (Jacobian evaluated at the start, the last FK pose), converged far
    tighter, to within fk_tol (the core's estimate of its remaining error holds)."""
    Y, _, _ = pitch_run(6.0)
    errs, iters = [], []
    for k in range(1, len(Y)):
        X, it, ok = kin.forward_kinematics(GEOM, Y[k, 15:21], Y[k - 1, 9:15], 1e-14, 30, 1e-7)
        assert ok
        errs.append(np.max(np.abs(np.array(X) - Y[k, 9:15])))
        iters.append(it)
    print(f"\ncore FK vs from-scratch Newton: max difference {max(errs):.1e}; iterations core "
          f"{np.bincount(Y[1:, 21].astype(int))}, from scratch {np.bincount(iters)} (index = count)")
    assert max(errs) <= 1e-10


def test_saturation_flags_and_clamps():
    plat = Platform()
    for k in range(200):
        y = plat.step(k * T, T, np.array([0.0, 0.0, 0.5, 0.0, math.radians(40), 0.0]))
    assert y[23] == 1.0
    assert np.all(np.array(plat.q) >= plat.lo) and np.all(np.array(plat.q) <= plat.hi)
    assert y[22] == 1.0  # the clamped pose is still a pose


@pytest.mark.parametrize("kw, name", [
    ({"rail_direction": 0.0}, r"geometry \(rail_radius, rail_direction, joint_radius, home_height\)"),
    ({"joint_radius": float("nan")}, "joint_radius"), ({"servo_bandwidth": [8, 9, 10, 15, 0, 19]}, "servo_bandwidth"),
    ({"leg_max": 0.40}, "leg_max"), ({"fk_tol": -1.0}, "fk_tol"), ({"home_height": 0.8}, r"leg_min, leg_max"),
    ({"fk_compliance": [4.0, 4.0, 4.0, 0.0, 0.0, 0.1]}, "fk_compliance"),
    ({"fk_mode": [9.0, 0.0, 0.2]}, "fk_mode"),
])
def test_bad_parameters(kw, name):
    with pytest.raises(ParameterError, match=rf"parameter {name}"):
        Platform(**kw)


def test_seed_reproducible_and_reset():
    a, _, pa = pitch_run(2.0, seed=3)
    b, _, _ = pitch_run(2.0, seed=3)
    c, _, _ = pitch_run(2.0, seed=4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    prof = MotionProfile(scenario="pitch_sin", t_rest=0.5, t_ramp=1.5)
    pa.reset()
    again = np.array([pa.step(k * T, T, prof.pose((k + 1) * T)[0]).copy() for k in range(200)])
    assert np.array_equal(again, a)


@pytest.mark.parametrize("kw", [{}, {"fk_backlash": [0.3e-3] * 6, "fk_compliance": list(TRANSMISSION_FREQUENCY),
                                     "fk_mode": list(MODE_FREQUENCY)}])
def test_state_round_trip_continues_bit_identically(kw):
    prof = MotionProfile(scenario="multisine", t_rest=0.2, t_ramp=0.5)
    plat = Platform(**kw)
    for k in range(100):
        plat.step(k * T, T, prof.pose((k + 1) * T)[0])
    s = plat.get_state()
    first = np.array([plat.step(k * T, T, prof.pose((k + 1) * T)[0]).copy() for k in range(100, 200)])
    plat.set_state(s)
    second = np.array([plat.step(k * T, T, prof.pose((k + 1) * T)[0]).copy() for k in range(100, 200)])
    assert np.array_equal(first, second)


def test_true_rotation_is_mechanism_times_deflection():
    """R_true = R(X_mech)·R(δ), δ = V·η: the modal deflections along the mode axes V = R(mode_axes)."""
    _, R, plat = pitch_run(1.0)
    np.testing.assert_allclose(R[-1], rot_zyx(*plat.X_mech[3:]) @ rot_zyx(*plat.delta), atol=1e-15)
    np.testing.assert_allclose(plat.delta, rot_zyx(*plat.p["mode_axes"]) @ np.array(plat.eta), atol=1e-18)
