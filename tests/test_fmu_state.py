"""FMU states are data only and all-or-nothing: a state that would run code, a corrupt, foreign,
short or crafted one is refused and the instance is exactly as it was (then steps exactly as an
untouched twin does); a good one continues bit for bit. In the slave (every check) and through the
C bridge in fmpy (serialise / deserialise)."""
from __future__ import annotations

import base64
import hashlib
import json
import os
import pickle
import sys

import numpy as np
import pytest
from fmi_helpers import DT
from fmpy.fmi1 import FMICallException

from gyroalign.packaging import build
from gyroalign.validation.validate import FmuRunner
from gyroalign_components.common import state as S
from gyroalign_components.common.fmu_adapter import ERROR, OK, STATE_MAGIC, CoreSlave
from gyroalign_components.fuzzy_ekf.core import FuzzyEKF
from gyroalign_components.gyro.core import Gyro

BRIDGE_HEADER = 4  # the bridge's serialised header: "GAFS" (the FMI state is the payload's)


def _slave(core, name="g", params=None):
    cls = type(f"Slave{core.__name__}", (CoreSlave,), {"CORE": core})
    s = cls(instance_name=name, resources=None)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    for n, v in (params or {}).items():
        s._v[s._names.index(n)] = v
    assert s._exit_init() == OK
    return s


def _run(s, k0, k1):
    for k in range(k0, k1):
        s._v[s._in] = np.sin(0.1 * k + np.arange(s._in.stop - s._in.start))  # rates in rad/s, volts
        assert s._step(k * DT, DT) == OK, s.log_queue[-1:]
    return s._v.copy()


def _body(blob: bytes) -> dict:
    return json.loads(blob[len(STATE_MAGIC):].partition(b"\n")[2])


def _seal(d: dict) -> bytes:
    """A well-formed state (magic, a matching SHA-256) holding ``d``: what a crafter would write."""
    body = json.dumps(d).encode()
    return STATE_MAGIC + hashlib.sha256(body).hexdigest().encode() + b"\n" + body


class _Boom:
    def __reduce__(self):
        return os.system, (f"touch {self.path}",)


