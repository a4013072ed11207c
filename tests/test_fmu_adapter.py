"""The FMU machinery (adapter, build, modelDescription fix-up) on a toy core
with one port of every kind: standard conformance and importer behaviour."""
from __future__ import annotations

import ctypes
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import pythonfmu
import xmlschema
from fmi_helpers import DT, Log
from fmi_helpers import init as _init
from fmi_helpers import steps as _steps
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from gyroalign.packaging import bridge, fmu_build
from gyroalign.validation.validate import FmuRunner, run_core, run_fmu
from gyroalign_components.common.fmu_adapter import DISCARD_BAD_INPUT, INIT_ERROR

HERE = Path(__file__).parent
FMPY_SCHEMA = Path(read_model_description.__code__.co_filename).parent / "schema" / "fmi2" / "fmi2ModelDescription.xsd"
FMI2_CS_FUNCTIONS = (  # FMI 2.0 §2.1 (common) and §4.2 (co-simulation)
    "fmi2GetTypesPlatform fmi2GetVersion fmi2SetDebugLogging fmi2Instantiate fmi2FreeInstance fmi2SetupExperiment "
    "fmi2EnterInitializationMode fmi2ExitInitializationMode fmi2Terminate fmi2Reset fmi2GetReal fmi2GetInteger "
    "fmi2GetBoolean fmi2GetString fmi2SetReal fmi2SetInteger fmi2SetBoolean fmi2SetString fmi2GetFMUstate "
    "fmi2SetFMUstate fmi2FreeFMUstate fmi2SerializedFMUstateSize fmi2SerializeFMUstate fmi2DeSerializeFMUstate "
    "fmi2GetDirectionalDerivative fmi2SetRealInputDerivatives fmi2GetRealOutputDerivatives fmi2DoStep "
    "fmi2CancelStep fmi2GetStatus fmi2GetRealStatus fmi2GetIntegerStatus fmi2GetBooleanStatus fmi2GetStringStatus"
).split()


def _toy_source(root: Path, name: str, gain_power: int) -> Path:
    """A components/-like tree holding the toy core as component ``name``;
    ``gain_power`` changes the code (y uses gain**gain_power) so two toys differ."""
    src = HERE.parent / "components"
    (root / "common").mkdir(parents=True)
    shutil.copy2(src / "__init__.py", root)
    for f in (src / "common").glob("*.py"):
        shutil.copy2(f, root / "common")
    (root / name).mkdir()
    (root / name / "__init__.py").write_text("")
    code = (HERE / "fmu_toy" / "core.py").read_text()
    code = code.replace('self.p["gain"] * u[:3]', f'self.p["gain"] ** {gain_power} * u[:3]')
    (root / name / "core.py").write_text(code)
    return root


@pytest.fixture(scope="session")
def toys(tmp_path_factory):
    """Two toy FMUs with different code, built once: {name: (fmu path, core class)}."""
    base = tmp_path_factory.mktemp("toy_fmus")
    out = {}
    for name, power in (("toy", 1), ("toy_b", 2)):
        src = _toy_source(base / f"src_{name}", name, power)
        fmu = fmu_build.build_fmu(name, "Toy", base / name, base / "work", src)
        out[name] = (fmu, fmu_build.load_core(name, "Toy", src))
    return out


@pytest.fixture
def toy(toys):
    return toys["toy"]


def _inputs(n, seed=0):
    rng = np.random.default_rng(seed)
    u = np.column_stack([rng.normal(size=(n, 3)), (rng.random(n) > 0.2).astype(float)])
    return u


# -- standard conformance ----------------------------------------------------------------
def test_fmpy_validate_and_xsd(toy):
    fmu, _ = toy
    assert validate_fmu(str(fmu)) == []
    with zipfile.ZipFile(fmu) as z:
        xmlschema.XMLSchema(str(FMPY_SCHEMA)).validate(z.read("modelDescription.xml").decode())


