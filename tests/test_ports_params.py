"""The port declaration and parameter validation shared by every core."""
import numpy as np
import pytest

from gyroalign import system
from gyroalign_components.common.core import Core, ParameterError, parse_params
from gyroalign_components.common.ports import Port, signal_names


class Toy(Core):
    PORTS = (
        Port("gain", "parameter", "gain", start=2.0),
        Port("bias", "parameter", "bias", unit="rad/s", shape=(3,), start=(0.0, 0.0, 0.0)),
        Port("n", "parameter", "count", type="Integer", unit="", start=3),
        Port("u", "input", "in", unit="rad/s", shape=(3,), start=(0, 0, 0)),
        Port("y", "output", "out", unit="rad/s", shape=(3,), start=(0, 0, 0)),
    )

    def _configure(self):
        self.require_positive("gain")

    def reset(self):
        self.y = np.zeros(3)

    def step(self, t, dt, u):
        self.y = self.p["gain"] * u + self.p["bias"]
        return self.y


def test_structured_names():
    assert signal_names(Toy.PORTS, "input") == ["u[1]", "u[2]", "u[3]"]
    m = Port("M", "parameter", "matrix", shape=(2, 2), start=((1, 0), (0, 1)))
    assert m.scalar_names() == ["M[1,1]", "M[1,2]", "M[2,1]", "M[2,2]"]
    assert m.scalar_starts() == [1, 0, 0, 1]


@pytest.mark.parametrize(
    "kw, name",
    [({"gain": -1.0}, "gain"), ({"gain": float("nan")}, "gain"), ({"bias": [1, 2]}, "bias"),
     ({"n": 2.5}, "n"), ({"gian": 1.0}, "gian")],
)
def test_bad_parameters_are_named(kw, name):
    with pytest.raises(ParameterError, match=rf"parameter {name}(\[[0-9,]+\])?="):
        Toy(**kw)


def test_state_round_trip():
    t = Toy(gain=3.0)
    s = t.get_state()
    t.step(0, 0.01, np.ones(3))
    t.set_state(s)
    assert np.all(t.y == 0)


def test_value_errors_cross_a_process_pool_whole():
    """A ParameterError or InputError raised in a pool worker reaches the caller with its message and
    fields (an unpicklable exception would hang multiprocessing.Pool's result thread)."""
    import multiprocessing
    import pickle

    from gyroalign_components.common.core import InputError

    for e in (ParameterError("fk_lead_threshold", np.zeros(3), "a scalar"), InputError("rate[1]", 1e9, "> 50")):
        back = pickle.loads(pickle.dumps(e))
        assert type(back) is type(e) and str(back) == str(e) and back.name == e.name and back.reason == e.reason
    with multiprocessing.get_context("fork").Pool(1) as pool, pytest.raises(ParameterError, match="gain=-1: must"):
        pool.apply(_raise, ())


def _raise():
    raise ParameterError("gain", -1, "must be > 0")


CHOICES = [(c, p) for c in system.COMPONENTS for p in system.core_class(c).PORTS if p.type == "Enumeration"]


def test_every_choice_is_declared_as_an_enumeration():
    """The parameters that pick a method or a motion are the ports with choices (no String choice left)."""
    assert {f"{c}.{p.name}" for c, p in CHOICES} == {
        "motion_profile.scenario", "platform.fk_source", "compensator.static_mode", "compensator.dyn2_method",
        "fuzzy_ekf.filter", "fuzzy_ekf.mode", "fuzzy_ekf.weighting"}
    strings = [f"{c}.{p.name}" for c in system.COMPONENTS for p in system.core_class(c).PORTS if p.type == "String"]
    assert strings == ["motion_profile.csv_path"]


@pytest.mark.parametrize("component,port", CHOICES, ids=[f"{c}.{p.name}" for c, p in CHOICES])
def test_a_choice_is_taken_by_name_or_item_number_and_nothing_else(component, port):
    ports = system.core_class(component).PORTS
    for k, choice in enumerate(port.choices, start=1):
        assert port.item(choice) == k
        for given in (choice, k, float(k)):
            assert parse_params(ports, {port.name: given})[port.name] == choice
    n = len(port.choices)
    for bad in (0, -1, n + 1, 2**31 - 1, 1.5, True, "no_such_choice", "", None, choice.upper()):
        with pytest.raises(ParameterError) as e:
            parse_params(ports, {port.name: bad})
        assert e.value.name == port.name and all(f"{k} = {c}" in str(e.value) for k, c in enumerate(port.choices, 1))


def test_an_enumeration_port_is_checked_where_it_is_declared():
    for kw, why in [(dict(type="Enumeration", start="a"), "only an Enumeration"),
                    (dict(type="String", start="a", choices=("a",)), "only an Enumeration"),
                    (dict(type="Enumeration", start="c", choices=("a", "b")), "not one of"),
                    (dict(type="Enumeration", start="a", choices=("a", "a")), "distinct"),
                    (dict(type="Enumeration", start="a", choices=("a", "b c")), "distinct identifiers"),
                    (dict(type="Enumeration", start="a", choices=("a",), min=1), "no min/max")]:
        with pytest.raises(ValueError, match=why):
            Port("x", "parameter", "x", unit="", **kw)
    with pytest.raises(ValueError, match="is a parameter"):
        Port("x", "input", "x", unit="", type="Enumeration", start="a", choices=("a",))


@pytest.mark.parametrize("component,port", CHOICES, ids=[f"{c}.{p.name}" for c, p in CHOICES])
def test_a_choice_is_an_fmi_integer_naming_its_items(component, port):
    """In the modelDescription a choice is an Integer 1..n, its start the default's item number and
    its description naming every item (the type libcosim, OMSimulator and fmpy all bind)."""
    import xml.etree.ElementTree as ET

    from gyroalign.packaging.model_description import fix_model_description

    cls = system.core_class(component)
    md = ET.Element("fmiModelDescription")
    ET.SubElement(md, "CoSimulation")
    mv = ET.SubElement(md, "ModelVariables")
    for p in cls.PORTS:
        for name, start, desc in zip(p.scalar_names(), p.scalar_starts(), p.scalar_descriptions()):
            sv = ET.SubElement(mv, "ScalarVariable", name=name, causality=p.causality, description=desc)
            kind = "Integer" if p.type == "Enumeration" else p.type
            ET.SubElement(sv, kind, {} if p.causality == "output" else
                          {"start": str(port.item(start)) if p is port else str(start)})
    root = ET.fromstring(fix_model_description(ET.tostring(md), cls, "x"))
    sv = next(v for v in root.iter("ScalarVariable") if v.get("name") == port.name)
    assert [e.tag for e in sv] == ["Integer"]
    assert sv.find("Integer").attrib == {"start": str(port.item(port.start)), "min": "1",
                                         "max": str(len(port.choices))}
    assert sv.get("description").endswith(", ".join(f"{k} = {c}" for k, c in enumerate(port.choices, 1)))
    assert root.find("TypeDefinitions") is None
