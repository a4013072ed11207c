"""Values are checked where they enter, before any run, with one message naming the parameter:
the master's conversion (no int32 wrap, no cut fraction, no loose Boolean), --set / .ssv /
parameters=, --seeds and seed triples in a sweep plan, and a stop time shorter than one step."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import pytest

from gyroalign import batch
from gyroalign.batch import engine
from gyroalign.cosim import master
from gyroalign.cosim.ssp_system import SimulationError, convert
from gyroalign.packaging import build


class _Var:
    def __init__(self, lo, hi):
        self.min, self.max = lo, hi


@pytest.mark.parametrize("typ, value, var, message", [
    ("Integer", 4294967297, _Var("0", "2147483647"), "out of range: must be in [0, 2147483647]"),
    ("Integer", 99999999999, None, "out of range: must be in [-2147483648, 2147483647]"),
    ("Integer", 10.7, None, "not a whole number"),
    ("Integer", "10.7", None, "not a whole number"),
    ("Integer", "ten", None, "not a valid Integer"),
    ("Boolean", "ture", None, "not a valid Boolean"),
    ("Boolean", "yes", None, "not a valid Boolean"),
    ("Boolean", "on", None, "not a valid Boolean"),
    ("Boolean", 2, None, "not a valid Boolean"),
    ("Real", "nan", None, "not finite"),
    ("Real", 0.3, _Var("0.0", "0.2"), "out of range: must be in [0.0, 0.2]"),
    ("String", 3, None, "not a valid String"),
])
def test_conversion_refuses_what_the_fmu_would_not_take(typ, value, var, message):
    with pytest.raises(SimulationError, match=r"parameter c\.v=") as e:
        convert(typ, value, "c.v", var)
    assert message in str(e.value)


@pytest.mark.parametrize("typ, value, expected", [
    ("Integer", "10", 10), ("Integer", 10.0, 10), ("Integer", -2**31, -2**31), ("Boolean", "TRUE", True),
    ("Boolean", " false ", False), ("Boolean", 1, True), ("Boolean", "0", False), ("Real", "1e-3", 1e-3),
])
def test_conversion_takes_every_valid_form(typ, value, expected):
    assert convert(typ, value, "c.v") == expected and type(convert(typ, value, "c.v")) is type(expected)


def test_stop_time_shorter_than_a_step_or_between_steps():
    for t, msg in ((0.005, "shorter than one step"), (0.015, "not a whole number of steps"),
                   (-1.0, "must be finite and >= 0")):
        with pytest.raises(SimulationError, match=msg):
            master.step_count(t, 0.01)
    assert master.step_count(60.0, 0.01) == 6000 and master.step_count(0, 0.01) == 0
    assert master.step_count(3600.0, 0.01) == 360_000


@pytest.fixture(scope="module")
def pitch(tmp_path_factory):
    return build.build_system(tmp_path_factory.mktemp("build")) / "pitch_sin.ssp"


@pytest.mark.parametrize("parameters, message", [
    ({"compensator.lowpass": "ture"}, "parameter compensator.lowpass='ture': not a valid Boolean"),
    ({"platform.n_substeps": 10.7}, "parameter platform.n_substeps=10.7: not a whole number"),
    ({"gyro.seed": 4294967297}, "parameter gyro.seed=4294967297: out of range"),
])
def test_the_master_refuses_before_any_run(pitch, parameters, message):
    with master.System(pitch) as s:
        with pytest.raises(SimulationError, match=message):
            s.simulate(stop_time=0.1, parameters=parameters)
        assert not s.ran  # refused before any FMU was instantiated
        with pytest.raises(SimulationError, match="shorter than one step"):
            s.simulate(stop_time=0.005)
        assert not s.ran


@pytest.mark.parametrize("kw, message", [
    (dict(seeds=[1, 4294967297]), "parameter gyro.seed=4294967297: out of range"),
    (dict(seeds=[(1, 2, 2.5)]), "a (gyro, platform, motion) triple of ints"),
    (dict(grid={"compensator.lowpass": ["true", "yes"]}), "compensator.lowpass='yes': not a valid Boolean"),
    (dict(grid={"platform.n_substeps": [10, 10.7]}), "platform.n_substeps=10.7: not a whole number"),
    (dict(stop_time=0.005), "shorter than one step"),
])
def test_a_sweep_plan_refuses_before_any_run(pitch, kw, message):
    with pytest.raises(batch.BatchError, match=message.replace("(", r"\(").replace(")", r"\)")):
        batch.plan(pitch, **kw)


def test_cli_seeds_beyond_int32_are_one_line(pitch, tmp_path):
    p = subprocess.run([sys.executable, "-m", "gyroalign", "sweep", str(pitch), "--seeds", "1,4294967297",
                        "--workers", "1", "--stop-time", "0.1", "-o", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode != 0 and "gyro.seed=4294967297: out of range" in p.stderr, p.stderr[-1500:]
    assert "Traceback" not in p.stderr and not (tmp_path / "out" / "runs.csv").exists()


def test_a_folder_held_by_a_running_sweep_is_refused(pitch, tmp_path):
    """The lock of a live sweep (this process stands in for it) refuses a second sweep before it
    reads the journal or starts a cluster, naming the holder; the lock stays the holder's."""
    out = tmp_path / "out"
    out.mkdir()
    holder = {"pid": os.getpid(), "host": socket.gethostname(), "since": "earlier"}
    (out / engine.LOCK).write_text(json.dumps(holder))
    runs = batch.plan(pitch, stop_time=0.1)
    with pytest.raises(batch.BatchError, match=rf"in use by another sweep \(pid {os.getpid()} on "):
        batch.run(runs, out, workers=1)
    assert json.loads((out / engine.LOCK).read_text()) == holder and not (out / "runs.jsonl").exists()


def test_a_lock_left_by_a_sweep_that_is_gone_is_taken_over(pitch, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (out / engine.LOCK).write_text(json.dumps({"pid": int(gone.stdout), "host": socket.gethostname(), "since": "x"}))
    table = batch.run(batch.plan(pitch, stop_time=0.1), out, workers=1)
    assert list(table["status"]) == ["ok"] and not (out / engine.LOCK).exists()


def test_a_bad_parameter_file_is_named_as_what_it_is(pitch, tmp_path):
    """fmpy calls every file it validates SystemStructure.ssd: the message names the .ssv and its fault."""
    bad = tmp_path / "bad.ssv"
    bad.write_text('<?xml version="1.0"?>\n<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/'
                   'SystemStructureParameterValues" version="1.0" name="x"><ssv:Parameters><ssv:Parameter '
                   'name="gyro.arw[1]"><ssv:Real valu="1"/></ssv:Parameter></ssv:Parameters></ssv:ParameterSet>\n')
    with pytest.raises(SimulationError) as e:
        master.simulate(pitch, stop_time=1.0, ssv=bad)
    text = str(e.value)
    assert text.startswith(f"{bad}: not a valid SSP 1.0 parameter set (.ssv): ") and "'valu'" in text
    assert "SystemStructure.ssd" not in text
