"""Sampled-data time: a step runs every sample instant k·T in (t, t + h], so 5 ms, 20 ms and a
summed clock's picosecond remainder all give the 10 ms run's outputs at the sample instants; steps
are bounded (MAX_STEP), stopTime is respected, the start time representable. A bad input ends the
run with an fmi2Error naming it (fmpy.simulate_fmu returns), or discards it when asked."""
from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from gyroalign.packaging import build
from gyroalign.validation.validate import FmuRunner
from gyroalign_components.common.fmu_adapter import DISCARD, ERROR, MAX_STEP, OK, SAMPLE_PERIOD, CoreSlave
from gyroalign_components.gyro.core import Gyro

T = SAMPLE_PERIOD


class _Gyro(CoreSlave):
    CORE = Gyro


def _slave(start=0.0, stop=None, discard=False):
    s = _Gyro(instance_name="g", resources=None)
    assert s.setup_experiment(start, stop) == OK
    s.enter_initialization_mode()
    s._v[s._discard] = float(discard)
    assert s._exit_init() == OK
    return s


def _u(k: int, n: int = 6) -> np.ndarray:
    """The input held over sample k (rad/s, rad)."""
    return 0.3 * np.sin(0.05 * k + np.arange(n))


def _reference(n: int) -> np.ndarray:
    """Outputs after each of n 10 ms steps (row k: at instant (k + 1)·T)."""
    s = _slave()
    out = []
    for k in range(n):
        s._v[s._in] = _u(k)
        assert s._step(k * T, T) == OK
        out.append(s._v[s._out].copy())
    return np.array(out)


def _run(steps, start=0.0):
    """Outputs after each (t, h) step, the input of the sample the step ends in (or past) held."""
    s = _slave(start)
    out = []
    for t, h in steps:
        s._v[s._in] = _u(int(np.floor((t - start) / T + 1e-6)))
        assert s._step(t, h) == OK, s.log_queue[-1].msg
        out.append(s._v[s._out].copy())
    return np.array(out)


def test_half_steps_equal_the_10ms_run_at_the_instants_and_hold_between():
    ref = _reference(200)
    y = _run([(k * T / 2, T / 2) for k in range(400)])
    np.testing.assert_array_equal(y[1::2], ref)
    np.testing.assert_array_equal(y[2::2], ref[:-1])  # after a half step, the outputs are held
    assert np.array_equal(y[0], _slave()._v[_slave()._out])


