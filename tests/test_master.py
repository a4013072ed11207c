"""The co-simulation master: agreement with the monolithic chain (Gauss-Seidel,
bit for bit) and with OSP libcosim (Jacobi), CSV output, errors before any step."""
import csv
import re
import zipfile

import numpy as np
import pytest

from gyroalign import experiments, system
from gyroalign.cosim import chain, master, ssp_system
from gyroalign.packaging import build

T_AGREE = 15.0  # s: rest (5 s), smooth start, four 3-s windows of dynamic compensation


@pytest.fixture(scope="module")
def ssp_dir(tmp_path_factory):
    return build.build_system(tmp_path_factory.mktemp("build"))


@pytest.fixture(scope="module")
def pitch_gs(ssp_dir):
    return master.simulate(ssp_dir / "pitch_sin.ssp", stop_time=T_AGREE, progress=False)


def test_gauss_seidel_equals_the_monolithic_chain_bit_for_bit(pitch_gs):
    ref = chain.run_chain(experiments.get("pitch_sin").params, T_AGREE)
    assert len(pitch_gs) == len(ref) == int(T_AGREE / 0.01) + 1
    differ = [f for f in ref.dtype.names if not np.array_equal(ref[f], pitch_gs[f])]
    assert differ == []
    # recorded inputs are what the wiring fed them: in Gauss-Seidel the source's output of the same step
    assert np.array_equal(pitch_gs["fuzzy_ekf.rate[2]"], pitch_gs["compensator.rate_comp[2]"])
    assert np.array_equal(pitch_gs["fuzzy_ekf.running"], pitch_gs["motion_profile.running"])
    assert pitch_gs["platform.att_true[2]"].std() > 0.05  # the pitch sine really ran


@pytest.mark.parametrize("name", ["best_pitch_sin", "best_multisine", "best_profile"])
def test_the_best_chain_co_simulated_equals_the_monolithic_chain_bit_for_bit(ssp_dir, name):
    """The best chain (the FK's play and quasi-static deflection out, the bias KF): the FMUs give the
    chain's bits, through the rise of running (5 s) and 3 s of motion."""
    ref = chain.run_chain(experiments.get(name).params, 8.0)
    cosim = master.simulate(ssp_dir / f"{name}.ssp", stop_time=8.0, progress=False)
    assert [f for f in ref.dtype.names if not np.array_equal(ref[f], cosim[f])] == []
    assert max(ref[f"platform.att_true[{i}]"].std() for i in (1, 2, 3)) > 5e-4  # it moved (the profile starts slowly)
    assert ref["fuzzy_ekf.bias_est[2]"].std() > 0


def _libcosim(ssp, stop_time, fields):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    n = int(round(stop_time / 0.01))
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=10_000_000)  # ns
    obs = CosimObserver.create_time_series(buffer_size=n + 10)
    ex.add_observer(obs)
    kinds = {0: (CosimVariableType.REAL, obs.time_series_real_samples),
             1: (CosimVariableType.INTEGER, obs.time_series_integer_samples)}
    wanted = {}
    for s in ex.slave_infos():
        for v in ex.slave_variables(s.index):
            f = f"{s.name.decode()}.{v.name.decode()}"
            if f in fields and v.type in kinds:
                wanted[f] = (s.index, v.reference, v.type)
                obs.start_time_series(s.index, v.reference, kinds[v.type][0])
    assert ex.step(n)
    out = {}
    for f, (si, vr, ty) in wanted.items():
        _, steps, vals = kinds[ty][1](si, vr, 0, n + 1)  # (times in ns, step numbers, values)
        out[f] = (np.array(steps), np.array(vals, dtype=float))
    return out


