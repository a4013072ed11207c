"""gyroalign identify: the mechanism from encoders and gyro (gyroalign/identify.py), on the chain's short runs."""
from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest

from gyroalign import calibration, experiments, identify, identify_noise, scoring
from gyroalign.cosim import chain
from gyroalign.thesis import alignment
from gyroalign_components.gyro.core import Gyro
from gyroalign_components.gyro.noise import N_DRAWS
from gyroalign_components.platform.core import TRANSMISSION_FREQUENCY

ALIGN = calibration.read(calibration.FULL)["compensator"]["align_matrix"]
SLOW = {"transmission_frequency": [0.8 * f for f in TRANSMISSION_FREQUENCY]}  # transmissions x 0.8
STIFF = {"backlash": [2e-5] * 6, "transmission_frequency": [30.0, 32.0, 34.0, 36.0, 38.0, 40.0],
         "mode_frequency": [25.0, 20.0, 30.0]}  # benchmarks/platform_fk.py's stiffer machine
RAW_FK = {"fk_backlash": [0.0] * 6, "fk_compliance": [0.0] * 6, "fk_mode": [0.0] * 3}  # no FK compensation


def plant(over: dict) -> identify.Mechanism:
    return identify.design_mechanism(over)


@pytest.fixture(scope="module")
def nominal_logs():
    return identify.rig_logs()


@pytest.fixture(scope="module")
def nominal(nominal_logs):
    return identify.identify(nominal_logs)


def test_lowpassed_is_the_alignments():
    w = np.random.default_rng(1).normal(size=(200, 3))
    assert np.abs(identify.lowpassed(w) - alignment.lowpassed(w, alignment.BANDWIDTH)).max() < 1e-14


def test_model_with_the_plants_values_gives_its_rate():
    """With the plant's own play, transmissions and modes, the model turns the encoders into the plate's true
    body rate: what is left is < 8 % of what the encoders' FK misses (pitch sine, 20 s)."""
    p = alignment.run_params("pitch_sin")
    p["platform"] = {"seed": 3}
    r = chain.run_chain(p, 20.0)
    run = identify.prepare(identify.log_of(r), ALIGN)
    V = np.array(identify.Platform().mode_axes).reshape(3, 3)
    theta_T, delta = identify.rotation(run, plant({}), V)
    true = np.column_stack([r[f"platform.rate_true[{i}]"] for i in (1, 2, 3)])
    k0 = 800  # from the motion's start
    missed = np.sqrt(np.mean((true - run.omega)[k0:] ** 2, axis=0))
    left = np.sqrt(np.mean((true - run.omega - identify._rate(theta_T + delta, run.omega))[k0:] ** 2, axis=0))
    print(f"\nFK misses {missed} rad/s, the model leaves {left}")
    assert np.all(left < 0.08 * missed)


WEAK = {("mode", 2)}  # the 12 Hz plate mode about the turned yaw axis: the alignment sines barely excite it


def check_identified(ident: identify.Identification, truth: identify.Mechanism) -> None:
    """Frequencies within 5 %, plays within 20 % of the plant's, every term kept but the weakly excited ones."""
    m, f = ident.fit.mechanism, ident.fit
    print("\n" + ident.report())
    assert {(kind, i) for kind, i, _ in identify.TERMS if not f.on(kind, i)} <= WEAK
    assert np.all(np.abs(m.frequency / truth.frequency - 1.0) < 0.05)
    kept = [f.on("mode", s) for s in range(3)]
    assert np.all(np.abs(m.mode_frequency / truth.mode_frequency - 1.0)[kept] < 0.05)
    assert np.all(np.abs(m.play / truth.play - 1.0) < 0.2)


