"""The shipped recorded-style profile (components/motion_profile/profiles/cueing.csv)."""
from __future__ import annotations

import importlib.util
import math

import numpy as np

from gyroalign_components.motion_profile import scenarios
from gyroalign_components.motion_profile.core import MotionProfile


def _generator():
    spec = importlib.util.spec_from_file_location("make_cueing", scenarios.PROFILES / "make_cueing.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_committed_profile_is_what_its_script_generates():
    t, m = _generator().profile()
    table = scenarios.read_pose_csv("cueing.csv")  # a bare name finds the shipped profile
    assert np.array_equal(table[:, 0], np.round(t, 7))
    assert np.allclose(table[:, 1:], m, rtol=1e-6, atol=1e-12)


def test_profile_is_a_non_periodic_cueing_motion_within_the_platform_reach():
    table = scenarios.read_pose_csv("cueing.csv")
    t, m = table[:, 0], table[:, 1:]
    assert t[-1] == 55.0 and np.all(m[0] == 0.0)
    peak = np.max(np.abs(m), axis=0)
    assert np.all(peak[:3] <= 0.025) and np.all(peak[3:] <= math.radians(6.0))
    pitch = m[:, 4]
    sustained = (t > 6.0) & (t < 11.0)  # take-off roll: tilt coordination holds a nose-up pitch
    assert np.all(pitch[sustained] > math.radians(1.0))
    rumble = np.diff(m[:, 2], 2)[(t[1:-1] > 2.0) & (t[1:-1] < 3.0)]  # heave rumble: fast, small
    assert 1e-7 < np.std(rumble) < 1e-4
    c = np.correlate(pitch - pitch.mean(), pitch - pitch.mean(), "full")[len(pitch) - 1:]
    assert np.max(c[500:] / c[0]) < 0.5  # no repeat beyond 5 s lag


def test_motion_profile_plays_the_shipped_profile():
    mp = MotionProfile(scenario="csv", csv_path="cueing.csv")
    table = scenarios.read_pose_csv("cueing.csv")
    k = 3000  # τ = 30 s, after the smooth start
    pose = mp.pose_at(mp.p["t_rest"] + table[k, 0])
    assert np.allclose(np.array(pose) - mp.work, table[k, 1:], atol=1e-15)


def test_the_cueing_scenario_is_the_shipped_file_without_a_path():
    """scenario = cueing needs no String (a host that binds no String from an .ssv runs it):
    the same poses as scenario = csv with csv_path = cueing.csv."""
    t = np.arange(0.0, 60.0, 0.01)
    np.testing.assert_array_equal(MotionProfile(scenario="cueing").pose(t),
                                  MotionProfile(scenario="csv", csv_path="cueing.csv").pose(t))
