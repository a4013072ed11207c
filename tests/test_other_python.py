"""One build of the five FMUs under every CPython 3.10-3.13 on this machine (issue 28).

The FMUs are built once by this session's Python. For each supported CPython found (the ones the
bridges are compiled for), a virtual environment gets numpy and fmpy from PyPI (skipped, with pip's
words, when that fails). In it, fmpy runs each FMU on its pitch-sine reference; and our C host
(tests/c_host/fmi2_host.c, no Python on PATH) runs each FMU for 2 s with $GYROALIGN_PYTHON naming
that environment's python: the outputs match the references within validate's tolerance, and the
dynamic loader shows that Python's libpython, bridge and numpy were the ones loaded. A Python without
numpy is refused with one message naming every candidate and where numpy was looked for."""
from __future__ import annotations

import functools
import json
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from test_c_host import foreign_env, outputs, plan

from gyroalign import system
from gyroalign.packaging import bridge, build, fmu_build
from gyroalign.validation import validate

HERE = Path(__file__).parent
NAMES = list(system.COMPONENTS)
CC = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler: the FMUs carry no bridge")
VERSIONS = [py["version"] for py in bridge.pythons()]
C_HOST_ROWS = 200  # 2 s at 10 ms


@pytest.fixture(scope="module")
def unzipped(tmp_path_factory):
    out = tmp_path_factory.mktemp("build")
    fmus = dict(zip(NAMES, build.build_fmus(out)))
    assert all(bridge.has_bridge(p) for p in fmus.values())
    base = tmp_path_factory.mktemp("unzipped")
    for name, fmu in fmus.items():
        with zipfile.ZipFile(fmu) as z:
            z.extractall(base / name)
    return {name: base / name for name in NAMES}


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    exe = tmp_path_factory.mktemp("host") / "fmi2_host"
    subprocess.run([CC, "-O1", "-Wall", "-o", str(exe), str(HERE / "c_host" / "fmi2_host.c"), "-ldl"], check=True)
    return exe


@functools.cache
def _venv(version: str, base: str) -> Path:
    """A virtual environment of the Python of ``version`` with numpy and fmpy; its python."""
    py = next(p for p in bridge.pythons() if p["version"] == version)
    where = Path(base) / f"venv{version}"
    subprocess.run([py["executable"], "-m", "venv", str(where)], check=True, capture_output=True, timeout=300)
    pip = subprocess.run([str(where / "bin" / "python"), "-m", "pip", "install", "-q", "numpy", "fmpy"],
                         capture_output=True, text=True, timeout=900)
    if pip.returncode != 0:
        pytest.skip(f"pip install numpy fmpy into a Python {version} venv failed: {pip.stderr.strip()[-1500:]}")
    return where / "bin" / "python"


@pytest.fixture(params=VERSIONS)
def venv_python(request, tmp_path_factory):
    return _venv(request.param, str(tmp_path_factory.getbasetemp() / "other-pythons"))


# fmpy in the other Python: each FMU on its reference inputs, parameters set before initialisation, the
# outputs after each 10 ms step written as .npy
FMPY_RUN = textwrap.dedent("""
    import json, sys
    import numpy as np
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave
    job = json.load(open(sys.argv[1]))
    for run in job["runs"]:
        md = read_model_description(run["unzipped"])
        f = FMU2Slave(guid=md.guid, unzipDirectory=run["unzipped"], modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=run["name"])
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        set_ = {"R": f.setReal, "I": f.setInteger, "B": f.setBoolean, "S": f.setString}
        get = {"R": f.getReal, "I": f.getInteger, "B": f.getBoolean}
        for kind, vr, value in run["params"]:
            set_[kind]([vr], [value])
        f.exitInitializationMode()
        u = np.load(run["u"])
        y = np.empty((len(u) - 1, len(run["outs"])))
        for k in range(len(u) - 1):
            for (kind, vr), x in zip(run["ins"], u[k]):
                set_[kind]([vr], [float(x) if kind == "R" else int(x)])
            f.doStep(currentCommunicationPoint=k * job["dt"], communicationStepSize=job["dt"])
            y[k] = [get[kind]([vr])[0] for kind, vr in run["outs"]]
        f.terminate()
        f.freeInstance()
        np.save(run["y"], y)
    print("PYTHON", sys.version.split()[0])
""")


def _fmpy_job(unzip: Path, name: str, work: Path) -> dict:
    md = read_model_description(str(unzip))
    by_name = {v.name: v for v in md.modelVariables}
    code = {"Real": "R", "Integer": "I", "Boolean": "B", "String": "S"}
    cls = system.core_class(name)
    ref = validate.read_reference(validate.reference_path(name), cls)
    np.save(work / f"{name}_u.npy", ref.u)
    params = validate.scalar_params(name, validate.reference_params(name))
    return {"name": name, "unzipped": str(unzip), "u": str(work / f"{name}_u.npy"), "y": str(work / f"{name}_y.npy"),
            "params": [(code[by_name[n].type], by_name[n].valueReference,
                        x if by_name[n].type == "String" else float(x) if by_name[n].type == "Real" else int(x))
                       for n, x in params.items()],
            "ins": [(code[by_name[n].type], by_name[n].valueReference) for n in cls.input_names()],
            "outs": [(code[by_name[n].type], by_name[n].valueReference) for n in cls.output_names()]}


