"""The one FMU adapter: a pythonfmu ``Fmi2Slave`` driven by a core's ``PORTS``.

Each FMU's slave script subclasses ``CoreSlave`` and sets ``CORE``. Value
references follow the flat port order: parameters, then inputs, then outputs,
every vector/matrix element a scalar ``name[i]`` / ``name[i,j]``, then the
adapter's own two: the hidden local Integer ``_init_error`` and the Boolean
parameter ``discard_bad_input``. Every Real, Integer, Boolean and Enumeration
(its item number) value lives in one float64 array ``_v`` indexed by value reference (a String's slot
is unused; Strings live in ``_s``). ``_v`` is never rebound: on linux64 the
FMU's C bridge (gyroalign/packaging/shim/fmi2_bridge.c) reads and writes it in place,
so fmi2Get/Set of numbers never enter Python.

Time: the FMU samples at its own instants t_k = t_start + k·T (``SAMPLE_PERIOD``).
A communication step from t to t + h runs every sample whose instant falls in
(t, t + h] (an instant up to CLOCK_TOLERANCE·T after t + h counts as reached:
clock rounding), each with the inputs held; a step that reaches no instant
only advances time (outputs held). So any host clock (fmpy's, libcosim's
integer nanoseconds, a summed ``t += h`` with its picosecond remainder step,
5 ms or 20 ms steps) gives the same outputs at the sample instants. A step
must start where the last one ended, be at most MAX_STEP long and not end
after a defined stopTime; every time lies within ±MAX_TIME.

Statuses: a parameter out of range makes initialisation fail (fmi2Error, the
message names the parameter, value and range); an input out of range is an
fmi2Error naming the input (the instance is then in the error state, so
every master ends the run), or, with ``discard_bad_input`` true, the step is
fmi2Discard with the state unchanged (the next good input continues); an
output that is not finite is an fmi2Error (never a NaN out). The bridge
calls ``_exit_init`` and ``_step``, which return the status; the stock
pythonfmu binary (win64) calls ``exit_initialization_mode`` (return ignored:
the error is then logged, flagged in ``_init_error`` and every doStep discards)
and ``do_step`` (False = fmi2Discard). Nothing here raises.

FMU state (``_get_fmu_state`` / ``_set_fmu_state``): data only (STATE_MAGIC,
the SHA-256 of the rest in hex and a newline, then JSON: version, the FMU's GUID, its model, the FMI state-machine state
``_phase`` (the bridge's codes), the clock, the values, the Strings and the
core's state as common/state.py writes it). Setting a state checks all of it
first and changes nothing unless every check passes.

This is the only module under components/ that imports pythonfmu; it ships
inside the FMUs only (``gyroalign_components_<name>.common.fmu_adapter``).
"""
from __future__ import annotations

import base64
import copy
import hashlib
import json
import math
import re
from pathlib import Path

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from . import state as _state
from .core import InputError, ParameterError

# an Enumeration is an Integer to pythonfmu and at the C API (its item number); the modelDescription declares its items
_VARIABLE = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "Enumeration": Integer, "String": String}
INIT_ERROR = "_init_error"  # hidden local Integer: 1 if the core could not be built from the parameters
DISCARD_BAD_INPUT = "discard_bad_input"  # Boolean parameter: a bad input discards the step instead of failing
_CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input, "output": Fmi2Causality.output}
SAMPLE_PERIOD = 0.01  # s: the period every core is discretised for (the DefaultExperiment's stepSize)
# A sample instant up to this share of T after a step's end counts as reached (and a step may start
# this far from where the last one ended). Hosts that add h to their time every step drift: their last
# step to the stop time is off by 1.7e-13 s after 10 s, 3.2e-8 s after 1 h at h = 0.01; 1e-3·T = 10 µs
# covers runs of many hours.
CLOCK_TOLERANCE = 1e-3
MAX_STEP = 100.0  # s: the longest communication step (10 000 samples: doStep returns within seconds)
MAX_TIME = 1e9  # s: every time within ±MAX_TIME (its float spacing, 1.2e-7 s, far below the tolerance)
OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3  # fmi2Status values returned to the bridge
INSTANTIATED, INITIALISATION, STEP_COMPLETE, TERMINATED, FAILED = range(5)  # the bridge's state codes
STATE_MAGIC = b"gyroalign FMU state\n"
STATE_VERSION = 1
# the bridge's table: one byte per value reference, type | causality << 2
TYPE_CODE = {"Real": 0, "Integer": 1, "Boolean": 2, "String": 3}
CAUSALITY_CODE = {"parameter": 0, "input": 1, "output": 2, "local": 3}