def test_20ms_steps_equal_the_10ms_run_with_inputs_held():
    s, ref = _slave(), []
    for k in range(200):
        s._v[s._in] = _u(2 * (k // 2))  # the 10 ms run with the 20 ms host's held inputs
        s._step(k * T, T)
        ref.append(s._v[s._out].copy())
    y = _run([(k * 2 * T, 2 * T) for k in range(100)])
    np.testing.assert_array_equal(y, np.array(ref)[1::2])


def test_a_summed_clock_and_its_remainder_step_equal_the_10ms_run():
    """t += 0.01 to 60 s (OMSimulator's clock) ends with a step of a few picoseconds."""
    n = 6000
    steps, t = [], 0.0
    while t < n * T:
        h = min(T, n * T - t)
        steps.append((t, h))
        t += h
    assert len(steps) == n + 1 and 0 < steps[-1][1] < 1e-10  # the remainder step
    y = _run(steps)
    ref = _reference(n)
    np.testing.assert_array_equal(y[:n], ref)
    np.testing.assert_array_equal(y[n], ref[-1])


@pytest.mark.parametrize("h", [1e9, 1e300, MAX_STEP * 1.001, float("inf"), float("nan"), 0.0, -T])
def test_a_step_beyond_the_largest_is_refused_at_once(h):
    s = _slave()
    t = time.perf_counter()
    assert s._step(0.0, h) == ERROR
    assert time.perf_counter() - t < 0.1
    assert f"at most {MAX_STEP!r} s" in s.log_queue[-1].msg


def test_the_largest_step_runs():
    s = _slave()
    t = time.perf_counter()
    assert s._step(0.0, MAX_STEP) == OK and s._k == round(MAX_STEP / T)
    assert time.perf_counter() - t < 30


def test_steps_past_the_stop_time_are_refused():
    s = _slave(stop=0.05)
    for k in range(5):
        assert s._step(k * T, T) == OK
    assert s._step(0.05, T) == ERROR and "ends after the stop time 0.05" in s.log_queue[-1].msg


@pytest.mark.parametrize("start, stop", [(1e300, None), (0.0, 1e300), (-2e9, None)])
def test_times_the_clock_cannot_represent_are_refused(start, stop):
    s = _Gyro(instance_name="g", resources=None)
    assert s.setup_experiment(start, stop) == ERROR and "must be within ±1000000000.0 s" in s.log_queue[-1].msg


def test_a_step_must_start_where_the_last_ended():
    s = _slave()
    assert s._step(0.0, T) == OK
    assert s._step(0.05, T) == ERROR and "the FMU is at t=0.01" in s.log_queue[-1].msg


def test_a_late_start_counts_samples_from_it():
    t0 = 1000.0
    ref = _run([(t0 + k * T, T) for k in range(50)], start=t0)
    np.testing.assert_array_equal(_run([(t0 + k * T / 2, T / 2) for k in range(100)], start=t0)[1::2], ref)


@pytest.mark.parametrize("discard", [False, True])
def test_a_bad_input_fails_the_run_or_discards_it(discard):
    s = _slave(discard=discard)
    assert s._step(0.0, T) == OK
    s._v[s._in.start + 1] = 99.0  # rate_true[2] beyond ±50 rad/s
    before = s._get_fmu_state()
    status = s._step(T, 2 * T)
    assert "input rate_true[2]=99.0: out of range: must be in [-50.0, 50.0]" in s.log_queue[-1].msg
    if discard:
        assert status == DISCARD and s._get_fmu_state() == before  # nothing changed: the step was not taken
    else:
        assert status == ERROR and s._core is None


# -- through the C bridge --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def gyro_fmu(tmp_path_factory):
    return build.build_fmus(tmp_path_factory.mktemp("clock_build"), only=["gyro"])[0]


def test_bridge_half_steps_and_a_remainder_step(gyro_fmu):
    r = FmuRunner(gyro_fmu)
    ins = [r.vars[n].valueReference for n in Gyro.input_names()]
    outs = [r.vars[n].valueReference for n in Gyro.output_names()]
    try:
        r.fmu.setupExperiment(startTime=0.0, stopTime=0.5 + 1e-12)
        r.fmu.enterInitializationMode()
        r.fmu.exitInitializationMode()
        y = []
        for k in range(100):
            r.fmu.setReal(ins, _u(k // 2).tolist())
            r.fmu.doStep(currentCommunicationPoint=k * T / 2, communicationStepSize=T / 2)
            y.append(r.fmu.getReal(outs))
        r.fmu.doStep(currentCommunicationPoint=0.5, communicationStepSize=1e-12)  # the remainder
        np.testing.assert_array_equal(r.fmu.getReal(outs), y[-1])
        with pytest.raises(FMICallException):
            r.fmu.doStep(currentCommunicationPoint=0.5 + 1e-12, communicationStepSize=T)  # past the stop time
    finally:
        r.free()
    np.testing.assert_array_equal(np.array(y)[1::2], _reference(50))


def test_fmpy_simulate_fmu_ends_on_one_bad_input_sample(gyro_fmu, tmp_path):
    """fmpy retries a discarded step for ever; an fmi2Error ends its run with the message."""
    script = tmp_path / "run.py"
    script.write_text(textwrap.dedent(f"""
        import numpy as np
        from fmpy import simulate_fmu
        t = np.arange(0, 1.0, 0.01)
        rate = np.where(np.abs(t - 0.5) < 1e-9, 99.0, 0.1)  # one sample beyond ±50 rad/s
        u = np.array(list(zip(t, rate)), dtype=[("time", float), ("rate_true[1]", float)])
        try:
            simulate_fmu({str(gyro_fmu)!r}, stop_time=1.0, output_interval=0.01, input=u,
                         logger=lambda *a: print(a[-1].decode()), debug_logging=False)
        except Exception as e:
            print("ENDED", type(e).__name__, e)
    """))
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert "ENDED" in p.stdout, (p.stdout[-2000:], p.stderr[-2000:])
    assert "input rate_true[1]=99.0: out of range: must be in [-50.0, 50.0]" in p.stdout