def test_fmpy_in_each_python_matches_the_references(unzipped, venv_python, tmp_path):
    """fmpy under that Python runs every FMU of the one build on its pitch-sine reference (60 s): within
    the reference's tolerance."""
    job = {"dt": system.DT, "runs": [_fmpy_job(unzipped[n], n, tmp_path) for n in NAMES]}
    (tmp_path / "job.json").write_text(json.dumps(job))
    script = tmp_path / "run.py"
    script.write_text(FMPY_RUN)
    r = subprocess.run([str(venv_python), str(script), str(tmp_path / "job.json")], capture_output=True, text=True,
                       timeout=900, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    version = subprocess.run([str(venv_python), "-c", "import sys; print(sys.version.split()[0])"],
                             capture_output=True, text=True).stdout.strip()
    assert f"PYTHON {version}" in r.stdout
    for name in NAMES:
        ref = validate.read_reference(validate.reference_path(name), system.core_class(name))
        y = np.load(tmp_path / f"{name}_y.npy")
        assert y.shape == ref.y[1:].shape
        assert validate.differences(name, ref.time[1:], ref.y[1:], y) == [], (name, version)


def test_the_c_host_runs_each_python_named_by_gyroalign_python(unzipped, host, venv_python, tmp_path):
    """A C host with no Python on PATH and $GYROALIGN_PYTHON naming that venv's python: every FMU runs
    2 s within the reference's tolerance, with that Python's libpython, its bridge and the venv's numpy."""
    version = subprocess.run([str(venv_python), "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                             capture_output=True, text=True).stdout.strip()
    venv = venv_python.parent.parent
    for name in NAMES:
        p = plan(tmp_path / f"{name}.plan", unzipped[name], name, rows=C_HOST_ROWS)
        env = {**foreign_env("no-python"), "GYROALIGN_PYTHON": str(venv_python), "LD_DEBUG": "files"}
        r = subprocess.run([str(host), str(p)], capture_output=True, text=True, env=env, timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
        assert "init 0" in r.stdout and "step " not in r.stdout, r.stdout[:500] + r.stderr[-3000:]
        loaded = [line for line in r.stderr.splitlines() if "file=" in line and "dynamically loaded" in line]
        assert any(f"libpython{version}" in line for line in loaded), name
        assert any(f"_bridge_cp{version.replace('.', '')}.so" in line for line in loaded), name
        assert any(f"{venv}/lib/python{version}/site-packages/numpy" in line for line in loaded), name
        ref = validate.read_reference(validate.reference_path(name), system.core_class(name))
        y = outputs(r.stdout)
        assert y.shape == ref.y[1:C_HOST_ROWS + 1].shape
        assert validate.differences(name, ref.time[1:C_HOST_ROWS + 1], ref.y[1:C_HOST_ROWS + 1], y) == [], name


def test_a_python_without_numpy_is_refused_with_one_message(host, tmp_path, monkeypatch):
    """$GYROALIGN_PYTHON and the recorded Python are bare venvs (no numpy), no python3 on PATH:
    instantiate returns NULL with one message naming each candidate, the folders numpy was looked for
    in, and what to install or set."""
    bare, recorded = tmp_path / "bare", tmp_path / "recorded"
    for v in (bare, recorded):
        subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(v)], check=True, timeout=300)
    record = bridge.probe(str(recorded / "bin" / "python"))
    monkeypatch.setattr(bridge, "python_record", lambda: record)
    from test_hostile_host import build_toy, unzip  # the toy: its loader compiled with this record

    d = unzip(build_toy(tmp_path / "toy"), tmp_path / "unzipped")
    md = read_model_description(str(d))
    lines = [f"lib {d}/{bridge.SHIM_BINARIES}/{md.coSimulation.modelIdentifier}.so", f"guid {md.guid}",
             f"resources {(d / 'resources').as_uri()}", "steps 1", f"dt {system.DT!r}", "print 0"]
    (tmp_path / "plan").write_text("\n".join(lines) + "\n")
    env = {**foreign_env("no-python"), "GYROALIGN_PYTHON": str(bare / "bin" / "python")}
    r = subprocess.run([str(host), str(tmp_path / "plan")], capture_output=True, text=True, env=env, timeout=300)
    assert "instantiate NULL" in r.stdout, r.stdout + r.stderr
    msgs = [line for line in r.stderr.splitlines() if line.startswith("LOG 3")]
    assert len(msgs) == 1, r.stderr
    msg = msgs[0]
    version = f"{sys.version_info[0]}.{sys.version_info[1]}"
    for v, label in ((bare, "$GYROALIGN_PYTHON"), (recorded, "recorded at build")):
        assert f"{v}/bin/python ({label}): Python {version}: numpy not found in" in msg, msg
        assert f"{v}/lib/python{version}/site-packages" in msg, msg
    assert "python3 (python3 on PATH): no such executable" in msg
    assert "ModuleNotFoundError: No module named 'numpy'" in msg
    assert "pip install numpy" in msg and "set GYROALIGN_PYTHON" in msg
    assert fmu_build.package_name("toy") not in msg  # one message about Python, not about the model