def test_jacobi_equals_osp_libcosim_on_every_recorded_signal(ssp_dir):
    """libcosim (in-process: the FMUs reuse this interpreter) runs the same .ssp with its .ssv
    bindings on its integer-nanosecond clock; our Jacobi master on the uniform clock agrees exactly:
    each FMU counts its own samples (h within a few ulps of 0.01 is one sample), so every host's
    clock gives the same bits."""
    ssp = ssp_dir / "pitch_sin.ssp"
    ours = master.simulate(ssp, stop_time=T_AGREE, master="jacobi", progress=False)
    ns = master.simulate(ssp, stop_time=T_AGREE, master="jacobi", progress=False, time_grid="ns")
    assert [f for f in ours.dtype.names if f != "time" and not np.array_equal(ours[f], ns[f])] == []
    theirs = _libcosim(ssp, T_AGREE, set(ours.dtype.names))
    booleans = {f for f in ours.dtype.names if f.endswith(("running", "converged", "saturated", "singular"))}
    # every Real/Integer connector (libcosimpy has no Boolean time-series reader)
    assert set(theirs) == set(ours.dtype.names) - booleans - {"time"}
    inputs = {f"{c.dst}.{c.dst_name}" for c in system.scalar_connections()}
    worst = 0.0
    for f, (steps, vals) in theirs.items():
        assert len(vals) >= len(ours) - 1
        # libcosim samples an input at t = 0 before its initial exchange (start value), we after it
        k0 = 1 if f in inputs else 0
        np.testing.assert_allclose(vals[k0:], ours[f][steps[k0:]], rtol=0, atol=1e-12, err_msg=f)
        worst = max(worst, np.max(np.abs(vals[k0:] - ours[f][steps[k0:]])))
    assert worst == 0.0


def test_jacobi_lags_gauss_seidel_by_one_step_on_a_direct_wire(ssp_dir, pitch_gs):
    jac = master.simulate(ssp_dir / "pitch_sin.ssp", stop_time=2.0, master="jacobi", progress=False)
    n = len(jac)
    assert np.array_equal(jac["platform.att_cmd[2]"][1:], jac["motion_profile.att_cmd[2]"][:-1])
    assert np.array_equal(jac["motion_profile.att_cmd[2]"], pitch_gs["motion_profile.att_cmd[2]"][:n])


@pytest.mark.parametrize("name", ["gauss-seidel", "jacobi"])
def test_a_record_subset_equals_the_full_run(ssp_dir, name):
    """Unrecorded buffers keep only two rows of history: a subset (wired outputs, unwired outputs,
    inputs, Integer and Boolean signals) must still be the full run's columns bit for bit."""
    kw = {"stop_time": 2.0, "master": name, "progress": False, "parameters": {"motion_profile.t_rest": 0.5}}
    rec = ["fuzzy_ekf.att_est[2]", "compensator.rate_comp[2]", "fuzzy_ekf.rate[2]", "platform.att_true[2]",
           "gyro.volts[1]", "platform.fk_iterations", "motion_profile.running"]
    full = master.simulate(ssp_dir / "pitch_sin.ssp", **kw)
    sub = master.simulate(ssp_dir / "pitch_sin.ssp", record=rec, **kw)
    assert sub.dtype.names == ("time", *rec)
    assert [f for f in sub.dtype.names if not np.array_equal(sub[f], full[f])] == []
    assert full["platform.att_true[2]"].std() > 1e-3  # the plate moved (the motion starts at 0.5 s)


def test_csv_has_units_in_the_header_and_the_recorded_values(ssp_dir, tmp_path):
    out = tmp_path / "run.csv"
    rec = ["platform.att_true[2]", "platform.fk_iterations", "motion_profile.running", "gyro.volts[1]"]
    r = master.simulate(ssp_dir / "pitch_sin.ssp", stop_time=6.0, record=rec, output=out, progress=False)
    assert r.dtype.names == ("time", *rec)
    with open(out) as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time [s]", "platform.att_true[2] [rad]", "platform.fk_iterations", "motion_profile.running",
                       "gyro.volts[1] [V]"]
    data = np.array(rows[1:], dtype=float)
    for i, name in enumerate(r.dtype.names):
        assert np.array_equal(data[:, i], r[name])
    assert r["motion_profile.running"][0] == 0 and r["motion_profile.running"][-1] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["run.csv"]  # no temporary file left


