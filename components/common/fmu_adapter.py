"""The one FMU adapter: a pythonfmu ``Fmi2Slave`` driven by a core's ``PORTS``.

Each FMU's slave script subclasses ``CoreSlave`` and sets ``CORE``. Value
references follow the flat port order: parameters, then inputs, then outputs,
every vector/matrix element a scalar ``name[i]`` / ``name[i,j]``, then one
hidden local Integer ``_init_error``. Every Real, Integer and Boolean value
lives in one float64 array ``_v`` indexed by value reference (a String's slot
is unused; Strings live in ``_s``). ``_v`` is never rebound: on linux64 the
FMU's C bridge (gyroalign/packaging/shim/fmi2_bridge.c) reads and writes it in place,
so fmi2Get/Set of numbers never enter Python.

Time is the FMU's own (FMI 2.0 fixed-step model, sample period ``SAMPLE_PERIOD``):
t_k = t_start + k·T. A communication step h of n whole samples (within a few
ulps of the host's clock) runs n core steps with the inputs held; any other h,
or a doStep at a time that is not the FMU's, is an error naming the sample
period. So every host's clock (fmpy's, libcosim's integer nanoseconds, fmusim's
(k+1)·h − k·h) gives the same bits.

Statuses: a parameter out of range makes initialisation fail (fmi2Error, the
message names the parameter, value and range); an input out of range makes
the step fmi2Discard with the state unchanged (the next good input continues);
an output that is not finite is an fmi2Error (never a NaN out). The bridge
calls ``_exit_init`` and ``_step``, which return the status; the stock
pythonfmu binary (win64) calls ``exit_initialization_mode`` (return ignored:
the error is then logged, flagged in ``_init_error`` and every doStep discards)
and ``do_step`` (False = fmi2Discard). Nothing here raises.

This is the only module under components/ that imports pythonfmu; it ships
inside the FMUs only (``gyroalign_components_<name>.common.fmu_adapter``).
"""
from __future__ import annotations

import math
import pickle

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from .core import InputError, ParameterError

_VARIABLE = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
INIT_ERROR = "_init_error"  # hidden local Integer: 1 if the core could not be built from the parameters
_CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input, "output": Fmi2Causality.output}
SAMPLE_PERIOD = 0.01  # s: the period every core is discretised for (the DefaultExperiment's stepSize)
# A host's step may differ from n·T by this share of T. Hosts that add h to their time every step
# (the FMU Compliance Checker) drift: their last step to the stop time is off by 1.7e-13 s after 10 s,
# 3.2e-8 s after 1 h at h = 0.01 (and grows about with the square of the run); 1e-3·T = 10 µs covers
# runs of many hours and is still far from any step that is not a whole number of samples (≥ T/2 off).
CLOCK_TOLERANCE = 1e-3
OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3  # fmi2Status values returned to the bridge
# the bridge's table: one byte per value reference, type | causality << 2
TYPE_CODE = {"Real": 0, "Integer": 1, "Boolean": 2, "String": 3}
CAUSALITY_CODE = {"parameter": 0, "input": 1, "output": 2, "local": 3}


def variability(port) -> str:
    """FMI variability of a port: fixed parameters, discrete Integer/Boolean, continuous Real."""
    if port.causality == "parameter":
        return "fixed"
    return "discrete" if port.type in ("Integer", "Boolean") else "continuous"


def _cast(kind: str, value):
    """A scalar of FMI type ``kind`` as the pythonfmu variable declaration expects it."""
    return {"Real": float, "Integer": int, "Boolean": bool, "String": str}[kind](value)


def _unused(*_):
    """The pythonfmu getter and setter of every variable: never called (get_*/set_* use ``_v``);
    unlike pythonfmu's default ones they keep no reference to the slave, so an instance is
    freed as soon as the host frees it (no reference cycle waiting for the garbage collector)."""