def variability(port) -> str:
    """FMI variability of a port: fixed parameters, discrete Integer/Boolean, continuous Real."""
    if port.causality == "parameter":
        return "fixed"
    return "discrete" if port.type in ("Integer", "Boolean") else "continuous"


def _cast(port, value):
    """A scalar start value of ``port`` as the pythonfmu variable declaration expects it (an
    Enumeration's: its item number)."""
    if port.type == "Enumeration":
        return port.item(value)
    return {"Real": float, "Integer": int, "Boolean": bool, "String": str}[port.type](value)


def _unused(*_):
    """The pythonfmu getter and setter of every variable: never called (get_*/set_* use ``_v``);
    unlike pythonfmu's default ones they keep no reference to the slave, so an instance is
    freed as soon as the host frees it (no reference cycle waiting for the garbage collector)."""


def last_sample(t_end: float, t0: float, period: float = SAMPLE_PERIOD) -> int:
    """Index of the last sample instant t0 + k·T at or before ``t_end`` (within CLOCK_TOLERANCE·T)."""
    return math.floor((t_end - t0) / period + CLOCK_TOLERANCE)


def step_problem(t: float, h: float, t_now: float, stop) -> str | None:
    """Why doStep(t, h) cannot run on an FMU at time ``t_now`` with stop time ``stop`` (None: it can)."""
    tol = CLOCK_TOLERANCE * SAMPLE_PERIOD
    if not (math.isfinite(t) and math.isfinite(h)) or not 0.0 < h <= MAX_STEP:
        return f"communication step size h={h!r} at t={t!r}: must be > 0 and at most {MAX_STEP!r} s"
    if abs(t - t_now) > tol:
        return f"doStep at t={t!r}, but the FMU is at t={t_now!r} (steps must be contiguous)"
    if stop is not None and t + h > stop + tol:
        return f"doStep from t={t!r} by h={h!r} ends after the stop time {stop!r} (FMI 2.0: not allowed)"
    if abs(t + h) > MAX_TIME:
        return f"doStep to t={t + h!r}: beyond the largest time ±{MAX_TIME!r} s"
    return None


def model_guid(resources) -> str:
    """The GUID in the modelDescription.xml next to the FMU's resources folder ("" if none)."""
    try:
        with open(Path(resources).parent / "modelDescription.xml", "rb") as f:
            head = f.read(4096)
    except (OSError, TypeError):
        return ""
    m = re.search(rb'\sguid="([^"]*)"', head)
    return m.group(1).decode("utf-8", "replace") if m else ""


