"""results/ machinery: the scoring helpers on analytic cases, the chain re-step against run_chain,
and the atomic write of the `figures` command."""
import numpy as np
import pytest

from gyroalign import experiments, scoring, system
from gyroalign.cosim import chain, master
from gyroalign.packaging import build
from gyroalign.thesis import chapter4, claims, figures, plots

DT = system.DT


@pytest.fixture(scope="module")
def ssp_dir(tmp_path_factory):
    return build.build_system(tmp_path_factory.mktemp("build"))  # FMUs of the cores as they are now


def record(n: int, k0: int, fields: dict) -> np.ndarray:
    """A synthetic record: time, running rising at row k0, and (n, 3) arrays as name[1..3]."""
    names = ["time", "motion_profile.running"] + [f"{f}[{i}]" for f in fields for i in (1, 2, 3)]
    r = np.zeros(n, dtype=[(f, float) for f in names])
    r["time"] = np.arange(n) * DT
    r["motion_profile.running"][k0:] = 1.0
    for f, v in fields.items():
        for i in range(3):
            r[f"{f}[{i + 1}]"] = v[:, i]
    return r


def test_ls_slope_is_exact_on_a_line_and_equals_the_span_on_a_parabola():
    t = np.arange(0.0, 60.0, DT)
    y = np.column_stack([3.0 - 0.25 * t, np.full(t.size, 7.0), t**2])
    s = scoring.ls_slope(t, y)
    assert s[0] == pytest.approx(-0.25, rel=1e-12) and abs(s[1]) < 1e-12
    # on a grid symmetric about its centre c, cov(t, t²)/var(t) = 2c = t_first + t_last
    assert s[2] == pytest.approx(t[0] + t[-1], rel=1e-12)
    assert scoring.ls_slope(t[:1], y[:1]).tolist() == [0.0, 0.0, 0.0]


def test_score_starts_at_the_rise_of_running_and_wraps_the_error():
    n, k0 = 1001, 300
    truth = np.zeros((n, 3))
    est = np.zeros((n, 3))
    est[:k0] = 5.0  # a huge error before the trigger is not scored
    est[k0:, 0] = np.deg2rad(0.5 / 60.0) * (np.arange(n - k0) * DT)  # 0.5 °/min ramp from the rise
    est[k0:, 1] = 2 * np.pi + np.deg2rad(0.1)  # wraps to +0.1°
    est[k0:, 2] = -np.pi + np.deg2rad(0.2) - np.pi  # -2π + 0.2°: wraps to +0.2°
    s = chapter4.score(record(n, k0, {chapter4.GYRO: est, scoring.TRUTH: truth}), chapter4.GYRO)
    assert s[0]["drift_deg_min"] == pytest.approx(0.5, rel=1e-9)
    assert s[0]["max_deg"] == pytest.approx(0.5 * (n - k0 - 1) * DT / 60.0, rel=1e-9)
    assert s[1]["rms_deg"] == pytest.approx(0.1, rel=1e-9) and s[1]["max_deg"] == pytest.approx(0.1, rel=1e-9)
    assert s[2]["rms_deg"] == pytest.approx(0.2, rel=1e-9) and abs(s[2]["drift_deg_min"]) < 1e-9
    assert scoring.start_index(record(10, 10, {})) == 0  # never rises: score everything


def test_rate_stats_recover_a_bias_and_the_sd_of_a_sine_over_whole_periods():
    n, k0 = 1500 + 200, 200
    t = np.arange(n) * DT
    true = np.column_stack([np.sin(t), np.zeros(n), np.cos(t)])
    meas = true + np.deg2rad([0.5, -0.3, 0.0])
    meas[k0:, 2] += np.deg2rad(0.2) * np.sin(2 * np.pi * (t[k0:] - t[k0]) / 3.0)  # 5 whole periods
    meas[:k0] += 1.0  # before the trigger: not scored
    r = record(n, k0, {"compensator.rate_comp": meas, "platform.rate_true": true})
    m, sd = chapter4.rate_stats(r, "compensator.rate_comp")
    assert m[:2] == pytest.approx([0.5, -0.3], rel=1e-9) and sd[:2] == pytest.approx([0, 0], abs=1e-9)
    assert abs(m[2]) < 1e-9 and sd[2] == pytest.approx(0.2 / np.sqrt(2), rel=1e-9)


def test_moving_mean_is_the_trailing_window_mean():
    y = np.arange(10.0)[:, None]
    m = chapter4.moving_mean(y, 3)[:, 0]
    assert m[:3].tolist() == [0.0, 0.5, 1.0]  # fewer samples at the start
    assert m[3:] == pytest.approx(np.arange(3, 10) - 1.0)  # mean of k-2, k-1, k