def samples(t: float, h: float, t_now: float, period: float = SAMPLE_PERIOD) -> int | str:
    """Whole samples in the communication step [t, t + h], or the reason it is not one:
    h = n·T within CLOCK_TOLERANCE·T, n ≥ 1, and t the FMU's time t_now to within half a sample."""
    if not (math.isfinite(t) and math.isfinite(h)) or h <= 0.0:
        return f"communication step size h={h!r} at t={t!r}: must be a positive multiple of the sample period " \
               f"T={period!r} s"
    n = round(h / period)
    if n < 1 or abs(h - n * period) > CLOCK_TOLERANCE * period:
        near = f"the nearest whole number of samples is {n} × T = {n * period!r} s" if n >= 1 else \
            "less than one sample"
        return f"communication step size h={h!r}: not a whole number of the sample period T={period!r} s " \
               f"({near})"
    if abs(t - t_now) > 0.5 * period:
        return f"doStep at t={t!r}, but the FMU is at t={t_now!r} (steps must be contiguous, sample period " \
               f"T={period!r} s)"
    return n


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
                var = _VARIABLE[p.type](
                    name,
                    causality=_CAUSALITY[p.causality],
                    variability=Fmi2Variability[variability(p)],
                    description=desc,
                    start=None if p.causality == "output" else _cast(p.type, start),
                    getter=_unused, setter=_unused,  # values live in _v (no reference cycle to self)
                )
                self.register_variable(var, nested=False)
                if p.type == "String":
                    self._s[len(values)] = str(start)
                values.append(0.0 if p.type == "String" else float(start))
                kinds.append(p.type)
                codes.append(TYPE_CODE[p.type] | CAUSALITY_CODE[p.causality] << 2)
        n_par = sum(p.size for p, _ in self._params)
        n_in = sum(p.size for p in ordered if p.causality == "input")
        self._in = slice(n_par, n_par + n_in)
        self._out = slice(n_par + n_in, len(values))
        self._init_error = len(values)  # value reference of INIT_ERROR
        flag = Integer(INIT_ERROR, causality=Fmi2Causality.local, variability=Fmi2Variability.discrete,
                       description="1 if the core could not be built from the parameters (see the log)",
                       getter=_unused, setter=_unused)
        self.register_variable(flag, nested=False)
        values.append(0.0)
        kinds.append("Integer")
        codes.append(TYPE_CODE["Integer"] | CAUSALITY_CODE["local"] << 2)
        self._v = np.array(values, dtype=np.float64)  # never rebound (the bridge holds its buffer)
        self._kind = kinds
        self._table = bytes(codes)  # read by the bridge
        self._names = [v.name for v in self.vars.values()]  # read by the bridge
        self._core = None  # constructed when leaving initialisation mode
        self._error = None  # message of an unrecoverable error (invalid parameter, failed step)
        self._t0, self._k = 0.0, 0  # start time and samples done: t = t0 + k·T

    # -- life cycle --------------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        self._t0 = float(start_time)

    def _exit_init(self) -> int:
        """Construct the core from the parameter values; outputs := core.y at t = t_start."""
        kw = {}
        for p, vr0 in self._params:
            if p.type == "String":
                kw[p.name] = self._s[vr0]
                continue
            vals = self._v[vr0:vr0 + p.size]  # an Integer or Boolean as stored: the core checks whole / 0 or 1
            kw[p.name] = vals.reshape(p.shape).copy() if p.shape else float(vals[0])
        try:
            self._core = self.CORE(**kw)
            self._k = 0
            self._error, self._v[self._init_error] = None, 0.0
            return self._publish(self._core.y, "initialisation")
        except ParameterError as e:
            return self._fail_init(f"{self.instance_name}: {e}")
        except Exception as e:  # noqa: BLE001 - never let an exception reach the C side
            return self._fail_init(f"{self.instance_name}: initialisation failed: {type(e).__name__}: {e}")

    def exit_initialization_mode(self):
        self._exit_init()

    def _step(self, current_time: float, step_size: float) -> int:
        """One communication step of n samples: u (held) -> n × core.step -> y. The common case, one
        sample at exactly the FMU's own time, skips the clock check (``samples`` would return 1)."""
        core, T = self._core, SAMPLE_PERIOD
        if core is None:
            self.log(self._error or f"{self.instance_name}: doStep before initialisation", Fmi2Status.error)
            return ERROR
        t = self._t0 + self._k * T
        n = 1 if step_size == T and current_time == t else samples(current_time, step_size, t, T)
        if n.__class__ is str:
            self.log(f"{self.instance_name}: {n}", Fmi2Status.error)
            return ERROR
        u = self._v[self._in].tolist()
        k0, state = self._k, core.get_state() if n > 1 else None  # n samples are one step: all or none
        try:
            for _ in range(n):
                y = core.step(self._t0 + self._k * T, T, u)
                self._k += 1
        except InputError as e:  # raised before the core changed (the Core contract)
            if state is not None:
                core.set_state(state)
            self._k = k0
            self.log(f"{self.instance_name}: t={current_time!r}: {e}", Fmi2Status.discard)
            return DISCARD
        except Exception as e:  # noqa: BLE001
            return self._fail(f"{self.instance_name}: t={current_time!r}: step failed: {type(e).__name__}: {e}")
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
        self._error, self._core = msg, None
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
            elif r >= self._out.start:
                var = self.vars[r]
                self.log(f"{self.instance_name}: {var.causality.name} {var.name} cannot be set", Fmi2Status.error)
            elif r < self._in.start and self._core is not None:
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

    # -- FMU state: the whole core state plus the variable values ----------------
    def _get_fmu_state(self):
        try:
            core = None if self._core is None else self._core.get_state()
            return pickle.dumps((self._v.tobytes(), dict(self._s), self._k, core, self._error),
                                protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as e:  # noqa: BLE001
            self.log(f"{self.instance_name}: getFMUstate failed: {type(e).__name__}: {e}", Fmi2Status.error)
            return b""

    def _set_fmu_state(self, state) -> int:
        try:
            values, strings, k, core, error = pickle.loads(state)
            if core is None:
                self._core = None
            else:
                self._core = self.CORE.__new__(self.CORE)
                self._core.set_state(core)
            self._v[:] = np.frombuffer(values, dtype=np.float64)
            self._s, self._k, self._error = dict(strings), k, error
            return OK
        except Exception as e:  # noqa: BLE001
            self.log(f"{self.instance_name}: setFMUstate failed: {type(e).__name__}: {e}", Fmi2Status.error)
            return ERROR

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return state if isinstance(state, bytes) else b""

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        return bytes(state)
