"""Fault injection generated from the port declarations (gyroalign/validation/faults.py): every parameter and
input of every FMU with NaN, ±Inf, 1e308 and values just outside its range, and the FMI state
machine. Zero silently accepted values, zero NaN outputs, zero unnamed messages, every rejected
input recovered bit for bit."""
from __future__ import annotations

import pytest

from gyroalign import system
from gyroalign.packaging import build
from gyroalign.validation import faults


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("build")
    build.build_fmus(out)
    return faults.run(out / "fmus")


def test_cases_are_generated_from_every_port():
    for name in system.COMPONENTS:
        cls = system.core_class(name)
        cases = faults.cases(name)
        params = {n for p in cls.PORTS if p.causality == "parameter" for n in p.scalar_names()}
        inputs = set(cls.input_names())
        assert {c.variable for c in cases if c.kind == "parameter"} == params
        assert {c.variable for c in cases if c.kind == "input"} == inputs
        strings = any(p.type == "String" for p in cls.PORTS)
        skipped = {case for case, wanted in (("bad input by default", inputs), ("a 1 MB String", strings))
                   if not wanted}
        assert [c.variable for c in cases if c.kind == "state"] == [c for c in faults.STATE_CASES if c not in skipped]


def test_every_other_mode_runs_the_values_inside_the_ranges():
    """Each other item of every choice and the other value of every Boolean parameter is a mode the
    parameter cases inside their ranges and every input case run in again (unless the core refuses
    the mode alone)."""
    for name in system.COMPONENTS:
        cls = system.core_class(name)
        ref = faults.validate.reference_params(name)
        modes = set(faults.variants(name))
        for p in cls.PORTS:
            if p.type == "Enumeration":
                assert {f"{p.name}={c}" for c in p.choices if c != ref.get(p.name, p.start)} - modes \
                    <= {f"{p.name}=csv"}  # csv needs a file the reference does not give
            if p.type == "Boolean" and p.causality == "parameter":
                assert f"{p.name}={str(not ref.get(p.name, p.start)).lower()}" in modes
        inside = {c.variable for c in faults.parameter_cases(name) if c.expect != "error"}
        for mode in modes:
            run = {c.variable for c in faults.cases(name) if c.variant == mode and c.kind == "parameter"}
            assert run == {v for v in inside if v.split("[")[0] != mode.partition("=")[0]}
            assert {c.variable for c in faults.cases(name) if c.variant == mode and c.kind == "input"} == \
                set(cls.input_names())


def test_every_case_passes(rows):
    assert {r.component for r in rows} == set(system.COMPONENTS)
    assert [r for r in rows if r.kind == "worker"] == []
    bad = [(r.component, r.variable, r.value, r.status, r.message[:120]) for r in rows if not r.passed]
    assert bad == []


def test_bad_values_are_never_silently_accepted(rows):
    assert [r for r in rows if r.expect in ("error", "discard") and r.status == "OK"] == []
    assert all(r.finite for r in rows)
    assert all(r.recovered for r in rows if r.kind == "input")


def test_report_lists_every_component(rows):
    text = faults.report(rows)
    assert all(system.COMPONENTS[n] in text for n in system.COMPONENTS)
    assert "## Cases that did not pass: 0" in text