def test_nominal_platform(nominal):
    check_identified(nominal, plant({}))
    # the ARW from the runs' rests within 10 % of the gyro's 0.05 °/√s
    assert np.all(np.abs(nominal.arw * alignment.RAD_TO_DEG / 0.05 - 1.0) < 0.1)
    # on the platform it was tuned on, the bias filter comes back as BEST_KF's shaping within 10 %
    kf = nominal.fuzzy_ekf()
    for name in ("fk_colour", "fk_colour_frequency"):
        assert np.allclose(kf[name], experiments.BEST_KF[name], rtol=0.1), name
    assert kf["fk_error"] == experiments.BEST_KF["fk_error"]  # every axis rings: the tuned white error stays
    for name in ("bias_instability", "bias_corr_time", "rrw"):
        assert name not in kf  # no rest log: the filter keeps its own


def test_slow_transmissions():
    ident = identify.identify(identify.rig_logs(SLOW, seed=4001))
    check_identified(ident, plant(SLOW))
    assert np.allclose(ident.platform()["fk_compliance"], SLOW["transmission_frequency"], rtol=0.05)


def fk_rms(platform: dict, seeds=(1, 0), stop_time: float = 20.0) -> float:
    """RMS norm (°) of the FK's attitude error on the pitch sine, from 5 s after the rise."""
    r = chain.run_chain(experiments.with_seeds("best_pitch_sin", seeds, {"platform": platform}), stop_time)
    return float(np.linalg.norm(scoring.score(r, "platform.att_fk", 5.0).rms))


def test_stiff_platform_falls_back_to_fk():
    """30–40 Hz transmissions with 0.02 mm play, 20–30 Hz modes: the nominal FK compensation makes the FK
    worse than the raw encoders' (the issue's 0.073 against 0.056°); identify switches every term off, so the
    FK is the raw one; the bias filter drops its shaping state and ringing lines, and since the FK's measured
    white error is below the gyro's attitude noise per step, it follows the FK (the tuned 0.01° made it
    1.2–1.9× the FK on the still axes): no worse than the FK on any axis on a pitch sine and a multisine it
    did not see."""
    ident = identify.identify(identify.rig_logs(STIFF, seed=5001))
    print("\n" + ident.report())
    assert not any(ident.fit.on(kind, i) for kind, i, _ in identify.TERMS)
    fk, kf = ident.platform(), ident.fuzzy_ekf()
    assert fk == RAW_FK
    assert kf["fk_colour"] == [0.0] * 3 and np.all(np.asarray(kf["fk_ring_gain"]) == 0.0)
    # the FK's white error is below what the gyro resolves in a step: the filter follows the FK
    assert np.all(ident.white < ident.arw * np.sqrt(identify.DT))
    assert kf["fk_error"] == experiments.BEST_KF["fk_error_rest"]
    raw, nominal = (fk_rms({**STIFF, **c}) for c in (RAW_FK, experiments.BEST_PLATFORM))
    print(f"FK RMS norm: raw {raw:.4f}°, nominal compensation {nominal:.4f}°")
    assert nominal > 1.1 * raw
    for name in ("best_pitch_sin", "best_multisine"):
        r = chain.run_chain(experiments.with_seeds(name, (1, 0), {"platform": {**STIFF, **fk}, "fuzzy_ekf": kf}),
                            30.0)
        fk_axes, kf_axes = (scoring.score(r, s, 5.0).rms for s in ("platform.att_fk", "fuzzy_ekf.att_est"))
        print(f"{name}: bias_kf / FK per axis {kf_axes / fk_axes}")
        assert np.all(kf_axes <= (1.0 + 1e-6) * fk_axes)


def hour_at_rest(seed: int = 5) -> identify.Log:
    """An hour of the simulated gyro's noise (its default ADXRS150-class terms) as a rest log, encoders still."""
    g = Gyro(seed=seed)
    n = 360_000
    rate = g.noise.record(g.rng.standard_normal((n, N_DRAWS)))
    return identify.Log(np.arange(n) * identify.DT, np.zeros((n, 6)), rate)


