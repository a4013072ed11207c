"""The five component FMUs, built once per session: conformance, each FMU alone
against its reference CSV and its core (bit for bit), state, reset, bad input,
several instances and several FMUs in one process."""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest
import xmlschema
from fmi_helpers import Log, steps
from fmi_helpers import init as _init
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from gyroalign import system
from gyroalign.packaging import bridge, build, docs, fmu_build
from gyroalign.validation import validate
from gyroalign.validation.validate import FmuRunner, run_core, run_fmu
from gyroalign_components.common.fmu_adapter import DISCARD_BAD_INPUT

FMPY_SCHEMA = Path(read_model_description.__code__.co_filename).parent / "schema" / "fmi2" / "fmi2ModelDescription.xsd"
NAMES = list(system.COMPONENTS)
DT = system.DT


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("build")
    paths = build.build_fmus(out)
    return {n: p for n, p in zip(NAMES, paths)}


def _case(name, rows=None):
    """(core class, reference, FMI-scalar params, port params) of component ``name``."""
    cls = system.core_class(name)
    ref = validate.read_reference(validate.reference_path(name), cls)
    if rows:
        ref = validate.Reference(ref.time[:rows], ref.u[:rows], ref.y[:rows], ref.input_names, ref.output_names)
    kw = validate.reference_params(name)
    return cls, ref, validate.scalar_params(name, kw), kw


def _steps(r, cls, u, k0, k1):
    ins, outs = r.groups(cls.input_names()), r.groups(cls.output_names())
    return steps(r, ins, outs, u, k0, k1, len(cls.output_names()))


@pytest.mark.parametrize("name", NAMES)
def test_conformance(fmus, name):
    fmu = fmus[name]
    assert validate_fmu(str(fmu)) == []
    with zipfile.ZipFile(fmu) as z:
        xmlschema.XMLSchema(str(FMPY_SCHEMA)).validate(z.read("modelDescription.xml").decode())
        names = z.namelist()
    pkg = fmu_build.package_name(name)
    assert f"resources/{pkg}_slave.py" in names and f"resources/{pkg}/{name}/core.py" in names
    # nothing of another component, nothing of the tooling, not the shared package itself
    others = [f"resources/{fmu_build.package_name(o)}/" for o in NAMES if o != name]
    assert not [n for n in names if n.startswith(("resources/gyroalign/", "resources/gyroalign_components/",
                                                  *others))]
    md = read_model_description(str(fmu))
    cls = system.core_class(name)
    params = [n for p in cls.PORTS if p.causality == "parameter" for n in p.scalar_names()]
    assert [v.name for v in md.modelVariables if v.causality == "parameter"] == params + [DISCARD_BAD_INPUT]
    assert [v.name for v in md.modelVariables if v.causality == "input"] == cls.input_names()
    assert [u.variable.name for u in md.initialUnknowns] == cls.output_names()
    assert all(v.unit and v.displayUnit for v in md.modelVariables if v.type == "Real")
    assert all(v.variability == "discrete" for v in md.modelVariables
               if v.type in ("Integer", "Boolean") and v.causality != "parameter")


@pytest.mark.parametrize("name", NAMES)
def test_fmu_alone_equals_core_and_validates_against_the_reference(fmus, name):
    """On one machine the FMU and its core agree bit for bit; the shipped reference (recorded on another
    machine, perhaps) within each signal's tolerance."""
    cls, ref, params, kw = _case(name)
    y_fmu = run_fmu(fmus[name], cls, ref.u, DT, params)
    np.testing.assert_array_equal(y_fmu, run_core(cls, ref.u, DT, kw))
    assert validate.differences(name, ref.time, ref.y, y_fmu) == []


def _validate_with(tmp_path, monkeypatch, fmus, name, y):
    """validate and the CLI of component ``name`` against a pitch-sine reference with outputs ``y``."""
    cls, ref, _, _ = _case(name)
    bad = tmp_path / "reference.csv.gz"
    validate.write_reference(bad, ref.time, ref.input_names, ref.u, ref.output_names, y)
    real, first = validate.reference_path, validate.REFERENCE_EXPERIMENT
    monkeypatch.setattr(validate, "reference_path", lambda n, e=first: bad if e == first else real(n, e))
    from gyroalign import cli

    return validate.validate(fmus[name].parent, [name]), cli.main(["validate", "--fmu-dir", str(fmus[name].parent),
                                                                  "--only", name])


