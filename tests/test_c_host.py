"""The FMUs in hosts that are not our Python: a C program of our own that speaks
only the FMI 2.0 C API (tests/c_host/fmi2_host.c, compiled here), with no
LD_PRELOAD and no Python (or another Python) on PATH; and plain fmpy scripts.
Reference bits on every clock, messages as text, no crash at exit, no memory
kept per instance."""
from __future__ import annotations

import functools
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

from gyroalign import system
from gyroalign.packaging import bridge, build
from gyroalign.validation import validate

HERE = Path(__file__).parent
NAMES = list(system.COMPONENTS)
CC = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler: the FMUs carry no bridge either")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("build")
    paths = dict(zip(NAMES, build.build_fmus(out)))
    assert all(bridge.has_bridge(p) for p in paths.values())
    return paths


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    exe = tmp_path_factory.mktemp("host") / "fmi2_host"
    subprocess.run([CC, "-O1", "-Wall", "-o", str(exe), str(HERE / "c_host" / "fmi2_host.c"), "-ldl"], check=True)
    return exe


@pytest.fixture(scope="module")
def unzipped(fmus, tmp_path_factory):
    base = tmp_path_factory.mktemp("unzipped")
    out = {}
    for name, fmu in fmus.items():
        with zipfile.ZipFile(fmu) as z:
            z.extractall(base / name)
        out[name] = base / name
    return out