def test_bias_terms_from_an_hour_at_rest():
    """The Allan deviation of an hour's rest gives the simulated gyro's bias instability within 15 % (and 4 SE),
    its correlation time within 40 %; the rate random walk is barely resolved in an hour: the truth within 3 SE.
    The .ssv's bias filter takes them."""
    p = Gyro().p
    terms = identify_noise.bias_terms([hour_at_rest()], np.eye(3))
    for name, rtol, n_se in (("bias_instability", 0.15, 4.0), ("bias_corr_time", 0.4, 4.0), ("rrw", None, 3.0)):
        got, se, true = (np.asarray(v) for v in (terms[name], terms[name + "_se"], p[name]))
        print(f"{name}: {got} ± {se}, simulated {true}")
        assert np.all(np.abs(got - true) <= n_se * se), name
        if rtol is not None:
            assert np.allclose(got, true, rtol=rtol), name
    assert np.all(np.asarray(terms["rrw_se"]) < 3.0 * p["rrw"][0])  # an interval, not no information


def test_rest_terms_reach_the_filter(nominal):
    """Bias terms from a rest log go into the bias filter the .ssv gives, and into the report."""
    terms = identify_noise.bias_terms([hour_at_rest(6)], np.eye(3))
    with_rest = dataclasses.replace(nominal, bias=terms)
    kf = with_rest.fuzzy_ekf()
    for name in ("bias_instability", "bias_corr_time", "rrw"):
        assert kf[name] == terms[name]
    assert "gyro bias from 3600 s of rest (Allan)" in with_rest.report()


def test_short_rest_is_named():
    log = hour_at_rest()
    short = identify.Log(log.time[:30_000], log.q_meas[:30_000], log.rate[:30_000])
    with pytest.raises(identify.IdentifyError, match=r"rest log=300\.0.*>= 600 s"):
        identify_noise.bias_terms([short], np.eye(3))