def test_rest_raw_turns_the_low_pass_off_so_fig_4_2_is_a_co_simulation_signal(ssp_dir):
    assert experiments.get("rest_raw").params["compensator"]["lowpass"] is False
    assert chapter4.FIGURES["4-2"][:2] == ("rest_raw", "att_gyro")
    assert experiments.get("rest_filtered").params["compensator"].get("lowpass", True)
    # every figure plots signals the co-simulation records
    r = master.simulate(ssp_dir / "rest_raw.ssp", stop_time=0.05, progress=False)
    for fig, (name, kind, _) in chapter4.FIGURES.items():
        for field in plots.curves_of(name, kind).values():
            assert f"{field}[1]" in r.dtype.names, (fig, field)


def test_every_compared_estimator_runs_on_a_known_run_and_variants_set_their_overrides():
    for label, (run, field) in chapter4.ESTIMATORS.items():
        assert run in chapter4.RUNS and field in (chapter4.GYRO, chapter4.FK, chapter4.EKF), label
    for run, (exp, overrides) in chapter4.VARIANTS.items():
        assert run.startswith(exp) and overrides
        p = chapter4.chain_params(run, (7, 8))
        chain.build(p)  # valid parameters
        changed = False
        for comp, values in overrides.items():
            for var, value in values.items():
                assert np.array_equal(p[comp][var], value), (run, comp, var)
                base = experiments.get(exp).params.get(comp, {}).get(var)
                changed |= base is None or not np.array_equal(base, value)
        assert changed, run
        assert p["gyro"]["seed"] == 7 and p["platform"]["seed"] == 8


def test_a_claim_of_several_parts_holds_only_if_every_part_holds():
    assert claims.halves(("(a)", True), ("(b)", True)) is True
    assert claims.halves(("(a)", True), ("(b)", False)) == "partly: (a) only"
    assert claims.halves(("(a)", False), ("(b)", False)) is False


@pytest.mark.parametrize("run", list(chapter4.VARIANTS))
def test_a_co_simulated_variant_equals_the_chain_with_the_same_parameters(ssp_dir, run):
    exp, extra = chapter4.RUNS[run]
    cosim = master.simulate(ssp_dir / f"{exp}.ssp", stop_time=6.0, parameters=chapter4.flat(extra), progress=False)
    ref = chain.run_chain(chapter4.chain_params(run, (1, 0)), 6.0)  # the experiments' default seeds
    for f in (chapter4.GYRO, chapter4.EKF, chapter4.FK):
        assert np.array_equal(scoring.vec(cosim, f), scoring.vec(ref, f)), (run, f)


def test_rerun_of_compensator_and_ekf_equals_run_chain_bit_for_bit():
    stop = 11.0  # the rise at 5 s, then two dynamic windows
    base = chain.run_chain(chapter4.chain_params("pitch_sin", (2, 1)), stop)
    for run in ("pitch_sin", "pitch_sin_means", "pitch_sin_ratio", "pitch_sin_full", "pitch_static"):
        p = chapter4.chain_params(run, (2, 1))
        ref, got = chain.run_chain(p, stop), chain.rerun(base, p)
        assert got.dtype == ref.dtype
        for f in ref.dtype.names:
            assert np.array_equal(got[f], ref[f]), (run, f)


def test_rerun_refuses_a_part_that_feeds_the_recorded_components():
    base = chain.run_chain(stop_time=0.1)
    with pytest.raises(ValueError, match="gyro -> compensator"):
        chain.rerun(base, {}, names=("gyro",))


def test_write_all_leaves_the_folder_as_it_was_when_a_file_fails(tmp_path):
    (tmp_path / "a.md").write_text("old")
    with pytest.raises(TypeError):
        figures.write_all(tmp_path, {"a.md": b"new", "b.png": None})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.md"] and (tmp_path / "a.md").read_text() == "old"
    written = figures.write_all(tmp_path, {"a.md": b"new", "b.png": b"\x89PNG"})
    assert [p.name for p in written] == ["a.md", "b.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.md", "b.png"] and (tmp_path / "a.md").read_text() == "new"


@pytest.mark.parametrize("fail", ["simulation", "seeds", "plot"])
def test_figures_command_writes_nothing_when_a_run_or_a_figure_fails(tmp_path, monkeypatch, fail):
    (tmp_path / "README.md").write_text("old")
    rec = chain.run_chain(stop_time=0.2)

    def boom(*a, **k):
        raise master.SimulationError("injected failure")

    monkeypatch.setattr(figures, "run_all", boom if fail == "simulation" else lambda *a, **k: {n: rec for n in
                                                                                            chapter4.RUNS})
    monkeypatch.setattr(figures, "seed_table", boom if fail == "seeds" else lambda *a, **k: {})
    monkeypatch.setattr(figures, "alignment_study", lambda: (None, None))
    if fail == "plot":
        monkeypatch.setattr(figures, "plot", boom)
    with pytest.raises(master.SimulationError, match="injected"):
        figures.make_all(tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == ["README.md"] and (tmp_path / "README.md").read_text() == "old"
