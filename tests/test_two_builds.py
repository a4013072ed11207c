"""Two builds of one FMU side by side: every component built as shipped (A) and with one number of its
equations changed (B, tests/test_validate.py's mutations), run alternately in one process — and a batch
worker that runs A's system, then B's — each gives its own build's numbers."""
from __future__ import annotations

import shutil

import numpy as np
import pytest
from test_validate import MUTATIONS

from gyroalign import batch, system
from gyroalign.packaging import build, fmu_build, ssp_build
from gyroalign.validation import validate

ROWS = 1500  # 15 s of each reference: past the 5 s rest, every mutation shows


def _builds(tmp_path, name, path, old, new):
    src = tmp_path / "src"
    shutil.copytree(fmu_build.COMPONENTS_DIR, src, ignore=shutil.ignore_patterns("*.gz", "*.png", "__pycache__"))
    a = fmu_build.build_fmu(name, system.COMPONENTS[name], tmp_path / "a", tmp_path / "wa", src)
    (src / path).write_text((src / path).read_text().replace(old, new))
    b = fmu_build.build_fmu(name, system.COMPONENTS[name], tmp_path / "b", tmp_path / "wb", src)
    return a, b, src


@pytest.mark.parametrize("name, path, old, new", MUTATIONS, ids=[m[0] for m in MUTATIONS])
def test_two_builds_in_one_process_each_run_their_own_code(tmp_path, name, path, old, new):
    a, b, _ = _builds(tmp_path, name, path, old, new)
    cls = system.core_class(name)
    exp = "multisine" if name == "compensator" else validate.REFERENCE_EXPERIMENT
    ref = validate.read_reference(validate.reference_path(name, exp), cls)
    params = validate.scalar_params(name, validate.reference_params(name, exp))
    u = ref.u[:ROWS]
    y_a1, y_b, y_a2 = (validate.run_fmu(f, cls, u, system.DT, params) for f in (a, b, a))
    np.testing.assert_array_equal(y_a1, validate.run_core(cls, u, system.DT, validate.reference_params(name, exp)))
    np.testing.assert_array_equal(y_a1, y_a2)
    assert not np.array_equal(y_a1, y_b), f"{name}: B ran A's code"


@pytest.mark.filterwarnings("ignore::gyroalign.cosim.ssp_system.StaleBuildWarning")  # B: built from other sources
def test_one_batch_worker_runs_two_builds_of_a_system(tmp_path):
    """A worker that has run A's .ssp runs B's (the Gyro built with another self-heating term) with B's
    code: B's row equals B run alone, and differs from A's."""
    name, path, old, new = next(m for m in MUTATIONS if m[0] == "gyro")
    sys_a = tmp_path / "A"
    build.build_system(sys_a)
    _, gyro_b, _ = _builds(tmp_path, name, path, old, new)
    sys_b = tmp_path / "B"
    shutil.copytree(sys_a / "fmus", sys_b / "fmus")
    shutil.copy2(gyro_b, sys_b / "fmus" / gyro_b.name)
    ssp_build.pack(sys_b / "fmus", sys_b / "ssp", sys_a / "ssp_src")
    a, b = (str(s / "ssp" / "pitch_sin.ssp") for s in (sys_a, sys_b))
    col = batch.score_column("compensator.att_gyro", "rms", "roll")
    together = batch.run(batch.plan([a, b], seeds=[1], stop_time=8.0), workers=1)
    alone = batch.run(batch.plan(b, seeds=[1], stop_time=8.0), workers=1)
    assert list(together["status"]) == ["ok", "ok"] and together["pid"].nunique() == 1  # one worker ran both
    assert together[col].iloc[1] == alone[col].iloc[0] != together[col].iloc[0]