def _variant(ssp_dir, tmp_path, edit_ssd=None, edit_md=None):
    """A copy of pitch_sin.ssp with the SSD text and/or Compensator's modelDescription edited."""
    src = ssp_dir / "pitch_sin.ssp"
    dst = tmp_path / "variant.ssp"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "SystemStructure.ssd" and edit_ssd:
                data = edit_ssd(data.decode()).encode()
            if item.filename == "resources/Compensator.fmu" and edit_md:
                fmu = tmp_path / "c.fmu"
                fmu.write_bytes(data)
                with zipfile.ZipFile(fmu) as fin, zipfile.ZipFile(tmp_path / "c2.fmu", "w") as fout:
                    for it in fin.infolist():
                        d = fin.read(it.filename)
                        if it.filename == "modelDescription.xml":
                            d = edit_md(d.decode()).encode()
                        fout.writestr(it, d)
                data = (tmp_path / "c2.fmu").read_bytes()
            zout.writestr(item, data)
    return dst


def _drop_volts1_wire(s):
    return re.sub(r'\s*<ssd:Connection startElement="gyro" startConnector="volts\[1\]"[^>]*/>', "", s)


def _drop_volts1_start(s):
    return re.sub(r'(name="volts\[1\]".*?<Real[^>]*?) start="[^"]*"', r"\1", s, count=1, flags=re.S)


@pytest.mark.parametrize("edit_ssd, edit_md, message", [
    (lambda s: s.replace('<ssc:Real unit="V" />', '<ssc:Real unit="rad" />', 1), None, "connector unit 'rad'"),
    (lambda s: s.replace('name="running" kind="input" description="Motion has started (Ethernet trigger)">\n'
                         '            <ssc:Boolean />', 'name="running" kind="input" description="x">\n'
                         '            <ssc:Real unit="1" />', 1), None, "connector type Real"),
    (_drop_volts1_wire, _drop_volts1_start, 'Variable "volts[1]" (line'),
    (lambda s: s.replace('startConnector="att_fk[1]"', 'startConnector="att_true[1]"').replace(
        'startConnector="att_true[1]" endElement="gyro"', 'startConnector="att_fk[1]" endElement="gyro"'), None,
     None),
])
def test_bad_systems_fail_before_any_step(ssp_dir, tmp_path, edit_ssd, edit_md, message):
    out = tmp_path / "out" / "r.csv"
    out.parent.mkdir()
    ssp = _variant(ssp_dir, tmp_path, edit_ssd, edit_md)
    if message is None:  # a legal rewiring (same type and unit) still runs
        master.simulate(ssp, stop_time=0.05, progress=False)
        return
    with pytest.raises(master.SimulationError, match=re.escape(message)):
        master.simulate(ssp, stop_time=1.0, output=out, progress=False)
    assert list(out.parent.iterdir()) == []


def test_an_unconnected_input_with_a_start_value_is_fine(ssp_dir, tmp_path):
    r = master.simulate(_variant(ssp_dir, tmp_path, _drop_volts1_wire), stop_time=0.05, progress=False)
    assert np.all(r["compensator.volts[1]"] == 2.5)  # held at its start value


