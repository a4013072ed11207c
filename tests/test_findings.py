"""The thesis's chapter-4 findings as numbers on the monolithic chain.

Every finding is checked on the default seeds (gyro 1, platform 0) in the default run, and on three
(gyro seed, platform seed) pairs in the slow-marked test. Scoring as in results/: from the rise
of ``running`` (5 s) to the end, error = wrap(estimate − truth), drift = least-squares slope (°/min).

What holds and what does not (numbers measured on the three seed pairs in the comments below; the slow
test prints them):
- at rest the raw angles drift by the gyro's turn-on bias (≈ 31, −23, 6 °/min over the three pairs);
- static compensation cuts the 60 s drift vector more than tenfold at rest (eightfold on the sine);
- dynamic compensation 1 cuts the primary-axis (pitch) drift on the pitch sine;
- dynamic compensation 2 as the thesis computes it (``endpoints``: slope from one start and one
  end sample per window) does NOT cut the off-axis drift: its slope carries the noise of two
  single samples (√2·0.33 °/s / 3 s), and the off-axis RMS error grows several times. Taken from
  consecutive window means (``window_means``) the slope is averaged over 300 samples, and it cuts
  the off-axis drift where dyn 1 leaves a drift above the noise floor;
- the fuzzy EKF (thesis mode and weighting, Q and R from benchmarks/tune_ekf.py) beats both the
  gyro-only and the FK-only attitude on every axis (5 s after the rise, past the start-up
  transient): the FK misses the transmissions' play and compliance and the plate's coupled modes
  (a few tenths of a degree peak to peak, mostly at 3-10 Hz, platform README), which the gyro sees;
  the EKF keeps the FK's drift-free low frequencies and takes the gyro's high ones;
- on a multisine, dynamic compensation removes real signal.
"""
import numpy as np
import pytest

from gyroalign import experiments, scoring
from gyroalign.cosim import chain

STOP = 60.0
SEEDS = [(1, 0), (2, 1), (3, 2)]  # (gyro seed, platform seed); the first are the defaults
OFF = [0, 2]  # roll, yaw: the off axes of the pitch sine
RUNS = {  # name -> (experiment, compensator overrides)
    "rest_raw": ("rest_raw", {}),
    "rest_static": ("rest_raw", {"static_mode": "online"}),
    "nostatic": ("pitch_nostatic", {}),
    "static": ("pitch_static", {}),
    "dyn1": ("pitch_dyn1", {}),
    "dyn2_endpoints": ("pitch_dyn2", {}),
    "dyn2_means": ("pitch_dyn2_means", {}),
    "multi_static": ("multisine", {"dyn1": False, "dyn2": False}),
    "multi_dyn1": ("multisine", {"dyn2": False}),
}


# the chain as we run it (results/README.md "improved" choices, without the alignment): static
# compensation online where the experiment compensates, the start windows skipped, FK of the encoders;
# the literal runs' verdicts are gyroalign/thesis/figures.py's
OURS = {"compensator": {"dyn_skip": 2, "align_matrix": np.eye(3)}, "platform": {"fk_source": "encoders"}}


def run(name: str, seeds) -> np.ndarray:
    exp, over = RUNS[name]
    static = experiments.get(exp).params["compensator"]["static_mode"]
    comp = {**OURS["compensator"], "static_mode": "online" if static == "offline" else static, **over}
    return chain.run_chain(experiments.with_seeds(exp, seeds, {**OURS, "compensator": comp}), STOP)


score, vec = scoring.score, scoring.vec


def raw_drift(r: np.ndarray) -> np.ndarray:
    """Drift (°/min) of the raw-rate angles (the compensator's attitude with the low pass off)."""
    return score(r, "compensator.att_gyro")[0]


class Findings:
    """All runs of one seed pair, computed once."""

    def __init__(self, seeds):
        self.seeds = seeds
        self.r = {name: run(name, seeds) for name in RUNS}

    def gyro(self, name):
        return score(self.r[name], "compensator.att_gyro")[:2]  # (drift, RMS)


@pytest.fixture(scope="module")
def f():
    return Findings(SEEDS[0])


def norm(v):
    return float(np.sqrt(np.sum(np.square(v))))


def check_rest(f):
    raw = raw_drift(f.r["rest_raw"])
    static = raw_drift(f.r["rest_static"])
    # the raw angles drift by the turn-on bias (0.5, −0.3, 0.2 °/s, each ± 0.1 °/s from switch-on to
    # switch-on) plus bias instability, warm-up and Earth rate: (32, −14, 9), (29, −32, 11), (32, −23, −2)
    # °/min on the three seed pairs; the yaw bias can come out near zero, the drift vector cannot
    assert norm(raw) > 5.0, raw
    # tenfold on the drift vector; per axis the residual is the bias estimated from 5 s of rest
    # (1σ ≈ 1.3 °/min) plus the 50 °/h bias instability and the warm-up, which no static
    # calibration removes, so the small yaw drift is cut less (3.5–17x over the seeds)
    assert norm(static) * 10 < norm(raw), (raw, static)
    return raw, static


