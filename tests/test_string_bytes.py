"""String values are bytes: a value that is not UTF-8 passes through the FMU unchanged (Python's
surrogateescape), so a legal non-UTF-8 file name can be given, and fmi2GetString returns the same bytes."""
from __future__ import annotations

import ctypes
import shutil

import numpy as np
import pytest
from fmpy.fmi2 import fmi2String, fmi2ValueReference

from gyroalign import system
from gyroalign.packaging import bridge, build
from gyroalign.validation.validate import FmuRunner

NAME = "motion_profile"
CUEING = build.fmu_build.COMPONENTS_DIR / NAME / "profiles" / "cueing.csv"


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    (path,) = build.build_fmus(tmp_path_factory.mktemp("build"), [NAME])
    if not bridge.has_bridge(path):
        pytest.skip("no C compiler: the stock binary")
    return path


def run(fmu, csv_path: bytes, steps: int = 800) -> tuple[np.ndarray, bytes]:
    """Outputs of the profile read from ``csv_path`` (given as raw bytes), and csv_path as got back."""
    r = FmuRunner(fmu)
    cls = system.core_class(NAME)
    try:
        vr = {v.name: v.valueReference for v in r.md.modelVariables}
        r.fmu.setupExperiment(startTime=0.0)
        r.fmu.enterInitializationMode()
        r.fmu.setInteger([vr["scenario"]], [cls.PORTS[0].item("csv")])
        status = r.fmu.fmi2SetString(r.fmu.component, (fmi2ValueReference * 1)(vr["csv_path"]), 1,
                                     (fmi2String * 1)(csv_path))
        assert status == 0
        r.fmu.exitInitializationMode()
        got = (fmi2String * 1)()
        assert r.fmu.fmi2GetString(r.fmu.component, (fmi2ValueReference * 1)(vr["csv_path"]), 1, got) == 0
        outs = r.groups(cls.output_names())
        y = np.empty((steps, len(cls.output_names())))
        for k in range(steps):
            r.fmu.doStep(currentCommunicationPoint=k * system.DT, communicationStepSize=system.DT)
            r.get(outs, y[k])
        r.fmu.terminate()
        return y, ctypes.string_at(got[0])
    finally:
        r.free()


def test_a_non_utf8_file_name_passes_through(fmu, tmp_path):
    latin1 = bytes(tmp_path) + b"/Pr\xfcfstand.csv"  # "Prüfstand" in Latin-1: not UTF-8
    shutil.copy2(CUEING, latin1)
    plain = tmp_path / "plain.csv"
    shutil.copy2(CUEING, plain)
    y_latin1, back = run(fmu, latin1)
    y_plain, _ = run(fmu, str(plain).encode())
    assert back == latin1
    np.testing.assert_array_equal(y_latin1, y_plain)
    assert np.ptp(y_plain, axis=0).max() > 0  # the profile moved (after the 5 s rest)