@pytest.mark.parametrize("kwargs, message", [
    ({"scenario": "no_such_scenario"}, "unknown scenario 'no_such_scenario'"),
    ({"scenario": "/nonexistent/x.ssp"}, "does not exist"),
    ({"ssv": "/nonexistent/p.ssv"}, "parameter file '/nonexistent/p.ssv' does not exist"),
    ({"parameters": {"compensator.no_such": 1.0}}, "parameter compensator.no_such: no such parameter"),
    ({"parameters": {"nobody.window": 3}}, "parameter 'nobody.window'"),
    ({"master": "newton"}, "master='newton'"),
    ({"record": ["platform.nothing"]}, "record: no connector 'platform.nothing'"),
    ({"stop_time": float("inf")}, "stop_time=inf: must be finite and >= 0"),
    ({"stop_time": float("nan")}, "stop_time=nan: must be finite and >= 0"),
    ({"stop_time": 1e9}, "100000000001 rows ×"),
])
def test_bad_requests_fail_with_a_clear_message(ssp_dir, kwargs, message):
    kw = {"scenario": ssp_dir / "pitch_sin.ssp", "stop_time": 0.1, "progress": False, **kwargs}
    with pytest.raises(master.SimulationError, match=re.escape(message)):
        master.simulate(**kw)


def test_parameters_and_ssv_override_the_bindings(ssp_dir, tmp_path):
    ssv = tmp_path / "p.ssv"
    ssv.write_text('<?xml version="1.0" encoding="UTF-8"?>\n<ssv:ParameterSet version="1.0" name="x" '
                   'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"><ssv:Parameters>'
                   '<ssv:Parameter name="motion_profile.t_rest"><ssv:Real value="1.0"/></ssv:Parameter>'
                   '</ssv:Parameters></ssv:ParameterSet>\n')
    r = master.simulate(ssp_dir / "pitch_sin.ssp", stop_time=2.0, ssv=ssv, progress=False,
                        record=["motion_profile.running"])
    assert abs(r["time"][np.argmax(r["motion_profile.running"] > 0)] - 1.0) <= 0.01 + 1e-12
    r = master.simulate(ssp_dir / "pitch_sin.ssp", stop_time=2.0, parameters={"motion_profile.t_rest": 0.5},
                        progress=False, record=["motion_profile.running"])
    assert abs(r["time"][np.argmax(r["motion_profile.running"] > 0)] - 0.5) <= 0.01 + 1e-12


@pytest.mark.parametrize("name", ["gauss-seidel", "jacobi"])
def test_the_c_loop_equals_the_python_loop(ssp_dir, monkeypatch, name):
    """The master's inner loop in C (native_loop) and in Python give the same bits, and a run that fails
    (the heave drives the plate into the base: pos_cmd z <= 0 is refused) fails at the same step with
    the same message."""
    from gyroalign.cosim import native_loop, stepping

    assert native_loop.library() is not None  # the suite has a C compiler
    run = stepping.run
    bad = {"motion_profile.scenario": "heave_sin", "motion_profile.heave_amplitude": 0.5,
           "motion_profile.t_rest": 0.05, "motion_profile.t_ramp": 0.05, "motion_profile.period": 0.5}
    results = {}
    for native in (True, False):
        monkeypatch.setattr(stepping, "run", lambda *a, native=native, **k: run(*a, native=native, **k))
        results[native] = master.simulate(ssp_dir / "pitch_sin.ssp", stop_time=2.0, master=name, progress=False)
        with pytest.raises(master.SimulationError) as e:
            master.simulate(ssp_dir / "pitch_sin.ssp", stop_time=2.0, master=name, parameters=bad, progress=False)
        results[native, "error"] = str(e.value)
    a, b = results[True], results[False]
    assert a.dtype == b.dtype and all(np.array_equal(a[f], b[f]) for f in a.dtype.names)
    assert results[True, "error"] == results[False, "error"]
    assert re.search(r"platform: fmi2DoStep failed at t=\S+ s: .*pos_cmd\[3\]", results[True, "error"])