def test_model_description_units_and_structure(toy):
    fmu, cls = toy
    md = read_model_description(str(fmu))
    units = {u.name: u for u in md.unitDefinitions}
    assert units["rad/s"].baseUnit.rad == 1 and units["rad/s"].baseUnit.s == -1
    disp = {d.name: d for d in units["rad/s"].displayUnits}
    assert disp["deg/h"].factor == pytest.approx(180 / np.pi * 3600, rel=1e-15)
    assert {d.name: d.offset for d in units["K"].displayUnits}["degC"] == -273.15
    v = {x.name: x for x in md.modelVariables}
    assert all(x.unit and x.displayUnit for x in md.modelVariables if x.type == "Real")
    assert v["bias[2]"].displayUnit == "deg/h" and v["bias[2]"].start == "0.2"
    assert v["M[2,1]"].causality == "parameter" and v["mode"].start == "add" and v["seed"].type == "Integer"
    assert v["running"].variability == "discrete" and v["count"].variability == "discrete"
    outs = [x.name for x in md.modelVariables if x.causality == "output"]
    assert [u.variable.name for u in md.outputs] == outs == cls.output_names()
    assert [u.variable.name for u in md.initialUnknowns] == outs
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert md.variableNamingConvention == "structured" and md.generationTool.startswith("gyroalign")
    # every parameter of the core, with its default as start, then the adapter's own
    params = [n for p in cls.PORTS if p.causality == "parameter" for n in p.scalar_names()] + [DISCARD_BAD_INPUT]
    assert [x.name for x in md.modelVariables if x.causality == "parameter"] == params


def test_fresh_guid_per_build(toys, tmp_path):
    fmu, cls = toys["toy"]
    src = _toy_source(tmp_path / "src", "toy", 1)
    again = fmu_build.build_fmu("toy", "Toy", tmp_path / "out", tmp_path / "work", src)
    assert read_model_description(str(again)).guid != read_model_description(str(fmu)).guid


# -- agreement and state ------------------------------------------------------------------
def test_fmu_equals_core_bit_for_bit(toy):
    fmu, cls = toy
    u = _inputs(300)
    np.testing.assert_array_equal(run_fmu(fmu, cls, u, DT), run_core(cls, u, DT))


def test_parameters_reach_the_core(toy):
    fmu, cls = toy
    u = _inputs(50)
    params = {"gain": 0.5, "bias[3]": -1.25, "seed": 7, "mode": "hold", "sigma": 0.0}
    kw = {"gain": 0.5, "bias": [0.1, 0.2, -1.25], "seed": 7, "mode": "hold", "sigma": 0.0}
    np.testing.assert_array_equal(run_fmu(fmu, cls, u, DT, params), run_core(cls, u, DT, kw))


@pytest.mark.parametrize("serialize", [False, True])
def test_state_round_trip(toy, serialize):
    fmu, cls = toy
    u = _inputs(120, seed=3)
    r = FmuRunner(fmu)
    try:
        ins, outs = r.groups(cls.input_names()), r.groups(cls.output_names())
        n = len(cls.output_names())
        _init(r)
        _steps(r, ins, outs, u, 0, 40, n)
        s = r.fmu.getFMUstate()
        first = _steps(r, ins, outs, u, 40, 120, n)
        if serialize:
            blob = r.fmu.serializeFMUstate(s)
            r.fmu.freeFMUstate(s)
            s = r.fmu.deSerializeFMUstate(blob)
        r.fmu.setFMUstate(s)
        again = _steps(r, ins, outs, u, 40, 120, n)
        r.fmu.freeFMUstate(s)
    finally:
        r.free()
    np.testing.assert_array_equal(first, again)
    assert np.ptp(first[:, 0]) > 0  # the noise (RNG state) really is part of it


