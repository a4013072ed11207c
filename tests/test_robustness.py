"""The robustness study's report (gyroalign/study/robustness.py) states each target met or not from the numbers."""
from __future__ import annotations

import numpy as np

from gyroalign.study import robustness as rb


class Ident:
    def report(self) -> str:
        return "identified"


def fake(kf_over_fk: float, pairs: int = 2) -> dict:
    """A variant's results: every estimator 1 ° per axis, bias_kf after identify ``kf_over_fk`` of its FK."""
    one = (np.ones(3), np.ones(3), np.ones(3))

    def row():
        out = {e: one for e in rb.ESTIMATORS}
        out["bias_kf_identified"] = (np.array([0.5, 0.5, kf_over_fk]), np.ones(3), np.ones(3))
        out["bias"] = np.array([10.0])
        return out
    return {"ident": Ident(), "oracle": {m: [(1.0, 0.01, 1.0)] for m in rb.MOTIONS}, "time": 60.0,
            **{m: [row() for _ in range(pairs)] for m in rb.MOTIONS}}


def test_worse_than_fk_on_one_axis_is_not_met_and_a_short_variant_is_labelled():
    text = rb.report({"nominal": fake(0.9), "stiff": fake(1.01, pairs=1)}, pairs=2)
    assert "- Never worse than FK on any axis of any seed (worst axis / FK): **not met**: stiff / pitch_sin 1.01000" \
        in text
    assert "**Partial result:** not run: transmission frequency x0.8" in text and "stiff: 1 of the 2 pairs" in text
    assert "- At least as good as the thesis's chain: **met**" in text


def test_all_better_is_met():
    text = rb.report({n: fake(0.9) for n in rb.VARIANTS}, pairs=2)
    assert "**Partial result" not in text
    assert "- Never worse than FK on any axis of any seed (worst axis / FK): **met** (largest 0.90000)" in text