def test_a_streamed_run_equals_the_kept_one_and_holds_a_chunk(ssp_dir, tmp_path):
    """keep=False streams the rows into the CSV as they are computed: the same bytes as writing the kept
    result, with the history a ring of 1 % of the run (traced memory far below the kept run's)."""
    import tracemalloc

    with master.System(ssp_dir / "pitch_sin.ssp") as s:
        s.simulate(0.1, progress=False)  # warm: every FMU loaded and run once
        peaks = {}
        for keep in (True, False):
            tracemalloc.start()
            r = s.simulate(30.0, output=tmp_path / f"{keep}.csv", keep=keep, progress=False)
            peaks[keep] = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            assert (r is None) == (not keep)
    assert (tmp_path / "True.csv").read_bytes() == (tmp_path / "False.csv").read_bytes()
    print(f"\npeak traced memory: kept {peaks[True] / 2**20:.1f} MiB, streamed {peaks[False] / 2**20:.1f} MiB")
    assert peaks[False] < 0.2 * peaks[True]
    with pytest.raises(master.SimulationError, match="keep=False streams the run into output"):
        master.simulate(ssp_dir / "pitch_sin.ssp", stop_time=0.1, keep=False, progress=False)


POOL_SCRIPT = r'''
import multiprocessing, os, sys, threading, zipfile
import numpy as np
from gyroalign.cosim import master

ssp = sys.argv[1]
same = lambda x, y: all(np.array_equal(x[f], y[f]) for f in x.dtype.names)
a = master.simulate(ssp, stop_time=0.5, progress=False)
(s,) = master._idle
b = master.simulate(ssp, stop_time=0.5, progress=False)
assert master._idle == [s], "the second call reuses the idle system"
assert same(a, b), "a reused system gives the same bits"
folder = s.instances[0].fmu_dir

pid = os.fork()
if pid == 0:  # the child neither reuses nor deletes the parent's system; it exits through atexit
    ok = master._idle == [] and same(a, master.simulate(ssp, stop_time=0.5, progress=False))
    sys.exit(0 if ok else 3)
assert os.waitpid(pid, 0)[1] == 0, "forked child failed"
assert folder.is_dir(), "a forked child deleted the parent's files"

def child_run(q):  # a multiprocessing worker leaves by os._exit: its system must still be closed
    q.put(same(a, master.simulate(ssp, stop_time=0.5, progress=False)))
ctx = multiprocessing.get_context("fork")
q = ctx.Queue()
p = ctx.Process(target=child_run, args=(q,))
p.start()
assert q.get(timeout=120) and (p.join(120), p.exitcode)[1] == 0, "multiprocessing child failed"

barrier = threading.Barrier(2, timeout=120)  # both runs inside System.simulate at once
held, out = master.System.simulate, {}
master.System.simulate = lambda self, *args, **kw: (barrier.wait(), held(self, *args, **kw))[1]
def run(i):
    out[i] = master.simulate(ssp, stop_time=0.5, progress=False)
threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
for t in threads: t.start()
for t in threads: t.join()
master.System.simulate = held
assert all(same(a, out[i]) for i in range(2))
assert len({id(x) for x in master._idle}) == 2, "two runs at once never share a system"

bad = {"motion_profile.scenario": "heave_sin", "motion_profile.heave_amplitude": 0.5,
       "motion_profile.t_rest": 0.05, "motion_profile.t_ramp": 0.05, "motion_profile.period": 0.5}
try:  # a run that fails after instantiation closes its system
    master.simulate(ssp, stop_time=2.0, parameters=bad, progress=False)
    raise AssertionError("the bad run did not fail")
except master.SimulationError:
    pass
assert len(master._idle) == 1
try:  # one refused before instantiation puts it back
    master.simulate(ssp, stop_time=0.5, parameters={"gyro.no_such": 1.0}, progress=False)
except master.SimulationError:
    pass
assert len(master._idle) == 1

master.IDLE_MAX = 2
with zipfile.ZipFile(ssp, "a") as z:  # other bytes at the same path: a new system; the oldest closed
    z.comment = b"changed"
master.simulate(ssp, stop_time=0.1, progress=False)
(old,) = [x for x in master._idle if x.key != master._idle[-1].key]
assert len(master._idle) == 2
with zipfile.ZipFile(ssp, "a") as z:  # a third version: the least recently used is closed
    z.comment = b"changed again"
master.simulate(ssp, stop_time=0.1, progress=False)
assert len(master._idle) == 2 and old not in master._idle and old.instances == [], "LRU eviction"
assert not folder.exists(), "a closed system's files are removed at once"  # s: closed by now
print("ok")
'''