def test_reset_returns_to_instantiated_state(toy):
    fmu, cls = toy
    u = _inputs(61, seed=4)
    r = FmuRunner(fmu)
    try:
        ins, outs = r.groups(cls.input_names()), r.groups(cls.output_names())
        n = len(cls.output_names())
        _init(r, {"seed": 5})
        _steps(r, ins, outs, u, 0, 30, n)
        r.fmu.reset()
        y0 = np.empty(n)
        r.get(outs, y0)
        assert r.fmu.getInteger([r.vars["seed"].valueReference]) == [1]  # start value again
        _init(r)
        y = _steps(r, ins, outs, u, 0, 60, n)
    finally:
        r.free()
    np.testing.assert_array_equal(y, run_core(cls, u, DT)[1:61])


# -- bad input ----------------------------------------------------------------------------
NO_SHIM = "built without the linux64 FMI bridge (no C compiler, or not Linux): fmi2ExitInitializationMode " \
          "cannot return fmi2Error (test_build_without_compiler_keeps_the_stock_binary covers that case)"


@pytest.mark.parametrize("name, value, text", [("gain", -1.0, "parameter gain=-1.0: must be > 0"),
                                               ("mode", "spin", "parameter mode='spin'")])
def test_invalid_parameter_returns_error(toy, name, value, text):
    fmu, cls = toy
    if not bridge.has_bridge(fmu):
        pytest.skip(NO_SHIM)
    log = Log()
    r = FmuRunner(fmu, logger=log)
    try:
        with pytest.raises(FMICallException) as e:
            _init(r, {name: value})
        assert e.value.function == "fmi2ExitInitializationMode" and e.value.status == 3  # fmi2Error
        assert len(log.find(3, text)) == 1, log.records  # logged once, with status fmi2Error
        assert r.fmu.getInteger([r.vars[INIT_ERROR].valueReference]) == [1]
        with pytest.raises(FMICallException) as e:  # a host that steps anyway: refused (error state)
            r.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
        assert e.value.status == 3 and log.find(3, "fmi2DoStep is not allowed in state 'error'"), log.records
    finally:
        r.free()  # the host can always free the instance
    u = _inputs(30)  # the process is fine: a fresh instance runs
    np.testing.assert_array_equal(run_fmu(fmu, cls, u, DT), run_core(cls, u, DT))


def test_errors_reach_the_logger_with_debug_logging_off(toy):
    """FMI's loggingOn is about debug messages: with it off (fmpy's default) the bridge still forwards
    warnings, discards and errors (pythonfmu alone drops every message then)."""
    fmu, _ = toy
    if not bridge.has_bridge(fmu):
        pytest.skip(NO_SHIM)
    log = Log()
    r = FmuRunner(fmu, logger=log, logging_on=False)
    try:
        with pytest.raises(FMICallException) as e:
            _init(r, {"gain": -1.0})
        assert e.value.status == 3 and len(log.find(3, "parameter gain=-1.0: must be > 0")) == 1, log.records
    finally:
        r.free()
    log = Log()
    r = FmuRunner(fmu, logger=log, logging_on=False)
    try:
        _init(r)
        r.fmu.setReal([r.vars["u[2]"].valueReference], [float("nan")])
        with pytest.raises(FMICallException) as e:
            r.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
        assert e.value.status == 3 and log.find(3, "input u[2]=nan: must be finite"), log.records
    finally:
        r.free()


def test_reset_after_invalid_parameter_and_initialise_again(toy):
    fmu, cls = toy
    if not bridge.has_bridge(fmu):
        pytest.skip(NO_SHIM)
    u = _inputs(41, seed=9)
    r = FmuRunner(fmu)
    try:
        with pytest.raises(FMICallException) as e:
            _init(r, {"gain": 0.0})
        assert e.value.status == 3
        r.fmu.reset()
        flag = r.vars[INIT_ERROR].valueReference
        assert r.fmu.getInteger([flag]) == [0]
        _init(r, {"gain": 0.5})  # fmi2OK now
        assert r.fmu.getInteger([flag]) == [0]
        y = _steps(r, r.groups(cls.input_names()), r.groups(cls.output_names()), u, 0, 40, len(cls.output_names()))
    finally:
        r.free()
    np.testing.assert_array_equal(y, run_core(cls, u, DT, {"gain": 0.5})[1:])


