"""Gyro alignment (§3.1) and the offline static calibration (§3.2.1): what the fits recover."""
import math

import numpy as np
import pytest

from gyroalign import calibration
from gyroalign.cosim import chain
from gyroalign.scoring import RAD_TO_DEG
from gyroalign.thesis import alignment, static_calibration

QUIET = dict(arw=[0.0] * 3, bias_instability=[0.0] * 3, rrw=[0.0] * 3, emi_amplitude=[0.0] * 3, temp_coeff=[0.0] * 3,
             bias_repeatability=[0.0] * 3)
OFF = ~np.eye(3, dtype=bool)
TOL_M, TOL_EPS = 2e-3, 2e-3  # the stated tolerances: misalignment 2e-3 rad (0.11°), scale factor 0.2 %


def quiet_records(stop_time: float, **gyro) -> list:
    out = []
    for r, (_, scenario) in enumerate(alignment.RUNS):
        p = alignment.run_params(scenario)
        p["gyro"] = {**QUIET, **gyro, "seed": 1 + r * alignment.SEED_STRIDE}
        out.append(chain.run_chain(p, stop_time))
    return out


def test_noise_free_fit_is_exact_and_needs_the_gyro_bandwidth():
    """No noise: K to 2e-5 once the known body rates pass the gyro's 40 Hz low pass; without it the lag on
    the platform's 3-12 Hz ringing biases K by ≥ 1e-4 (the reason for alignment.lowpassed)."""
    recs = quiet_records(20.0)
    K = alignment.true_K()
    assert np.max(np.abs(alignment.fit(recs).K - K)) < 2e-5
    assert np.max(np.abs(alignment.fit(recs, bandwidth=1e9).K - K)) > 1e-4


def test_fit_recovers_misalignment_and_scale_factor_within_the_tolerance_over_seeds():
    """The default gyro (every noise on), the default 60 s runs, gyro seeds 1-3: every misalignment element
    within TOL_M and every scale-factor error within TOL_EPS of the Gyro's, and within 4 standard errors."""
    K = alignment.true_K()
    M, eps = K / np.diag(K)[:, None] - np.eye(3), np.diag(K) - 1.0
    for seed in (1, 2, 3):
        f = alignment.fit(alignment.records(seed))
        dM, de = (f.misalignment - M)[OFF], f.scale_error - eps
        print(f"\nseed {seed}: max |M̂ − M| {np.max(np.abs(dM)):.2e}, max |ε̂ − ε| {np.max(np.abs(de)):.2e}")
        assert np.all(np.abs(dM) <= TOL_M) and np.all(np.abs(de) <= TOL_EPS)
        assert np.all(np.abs(dM) <= 4 * f.misalignment_se[OFF]) and np.all(np.abs(de) <= 4 * np.diag(f.K_se))
        assert np.all(np.abs(f.residual_sd * RAD_TO_DEG - 0.46) < 0.05)  # the ARW at 100 Hz: the model fits


@pytest.mark.slow
def test_accuracy_grows_with_amplitude_and_run_length():
    """The standard error falls as 1/amplitude and about 1/√(run length); the errors themselves fall too
    (mean over gyro seeds 1-3)."""
    rows = {(a["amplitude_deg"], a["stop_time"]): a for a in alignment.accuracy()}
    print("\n" + "\n".join(f"{k}: M̂ {a['misalignment_rms']:.2e} (SE {a['misalignment_se']:.2e}), "
                           f"ε̂ {a['scale_rms']:.2e} (SE {a['scale_se']:.2e})" for k, a in rows.items()))
    se = {k: a["misalignment_se"] for k, a in rows.items()}
    assert se[(2.5, 60.0)] / se[(10.0, 60.0)] == pytest.approx(4.0, rel=0.1)
    moving = [(t - 8.0) for t in (20.0, 60.0)]  # 5 s rest + 3 s smooth start carry little rate
    assert se[(10.0, 20.0)] / se[(10.0, 60.0)] == pytest.approx(math.sqrt(moving[1] / moving[0]), rel=0.15)
    for key in ("misalignment_rms", "scale_rms"):
        assert rows[(2.5, 60.0)][key] > rows[(10.0, 60.0)][key] and rows[(10.0, 20.0)][key] > rows[(10.0, 60.0)][key]


def test_alignment_matrix_removes_the_coupling_on_a_pitch_sine():
    """Pitch sine through the compensator: the P and R error per unit pitch rate is the Gyro's K_xy, K_zy
    (±0.5 %) uncorrected and below 0.1 % with the committed alignment."""
    K = alignment.true_K()
    base = {"motion_profile": {"scenario": "pitch_sin"}, "compensator": {"static_mode": "online"}}
    raw = alignment.coupling(chain.run_chain(base, 30.0))
    full = calibration.read(calibration.FULL)
    fixed = alignment.coupling(chain.run_chain({**base, "compensator": {**base["compensator"], **full["compensator"]}},
                                               30.0))
    print(f"\ncoupling P, Q, R per q: uncorrected {raw}, aligned {fixed}")
    assert np.all(np.abs(raw - (K[:, 1] - [0, 1, 0])) < 1e-3)
    assert np.all(np.abs(fixed) < 1e-3) and np.all(np.abs(raw[[0, 2]]) > 3e-3)