def test_simulate_reuses_an_idle_system_of_the_same_bytes(ssp_dir, tmp_path):
    """Module-level simulate keeps the System it ran on: a second call on the same .ssp bytes reuses
    it with the same result bits; other bytes at the same path get a new one, the least recently used
    beyond IDLE_MAX is closed; two runs at once never share one; a failed run closes its System, a
    refused one puts it back; a forked child leaves the parent's files alone; nothing is left in the
    temporary folder when the process and its children (a multiprocessing worker among them) exit."""
    import os
    import shutil
    import subprocess
    import sys

    ssp = tmp_path / "pitch_sin.ssp"
    shutil.copy(ssp_dir / "pitch_sin.ssp", ssp)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    p = subprocess.run([sys.executable, "-c", POOL_SCRIPT, str(ssp)], capture_output=True, text=True,
                       env={**os.environ, "TMPDIR": str(tmp)}, timeout=300)
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr[-3000:]
    left = [f.name for f in tmp.iterdir() if f.name != f"gyroalign-{os.getuid()}"]
    assert left == []



def _plain(x):
    return x.decode() if isinstance(x, bytes) else x


def _bound_values(sys_: master.System) -> dict:
    """{(component, variable): (its fmpy variable, the FMI value its .ssv binding gives)}."""
    out = {}
    for inst in sys_.instances:
        mv = {v.name: v for v in inst.md.modelVariables}
        for name, _typ, value in inst.bindings:
            v = mv[name]
            out[(inst.name, name)] = (v, ssp_system.convert(v.type, value, name, v, inst.choices.get(name, ())))
    return out


def _getters(fmu) -> dict:
    return {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean, "String": fmu.getString}


def _libcosim_values(ssp, wanted: dict) -> dict:
    """The values libcosim's FMUs hold after initialisation and one step, of ``wanted``'s variables."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=10_000_000)
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    assert ex.step(1)
    index = {s.name.decode(): s.index for s in ex.slave_infos()}
    read = {"Real": obs.last_real_values, "Integer": obs.last_integer_values, "Boolean": obs.last_boolean_values,
            "String": obs.last_string_values}
    return {k: _plain(read[v.type](index[k[0]], [v.valueReference])[0]) for k, (v, _) in wanted.items()}


@pytest.mark.parametrize("name", sorted(experiments.EXPERIMENTS))
def test_every_ssv_bound_parameter_reaches_the_fmus_in_our_master_and_libcosim(ssp_dir, name):
    """Every parameter an experiment's .ssv sets (the choices too: FMI Integers, the one type every
    SSP tool binds) holds the bound value after initialisation, in our master and in libcosim."""
    ssp = ssp_dir / f"{name}.ssp"
    with master.System(ssp) as s:
        wanted = _bound_values(s)
        values = ssp_system.parameter_values(s.instances, None, None)
        ours = {}
        for inst in s.instances:
            master._instantiate(inst, values[inst.name], 1.0)
            ours.update({k: _plain(_getters(inst.fmu)[v.type]([v.valueReference])[0])
                         for k, (v, _) in wanted.items() if k[0] == inst.name})
            inst.fmu.fmi2FreeInstance(inst.fmu.component)  # (fmpy's freeInstance also unloads the library)
            inst.fmu.component = None
    expected = {k: x for k, (_, x) in wanted.items()}
    assert ours == expected
    assert _libcosim_values(ssp, wanted) == expected
    if name == "multisine":  # a choice away from its default
        scenario = system.core_class("motion_profile").PORTS[0]
        assert expected[("motion_profile", "scenario")] == scenario.item("multisine") != scenario.item(scenario.start)