def test_build_without_compiler_keeps_the_stock_binary(tmp_path, monkeypatch):
    """No C compiler: a warning, pythonfmu's binary, a conforming FMU; an invalid
    parameter is then logged (fmi2Error), flagged in _init_error and steps discard."""
    monkeypatch.setenv("CC", "no-such-cc")
    src = _toy_source(tmp_path / "src", "toy", 1)
    with pytest.warns(UserWarning, match="no C compiler found .'no-such-cc'"):
        fmu = fmu_build.build_fmu("toy", "Toy", tmp_path / "out", tmp_path / "work", src)
    assert not bridge.has_bridge(fmu) and validate_fmu(str(fmu)) == []
    with zipfile.ZipFile(fmu) as z:
        assert z.read("binaries/linux64/Toy.so") == (Path(pythonfmu.__file__).parent / "resources" / "binaries" /
                                                      "linux64" / "libpythonfmu-export.so").read_bytes()
    log = Log()
    r = FmuRunner(fmu, logger=log)
    try:
        _init(r, {"gain": -1.0})  # fmi2OK: the stock wrapper ignores the adapter's verdict
        assert log.find(3, "parameter gain=-1.0: must be > 0"), log.records
        assert r.fmu.getInteger([r.vars[INIT_ERROR].valueReference]) == [1]
        with pytest.raises(FMICallException) as e:
            r.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
        assert e.value.status == 2
    finally:
        r.free()


def test_binary_exports_every_fmi2_function(toy, tmp_path):
    fmu, _ = toy
    if not bridge.has_bridge(fmu):
        pytest.skip(NO_SHIM)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp_path)
    binary = ctypes.CDLL(str(tmp_path / "binaries" / "linux64" / "Toy.so"))
    for f in FMI2_CS_FUNCTIONS:
        assert hasattr(binary, f), f
    binary.fmi2GetVersion.restype = binary.fmi2GetTypesPlatform.restype = ctypes.c_char_p
    assert (binary.fmi2GetVersion(), binary.fmi2GetTypesPlatform()) == (b"2.0", b"default")


def test_loader_without_the_bridge_fails_instantiate_with_a_message(toy, tmp_path):
    fmu, _ = toy
    if not bridge.has_bridge(fmu):
        pytest.skip(NO_SHIM)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp_path)
    (tmp_path / "binaries" / "linux64" / f"Toy_bridge_cp{sys.version_info[0]}{sys.version_info[1]}.so").unlink()
    log = Log()
    with pytest.raises(Exception, match="instantiate"):
        FmuRunner(fmu, logger=log, unzip_dir=tmp_path)
    assert log.find(3, "this FMU has no bridge for it") and log.find(3, "rebuild the FMU"), log.records


def test_nan_input_discards_with_message(toy):
    """With discard_bad_input true, a bad input discards the step, state unchanged."""
    fmu, cls = toy
    log = Log()
    r = FmuRunner(fmu, logger=log)
    try:
        _init(r, {DISCARD_BAD_INPUT: True})
        r.fmu.setReal([r.vars["u[2]"].valueReference], [float("nan")])
        with pytest.raises(FMICallException) as e:
            r.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
        assert e.value.status == 2 and log.find(2, "input u[2]=nan: must be finite")
        r.fmu.setReal([r.vars["u[2]"].valueReference], [float("inf")])
        with pytest.raises(FMICallException):
            r.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
        assert log.find(2, "input u[2]=inf")
        r.fmu.setReal([r.vars["u[2]"].valueReference], [0.0])  # recovers: the step was not taken
        r.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
        assert r.fmu.getInteger([r.vars["count"].valueReference]) == [1]
    finally:
        r.free()


