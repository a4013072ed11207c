"""The SSP system structure: up to date with its generator, valid SSP 1.0,
every connector a variable of its FMU, every input fed."""
from pathlib import Path

import fmpy
import pytest
import xmlschema
from fmpy import read_model_description

from gyroalign import calibration, experiments, system
from gyroalign.packaging import build, ssp_build

SCHEMA = Path(fmpy.__file__).parent / "ssp" / "schema"


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("build")
    build.build_system(out)
    return out / "fmus"


def test_ssp_folder_is_up_to_date_with_the_generator():
    assert ssp_build.stale_files() == [], "run gyroalign docs"


def test_ssd_and_every_ssv_validate_against_the_ssp_1_0_schema():
    xmlschema.XMLSchema(SCHEMA / "SystemStructureDescription.xsd").validate(ssp_build.SSP_DIR / "SystemStructure.ssd")
    ssv = xmlschema.XMLSchema(SCHEMA / "SystemStructureParameterValues.xsd")
    files = sorted(ssp_build.SSP_DIR.glob("*/*.ssv"))  # every experiment's sets
    assert len(files) == len(experiments.EXPERIMENTS) * len(system.COMPONENTS)
    for f in files + [calibration.STATIC, calibration.MOUNTING, calibration.FULL]:  # and the calibrations
        ssv.validate(f)


def _ssd():
    import xml.etree.ElementTree as ET

    return ET.parse(ssp_build.SSP_DIR / "SystemStructure.ssd").getroot(), ssp_build.NS


def test_every_connector_matches_its_fmu_variable(fmus):
    root, ns = _ssd()
    units = {u.get("name") for u in root.iterfind("ssd:Units/ssc:Unit", ns)}
    n = 0
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", ns):
        md = read_model_description(str(fmus / Path(comp.get("source")).name))
        mv = {v.name: v for v in md.modelVariables}
        for c in comp.iterfind("ssd:Connectors/ssd:Connector", ns):
            v = mv[c.get("name")]
            (typ,) = list(c)
            got = (c.get("kind"), typ.tag.split("}")[1], typ.get("unit"))
            assert got == (v.causality, v.type, v.unit), c.get("name")
            if v.type == "Real":
                assert typ.get("unit") in units
            n += 1
        # and every input/output of the FMU is a connector
        assert {c.get("name") for c in comp.iterfind("ssd:Connectors/ssd:Connector", ns)} == {
            v.name for v in md.modelVariables if v.causality in ("input", "output")}
    assert n == sum(p.size for c in system.COMPONENTS for p in ssp_build.connector_ports(c))


def test_every_input_is_connected_or_has_a_start_value(fmus):
    root, ns = _ssd()
    wires = root.iterfind("ssd:System/ssd:Connections/ssd:Connection", ns)
    fed = {(c.get("endElement"), c.get("endConnector")) for c in wires}
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", ns):
        md = read_model_description(str(fmus / Path(comp.get("source")).name))
        for v in md.modelVariables:
            if v.causality == "input":
                assert (comp.get("name"), v.name) in fed or v.start is not None, v.name
    # the wiring of system.py, nothing more, nothing less
    assert fed == {(c.dst, c.dst_name) for c in system.scalar_connections()}


def test_unit_base_exponents():
    assert ssp_build.base_unit("rad/s2")[0] == {"kg": 0, "m": 0, "s": -2, "A": 0, "K": 0, "mol": 0, "cd": 0, "rad": 1}
    assert ssp_build.base_unit("V")[0]["kg"] == 1 and ssp_build.base_unit("V")[0]["A"] == -1


def test_packed_ssp_holds_ssd_fmus_and_parameter_sets(fmus):
    import zipfile

    with zipfile.ZipFile(fmus.parent / "ssp" / "pitch_sin.ssp") as z:
        names = set(z.namelist())
        assert z.read("SystemStructure.ssd") == ssp_build.with_stop_time(
            (ssp_build.SSP_DIR / "SystemStructure.ssd").read_bytes(), 60.0)  # the experiment's stop time
        assert b'<ssd:DefaultExperiment startTime="0.0" stopTime="60.0">' in z.read("SystemStructure.ssd")
        assert z.read("resources/compensator.ssv") == (ssp_build.SSP_DIR / "pitch_sin" / "compensator.ssv").read_bytes()
    fmus_in = {f"resources/{ssp_build.fmu_filename(c)}" for c in system.COMPONENTS}
    assert names == {"SystemStructure.ssd", ssp_build.BUILD_RECORD} | fmus_in | {
        f"resources/{c}.ssv" for c in system.COMPONENTS}
    with zipfile.ZipFile(fmus.parent / "ssp" / "pitch_sin.ssp") as z:
        rec = ssp_build.read_record(fmus.parent / "ssp" / "pitch_sin.ssp")
        assert rec["experiment"] == "pitch_sin" and set(rec["sources"]) == set(system.COMPONENTS)
        assert rec["files"] == ssp_build.record("pitch_sin", {n: z.read(n) for n in rec["files"]}, {})["files"]


def test_every_archive_carries_what_omsimulator_needs(fmus):
    """OpenModelica's OMSimulator loads an .ssp only with an explicit type on each component, its own
    master annotation on the system and a stop time in the DefaultExperiment (the experiment's)."""
    import xml.etree.ElementTree as ET
    import zipfile

    from gyroalign import experiments

    ns = ssp_build.NS
    for name in experiments.EXPERIMENTS:
        with zipfile.ZipFile(fmus.parent / "ssp" / f"{name}.ssp") as z:
            root = ET.fromstring(z.read("SystemStructure.ssd"))
        comps = root.findall("ssd:System/ssd:Elements/ssd:Component", ns)
        assert {c.get("type") for c in comps} == {ssp_build.FMU_TYPE} and len(comps) == len(system.COMPONENTS)
        master = root.find("ssd:System/ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/oms:Annotations/"
                           "oms:SimulationInformation/oms:FixedStepMaster", ns)
        assert float(master.get("stepSize")) == system.DT
        assert float(root.find("ssd:DefaultExperiment", ns).get("stopTime")) == experiments.get(name).stop_time
