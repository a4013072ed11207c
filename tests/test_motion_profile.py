"""MotionProfile: periods, running edge, smooth-start bound, multisine, CSV."""
import math

import numpy as np
import pytest

from gyroalign_components.common.core import ParameterError
from gyroalign_components.motion_profile.core import SCENARIOS, MotionProfile
from gyroalign_components.platform.core import Platform

T = 0.01


def run(prof, seconds):
    """Outputs at t = T, 2T, ... (step k returns the command at (k + 1)T)."""
    return np.array([prof.step(k * T, T, np.zeros(0)).copy() for k in range(int(round(seconds / T)))])


def test_work_point_is_platform_home():
    prof, plat = MotionProfile(), Platform()
    assert np.array_equal(prof.y[:6], plat.home)
    assert np.array_equal(prof.y[:6], np.concatenate([Platform.input_starts()]))


@pytest.mark.parametrize("name, axis", [("roll_sin", 3), ("pitch_sin", 4), ("yaw_sin", 5), ("heave_sin", 2)])
def test_sine_period_and_amplitude(name, axis):
    prof = MotionProfile(scenario=name, t_rest=1.0, t_ramp=3.0)
    t = np.arange(10.0, 30.0, T)  # after the ramp
    x = prof.pose(t)
    amp = 0.03 if name == "heave_sin" else math.radians(10.0)
    assert np.max(np.abs(x[:, axis] - prof.work[axis])) == pytest.approx(amp, rel=1e-4)
    shifted = prof.pose(t + 3.0)  # period 3 s = 300 samples
    np.testing.assert_allclose(shifted, x, atol=1e-12)
    others = [j for j in range(6) if j != axis]
    assert np.all(x[:, others] == prof.work[others])


@pytest.mark.parametrize("name", [s for s in SCENARIOS if s != "csv"])  # csv needs a file
def test_rest_then_running_edge(name):
    prof = MotionProfile(scenario=name, t_rest=5.0)
    y = run(prof, 8.0)
    k = np.flatnonzero(y[:, 6])[0]
    assert (k + 1) * T == pytest.approx(5.0)  # running rises exactly at the 500th sample
    assert np.all(y[k:, 6] == 1.0)
    assert np.all(y[:k + 1, :6] == prof.work)  # at the work point up to and including t_rest


@pytest.mark.parametrize("name", ["pitch_sin", "heave_sin", "multisine"])
def test_smooth_start_bounds_acceleration(name):
    """max |ẍ| over the run ≤ the steady motion's bound times the smooth-step factor; no jump at t_rest."""
    prof = MotionProfile(scenario=name, t_rest=1.0, t_ramp=3.0)
    t = np.arange(0.0, 20.0, 1e-3)
    x = prof.pose(t)
    acc = np.diff(x, 2, axis=0) / 1e-6
    if name == "multisine":
        f, amp, _ = prof.table
        a_motion = np.sum(amp * (2 * math.pi * f) ** 2, axis=1)
        v_motion = np.sum(amp * 2 * math.pi * f, axis=1)
        m_motion = np.sum(amp, axis=1)
    else:
        axis = {"pitch_sin": 4, "heave_sin": 2}[name]
        A = 0.03 if name == "heave_sin" else math.radians(10)
        w = 2 * math.pi / 3.0
        a_motion, v_motion, m_motion = (np.eye(6)[axis] * A * c for c in (w * w, w, 1.0))
    # |(w m)''| ≤ |w''| |m| + 2|w'| |m'| + |m''|, max w' = 1.875/t_ramp, max w'' = 5.7735/t_ramp²
    bound = 5.7735 / 9.0 * m_motion + 2 * 1.875 / 3.0 * v_motion + a_motion
    assert np.all(np.max(np.abs(acc), axis=0) <= bound * 1.001 + 1e-9)
    # the acceleration starts from zero at t_rest: no step in the command's derivatives
    k0 = 1000
    assert np.max(np.abs(acc[k0 - 5:k0 + 1])) <= 1e-3 * np.max(bound)