def test_wrong_access_is_an_error_naming_the_variable(toy):
    """FMI 2.0 §4.2.4: a fixed parameter after initialisation, an output, a local, a wrong type:
    fmi2Error with a message naming it; the value is unchanged and the instance goes on."""
    fmu, _ = toy
    log = Log()
    r = FmuRunner(fmu, logger=log)
    try:
        _init(r)
        cases = [(r.fmu.setReal, "gain", 9.0, "parameter gain is fixed"),
                 (r.fmu.setReal, "y[1]", 9.0, "output y[1] cannot be set"),
                 (r.fmu.setInteger, INIT_ERROR, 1, "local _init_error cannot be set"),
                 (r.fmu.getReal, "seed", None, "is not a Real variable")]
        for f, name, value, text in cases:
            with pytest.raises(FMICallException) as e:
                f([r.vars[name].valueReference], *([[value]] if value is not None else []))
            assert e.value.status == 3 and log.find(3, text), (name, log.records)
        assert r.fmu.getReal([r.vars["gain"].valueReference]) != [9.0]
        r.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)  # still alive
    finally:
        r.free()


# -- several instances in one process ----------------------------------------------------------
def test_two_seeds_are_independent(toy):
    fmu, cls = toy
    u = _inputs(81, seed=6)
    a, b = FmuRunner(fmu, "a"), FmuRunner(fmu, "b")
    try:
        ins, outs = a.groups(cls.input_names()), a.groups(cls.output_names())
        n = len(cls.output_names())
        _init(a, {"seed": 11})
        _init(b, {"seed": 12})
        ya, yb = np.empty((80, n)), np.empty((80, n))
        for k in range(80):  # interleaved
            for r, y in ((a, ya), (b, yb)):
                r.set(ins, u[k])
                r.fmu.doStep(currentCommunicationPoint=k * DT, communicationStepSize=DT)
                r.get(outs, y[k])
    finally:
        a.free()
        b.free()
    np.testing.assert_array_equal(ya, run_core(cls, u, DT, {"seed": 11})[1:])
    np.testing.assert_array_equal(yb, run_core(cls, u, DT, {"seed": 12})[1:])
    assert not np.array_equal(ya, yb)


def test_two_fmus_in_one_process_run_their_own_code(toys):
    (fa, ca), (fb, cb) = toys["toy"], toys["toy_b"]
    u = _inputs(40, seed=8)
    params = {"gain": 3.0}
    ya = run_fmu(fa, ca, u, DT, params)
    yb = run_fmu(fb, cb, u, DT, params)  # same module layout, different code (gain**2)
    np.testing.assert_array_equal(ya, run_core(ca, u, DT, params))
    np.testing.assert_array_equal(yb, run_core(cb, u, DT, params))
    assert not np.array_equal(ya, yb)
    ya2 = run_fmu(fa, ca, u, DT, params)  # and the first still runs its own
    np.testing.assert_array_equal(ya, ya2)


def test_every_host_clock_counts_whole_samples():
    """The clocks hosts keep: k·h (ours), integer nanoseconds (libcosim), (k+1)·h − k·h (fmpy,
    fmusim) and t += h with a last step to the stop time (the FMU Compliance Checker), over 1 h:
    each step starts where the last ended and reaches exactly one new sample instant."""
    from gyroalign_components.common.fmu_adapter import SAMPLE_PERIOD as T
    from gyroalign_components.common.fmu_adapter import last_sample, step_problem

    n = 360_000
    clocks = {"uniform": [(k * T, T) for k in range(n)],
              "ns": [(k * 10_000_000 / 1e9, ((k + 1) * 10_000_000 - k * 10_000_000) / 1e9) for k in range(n)],
              "difference": [(k * T, (k + 1) * T - k * T) for k in range(n)]}
    t, added = 0.0, []
    for k in range(n):
        h = T if k < n - 1 else n * T - t
        added.append((t, h))
        t += h
    clocks["t += h"] = added
    for name, steps in clocks.items():
        ends = [0.0] + [t + h for t, h in steps]
        bad = [(k, t, h) for k, (t, h) in enumerate(steps)
               if last_sample(t + h, 0.0) != k + 1 or step_problem(t, h, ends[k], None) is not None]
        assert bad == [], (name, bad[:3])