def test_offline_calibration_is_the_mean_over_switch_ons_and_its_spread_is_the_repeatability():
    """Eight 20 s rest runs: each run's rest mean is its own turn-on bias (+ Earth rate, warm-up, noise),
    the calibration their mean; the run-to-run SD is the 0.1 °/s repeatability (within its sampling error)."""
    cal = static_calibration.calibrate(range(501, 509), 20.0)
    from gyroalign_components.gyro.core import Gyro

    turn_on = np.array([Gyro(seed=s).bias_run for s in cal.seeds])
    # the rest mean sees the run's own bias (+ ARW over 15 s and bias instability: ≈ 0.025 °/s, 1σ)
    assert np.all(np.abs(cal.per_run - turn_on) < 0.1 / RAD_TO_DEG)
    assert np.allclose(cal.bias, cal.per_run.mean(axis=0)) and np.allclose(cal.se, cal.sd / math.sqrt(8))
    assert np.all(np.abs(cal.sd * RAD_TO_DEG / 0.1 - 1.0) < 3.0 / math.sqrt(2 * 7))


def test_calibration_files_round_trip(tmp_path):
    cal = static_calibration.StaticCalibration((1, 2), 20.0, np.array([[0.01, -0.02, 0.03], [0.03, -0.04, 0.05]]))
    back = calibration.read(static_calibration.write(cal, tmp_path / "s.ssv"))
    assert np.array_equal(back["compensator"]["bias_offline"], cal.bias)
    A = np.array([[1.01, 0.002, -0.003], [0.004, 0.99, 0.005], [-0.006, 0.007, 1.02]])
    f = alignment.Fit(np.linalg.inv(A), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(3), 1)
    back = calibration.read(alignment.write(f, "full", tmp_path / "a.ssv"))
    assert np.allclose(back["compensator"]["align_matrix"], A, rtol=0, atol=1e-15)
    with pytest.raises(FileNotFoundError, match="gyroalign calibrate"):
        calibration.read(tmp_path / "missing.ssv")


def test_align_and_calibrate_commands_write_sets_the_compensator_reads(tmp_path, capsys):
    """Short runs: the commands print their estimates and write .ssv sets whose values the Compensator takes."""
    from gyroalign import cli
    from gyroalign_components.compensator.core import Compensator

    assert cli.main(["align", "--stop-time", "12", "-o", str(tmp_path)]) == 0
    assert "misalignment M (± SE)" in capsys.readouterr().out
    assert cli.main(["calibrate", "--seeds", "1001,1002", "--stop-time", "8", "-o", str(tmp_path)]) == 0
    assert "run-to-run SD" in capsys.readouterr().out
    assert cli.main(["calibrate", "--seeds", "1001"]) == 2
    assert "at least two" in capsys.readouterr().err
    names = (calibration.MOUNTING.name, calibration.STATIC.name)
    params = {k: v for f in names for k, v in calibration.read(tmp_path / f)["compensator"].items()}
    c = Compensator(static_mode="offline", **params)
    assert np.array_equal(c.p["align_matrix"], params["align_matrix"]) and c.static.bias == list(params["bias_offline"])
    full = calibration.read(tmp_path / calibration.FULL.name)["compensator"]["align_matrix"]
    assert np.max(np.abs(np.linalg.inv(full) - alignment.true_K())) < 5e-3  # 12 s runs: a coarse fit


@pytest.mark.parametrize("command", [["calibrate", "--seeds", "1001-1002", "--stop-time", "2"],
                                     ["align", "--stop-time", "6"]])
def test_calibrations_go_where_the_user_says_and_the_shipped_ones_stay(tmp_path, command):
    """align and calibrate write into --output (default ./calibrations), never the shipped files unless
    --replace-shipped."""
    import subprocess
    import sys

    shipped = {p: p.read_bytes() for p in calibration.DIR.glob("*.ssv")}
    r = subprocess.run([sys.executable, "-m", "gyroalign", *command], cwd=tmp_path, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    written = sorted(p.name for p in (tmp_path / "calibrations").glob("*.ssv"))
    assert written == (["static_offline.ssv"] if command[0] == "calibrate" else
                       ["alignment_full.ssv", "alignment_mounting.ssv"])
    assert {p: p.read_bytes() for p in calibration.DIR.glob("*.ssv")} == shipped
    assert "replaced the shipped" not in r.stderr