def _crafted(blob: bytes, tmp_path) -> dict:
    """name -> a state that must be refused (each from the good state ``blob``)."""
    d = _body(blob)
    boom = _Boom()
    boom.path = tmp_path / "ran"
    flipped = bytearray(blob)
    flipped[len(blob) // 2] ^= 0x04
    out = {"pickle that runs code": pickle.dumps(boom), "magic then pickle": STATE_MAGIC + pickle.dumps(boom),
           "one corrupt byte": bytes(flipped), "empty": b""}
    values = base64.b64decode(d["values"])
    short = dict(d, values=base64.b64encode(values[:-8]).decode())
    out["values one element short"] = _seal(short)
    v = np.frombuffer(values, dtype=np.float64).copy()
    v[-3] = np.nan  # an output slot (the last outputs precede the adapter's two)
    out["NaN output"] = _seal(dict(d, values=base64.b64encode(v.tobytes()).decode()))
    out["other model"] = _seal(dict(d, model="FuzzyEKF"))
    out["other GUID"] = _seal(dict(d, guid="{00000000-0000-0000-0000-000000000000}"))
    out["newer version"] = _seal(dict(d, version=2))
    out["FMI state out of range"] = _seal(dict(d, phase=7))
    out["instantiated with a model state"] = _seal(dict(d, phase=0))
    out["clock that does not hold together"] = _seal(dict(d, k=d["k"] + 3))
    core = json.loads(json.dumps(d["core"]))
    core["d"].append(["extra", 1.0])
    out["model state with an extra name"] = _seal(dict(d, core=core))
    return out


@pytest.fixture(scope="module")
def gyro_states(tmp_path_factory):
    s = _slave(Gyro)
    _run(s, 0, 30)
    return s._get_fmu_state()


def test_good_state_continues_bit_for_bit(gyro_states):
    a, b = _slave(Gyro), _slave(Gyro, "other")
    _run(a, 0, 30)
    assert b._set_fmu_state(gyro_states) == OK
    np.testing.assert_array_equal(_run(a, 30, 60), _run(b, 30, 60))
    assert a._get_fmu_state() == b._get_fmu_state()


def test_bad_states_are_refused_and_change_nothing(gyro_states, tmp_path):
    for what, bad in _crafted(gyro_states, tmp_path).items():
        s, twin = _slave(Gyro), _slave(Gyro)
        _run(s, 0, 10)
        _run(twin, 0, 10)
        before = s._get_fmu_state()
        assert s._set_fmu_state(bad) == ERROR, what
        assert "refused, the instance is unchanged" in s.log_queue[-1].msg, what
        assert s._get_fmu_state() == before, what
        np.testing.assert_array_equal(_run(s, 10, 20), _run(twin, 10, 20), err_msg=what)
    assert not (tmp_path / "ran").exists()  # nothing was unpickled


def _replace(core: dict, name: str, node) -> None:
    """Set attribute ``name`` of an encoded model state to ``node``."""
    core["d"] = [[k, node if k == name else v] for k, v in core["d"]]


@pytest.mark.parametrize("edit, message", [
    (lambda c: dict(c["d"])["p"]["d"].append(["adc_bits", 99]), "parameter adc_bits: the value 16 is not the "
     "model's 99"),
    (lambda c: _replace(c, "rng", {"o": "os:system", "d": []}), "'os:system' is not a class of this model"),
    (lambda c: _replace(c, "rng", {"rng": {"bit_generator": "MT19937", "state": {}}}), "PCG64"),
    (lambda c: _replace(c, "Phi", {"a": "<f8", "s": [2, 2], "v": [1.0, 0.0, 0.0, 1.0]}), "state.Phi: array"),
    (lambda c: _replace(c, "x", [0.0, 0.0]), "state.x: 2 elements"),
])
def test_crafted_model_states_are_named(gyro_states, edit, message):
    d = _body(gyro_states)
    edit(d["core"])
    s = _slave(Gyro)
    assert s._set_fmu_state(_seal(d)) == ERROR
    assert message in s.log_queue[-1].msg


def test_parameters_must_be_the_models(gyro_states):
    """A state whose parameter slots differ from the parameters its model was built with is refused."""
    d = _body(gyro_states)
    s = _slave(Gyro)
    v = np.frombuffer(base64.b64decode(d["values"]), dtype=np.float64).copy()
    v[s._names.index("temp_ambient")] += 1.0
    assert s._set_fmu_state(_seal(dict(d, values=base64.b64encode(v.tobytes()).decode()))) == ERROR
    assert "parameter temp_ambient: the value" in s.log_queue[-1].msg
    # both agree, but out of range: the model's own check names it
    v = np.frombuffer(base64.b64decode(d["values"]), dtype=np.float64).copy()
    v[s._names.index("adc_bits")] = 99
    dict(d["core"]["d"])["p"]["d"].append(["adc_bits", 99])
    assert s._set_fmu_state(_seal(dict(d, values=base64.b64encode(v.tobytes()).decode()))) == ERROR
    assert "parameter adc_bits=99: out of range" in s.log_queue[-1].msg


def test_a_state_holds_no_code():
    """Every node of an encoded core state is plain JSON data, and objects only of the model's own classes."""
    core = FuzzyEKF(filter="bias_kf", meas_delay=2)
    u = FuzzyEKF.input_starts()
    u[FuzzyEKF.input_names().index("running")] = 1.0  # the bias filter is made at the rise of running
    for k in range(200):
        core.step(k * DT, DT, u.tolist())
    text = core.get_state()
    classes = {n for n in S.package_classes("gyroalign_components", sys.modules)}
    found = set()

    def walk(j):
        if isinstance(j, dict):
            if "o" in j:
                found.add(j["o"])
            for v in j.values():
                walk(v)
        elif isinstance(j, list):
            for v in j:
                walk(v)
    walk(json.loads(text))
    assert found and found <= classes  # named within the model package: the same in every copy of the FMU
    assert all(not n.startswith("gyroalign_components") for n in found)
    again = FuzzyEKF()
    again.set_state(text)
    assert again.get_state() == text


# -- through the C bridge --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def gyro_fmu(tmp_path_factory):
    return build.build_fmus(tmp_path_factory.mktemp("state_build"), only=["gyro"])[0]


def _fmpy_run(r, k0, k1):
    ins = [r.vars[n].valueReference for n in Gyro.input_names()]
    outs = [r.vars[n].valueReference for n in Gyro.output_names()]
    y = []
    for k in range(k0, k1):
        r.fmu.setReal(ins, np.sin(0.1 * k + np.arange(len(ins))).tolist())
        r.fmu.doStep(currentCommunicationPoint=k * DT, communicationStepSize=DT)
        y.append(r.fmu.getReal(outs))
    return np.array(y)


def test_bridge_refuses_bad_serialised_states(gyro_fmu, tmp_path):
    a, twin = FmuRunner(gyro_fmu), FmuRunner(gyro_fmu)
    try:
        for r in (a, twin):
            r.initialise()
            _fmpy_run(r, 0, 20)
        good = bytes(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
        header, payload = good[:BRIDGE_HEADER], good[BRIDGE_HEADER:]
        assert header[:4] == b"GAFS" and payload.startswith(STATE_MAGIC)
        assert _body(payload)["guid"] == a.md.guid  # the FMU's own, read from its modelDescription
        for what, bad in _crafted(payload, tmp_path).items():
            state = a.fmu.deSerializeFMUstate(header + bad)
            with pytest.raises(FMICallException):
                a.fmu.setFMUstate(state)
            a.fmu.freeFMUstate(state)
            np.testing.assert_array_equal(_fmpy_run(a, 20, 25), _fmpy_run(twin, 20, 25), err_msg=what)
            for r in (a, twin):  # both back to t = 20·DT
                r.fmu.setFMUstate(r.fmu.deSerializeFMUstate(good))
        assert not (tmp_path / "ran").exists()
        np.testing.assert_array_equal(_fmpy_run(a, 20, 40), _fmpy_run(twin, 20, 40))
    finally:
        a.free()
        twin.free()


def test_the_bridge_takes_the_fmi_state_from_the_checked_payload(gyro_fmu):
    """The serialised state's FMI state and clock are the payload's, checked by the slave: a step-complete
    state set into a fresh (instantiated) instance lets it step on exactly as the original does; the same
    state sealed as 'terminated' leaves the instance terminated (doStep refused)."""
    a, fresh = FmuRunner(gyro_fmu), FmuRunner(gyro_fmu)
    try:
        a.initialise()
        _fmpy_run(a, 0, 20)
        good = bytes(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
        header, payload = good[:BRIDGE_HEADER], good[BRIDGE_HEADER:]
        fresh.fmu.setFMUstate(fresh.fmu.deSerializeFMUstate(good))  # fresh: never initialised
        np.testing.assert_array_equal(_fmpy_run(fresh, 20, 30), _fmpy_run(a, 20, 30))
        d = _body(payload)
        assert d["phase"] == 2  # step complete
        fresh.fmu.setFMUstate(fresh.fmu.deSerializeFMUstate(header + _seal(dict(d, phase=3))))
        for call in (lambda: fresh.fmu.doStep(currentCommunicationPoint=20 * DT, communicationStepSize=DT),
                     fresh.fmu.terminate):  # the bridge allows fmi2Terminate in 'step complete' only
            with pytest.raises(FMICallException):
                call()
    finally:
        a.free()
        fresh.free()


@pytest.mark.parametrize("filt", ["fuzzy_ekf", "bias_kf"])
def test_the_models_own_invariants(filt):
    """FuzzyEKF.check_state: a covariance that is not symmetric, or a negative variance, is refused."""
    core = FuzzyEKF(filter=filt, meas_delay=2)
    u = FuzzyEKF.input_starts()
    u[FuzzyEKF.input_names().index("running")] = 1.0
    for k in range(50):
        core.step(k * DT, DT, u.tolist())
    good = json.loads(core.get_state())
    FuzzyEKF().set_state(json.dumps(good).encode())
    for i, j, v in ((0, 1, 1e-3), (1, 1, -1e-3)):
        bad = json.loads(json.dumps(good))
        holder = dict(dict(bad["d"])["kf"]["d"]) if filt == "bias_kf" else dict(bad["d"])
        P = holder["P"]
        if filt == "bias_kf":
            n = P["s"][1]
            P["v"][i * n + j] = v
        else:
            P[i][j] = v
        fresh = FuzzyEKF()
        before = fresh.get_state()
        with pytest.raises(S.StateError, match="is not symmetric with a non-negative diagonal"):
            fresh.set_state(json.dumps(bad).encode())
        assert fresh.get_state() == before