def test_validate_tells_identical_within_tolerance_and_differs(fmus, tmp_path, monkeypatch, capsys):
    """Three outcomes: a reference one ulp off at one sample is within tolerance (exit 0, the worst case
    printed); twice the tolerance off differs (exit 1, the signal, time and values named); a Boolean one
    sample off differs whatever the size."""
    name = "gyro"
    cls, ref, params, _ = _case(name)
    y0 = run_fmu(fmus[name], cls, ref.u, DT, params)
    y = y0.copy()
    y[500, 1] = np.nextafter(y[500, 1], np.inf)  # one ulp, one sample
    result, rc = _validate_with(tmp_path, monkeypatch, fmus, name, y)
    assert rc == 0 and not validate.failed(result)
    (c,) = [c for c in result[name]["pitch_sin"] if c.outcome != validate.IDENTICAL]
    assert (c.signal, c.outcome, c.n, c.t_worst) == ("volts[2]", validate.WITHIN, 1, 5.0)
    assert "within tolerance" in capsys.readouterr().out
    tol = validate.tolerances(cls, name, y0)[1]
    assert 0 < tol < 1e-9 * np.abs(y0[:, :3]).max()
    y[500, 1] = y0[500, 1] + 2 * tol
    result, rc = _validate_with(tmp_path, monkeypatch, fmus, name, y)
    assert rc == 1 and validate.failed(result)
    (line,) = validate.differences(name, ref.time, y, y0)
    assert line.startswith(f"volts[2]: differs at 1 of {len(ref.time)} points by more than ")
    assert "first at t=5.0: reference " in line
    assert "volts[2]: differs" in capsys.readouterr().out


def test_integer_and_boolean_outputs_must_be_identical():
    name = "motion_profile"
    cls = system.core_class(name)
    kinds = {n: p.type for p in cls.PORTS if p.causality == "output" for n in p.scalar_names()}
    flag = next(n for n, t in kinds.items() if t != "Real")
    _, ref, _, _ = _case(name)
    y = ref.y.copy()
    j = cls.output_names().index(flag)
    y[100, j] = 1.0 - y[100, j]
    assert validate.tolerances(cls, name, ref.y)[j] == 0.0
    assert [line.split(":")[0] for line in validate.differences(name, ref.time, ref.y, y)] == [flag]


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("serialize", [False, True])
def test_state_round_trip(fmus, name, serialize):
    cls, ref, params, _ = _case(name, rows=161)
    r = FmuRunner(fmus[name])
    try:
        _init(r, params)
        _steps(r, cls, ref.u, 0, 60)
        s = r.fmu.getFMUstate()
        first = _steps(r, cls, ref.u, 60, 160)
        if serialize:
            blob = r.fmu.serializeFMUstate(s)
            r.fmu.freeFMUstate(s)
            s = r.fmu.deSerializeFMUstate(blob)
        r.fmu.setFMUstate(s)
        again = _steps(r, cls, ref.u, 60, 160)
        r.fmu.freeFMUstate(s)
    finally:
        r.free()
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, ref.y[61:161])


@pytest.mark.parametrize("name", NAMES)
def test_reset(fmus, name):
    cls, ref, params, _ = _case(name, rows=81)
    r = FmuRunner(fmus[name])
    try:
        _init(r, params)
        _steps(r, cls, ref.u, 0, 50)
        r.fmu.reset()
        _init(r, params)
        y = _steps(r, cls, ref.u, 0, 80)
    finally:
        r.free()
    np.testing.assert_array_equal(y, ref.y[1:81])


@pytest.mark.parametrize("name", NAMES)
def test_invalid_parameter_returns_error(fmus, name):
    """fmi2ExitInitializationMode -> fmi2Error (the linux64 bridge), the log names the
    parameter and value, a step is refused (error state), the instance frees and a fresh one runs."""
    if not bridge.has_bridge(fmus[name]):
        pytest.skip("built without the linux64 FMI bridge (no C compiler): fmi2ExitInitializationMode returns fmi2OK")
    cls = system.core_class(name)
    p = next(p for p in cls.PORTS if p.causality == "parameter" and p.type == "Real")
    scalar = p.scalar_names()[0]
    log = Log()
    r = FmuRunner(fmus[name], logger=log)
    try:
        with pytest.raises(FMICallException) as e:
            _init(r, {scalar: float("nan")})
        assert e.value.function == "fmi2ExitInitializationMode" and e.value.status == 3  # fmi2Error
        msgs = log.find(3, f"parameter {scalar}=")
        assert len(msgs) == 1 and "nan" in msgs[0] and "must be finite" in msgs[0], log.records
        with pytest.raises(FMICallException) as e:
            r.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
        assert e.value.status == 3 and log.find(3, "not allowed in state 'error'")
    finally:
        r.free()
    cls, ref, params, _ = _case(name, rows=21)
    np.testing.assert_array_equal(run_fmu(fmus[name], cls, ref.u, DT, params), ref.y)


