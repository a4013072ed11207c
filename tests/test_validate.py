"""validate cannot pass changed code: an FMU built from sources with one number changed in any
stage's equation differs from its references, and validate names the experiment, the signal and
the time; an FMU built from other sources than the current ones is rebuilt before it is run."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from gyroalign import system
from gyroalign.packaging import fmu_build
from gyroalign.validation import validate

# (component, file under components/, text, the same with one number changed)
MUTATIONS = [
    ("motion_profile", "motion_profile/core.py", "(10.0 + s * (-15.0 + 6.0 * s))", "(10.0 + s * (-15.0 + 6.1 * s))"),
    ("platform", "platform/transmission.py", "inv_dt = 1.0 / self.dt", "inv_dt = 1.001 / self.dt"),
    ("gyro", "gyro/core.py", 'p["self_heating"] * (1.0 - math.exp(', 'p["self_heating"] * (1.01 - math.exp('),
    ("compensator", "compensator/compensation.py", "0.5 * (N + 1)", "0.5 * (N + 3)"),
    ("fuzzy_ekf", "fuzzy_ekf/fuzzy.py", '("ZE", "NS", "PB"),  # e(k−1) = PS', '("ZE", "NS", "PS"),  # e(k−1) = PS'),
]


@pytest.mark.parametrize("name, path, old, new", MUTATIONS, ids=[m[0] for m in MUTATIONS])
def test_a_one_number_change_fails_validation(tmp_path, name, path, old, new):
    src = tmp_path / "src"
    shutil.copytree(fmu_build.COMPONENTS_DIR, src, ignore=shutil.ignore_patterns("*.gz", "*.png", "__pycache__"))
    text = (src / path).read_text()
    assert text.count(old) == 1, f"{path}: the mutated text is not there any more; update MUTATIONS"
    (src / path).write_text(text.replace(old, new))
    fmu = fmu_build.build_fmu(name, system.COMPONENTS[name], tmp_path / "out", tmp_path / "work", src)
    diffs = [c for e in validate.REFERENCE_EXPERIMENTS for c in validate.check(fmu, name, e)
             if c.outcome == validate.DIFFERS]
    assert diffs, f"{name}: the change {old!r} -> {new!r} passed validation"
    worst = max(c.worst / c.tol if c.tol else np.inf for c in diffs)
    assert worst > 100, f"{name}: the change is only {worst:.3g} x the tolerance off"  # and not at its edge
    assert "differs at" in diffs[0].text() and "first at t=" in diffs[0].text()
    assert fmu_build.recorded_hash(fmu) != fmu_build.source_hash(name)  # and validate would rebuild it


def test_validate_rebuilds_a_stale_fmu(tmp_path):
    name = "motion_profile"
    fmu = tmp_path / f"{system.COMPONENTS[name]}.fmu"
    said = []
    fmu_build_hash = fmu_build.source_hash(name)
    result = validate.validate(tmp_path, [name], said.append)
    assert list(result) == [name] and not validate.failed(result)
    assert any("not found: building it" in s for s in said)
    assert fmu_build.recorded_hash(fmu) == fmu_build_hash
    said.clear()
    assert not validate.failed(validate.validate(tmp_path, [name], said.append))
    assert not any("building" in s for s in said)