def test_multisine_not_periodic_and_in_envelope():
    prof = MotionProfile(scenario="multisine", t_rest=0.0, t_ramp=1.0)
    t = np.arange(0.0, 600.0, 0.05)
    x = prof.pose(t) - prof.work
    peak = np.concatenate([prof.p["multisine_position_peak"], prof.p["multisine_attitude_peak"]])
    assert np.all(np.abs(x) <= peak + 1e-15)
    assert np.all(np.max(np.abs(x), axis=0) > 0.5 * peak)  # uses the envelope
    f = prof.table[0]
    assert f.shape[1] >= 5 and f.min() >= 0.05 - 1e-12 and f.max() <= 1.0
    # no period up to 300 s: the signal never repeats its first 20 s window
    w = x[(t >= 10) & (t < 30)]
    n = len(w)
    errs = [np.max(np.abs(x[i:i + n] - w) / peak) for i in range(220, len(x) - n)]
    print(f"multisine: closest repeat of a 20 s window in 600 s differs by {min(errs):.2f} of the peak")
    assert min(errs) > 0.1


def test_multisine_seeded():
    a, b, c = (MotionProfile(scenario="multisine", seed=s) for s in (1, 1, 2))
    t = np.linspace(0, 60, 601)
    assert np.array_equal(a.pose(t), b.pose(t))
    assert not np.array_equal(a.pose(t), c.pose(t))


def test_csv_interpolation(tmp_path):
    path = tmp_path / "pose.csv"
    rows = [(0.0, 0, 0, 0, 0, 0, 0), (1.0, 0.01, 0, 0.02, 0.1, -0.2, 0.05), (3.0, 0.03, 0, -0.02, 0, 0, 0)]
    path.write_text("t,x,y,z,roll,pitch,yaw\n" + "\n".join(",".join(str(v) for v in r) for r in rows))
    prof = MotionProfile(scenario="csv", csv_path=str(path), t_rest=2.0, t_ramp=0.5)
    m = prof.pose([2.0 + 1.5, 2.0 + 2.0, 2.0 + 10.0]) - prof.work
    np.testing.assert_allclose(m[0], [0.015, 0, 0.01, 0.075, -0.15, 0.0375], atol=1e-15)  # 1/4 from row 1 s to 3 s
    np.testing.assert_allclose(m[1], [0.02, 0, 0.0, 0.05, -0.1, 0.025], atol=1e-15)
    np.testing.assert_allclose(m[2], [0.03, 0, -0.02, 0, 0, 0], atol=1e-15)  # held after the end


def test_bad_csv_is_named(tmp_path):
    with pytest.raises(ParameterError, match=r"parameter csv_path='/no/such\.csv'.*No such file"):
        MotionProfile(scenario="csv", csv_path="/no/such.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,z,roll,pitch,yaw\n0,0,0,0,0,0,0\n1,0,0,zero,0,0,0\n")
    with pytest.raises(ParameterError, match=r"csv_path=.*line 3"):
        MotionProfile(scenario="csv", csv_path=str(bad))


@pytest.mark.parametrize("kw, name", [({"scenario": "zigzag"}, "scenario"), ({"period": 0.0}, "period"),
                                      ({"period": -3.0}, "period"), ({"amplitude": float("nan")}, "amplitude"),
                                      ({"t_ramp": 0.0}, "t_ramp")])
def test_bad_parameters(kw, name):
    with pytest.raises(ParameterError, match=rf"parameter {name}(\[[0-9,]+\])?=") as e:
        MotionProfile(**kw)
    if name == "scenario":
        assert all(s in str(e.value) for s in SCENARIOS)


def test_reset_and_state():
    prof = MotionProfile(scenario="multisine", t_rest=0.5)
    first = run(prof, 2.0)
    prof.reset()
    assert np.array_equal(run(prof, 2.0), first)
