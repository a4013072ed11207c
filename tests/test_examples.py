"""Every script in examples/ runs as a user runs it (its own process, a fresh folder) and prints what its
docstring says, so the examples cannot rot."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("examples")  # shared: ./build is made once, by the first example


def run(folder, script, *args) -> str:
    r = subprocess.run([sys.executable, str(EXAMPLES / script), *args], cwd=folder, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return r.stdout


def test_every_example_is_tested():
    tested = {n for n in globals() if n.startswith("test_")}
    for script in EXAMPLES.glob("*.py"):
        assert f"test_{script.stem}" in tested, f"examples/{script.name} has no test"


@pytest.mark.parametrize("name", ["gyro", "motion_profile"])
def test_one_fmu_in_fmpy(folder, name):
    """fmpy.simulate_fmu on the plain input CSV reproduces the component's reference, and the printed
    fmpy command names the files and the 10 ms output interval."""
    out = run(folder, "one_fmu_in_fmpy.py", name)
    assert f"{name} in fmpy, 6001 points: OK, " in out
    assert "fmpy simulate " in out and "--output-interval 0.01" in out
    assert (folder / f"{name}_pitch_sin_out.csv").read_text().startswith("time,")


def test_system_through_the_master(folder):
    out = run(folder, "system_through_the_master.py", "10")
    assert out.startswith("1000 steps of 10 ms")
    rms = {line.split()[0]: [float(x) for x in line.split("yaw ")[1].split(" deg")[0].split(" / ")]
           for line in out.splitlines()[1:]}
    assert max(rms["fuzzy_ekf.att_est"]) < max(rms["compensator.att_gyro"])  # the EKF beats the raw gyro


def test_a_sweep(folder):
    out = run(folder, "a_sweep.py", str(folder / "sweep"))
    assert "4 runs ->" in out and (folder / "sweep" / "runs.csv").is_file()
    assert out.count(" 2\n") == 2  # two seeds per value


def test_validate_a_changed_component(folder):
    out = run(folder, "validate_a_changed_component.py")
    assert "gyro as shipped: OK, " in out and "gyro changed: DIFFERS" in out and "volts[1]: differs at" in out