def test_log_round_trip_and_cli(nominal_logs, nominal, tmp_path):
    """Logs written as CSV read back bit for bit; ``gyroalign identify LOGS`` writes the .ssv the API gives,
    and the best chain takes it."""
    paths = [identify.write_log(log, tmp_path / f"{name}.csv") for (name, _), log in zip(identify.RUNS, nominal_logs)]
    for path, log in zip(paths, nominal_logs):
        back = identify.read_log(path)
        for a in ("time", "q_meas", "rate"):
            assert np.array_equal(getattr(back, a), getattr(log, a)), a
    out = tmp_path / "identified.ssv"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([os.getcwd(), os.environ.get("PYTHONPATH", "")])}
    res = subprocess.run([sys.executable, "-m", "gyroalign", "identify", *map(str, paths), "-o", str(out)],
                         capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stderr
    got = calibration.read(out)
    assert np.allclose(got["platform"]["fk_compliance"], nominal.platform()["fk_compliance"], rtol=1e-12)
    assert np.allclose(got["fuzzy_ekf"]["fk_colour"], nominal.fuzzy_ekf()["fk_colour"], rtol=1e-12)
    params = experiments.with_seeds("best_pitch_sin", (1, 0), got)
    r = chain.run_chain(params, 6.0)
    assert np.isfinite(r["fuzzy_ekf.att_est[2]"]).all()


def test_cosimulation_names_are_read(nominal_logs, tmp_path):
    """A co-simulation CSV (platform.q_meas[i], compensator.rate_raw[i], other columns beside) is a log."""
    log = nominal_logs[0]
    names = ["time", "platform.att_true[1]", *(f"platform.q_meas[{i}]" for i in range(1, 7)),
             *(f"compensator.rate_raw[{i}]" for i in range(1, 4))]
    rows = np.column_stack([log.time, np.zeros(len(log.time)), log.q_meas, log.rate])
    path = tmp_path / "cosim.csv"
    np.savetxt(path, rows, delimiter=",", header=",".join(f"{n} [x]" for n in names), comments="")
    back = identify.read_log(path)
    assert np.array_equal(back.q_meas, log.q_meas) and np.array_equal(back.rate, log.rate)


def write_rows(path, log, columns=identify.COLUMNS):
    data = {"time": log.time[:, None], "q_meas": log.q_meas, "rate": log.rate}
    rows = np.column_stack([data[c.split("[")[0]][:, int(c[-2]) - 1] if "[" in c else data[c][:, 0]
                            for c in columns])
    np.savetxt(path, rows, delimiter=",", header=",".join(columns), comments="")
    return path


@pytest.mark.parametrize("case, match", [
    ("missing", r"column rate\[2\].*missing"),
    ("sample_time", r"time=0\.02.*sample time.*must be 0\.01 s"),
    ("short", r"time=.*too short.*10\.0 s"),
    ("no_rest", r"q_meas=0\.0.*rest at the start"),
    ("not_finite", r"q_meas\[4\]=nan.*row 11: not finite"),
])
def test_bad_log(nominal_logs, tmp_path, case, match):
    log = nominal_logs[1]
    columns = identify.COLUMNS
    if case == "missing":
        columns = [c for c in columns if c != "rate[2]"]
    elif case == "sample_time":
        log = identify.Log(log.time[::2], log.q_meas[::2], log.rate[::2])  # every other sample: 20 ms
    elif case == "short":
        log = identify.Log(log.time[:900], log.q_meas[:900], log.rate[:900])
    elif case == "no_rest":
        log = identify.Log(log.time[:-600], log.q_meas[600:], log.rate[600:])
    elif case == "not_finite":
        q = log.q_meas.copy()
        q[10, 3] = np.nan
        log = identify.Log(log.time, q, log.rate)
    path = write_rows(tmp_path / f"{case}.csv", log, columns)
    with pytest.raises(identify.IdentifyError, match=match):
        identify.read_log(path)


def test_too_little_excitation(nominal_logs):
    """The pitch sine alone barely moves the sliders: their transmissions cannot be identified, and the error
    names the first of them."""
    with pytest.raises(identify.IdentifyError, match=r"excitation of s1=.*too little motion"):
        identify.identify([nominal_logs[1]])



def test_cli_names_a_bad_log(nominal_logs, tmp_path):
    """A bad log ends ``gyroalign identify`` with exit code 2 and one line naming the column, no .ssv written."""
    path = write_rows(tmp_path / "bad.csv", nominal_logs[0], [c for c in identify.COLUMNS if c != "q_meas[5]"])
    out = tmp_path / "identified.ssv"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([os.getcwd(), os.environ.get("PYTHONPATH", "")])}
    res = subprocess.run([sys.executable, "-m", "gyroalign", "identify", str(path), "-o", str(out)],
                         capture_output=True, text=True, env=env)
    assert res.returncode == 2
    assert "column q_meas[5]" in res.stderr and "missing" in res.stderr
    assert not out.exists()


def test_cli_names_a_short_rest(nominal_logs, tmp_path):
    """``gyroalign identify LOGS --rest REST`` with 300 s of rest: exit code 2, the rest log and its length
    named, before any fit, no .ssv written."""
    paths = [identify.write_log(log, tmp_path / f"{name}.csv") for (name, _), log in zip(identify.RUNS, nominal_logs)]
    rest = hour_at_rest()
    short = identify.write_log(identify.Log(rest.time[:30_000], rest.q_meas[:30_000], rest.rate[:30_000]),
                               tmp_path / "rest.csv")
    out = tmp_path / "identified.ssv"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([os.getcwd(), os.environ.get("PYTHONPATH", "")])}
    res = subprocess.run([sys.executable, "-m", "gyroalign", "identify", *map(str, paths), "--rest", str(short),
                          "-o", str(out)], capture_output=True, text=True, env=env)
    assert res.returncode == 2, res.stderr
    assert "rest log=300.0" in res.stderr and ">= 600 s" in res.stderr
    assert not out.exists()