class CoreSlave(Fmi2Slave):
    """FMI 2.0 co-simulation slave around one model core (``CORE``)."""

    CORE = None  # the model-core class, set by the generated slave script

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        ports = self.CORE.PORTS
        ordered = [p for c in ("parameter", "input", "output") for p in ports if p.causality == c]
        values, kinds, codes = [], [], bytearray()
        self._s: dict[int, str] = {}  # String values, by value reference
        self._params = []  # (port, first vr)
        for p in ordered:
            if p.causality == "parameter":
                self._params.append((p, len(values)))
            for name, start, desc in zip(p.scalar_names(), p.scalar_starts(), p.scalar_descriptions()):
                self._register(_VARIABLE[p.type], name, p.causality, variability(p), desc,
                               None if p.causality == "output" else _cast(p, start), values, kinds, codes)
        n_par = sum(p.size for p, _ in self._params)
        n_in = sum(p.size for p in ordered if p.causality == "input")
        self._in = slice(n_par, n_par + n_in)
        self._out = slice(n_par + n_in, len(values))
        self._init_error = len(values)  # value reference of INIT_ERROR
        self._register(Integer, INIT_ERROR, "local", "discrete",
                       "1 if the core could not be built from the parameters (see the log)", None, values, kinds, codes)
        self._discard = len(values)  # value reference of DISCARD_BAD_INPUT
        self._register(Boolean, DISCARD_BAD_INPUT, "parameter", "fixed",
                       "true: an input out of range discards the step (state unchanged) instead of failing the run",
                       False, values, kinds, codes)
        self._v = np.array(values, dtype=np.float64)  # never rebound (the bridge holds its buffer)
        self._kind = kinds
        self._table = bytes(codes)  # read by the bridge
        self._names = [v.name for v in self.vars.values()]  # read by the bridge
        self._guid = model_guid(self.resources)
        self._core = None  # constructed when leaving initialisation mode
        self._error = None  # message of an unrecoverable error (invalid parameter, failed step)
        self._phase = INSTANTIATED  # the FMI state-machine state, as the bridge keeps it
        self._t0, self._k, self._t, self._stop = 0.0, 0, 0.0, None  # start, samples done, time, stop time

    def _register(self, var_type, name, causality, var_variability, description, start, values, kinds, codes):
        """Declare one scalar variable to pythonfmu and give it the next value reference."""
        cause = Fmi2Causality.local if causality == "local" else _CAUSALITY[causality]
        self.register_variable(var_type(name, causality=cause, variability=Fmi2Variability[var_variability],
                                        description=description, start=start,
                                        getter=_unused, setter=_unused),  # values live in _v (no cycle to self)
                               nested=False)
        kind = var_type.__name__
        if kind == "String":
            self._s[len(values)] = str(start)
        values.append(0.0 if kind == "String" or start is None else float(start))
        kinds.append(kind)
        codes.append(TYPE_CODE[kind] | CAUSALITY_CODE[causality] << 2)

    # -- life cycle --------------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None) -> int:
        """Start (and stop) time, each within ±MAX_TIME; else fmi2Error naming it."""
        for what, t in (("start time", start_time), ("stop time", stop_time)):
            if t is not None and not (math.isfinite(t) and abs(t) <= MAX_TIME):
                self.log(f"{self.instance_name}: {what} {t!r}: must be within ±{MAX_TIME!r} s", Fmi2Status.error)
                return ERROR
        self._t0 = self._t = float(start_time)
        self._stop = None if stop_time is None else float(stop_time)
        return OK

    def enter_initialization_mode(self):
        self._phase = INITIALISATION

    def terminate(self):
        self._phase = TERMINATED

    def _exit_init(self) -> int:
        """Construct the core from the parameter values; outputs := core.y at t = t_start."""
        try:
            self._core = self.CORE(**self._parameters(self._v, self._s))
            self._k, self._t, self._phase = 0, self._t0, STEP_COMPLETE
            self._error, self._v[self._init_error] = None, 0.0
            return self._publish(self._core.y, "initialisation")
        except ParameterError as e:
            return self._fail_init(f"{self.instance_name}: {e}")
        except Exception as e:  # noqa: BLE001 - never let an exception reach the C side
            return self._fail_init(f"{self.instance_name}: initialisation failed: {type(e).__name__}: {e}")

    def _parameters(self, values, strings) -> dict:
        """The core's keyword parameters from value slots ``values`` and ``strings`` (an Integer,
        Boolean or Enumeration item number as stored: the core checks whole / 0 or 1 / an item)."""
        kw = {}
        for p, vr0 in self._params:
            if p.type == "String":
                kw[p.name] = strings[vr0]
                continue
            vals = values[vr0:vr0 + p.size]
            x = float(vals[0])
            kw[p.name] = vals.reshape(p.shape).copy() if p.shape else \
                int(x) if p.type != "Real" and x.is_integer() else x  # an Integer's message shows 3, not 3.0
        return kw

    def exit_initialization_mode(self):
        self._exit_init()

    def _step(self, current_time: float, step_size: float) -> int:
        """One communication step: every sample instant in (t, t + h] runs core.step with the
        inputs held, all or none; then outputs := y (held if no instant was reached)."""
        core, T = self._core, SAMPLE_PERIOD
        if core is None:
            return self._fail(self._error or f"{self.instance_name}: doStep before initialisation")
        why = step_problem(current_time, step_size, self._t, self._stop)
        if why is not None:
            return self._fail(f"{self.instance_name}: {why}")
        k_end = last_sample(current_time + step_size, self._t0)
        n = k_end - self._k
        if n <= 0:
            self._t = current_time + step_size
            return OK
        u = self._v[self._in].tolist()
        k0, saved = self._k, copy.deepcopy(core.__dict__) if n > 1 else None  # n samples are one step
        try:
            for _ in range(n):
                y = core.step(self._t0 + self._k * T, T, u)
                self._k += 1
        except InputError as e:  # the sample that raised left the core as it was (the Core contract)
            if saved is not None:
                core.__dict__ = saved
            self._k = k0
            msg = f"{self.instance_name}: t={current_time!r}: {e}"
            if self._v[self._discard]:
                self.log(msg, Fmi2Status.discard)
                return DISCARD
            return self._fail(msg)
        except Exception as e:  # noqa: BLE001
            return self._fail(f"{self.instance_name}: t={current_time!r}: step failed: {type(e).__name__}: {e}")
        self._t = current_time + step_size
        return self._publish(y, current_time)

    def do_step(self, current_time: float, step_size: float) -> bool:
        return self._step(current_time, step_size) <= WARNING

    def _publish(self, y, when) -> int:
        """Outputs := y, unless an element is not finite (then fmi2Error naming it). ``when``: the
        time for the message (a float: the step's start; else its text)."""
        y = np.asarray(y, dtype=float)
        vals = y.tolist()  # a plain sum is cheaper than numpy's; it overflows only if the values are huge
        if math.isfinite(sum(vals)) or all(map(math.isfinite, vals)):
            self._v[self._out] = y
            return OK
        names = self.CORE.output_names()
        bad = next(i for i, x in enumerate(vals) if not math.isfinite(x))
        when = f"t={when!r}" if isinstance(when, float) else when
        return self._fail(f"{self.instance_name}: {when}: output {names[bad]}={float(y[bad])!r} is not finite")

    def _fail(self, msg: str) -> int:
        """fmi2Error: the instance is in the error state (no core), ``msg`` logged."""
        self._error, self._core, self._phase = msg, None, FAILED
        self.log(msg, Fmi2Status.error)
        return ERROR

    def _fail_init(self, msg: str) -> int:
        """The core cannot be built: fmi2Error, later steps fail."""
        self._v[self._init_error] = 1.0
        return self._fail(msg)

    # -- variable access for the stock binary (the bridge does this in C) ---------
    def _get(self, vrs, kind: str, cast):
        bad = [r for r in vrs if not (0 <= r < len(self._kind)) or self._kind[r] != kind]
        if bad:
            self.log(f"{self.instance_name}: get{kind}: value references {bad} are not {kind} variables",
                     Fmi2Status.error)
            return [cast(0)] * len(vrs)
        if kind == "String":
            return [self._s[r] for r in vrs]
        return [cast(x) for x in self._v[list(vrs)].tolist()]

    def _set(self, vrs, values, kind: str):
        for r, x in zip(vrs, values):
            if not (0 <= r < len(self._kind)) or self._kind[r] != kind:
                self.log(f"{self.instance_name}: set{kind}: value reference {r} is not a {kind} variable",
                         Fmi2Status.error)
            elif self._table[r] >> 2 in (CAUSALITY_CODE["output"], CAUSALITY_CODE["local"]):
                var = self.vars[r]
                self.log(f"{self.instance_name}: {var.causality.name} {var.name} cannot be set", Fmi2Status.error)
            elif self._table[r] >> 2 == CAUSALITY_CODE["parameter"] and self._core is not None:
                self.log(f"{self.instance_name}: parameter {self.vars[r].name} is fixed; "
                         f"ignored {x!r} after initialisation", Fmi2Status.error)
            elif kind == "String":
                self._s[r] = str(x)
            else:
                self._v[r] = float(x)

    def get_real(self, vrs):
        return self._get(vrs, "Real", float)

    def get_integer(self, vrs):
        return self._get(vrs, "Integer", int)

    def get_boolean(self, vrs):
        return self._get(vrs, "Boolean", bool)

    def get_string(self, vrs):
        return self._get(vrs, "String", str)

    def set_real(self, vrs, values):
        self._set(vrs, values, "Real")

    def set_integer(self, vrs, values):
        self._set(vrs, values, "Integer")

    def set_boolean(self, vrs, values):
        self._set(vrs, values, "Boolean")

    def set_string(self, vrs, values):
        self._set(vrs, values, "String")

    # -- FMU state: data only, checked whole before anything changes ----------------
    def _get_fmu_state(self) -> bytes:
        """This instance's whole state as STATE_MAGIC + JSON (module doc); b"" if it cannot be stored."""
        try:
            body = json.dumps({
                "version": STATE_VERSION, "guid": self._guid, "model": self.CORE.__name__, "phase": self._phase,
                "t0": self._t0, "t": self._t, "k": self._k, "stop": self._stop, "error": self._error,
                "values": base64.b64encode(self._v.tobytes()).decode(),
                "strings": [[r, s] for r, s in self._s.items()],
                "core": None if self._core is None else _state.encode(self._core.__dict__)},
                allow_nan=False, separators=(",", ":")).encode()
            return STATE_MAGIC + hashlib.sha256(body).hexdigest().encode() + b"\n" + body
        except Exception as e:  # noqa: BLE001
            self.log(f"{self.instance_name}: getFMUstate failed: {type(e).__name__}: {e}", Fmi2Status.error)
            return b""

    def _set_fmu_state(self, state) -> int:
        """Apply a state from ``_get_fmu_state`` of an FMU with this GUID: all of it after every
        check passed, or nothing (fmi2Error naming what is wrong; the instance exactly as it was)."""
        try:
            new = self._checked_fmu_state(state)
        except (_state.StateError, ParameterError) as e:
            self.log(f"{self.instance_name}: setFMUstate: refused, the instance is unchanged: {e}", Fmi2Status.error)
            return ERROR
        except Exception as e:  # noqa: BLE001
            self.log(f"{self.instance_name}: setFMUstate: refused, the instance is unchanged: not a state of "
                     f"this FMU ({type(e).__name__})", Fmi2Status.error)
            return ERROR
        values = new.pop("values")
        self.__dict__.update(new)
        self._v[:] = values  # in place: the bridge holds this buffer
        return OK

    def _checked_fmu_state(self, state) -> dict:
        """The attributes ``state`` sets, every check passed (else StateError / ParameterError)."""
        bad = _state.StateError
        if not isinstance(state, (bytes, bytearray)) or not bytes(state[:len(STATE_MAGIC)]) == STATE_MAGIC:
            raise bad("not a gyroalign FMU state")
        digest, _, body = bytes(state[len(STATE_MAGIC):]).partition(b"\n")
        if digest != hashlib.sha256(body).hexdigest().encode():
            raise bad("corrupt state (its SHA-256 does not match)")
        d = _state.loads(body)
        keys = {"version", "guid", "model", "phase", "t0", "t", "k", "stop", "error", "values", "strings", "core"}
        if type(d) is not dict or d.keys() != keys:
            raise bad("not a gyroalign FMU state (fields)")
        if d["version"] != STATE_VERSION:
            raise bad(f"state version {d['version']!r}, this FMU reads version {STATE_VERSION}")
        if (d["model"], d["guid"]) != (self.CORE.__name__, self._guid):
            raise bad(f"a state of {d['model']!r} (GUID {d['guid']!r}); this FMU is {self.CORE.__name__!r} "
                      f"(GUID {self._guid!r})")
        phase, t0, t, k, stop, error = (d[n] for n in ("phase", "t0", "t", "k", "stop", "error"))
        if type(phase) is not int or not INSTANTIATED <= phase <= FAILED:
            raise bad(f"FMI state {phase!r} is not one of {INSTANTIATED}..{FAILED}")
        if not all(type(x) is float and abs(x) <= MAX_TIME for x in (t0, t) + (() if stop is None else (stop,))):
            raise bad(f"times t0={t0!r}, t={t!r}, stop={stop!r}: must be numbers within ±{MAX_TIME!r} s")
        stepped = phase in (STEP_COMPLETE, TERMINATED)
        if type(k) is not int or k < 0 or stepped and k != last_sample(t, t0) \
                or phase in (INSTANTIATED, INITIALISATION) and (k, t) != (0, t0) \
                or stop is not None and t > stop + CLOCK_TOLERANCE * SAMPLE_PERIOD:
            raise bad(f"clock t0={t0!r}, t={t!r}, {k!r} samples, stop={stop!r} does not hold together")
        if (phase == FAILED) != (type(error) is str) or error is not None and type(error) is not str:
            raise bad(f"error message {error!r} does not go with FMI state {phase}")
        strings = d["strings"]
        if type(strings) is not list or not all(type(e) is list and len(e) == 2 and type(e[1]) is str
                                                for e in strings) or [e[0] for e in strings] != list(self._s):
            raise bad("String values: not one for each String variable")
        strings = {r: s for r, s in strings}
        values = self._checked_values(d["values"])
        core = d["core"]
        if (core is None) == stepped:
            raise bad(f"model state {'missing' if core is None else 'present'} in FMI state {phase}")
        if core is not None:
            core = self.CORE.__new__(self.CORE)
            core.__dict__ = self.CORE.checked_state(d["core"], self._parameters(values, strings))
            if not np.array_equal(values[self._out], np.asarray(core.y, dtype=float)):
                raise bad("outputs: not the model's outputs")
        return {"_phase": phase, "_t0": t0, "_t": t, "_k": k, "_stop": stop, "_error": error, "_s": strings,
                "_core": core, "values": values}

    def _checked_values(self, text) -> np.ndarray:
        """The value slots in a state: one float64 per value reference; Integers and Booleans whole,
        outputs finite, _init_error 0 or 1 (Real parameters and inputs may hold anything a host set)."""
        bad = _state.StateError
        try:
            raw = base64.b64decode(text, validate=True) if type(text) is str else b""
        except ValueError:
            raw = b""
        if len(raw) != self._v.nbytes:
            raise bad(f"{len(raw) // 8} values, this FMU has {self._v.size}")
        values = np.frombuffer(raw, dtype=np.float64).copy()
        for r, (x, kind) in enumerate(zip(values.tolist(), self._kind)):
            if kind in ("Integer", "Boolean") and not (math.isfinite(x) and x == int(x)) \
                    or r >= self._out.start and not math.isfinite(x) \
                    or r == self._init_error and x not in (0.0, 1.0):
                raise bad(f"{self._names[r]}={x!r}: not a value this {kind} variable can hold")
        return values

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return state if isinstance(state, bytes) else b""

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        return bytes(state)
