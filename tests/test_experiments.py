"""The experiments as data, and the scoring used in results/."""
import numpy as np
import pytest

from gyroalign import experiments, scoring, ssv
from gyroalign.cosim import chain
from gyroalign.thesis import alignment, chapter4


def test_every_thesis_figure_4_1_to_4_13_has_an_experiment_and_a_plot():
    figs = [f for e in experiments.EXPERIMENTS.values() for f in e.figures]
    assert figs == [f"4-{i}" for i in range(1, 14)]
    assert [f for f in chapter4.FIGURES if f[0].isdigit()] == figs
    for fig, (name, _, _) in chapter4.FIGURES.items():
        assert fig in experiments.get(name).figures or not fig[0].isdigit()
    assert experiments.DEFAULT == "pitch_sin" and "multisine" in experiments.EXPERIMENTS


@pytest.mark.parametrize("name", list(experiments.EXPERIMENTS))
def test_experiment_parameters_are_valid_core_parameters(name):
    e = experiments.get(name)
    assert e.stop_time > 0
    cores = chain.build(e.params)  # ParameterError / KeyError on a bad name or value
    for comp, values in e.params.items():
        for k, v in values.items():
            assert np.array_equal(cores[comp].p[k], v), (comp, k)
        assert ssv.scalar_parameters(comp, values)  # and they map to FMU scalar names


def test_the_stages_switch_the_compensations_in_the_thesis_order():
    c = {n: experiments.get(n).params["compensator"] for n in experiments.EXPERIMENTS}
    assert c["pitch_nostatic"]["static_mode"] == "off" and c["pitch_static"]["static_mode"] == "offline"
    assert not c["pitch_static"].get("dyn1") and c["pitch_dyn1"]["dyn1"] and not c["pitch_dyn1"].get("dyn2")
    assert c["pitch_dyn2"]["dyn1"] and c["pitch_dyn2"]["dyn2"]


def test_the_chapter_4_experiments_run_the_thesis_choices():
    """Aligned as §3.1 (the mounting correction), offline static compensation, every dynamic window, FK of the
    commanded joints; the alignment runs see the raw, uncorrected gyro."""
    for n in chapter4.CHAPTER4:
        p = experiments.get(n).params
        assert np.array_equal(p["compensator"]["align_matrix"], experiments.MOUNTED["align_matrix"]), n
        assert p["platform"]["fk_source"] == "command", n
        assert p["compensator"].get("dyn_skip", 0) == 0 and p["compensator"]["static_mode"] in ("off", "offline"), n
    for n, _ in alignment.RUNS:
        assert "align_matrix" not in experiments.get(n).params["compensator"]


def test_unknown_experiment_names_the_known_ones():
    with pytest.raises(KeyError, match="pitch_sin"):
        experiments.get("pitch_cos")


def test_error_stats_recover_an_analytic_drift_rms_and_max():
    t = np.arange(0, 60.0, 0.01)
    truth = np.zeros((t.size, 3))
    est = np.column_stack([np.deg2rad(0.5 / 60.0) * t,  # 0.5 °/min ramp
                           np.deg2rad(0.2) * np.sin(2 * np.pi * t / 3.0),  # zero-mean sine
                           np.full(t.size, 2 * np.pi + np.deg2rad(0.1))])  # wraps to 0.1°
    s = scoring.error_stats(t, est, truth)
    assert s.drift[0] == pytest.approx(0.5, rel=1e-9)
    assert s.max[0] == pytest.approx(0.5 * t[-1] / 60.0, rel=1e-9)
    assert s.rms[1] == pytest.approx(0.2 / np.sqrt(2), rel=1e-6)
    # LS slope of A·sin(ωt) over whole periods [0, T]: −12A/(ωT²) (per second)
    assert s.drift[1] == pytest.approx(-60 * 12 * 0.2 / (2 * np.pi / 3.0 * 60.0**2), rel=2e-3)
    assert s.rms[2] == pytest.approx(0.1, rel=1e-9) and abs(s.drift[2]) < 1e-9
