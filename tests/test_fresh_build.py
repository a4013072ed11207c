"""Never stale: an entry point that runs an experiment by name (simulate, sweep, the figures' runs)
rebuilds ./build when its archives are missing or were built from other sources, experiments or
calibrations than the current ones; an archive given by path elsewhere runs as given, with a warning
when it is one of ours and stale."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gyroalign import calibration, paths
from gyroalign.cosim import ssp_system
from gyroalign.packaging import build, ssp_build


def gyroalign(cwd, *args) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, "-m", "gyroalign", *args], cwd=cwd, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return r


FIGURE_RUNS = ("import json; from gyroalign import scoring; from gyroalign.thesis import chapter4; "
               "r = chapter4.run_all(stop_time=20)['pitch_sin']; "
               "print(json.dumps([float(x) for x in scoring.vec(r, 'compensator.att_gyro')[-1]]))")


def outcomes(cwd, tag) -> dict:
    """What simulate, sweep and the figures' runs give for the pitch sine (20 s) in ``cwd``."""
    sim = gyroalign(cwd, "simulate", "pitch_sin", "--stop-time", "20", "-o", f"sim_{tag}.csv", "--print-score")
    table = pd.read_csv(cwd / f"sim_{tag}.csv")
    gyroalign(cwd, "sweep", "pitch_sin", "--seeds", "1", "--workers", "1", "--stop-time", "20", "-o", f"sweep_{tag}")
    sweep = pd.read_csv(cwd / f"sweep_{tag}" / "runs.csv")
    fig = subprocess.run([sys.executable, "-c", FIGURE_RUNS], cwd=cwd, capture_output=True, text=True, check=True)
    return {"simulate": table[[c for c in table.columns if c.startswith("compensator.att_gyro")]].iloc[-1].to_numpy(),
            "sweep": sweep[[c for c in sweep.columns if c.startswith("compensator.att_gyro.rms")]].iloc[0].to_numpy(),
            "figures": np.array(json.loads(fig.stdout)), "said": sim.stderr + fig.stderr}


@pytest.fixture
def calibrations(tmp_path, monkeypatch):
    """A copy of the shipped calibrations that the subprocesses' experiments take ($GYROALIGN_CALIBRATIONS)."""
    folder = tmp_path / "calibrations"
    shutil.copytree(paths.shipped_calibrations_dir(), folder)
    monkeypatch.setenv(paths.CALIBRATIONS_ENV, str(folder))
    return folder


def test_a_changed_calibration_is_used_without_a_build(tmp_path, calibrations):
    before = outcomes(tmp_path, "a")
    assert "missing: rebuilding" in before["said"]  # a fresh folder: built on first use
    static = calibrations / calibration.STATIC.name
    cal = calibration.read(static)
    cal["compensator"]["bias_offline"] = np.asarray(cal["compensator"]["bias_offline"]) + 0.01  # rad/s
    calibration.write(static, cal, "changed by the test")
    after = outcomes(tmp_path, "b")
    assert "static_offline" not in after["said"] and "compensator.ssv" in after["said"]  # said why
    for what in ("simulate", "sweep", "figures"):
        assert not np.allclose(before[what], after[what], rtol=1e-3, atol=0), what
    again = gyroalign(tmp_path, "simulate", "pitch_sin", "--stop-time", "1", "-o", "c.csv")
    assert "rebuilding" not in again.stderr  # current now: no second build


def test_a_stale_archive_elsewhere_runs_as_given_with_a_warning(tmp_path, monkeypatch):
    out = tmp_path / "other"
    build.build_system(out)
    ssp = out / "ssp" / "pitch_sin.ssp"
    assert build.stale(ssp) is None
    rec = ssp_build.read_record(ssp)
    rec["sources"]["gyro"] = "0" * 64
    stale = tmp_path / "stale.ssp"
    with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(stale, "w") as zout:
        for n in zin.namelist():
            zout.writestr(n, json.dumps(rec) if n == ssp_build.BUILD_RECORD else zin.read(n))
    assert "the gyro FMU" in build.stale(stale)
    monkeypatch.chdir(tmp_path)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        assert ssp_system.resolve_scenario(stale) == stale
    assert [x.category for x in w] == [ssp_system.StaleBuildWarning] and "the gyro FMU" in str(w[0].message)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert ssp_system.resolve_scenario(ssp) == ssp  # current: no warning


def test_a_process_whose_calibrations_changed_under_it_refuses_to_build(tmp_path, monkeypatch):
    """Its experiments hold the values it read: rebuilding with them would be stale from the start."""
    cal = tmp_path / "static_offline.ssv"
    shutil.copy2(calibration.STATIC, cal)
    monkeypatch.setattr(calibration, "READ", {})  # this process's record of what it read: only the copy
    calibration.read(cal)
    cal.write_text(cal.read_text().replace("offline static calibration", "changed"))
    with pytest.raises(RuntimeError, match="changed after this process read it"):
        build.ensure_built(tmp_path / "build")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ssp_system.SimulationError, match="run it again in a new process"):
        ssp_system.resolve_scenario("pitch_sin")


def test_the_source_hash_is_the_same_however_the_tool_is_started(tmp_path):
    """``python -m gyroalign`` (the working folder first on sys.path) and the ``gyroalign`` script (its bin
    folder first) record the same Python, so neither sees the other's build as stale; so do its
    executable's two names (python, python3)."""
    code = "import sys; sys.path.insert(0, sys.argv[1]); from gyroalign.packaging import fmu_build; " \
           "print(fmu_build.source_hash('gyro'))"
    other_name = Path(sys.executable).with_name("python3" if Path(sys.executable).name != "python3" else "python")
    exes = [sys.executable] + ([str(other_name)] if other_name.exists() else [])  # python or python3: the same
    hashes = {subprocess.run([exe, "-c", code, first], cwd=cwd, capture_output=True, text=True,
                             check=True).stdout for first, cwd in ((str(tmp_path), tmp_path),
                                                                   (str(Path(sys.executable).parent), "/"))
              for exe in exes}
    assert len(hashes) == 1