@pytest.mark.parametrize("name", [n for n in NAMES if system.core_class(n).input_names()])
def test_nan_input_discarded_with_message(fmus, name):
    """With discard_bad_input true: fmi2Discard naming the input, and the step can be retried."""
    cls, ref, params, _ = _case(name, rows=3)
    log = Log()
    r = FmuRunner(fmus[name], logger=log)
    try:
        _init(r, {**params, DISCARD_BAD_INPUT: True})
        r.set(r.groups(cls.input_names()), ref.u[0])
        bad = [n for n in cls.input_names() if r.vars[n].type == "Real"][-1]
        r.fmu.setReal([r.vars[bad].valueReference], [float("nan")])
        with pytest.raises(FMICallException) as e:
            r.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
        assert e.value.status == 2 and log.find(2, f"input {bad}=nan"), log.records
        r.set(r.groups(cls.input_names()), ref.u[0])  # the step was not taken: it can be retried
        y = _steps(r, cls, ref.u, 0, 2)
    finally:
        r.free()
    np.testing.assert_array_equal(y, ref.y[1:3])


@pytest.mark.parametrize("name", [n for n in NAMES if system.core_class(n).input_names()])
def test_nan_input_ends_the_run_by_default(fmus, name):
    """By default a bad input is an fmi2Error naming it; the instance is then in the error state."""
    cls, ref, params, _ = _case(name, rows=3)
    log = Log()
    r = FmuRunner(fmus[name], logger=log)
    try:
        _init(r, params)
        bad = [n for n in cls.input_names() if r.vars[n].type == "Real"][-1]
        r.fmu.setReal([r.vars[bad].valueReference], [float("nan")])
        with pytest.raises(FMICallException) as e:
            r.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
        assert e.value.status == 3 and log.find(3, f"input {bad}=nan: must be finite"), log.records
        with pytest.raises(FMICallException):
            r.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
        assert log.find(3, "not allowed in state 'error'"), log.records
    finally:
        r.free()


def test_two_gyro_seeds_are_independent(fmus):
    cls, ref, params, kw = _case("gyro", rows=101)
    a, b = FmuRunner(fmus["gyro"], "a"), FmuRunner(fmus["gyro"], "b")
    try:
        _init(a, {**params, "seed": 21})
        _init(b, {**params, "seed": 22})
        ya, yb = [], []
        for k in range(100):  # interleaved, one step each
            ya.append(_steps(a, cls, ref.u, k, k + 1)[0])
            yb.append(_steps(b, cls, ref.u, k, k + 1)[0])
    finally:
        a.free()
        b.free()
    np.testing.assert_array_equal(ya, run_core(cls, ref.u, DT, {**kw, "seed": 21})[1:])
    np.testing.assert_array_equal(yb, run_core(cls, ref.u, DT, {**kw, "seed": 22})[1:])
    assert not np.array_equal(ya, yb)


def test_all_five_fmus_in_one_process_interleaved(fmus):
    """Every FMU ships a module ``<pkg>.<name>.core``: interleaved, each runs its own code."""
    cases = {n: _case(n, rows=41) for n in NAMES}
    runners = {n: FmuRunner(fmus[n], n) for n in NAMES}
    try:
        for n, r in runners.items():
            _init(r, cases[n][2])
        ys = {n: [] for n in NAMES}
        for k in range(40):
            for n, r in runners.items():
                ys[n].append(_steps(r, cases[n][0], cases[n][1].u, k, k + 1)[0])
    finally:
        for r in runners.values():
            r.free()
    for n in NAMES:
        np.testing.assert_array_equal(ys[n], cases[n][1].y[1:41])


@pytest.mark.parametrize("name", NAMES)
def test_readme_port_table_is_generated_from_ports(name):
    cls = system.core_class(name)
    table = docs.port_table(cls)
    rows = table.splitlines()[2:]
    assert len(rows) == len(cls.PORTS)
    for p in cls.PORTS:
        row = next(r for r in rows if r.startswith(f"| `{p.name}"))
        assert f"| {p.causality} |" in row and (p.type != "Real" or f"| {p.unit} |" in row)
    readme = fmu_build.COMPONENTS_DIR / name / "README.md"
    if readme.exists() and docs.MARK_BEGIN in readme.read_text():
        assert table in readme.read_text(), "README port table is stale: run gyroalign docs"


@pytest.mark.parametrize("name", NAMES)
def test_readme_shows_the_reference_plot(name):
    """Each component README shows its reference result (like the Modelica Reference FMUs)."""
    folder = fmu_build.COMPONENTS_DIR / name
    assert "](reference.png)" in (folder / "README.md").read_text()
    assert (folder / "reference.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
