"""Every Real and Integer parameter has a min and a max; the bias filters' noise parameters at
1e308 / 1e30 are named errors at initialisation, and at any corner of their ranges the filters'
outputs stay finite with inputs anywhere in range."""
from __future__ import annotations

import re

import numpy as np
import pytest

from gyroalign import system
from gyroalign_components.common import ports
from gyroalign_components.common.core import ParameterError
from gyroalign_components.fuzzy_ekf.core import FuzzyEKF

NOISE = ("arw", "bias_instability", "bias_corr_time", "rrw", "bias_sigma0", "fk_error", "fk_colour",
         "fk_error_rest", "adapt_time")


def test_every_parameter_has_both_bounds():
    missing = [f"{n}.{p.name}" for n in system.COMPONENTS for p in ports.of(system.core_class(n).PORTS, "parameter")
               if p.type in ("Real", "Integer") and any(None in p.bounds(i) for i in range(p.size))]
    assert missing == []


@pytest.mark.parametrize("filt", ["bias_kf", "adaptive_bias_kf"])
@pytest.mark.parametrize("name", NOISE)
@pytest.mark.parametrize("value", [1e308, 1e30])
def test_huge_noise_parameters_are_named_at_initialisation(filt, name, value):
    with pytest.raises(ParameterError, match=re.escape(f"parameter {name}[1]={value!r}: out of range")):
        FuzzyEKF(filter=filt, **{name: [value] * 3})


@pytest.mark.parametrize("filt", ["bias_kf", "adaptive_bias_kf"])
def test_corners_of_the_ranges_stay_finite(filt):
    """20 random corners (each noise parameter at its min or max, the shaping state off, mid or at
    its top frequency) × 600 steps of random in-range inputs, the filter running from step 100."""
    rng = np.random.default_rng(29)
    decl = {p.name: p for p in ports.of(FuzzyEKF.PORTS, "parameter")}
    for trial in range(20):
        kw = {n: [decl[n].bounds(0)[rng.integers(2)]] * 3 for n in NOISE}
        c = FuzzyEKF(filter=filt, fk_colour_frequency=[rng.choice([0.0, 3.0, 45.0])] * 3, **kw)
        rate, att = rng.choice([0.01, 1.0, 50.0]), rng.choice([1.0, 1000.0])
        for k in range(600):
            u = np.concatenate([rate * rng.uniform(-1, 1, 3), att * rng.uniform(-1, 1, 3), [float(k > 100)]])
            y = c.step(k * 0.01, 0.01, u.tolist())
            assert np.all(np.isfinite(y)), (trial, k, kw)


def test_a_long_value_is_cut_in_the_message_with_its_length():
    big = "x" * 10**6
    for n in system.COMPONENTS:
        cls = system.core_class(n)
        for p in ports.of(cls.PORTS, "parameter"):
            if p.type == "String" and p.name != "csv_path":
                with pytest.raises(ParameterError) as e:
                    cls(**{p.name: big})
                assert len(str(e.value)) < 1000 and f"({len(repr(big))} characters)" in str(e.value), (n, p.name)
    from gyroalign.cosim.ssp_system import SimulationError, convert

    with pytest.raises(SimulationError, match=r"\(1000002 characters\): not a valid Integer"):
        convert("Integer", big, "gyro.seed")
