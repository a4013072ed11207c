"""A user's install, not ours: the wheel (non-editable) in a fresh virtual environment, run from
another directory. `gyroalign main` builds under ./build and writes ./results; `gyroalign
validate` finds the shipped references and passes."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from gyroalign.validation import validate

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    base = tmp_path_factory.mktemp("install")
    dist = base / "dist"
    src = base / "src"  # the tracked files only: a build/ folder of the checkout (setuptools' build/lib) stays out
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    for rel in tracked:
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, src / rel)
    installer([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
               "-w", str(dist), str(src)], "building the wheel")
    (wheel,) = dist.glob("gyroalign-*.whl")
    env = base / "venv"
    installer([sys.executable, "-m", "venv", str(env)], "making the virtual environment")
    r = installer([str(env / "bin" / "python"), "-m", "pip", "install", "--quiet", str(wheel)],
                  "installing the wheel", check=False)
    if r.returncode != 0 and "Could not find a version" in r.stderr + r.stdout:
        pytest.skip(f"no package index reachable to install the wheel's dependencies: {r.stderr[-300:]}")
    assert r.returncode == 0, shown(r, "installing the wheel")
    return env


def shown(r: subprocess.CompletedProcess, what: str) -> str:
    """The installer's own words: its command, exit code, and the end of what it printed."""
    return (f"{what} failed (exit {r.returncode}): {' '.join(map(str, r.args))}\n"
            f"--- stdout ---\n{r.stdout[-3000:]}\n--- stderr ---\n{r.stderr[-3000:]}")


def installer(cmd, what: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True)
    if check and r.returncode != 0:
        pytest.fail(shown(r, what), pytrace=False)
    return r


def test_wheel_runs_main_and_validate_from_another_directory(venv, tmp_path):
    gyroalign = str(venv / "bin" / "gyroalign")
    where = subprocess.run([str(venv / "bin" / "python"), "-c", "import gyroalign; print(gyroalign.__file__)"],
                           capture_output=True, text=True, cwd=tmp_path, check=True).stdout
    assert str(venv) in where and str(ROOT) not in where  # the installed copy, not this checkout
    r = subprocess.run([gyroalign, "main"], capture_output=True, text=True, cwd=tmp_path, timeout=900)
    assert r.returncode == 0, r.stdout[-1000:] + r.stderr[-2000:]
    assert (tmp_path / "results" / "pitch_sin.csv").stat().st_size > 0
    assert len(list((tmp_path / "build" / "fmus").glob("*.fmu"))) == 5
    r = subprocess.run([gyroalign, "validate"], capture_output=True, text=True, cwd=tmp_path, timeout=900)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert r.stdout.count(": OK, ") == 5 * len(validate.REFERENCE_EXPERIMENTS), r.stdout


def test_a_failed_install_step_shows_the_installers_own_words():
    with pytest.raises(pytest.fail.Exception) as e:
        installer([sys.executable, "-c", "import sys; print('out-words'); sys.exit('ERROR: pip said why')"],
                  "installing something")
    text = str(e.value)
    assert "installing something failed (exit 1)" in text and "ERROR: pip said why" in text and "out-words" in text