def foreign_env(kind: str) -> dict:
    """The environment of a C host that knows nothing of our Python: no LD_PRELOAD, no
    PYTHONHOME/PYTHONPATH/virtualenv; PATH with no Python, or the system's python3 first
    (and a bogus PYTHONHOME, which the FMU must ignore)."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("LD_PRELOAD", "LD_LIBRARY_PATH", "PYTHONHOME", "PYTHONPATH", "VIRTUAL_ENV")}
    if kind == "no-python":
        env["PATH"] = "/nonexistent"
    else:
        env["PATH"] = "/usr/bin:/bin"
        env["PYTHONHOME"] = "/nonexistent/python/home"
    return env


def _var(md, name):
    return next(v for v in md.modelVariables if v.name == name)


def plan(path: Path, unzip: Path, name: str, rows: int | None = None, clock="uniform", params=None,
         cycles=1, warm=1, instances=1, dlclose=0, print_y=1) -> Path:
    """Write the C host's plan for component ``name``: the reference experiment's parameters
    (plus ``params``), the reference inputs for ``rows`` steps."""
    md = read_model_description(str(unzip))
    cls = system.core_class(name)
    ref = validate.read_reference(validate.reference_path(name), cls)
    steps = len(ref.u) - 1 if rows is None else rows
    code = {"Real": "R", "Integer": "I", "Boolean": "B", "String": "S"}
    lines = [f"lib {unzip}/binaries/linux64/{md.coSimulation.modelIdentifier}.so", f"guid {md.guid}",
             f"resources {(unzip / 'resources').as_uri()}", f"steps {steps}", f"dt {system.DT!r}", f"clock {clock}",
             f"cycles {cycles}", f"warm {warm}", f"instances {instances}", f"dlclose {dlclose}", f"print {print_y}"]
    for n, x in {**validate.scalar_params(name, validate.reference_params(name)), **(params or {})}.items():
        v = _var(md, n)
        shown = x if v.type == "String" else repr(float(x)) if v.type == "Real" else str(int(x))
        lines.append(f"param {code[v.type]} {v.valueReference} {shown}")
    lines += [f"in {code[_var(md, n).type]} {_var(md, n).valueReference}" for n in cls.input_names()]
    lines += [f"out {code[_var(md, n).type]} {_var(md, n).valueReference}" for n in cls.output_names()]
    lines += ["row " + " ".join(repr(float(x)) for x in u) for u in ref.u[:steps]]
    path.write_text("\n".join(lines) + "\n")
    return path


@functools.cache
def core_outputs(name: str) -> tuple:
    """(the pitch-sine reference, the core's outputs on this machine for its inputs)."""
    cls = system.core_class(name)
    ref = validate.read_reference(validate.reference_path(name), cls)
    return ref, validate.run_core(cls, ref.u, system.DT, validate.reference_params(name))


def run_host(host, plan_path, env_kind="system-python") -> subprocess.CompletedProcess:
    return subprocess.run([str(host), str(plan_path)], capture_output=True, text=True, env=foreign_env(env_kind),
                          timeout=600)


def outputs(stdout: str) -> np.ndarray:
    return np.array([[float(x) for x in line.split()[2:]] for line in stdout.splitlines() if line.startswith("y ")])


@pytest.mark.parametrize("clock", ["uniform", "diff", "add"])
@pytest.mark.parametrize("env_kind", ["no-python", "system-python"])
@pytest.mark.parametrize("name", NAMES)
def test_c_host_reproduces_the_reference_bit_for_bit(host, unzipped, tmp_path, name, env_kind, clock):
    """The pitch-sine reference's inputs (60 s at 10 ms) replayed: every output equals the core's on this
    machine bit for bit (and so the reference within its tolerance), exit 0."""
    r = run_host(host, plan(tmp_path / "plan", unzipped[name], name, clock=clock), env_kind)
    assert r.returncode == 0, r.stderr
    assert "init 0" in r.stdout and "step " not in r.stdout, r.stdout[:500] + r.stderr
    ref, y_core = core_outputs(name)
    y = outputs(r.stdout)
    assert y.shape == ref.y[1:].shape
    np.testing.assert_array_equal(y, y_core[1:])
    assert validate.differences(name, ref.time[1:], ref.y[1:], y) == []


def test_percent_in_a_string_parameter_is_text_not_a_format(host, unzipped, tmp_path):
    """csv_path = '%s%s%s%n': a clear fmi2Error whose message shows the value literally, no crash."""
    csv = system.core_class("motion_profile").PORTS[0].item("csv")
    p = plan(tmp_path / "plan", unzipped["motion_profile"], "motion_profile", rows=3,
             params={"scenario": csv, "csv_path": "%s%s%s%n"})
    r = run_host(host, p)
    assert r.returncode == 0, r.stderr
    assert "init 3" in r.stdout
    assert "'%s%s%s%n'" in r.stderr and "csv_path" in r.stderr


def test_invalid_parameter_is_an_error_naming_it(host, unzipped, tmp_path):
    p = plan(tmp_path / "plan", unzipped["gyro"], "gyro", rows=3, params={"adc_bits": 0})
    r = run_host(host, p)
    assert r.returncode == 0 and "init 3" in r.stdout
    assert "adc_bits=0" in r.stderr


FMPY_SCRIPT = textwrap.dedent("""
    import sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    fmu, mode, settings = sys.argv[1], sys.argv[2], sys.argv[3:]  # settings: name=value ...
    md = read_model_description(fmu)
    d = extract(fmu)
    f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="x")
    if mode != "default-logger":
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        from fmpy.logging import addLoggerProxy
        def log(env, name, status, category, message):
            print("PYLOG", status, message.decode())
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        from ctypes import byref
        if mode == "python-logger":  # as fmpy's simulate_fmu(logger=...) does: the native proxy formats
            addLoggerProxy(byref(cb))
        f.instantiate(callbacks=cb)
    else:
        f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    for setting in settings:
        name, value = setting.split("=", 1)
        v = {x.name: x for x in md.modelVariables}[name]
        if v.type == "String":
            f.setString([v.valueReference], [value])
        else:
            f.setInteger([v.valueReference], [int(value)])
    try:
        f.exitInitializationMode()
        print("STATUS ok")
    except Exception as e:
        print("STATUS", type(e).__name__, e)
    f.freeInstance()
""")


@pytest.mark.parametrize("mode", ["default-logger", "python-logger"])
def test_invalid_parameter_through_fmpy_loggers(fmus, tmp_path, mode):
    """An invalid parameter in a plain fmpy process: fmi2Error at initialisation, the message names it,
    exit 0."""
    script = tmp_path / "run.py"
    script.write_text(FMPY_SCRIPT)
    r = subprocess.run([sys.executable, str(script), str(fmus["motion_profile"]), mode, "scenario=99"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "STATUS FMICallException" in r.stdout
    assert "parameter scenario=99: must be one of 1 = static, 2 = pitch_sin," in r.stdout


@pytest.mark.parametrize("mode", ["default-logger", "python-logger", "bare-python-logger"])
def test_percent_through_fmpy_loggers(fmus, tmp_path, mode):
    """fmpy's default logger and a Python logger behind fmpy's proxy print the value exactly; a bare
    ctypes Python logger gets the format unformatted: every '%' doubled, never interpreted."""
    script = tmp_path / "run.py"
    script.write_text(FMPY_SCRIPT)
    csv = system.core_class("motion_profile").PORTS[0].item("csv")
    r = subprocess.run([sys.executable, str(script), str(fmus["motion_profile"]), mode, f"scenario={csv}",
                        "csv_path=%s%s%s%n"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "STATUS FMICallException" in r.stdout
    assert ("'%%s%%s%%s%%n'" if mode == "bare-python-logger" else "'%s%s%s%n'") in r.stdout
    if mode != "default-logger":
        assert "PYLOG 3" in r.stdout


CYCLES, WARM = 1000, 200  # measured cycles, after warm-up cycles


@pytest.mark.parametrize("name", NAMES)
def test_c_host_cycles_keep_no_memory_and_exit_cleanly(host, unzipped, tmp_path, name):
    """1000 instantiate/initialise/step/free cycles: resident memory grows < 0.5 kB a cycle.
    Measured after 200 warm-up cycles (the interpreter's allocator and import caches grow
    by ~3 MB over the first few hundred cycles, then stay flat: measured 200 → 3000 cycles)."""
    p = plan(tmp_path / "plan", unzipped[name], name, rows=3, cycles=WARM + CYCLES, warm=WARM, print_y=0)
    r = run_host(host, p)
    assert r.returncode == 0, r.stderr
    start, end = map(int, r.stdout.split("rss_kb ")[1].split())
    assert (end - start) / CYCLES < 0.5, f"{name}: {start} kB -> {end} kB over {CYCLES} cycles"


@pytest.mark.parametrize("layout", [dict(instances=1, dlclose=0), dict(instances=5, dlclose=0),
                                    dict(instances=1, dlclose=1), dict(instances=5, dlclose=1)])
def test_c_host_exits_cleanly_every_time(host, unzipped, tmp_path, layout):
    """Exit code 0 in 20 of 20 runs per layout (the stock binary aborted at exit in some)."""
    names = ["platform", "gyro", "compensator", "motion_profile", "fuzzy_ekf"]
    codes = []
    for run in range(20):
        name = names[run % len(names)]
        p = plan(tmp_path / f"plan{run}", unzipped[name], name, rows=5, cycles=2, print_y=0, **layout)
        r = run_host(host, p)
        codes.append((name, r.returncode, r.stderr[-300:]))
    assert [c for c in codes if c[1] != 0] == []


FMPY_CYCLES = textwrap.dedent("""
    import resource, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    fmus, warm, cycles = sys.argv[1:-2], int(sys.argv[-2]), int(sys.argv[-1])
    loaded = []
    for fmu in fmus:
        md = read_model_description(fmu)
        loaded.append((md, extract(fmu)))
    def cycle():
        for md, d in loaded:
            f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                          instanceName="x")
            f.instantiate()
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
            f.exitInitializationMode()
            for k in range(3):
                f.doStep(currentCommunicationPoint=k * 0.01, communicationStepSize=0.01)
            f.terminate()
            f.freeInstance()
    def rss():
        with open("/proc/self/statm") as s:
            return int(s.read().split()[1]) * 4
    for _ in range(warm):
        cycle()
    start = rss()
    for _ in range(cycles):
        cycle()
    print("RSS", start, rss())
""")


def test_fmpy_cycles_keep_no_memory_and_exit_cleanly(fmus, tmp_path):
    """Plain fmpy: 1000 cycles (after 200 warm-up cycles) of all five FMUs (load, instantiate,
    steps, free, unload) in one process, < 0.5 kB a cycle and FMU; then 20 short runs of one
    Platform instance all exit 0."""
    script = tmp_path / "cycles.py"
    script.write_text(FMPY_CYCLES)
    paths = [str(fmus[n]) for n in NAMES]
    r = subprocess.run([sys.executable, str(script), *paths, str(WARM), str(CYCLES)], capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    start, end = map(int, r.stdout.split("RSS ")[1].split())
    assert (end - start) / (CYCLES * len(paths)) < 0.5, f"{start} kB -> {end} kB"
    codes = [subprocess.run([sys.executable, str(script), str(fmus["platform"]), "1", "1"], capture_output=True,
                            timeout=300).returncode for _ in range(20)]
    assert codes == [0] * 20


def test_fmpy_simulate_fmu_clock_gives_the_core_bits(fmus):
    """fmpy's simulate_fmu steps h = t_(k+1) − t_k, not 0.01 in the last bit on most steps; the
    FMU counts its own samples, so the outputs equal the core's on the uniform clock (MotionProfile: no
    inputs)."""
    from fmpy import simulate_fmu

    name = "motion_profile"
    cls = system.core_class(name)
    ref = validate.read_reference(validate.reference_path(name), cls)
    r = simulate_fmu(str(fmus[name]), stop_time=float(ref.time[-1]), output_interval=system.DT,
                     start_values=validate.scalar_params(name, validate.reference_params(name)),
                     output=cls.output_names())
    assert np.sum(np.diff(r["time"]) != system.DT) > len(r) // 2  # the clock is not uniform in the last bit
    y = np.column_stack([r[n] for n in cls.output_names()]).astype(float)
    np.testing.assert_array_equal(y, core_outputs(name)[1])
    assert validate.differences(name, ref.time, ref.y, y) == []