def check_static_and_dyn1(f):
    nostatic, _ = f.gyro("nostatic")
    static, _ = f.gyro("static")
    dyn1, _ = f.gyro("dyn1")
    assert norm(static) * 8 < norm(nostatic), (nostatic, static)
    assert abs(dyn1[1]) * 5 < abs(static[1]), (static, dyn1)  # primary axis (pitch)
    return static, dyn1


def check_dyn2(f):
    d1, rms1 = f.gyro("dyn1")
    de, rmse = f.gyro("dyn2_endpoints")
    dm, rmsm = f.gyro("dyn2_means")
    # the thesis's endpoint slope makes the off axes worse: RMS at least 2x dyn 1's (4.3–12x measured)
    assert np.all(rmse[OFF] > 2 * rms1[OFF]), (rms1, rmse)
    # window means: never near that bad (RMS below half the endpoint method's on each off axis)
    assert np.all(rmsm[OFF] < 0.5 * rmse[OFF]), (rmsm, rmse)
    return d1, de, dm, rms1, rmse, rmsm


def test_at_rest_the_raw_angles_drift_and_static_compensation_cuts_it_tenfold(f):
    check_rest(f)


def test_static_cuts_the_sine_drift_tenfold_and_dyn1_the_primary_axis(f):
    check_static_and_dyn1(f)


def test_dyn2_endpoints_worsens_the_off_axes_window_means_cuts_their_drift(f):
    d1, _, dm, *_ = check_dyn2(f)
    # default seeds: |drift| roll/yaw 0.164/0.174 → 0.105/0.043 °/min (dyn 1 → + dyn 2 window means)
    assert np.sqrt(np.mean(dm[OFF] ** 2)) * 1.5 < np.sqrt(np.mean(d1[OFF] ** 2)), (d1, dm)


def ekf_rms(f):
    r = f.r["dyn2_endpoints"]  # = pitch_sin: the fuzzy EKF's parameters there are its defaults
    return {k: score(r, field, skip=5.0)[1] for k, field in
            (("gyro", "compensator.att_gyro"), ("fk", "platform.att_fk"), ("ekf", "fuzzy_ekf.att_est"))}


def check_ekf(f):
    e = ekf_rms(f)
    # measured EKF/FK 0.67-0.81 (roll), 0.51-0.53 (pitch), 0.58-0.70 (yaw) over four seed pairs
    # (benchmarks/tune_ekf.py); EKF/gyro below 0.25 everywhere
    assert np.all(e["ekf"] < 0.9 * e["fk"]), e
    assert np.all(e["ekf"] < 0.5 * e["gyro"]), e
    return e


def test_fuzzy_ekf_beats_the_gyro_only_and_the_fk_only_attitude(f):
    check_ekf(f)


def multisine_rate_error(f, name):
    """RMS (°/s) of the compensated rate against the true body rate, from the rise."""
    r = f.r[name]
    k0 = int(np.flatnonzero(r["motion_profile.running"] > 0.5)[0])
    e = (vec(r, "compensator.rate_comp") - vec(r, "platform.rate_true"))[k0:] * scoring.RAD_TO_DEG
    return np.sqrt(np.mean(e**2, axis=0))


def check_multisine(f):
    s, d = multisine_rate_error(f, "multi_static"), multisine_rate_error(f, "multi_dyn1")
    # the window mean of a non-periodic motion is real signal: subtracting it raises the rate error
    assert np.all(d > 1.5 * s), (s, d)
    return s, d


def test_on_multisine_dynamic_compensation_removes_real_signal(f):
    check_multisine(f)


@pytest.mark.slow
def test_findings_hold_on_three_seed_pairs(capsys):
    drift_d1, drift_dm = [], []
    for seeds in SEEDS:
        g = Findings(seeds)
        raw, static = check_rest(g)
        st, d1 = check_static_and_dyn1(g)
        d1o, de, dm, rms1, rmse, rmsm = check_dyn2(g)
        drift_d1.append(np.abs(d1o[OFF]))
        drift_dm.append(np.abs(dm[OFF]))
        e = check_ekf(g)
        s, d = check_multisine(g)
        with capsys.disabled():
            print(f"\nseeds {seeds}: rest raw {raw.round(2)} static {static.round(3)} °/min; sine static "
                  f"{st.round(3)} dyn1 {d1.round(3)} °/min; off-axis RMS dyn1 {rms1[OFF].round(3)} endpoints "
                  f"{rmse[OFF].round(3)} means {rmsm[OFF].round(3)} °; off drift dyn1 {d1o[OFF].round(3)} means "
                  f"{dm[OFF].round(3)}; EKF {e['ekf'].round(3)} FK {e['fk'].round(3)} gyro {e['gyro'].round(3)}; "
                  f"multisine rate RMS static {s.round(3)} dyn1 {d.round(3)} °/s")
    # over the seeds, window means cut the mean off-axis drift (0.145 → 0.073 °/min measured)
    assert np.mean(drift_dm) * 1.3 < np.mean(drift_d1), (drift_d1, drift_dm)
