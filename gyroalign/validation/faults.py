"""Fault injection: every bad value a parameter file or a host can give, generated from PORTS.

Cases per FMU (each in a fresh instance, through fmpy, one worker process per FMU):

- parameter: every scalar parameter × {NaN, ±Inf, 0, −1, 1e308, min, max, just below min, just
  above max} (Booleans × {2, −1}; choices × {every item, 0, n + 1, ±2³¹}; Strings ×
  {'%s%s%s%n', 'no such value'}). Expected: fmi2Error from fmi2ExitInitializationMode naming the
  variable when the value is outside the port's range; a value inside it initialises (or fails a
  derived condition with a message naming it) and then runs RISE_STEPS steps on the reference
  inputs, past the rise of ``running``, every step OK and every output finite. The values inside
  the range run again in every other mode of the component (``variants``: each other item of
  each choice, the other value of each Boolean switch: the bias filters, the compensation modes).
- input: every input element × {NaN, ±Inf, 1e308, just outside its range}, set at step
  BAD_STEP (after the rise of ``running``) of a run driven by the component's reference inputs,
  with ``discard_bad_input`` true, in the reference's mode and in every other. Expected: fmi2Discard
  naming the input; then the good input of that step again: the rest of the run equals the
  undisturbed run of that mode bit for bit. (By default a bad input is an fmi2Error: a state case.)
- state: the FMI 2.0 state machine (set a fixed parameter after initialisation, set an output,
  doStep after fmi2Terminate, doStep before initialisation, h = 0, h < 0, h beyond the largest
  step, a step past the stop time, a bad input without ``discard_bad_input`` (fmi2Error), h = 2T
  equal to two steps of T) and FMU states (a serialised round trip repeats a step bit for bit; a
  state with one byte flipped or a pickle for its payload is refused, the run unchanged); a reset
  then the same run again, two instances interleaved and two on two threads (each the undisturbed
  run bit for bit); instantiation with a wrong GUID, a missing resources folder or as Model
  Exchange; a value reference out of range or of another type, a NULL value array; a 1 MB String
  (its message stays short).

Every case also checks that no output is ever NaN or infinite. ``python -m gyroalign faults``
writes the table (results/faults.md).
"""
from __future__ import annotations

import json
import math
import pickle
import subprocess
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from gyroalign import progress, system
from gyroalign.validation import validate
from gyroalign_components.common.fmu_adapter import DISCARD_BAD_INPUT

STEPS = 20  # steps of a state case's run
RISE_STEPS = 550  # steps of a parameter or input case: 0.5 s past the rise of running at t_rest = 5 s
BAD_STEP = 510  # the step whose input is bad: 0.1 s after the rise
MESSAGE_LIMIT = 4096  # characters: a message about a huge value stays this short
STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


@dataclass
class Case:
    component: str
    kind: str  # parameter | input | state
    variable: str  # FMI name (or the state-machine case)
    value: object  # the value set (as JSON: a float, int or str; non-finite floats as text)
    expect: str  # error | discard | ok | ok-or-named-error
    status: str = ""
    message: str = ""
    finite: bool = True
    recovered: bool | None = None  # input cases: the run after the bad input equals the undisturbed one
    variant: str = ""  # the mode the case runs in: "" (the reference's) or "<parameter>=<value>" (``variants``)

    @property
    def passed(self) -> bool:
        named = self.variable.split("[")[0] in self.message or self.kind == "state"
        if self.expect == "error":
            ok = self.status == "Error" and named
        elif self.expect == "discard":
            ok = self.status == "Discard" and named and self.recovered is True
        elif self.expect == "ok":
            ok = self.status == "OK"
        else:  # a valid value: initialises, or a derived condition names the variable
            ok = self.status == "OK" or (self.status == "Error" and named)
        return ok and self.finite


def _encode(x):
    return repr(x) if isinstance(x, float) and not math.isfinite(x) else x


def _decode(x):
    return float(x) if x in ("nan", "inf", "-inf") else x


def _beyond(p, i: int, values: list) -> list:
    """``values`` and, for each bound of element ``i`` of port ``p``, the float just beyond it."""
    lo, hi = p.bounds(i)
    return values + ([] if lo is None else [math.nextafter(float(lo), -math.inf)]) + \
        ([] if hi is None else [math.nextafter(float(hi), math.inf)])


def _elements(name: str, causality: str):
    """(port, element index, FMI name) of every element of component ``name``'s ports of ``causality``."""
    for p in system.core_class(name).PORTS:
        if p.causality == causality:
            for i, n in enumerate(p.scalar_names()):
                yield p, i, n


def parameter_cases(name: str) -> list[Case]:
    """The parameter cases of component ``name``, from its PORTS."""
    out = []
    for p, i, n in _elements(name, "parameter"):
        if p.type == "Boolean":
            out += [Case(name, "parameter", n, v, "error") for v in (2, -1)]
            continue
        if p.type == "String":
            out += [Case(name, "parameter", n, v, "ok-or-named-error") for v in ("%s%s%s%n", "no such value")]
            continue
        if p.type == "Enumeration":
            items = range(1, len(p.choices) + 1)
            out += [Case(name, "parameter", n, v, "ok-or-named-error" if v in items else "error")
                    for v in (-2**31, -1, 0, *items, len(items) + 1, 2**31 - 1)]
            continue
        lo, hi = p.bounds(i)
        values = _beyond(p, i, [math.nan, math.inf, -math.inf, 0.0, -1.0, 1e308]
                         + [float(b) for b in (lo, hi) if b is not None])
        if p.type == "Integer":
            values = [v for v in values if math.isfinite(v)]
            values = sorted({int(math.floor(v)) if v != 1e308 else 2**31 - 1 for v in values}
                            | ({int(lo) - 1} if lo is not None else set()) | ({int(hi) + 1} if hi is not None
                                                                               else set()))
            values = [v for v in values if -2**31 <= v < 2**31]
        for v in values:
            expect = "ok-or-named-error" if p.contains(v, i) else "error"
            out.append(Case(name, "parameter", n, _encode(float(v) if p.type == "Real" else v), expect))
    return list({(c.variable, repr(c.value)): c for c in out}.values())  # a bound may also be 0 or -1


def variants(name: str) -> list[str]:
    """The component's other modes, one change each from the reference's parameters: every other
    item of each choice, the other value of each Boolean parameter ("<parameter>=<value>"); a mode
    the core refuses with the reference's other parameters (e.g. scenario=csv without a file) is
    left out."""
    from gyroalign_components.common.core import ParameterError

    cls, ref = system.core_class(name), validate.reference_params(name)
    out = []
    for p in cls.PORTS:
        base = ref.get(p.name, p.start)
        others = [c for c in p.choices if c != base] if p.type == "Enumeration" else \
            [not base] if p.type == "Boolean" and p.causality == "parameter" else []
        for v in others:
            try:
                cls(**{**ref, p.name: v})
            except ParameterError:
                continue
            out.append(f"{p.name}={str(v).lower() if isinstance(v, bool) else v}")
    return out


def variant_params(name: str, variant: str) -> dict:
    """The FMI values (``{FMI name: value}``) that put component ``name`` in mode ``variant``."""
    if not variant:
        return {}
    port, _, text = variant.partition("=")
    p = next(p for p in system.core_class(name).PORTS if p.name == port)
    value = text == "true" if p.type == "Boolean" else text
    return validate.scalar_params(name, {port: value})


def variant_cases(name: str) -> list[Case]:
    """The parameter cases inside their ranges, in every other mode of the component (not the
    mode's own parameter)."""
    inside = [c for c in parameter_cases(name) if c.expect != "error"]
    return [Case(name, "parameter", c.variable, c.value, c.expect, variant=v) for v in variants(name)
            for c in inside if c.variable.split("[")[0] != v.partition("=")[0]]


def input_cases(name: str) -> list[Case]:
    """The input cases of component ``name``: every element beyond its range and non-finite."""
    out = []
    for p, i, n in _elements(name, "input"):
        if p.type == "Boolean":
            out += [Case(name, "input", n, v, "discard") for v in (2, -1, 7)]
            continue
        values = _beyond(p, i, [math.nan, math.inf, -math.inf, 1e308])
        out += [Case(name, "input", n, _encode(float(v)), "discard") for v in values]
    return out + [Case(name, "input", c.variable, c.value, c.expect, variant=v) for v in variants(name) for c in out]


STATE_CASES = ("set fixed parameter after init", "set output", "doStep after terminate", "doStep before init",
               "h = 0", "h < 0", "h = 1e9 s", "step past stopTime", "bad input by default",
               "FMU state: a corrupt byte", "FMU state: a pickle", "h = 2 T equals two steps",
               "FMU state: serialised round trip", "reset, then the same run", "two instances interleaved",
               "two instances on two threads", "instantiate: wrong GUID", "instantiate: no resources folder",
               "instantiate: as Model Exchange", "value reference out of range", "value reference of another type",
               "NULL value array", "a 1 MB String")


OK_STATE_CASES = ("h = 2 T equals two steps", "FMU state: serialised round trip", "reset, then the same run",
                  "two instances interleaved", "two instances on two threads")


def state_cases(name: str) -> list[Case]:
    cls = system.core_class(name)
    wanted = {"bad input by default": bool(cls.input_names()),
              "a 1 MB String": any(p.type == "String" for p in cls.PORTS)}
    return [Case(name, "state", c, None, "ok" if c in OK_STATE_CASES else "error") for c in STATE_CASES
            if wanted.get(c, True)]


def cases(name: str) -> list[Case]:
    return parameter_cases(name) + variant_cases(name) + input_cases(name) + state_cases(name)


# -- running (in a worker process: fmpy raises on an error status, so each call is checked) --------------
class _Run:
    """One FMU instance in fmpy with the reference's parameters and inputs, collecting messages."""

    def __init__(self, fmu: Path, name: str, unzip_dir: Path):
        self.name, self.cls = name, system.core_class(name)
        self.ref = validate.read_reference(validate.reference_path(name), self.cls)
        self.messages: list[tuple[int, str]] = []
        self.runner = validate.FmuRunner(fmu, logger=self._log, unzip_dir=unzip_dir)
        self.ins, self.outs = self.runner.groups(self.cls.input_names()), self.runner.groups(self.cls.output_names())

    def _log(self, env, instance, status, category, message):
        self.messages.append((status, message.decode(errors="replace").replace("%%", "%")))  # escaped as a format

    def call(self, f, *args) -> str:
        from fmpy.fmi1 import FMICallException

        try:
            f(*args)
            return "OK"
        except FMICallException as e:
            return STATUS[e.status]

    def message(self) -> str:
        worst = [m for s, m in self.messages if s >= 1]
        return worst[-1] if worst else ""

    def init(self, extra: dict | None = None, steps: int = STEPS) -> str:
        """Initialise with the reference's parameters and ``extra``, for a run of ``steps`` steps."""
        fmu = self.runner.fmu
        params = {**validate.scalar_params(self.name, validate.reference_params(self.name)), **(extra or {})}
        s = self.call(fmu.setupExperiment, None, 0.0, steps * system.DT)
        s = s if s != "OK" else self.call(fmu.enterInitializationMode)
        if s == "OK":
            for n, x in params.items():
                v = self.runner.vars[n]
                s = self.call(getattr(fmu, f"set{v.type}"), [v.valueReference], [x])
                if s != "OK":
                    return s
            s = self.call(fmu.exitInitializationMode)
        return s

    def outputs(self) -> np.ndarray:
        y = np.empty(len(self.cls.output_names()))
        self.runner.get(self.outs, y)
        return y

    def step(self, k: int, u=None, h: float | None = None) -> str:
        s = self.call(self.runner.set, self.ins, self.ref.u[k] if u is None else u)
        return s if s != "OK" else self.call(self.runner.fmu.doStep, k * system.DT, system.DT if h is None else h)

    def free(self):
        self.runner.fmu.freeInstance()


def _undisturbed(fmu, name, unzip, variant: str = "", steps: int = STEPS) -> np.ndarray:
    """The outputs of ``steps`` steps on the reference inputs in mode ``variant``."""
    r = _Run(fmu, name, unzip)
    r.init({**variant_params(name, variant), DISCARD_BAD_INPUT: True}, steps)
    y = []
    for k in range(steps):
        r.step(k)
        y.append(r.outputs())
    r.free()
    return np.array(y)


def run_case(c: Case, fmu: Path, unzip: Path, clean) -> Case:
    """Run one case in a fresh instance and fill in its outcome; ``clean(variant, steps)``: the
    undisturbed run."""
    r = _Run(fmu, c.component, unzip)
    value = _decode(c.value)
    try:
        if c.kind == "parameter":
            c.status = r.init({**variant_params(c.component, c.variant), c.variable: value}, RISE_STEPS)
            for k in range(RISE_STEPS if c.status == "OK" else 0):
                c.status = r.step(k)
                if c.status != "OK":
                    break
                c.finite = c.finite and bool(np.isfinite(r.outputs()).all())
        elif c.kind == "input":
            r.init({**variant_params(c.component, c.variant), DISCARD_BAD_INPUT: True}, RISE_STEPS)
            ys = []
            for k in range(RISE_STEPS):
                if k == BAD_STEP:  # the good row, then the bad element as the host would set it (raw)
                    r.runner.set(r.ins, r.ref.u[k])
                    v = r.runner.vars[c.variable]
                    getattr(r.runner.fmu, f"set{v.type}")([v.valueReference], [value])
                    c.status = r.call(r.runner.fmu.doStep, k * system.DT, system.DT)
                    c.finite = bool(np.isfinite(r.outputs()).all())
                r.step(k)
                ys.append(r.outputs())
            c.recovered = bool(np.array_equal(np.array(ys), clean(c.variant, RISE_STEPS)))
            c.finite = c.finite and bool(np.isfinite(ys).all())
        else:
            c.status = _state_case(r, c.variable, clean("", STEPS))
        c.message = r.message() if c.status != "OK" else ""
    finally:
        r.free()
    return c


def _state_case(r: _Run, case: str, clean: np.ndarray) -> str:
    fmu = r.runner.fmu
    if case == "doStep before init":
        r.call(fmu.setupExperiment, None, 0.0)
        return r.step(0)
    r.init()
    if case == "set fixed parameter after init":
        p = next(p for p in r.cls.PORTS if p.causality == "parameter" and p.type == "Real")
        return r.call(fmu.setReal, [r.runner.vars[p.scalar_names()[0]].valueReference], [1.0])
    if case == "set output":
        n = r.cls.output_names()[0]
        v = r.runner.vars[n]
        return r.call(getattr(fmu, f"set{v.type}"), [v.valueReference], [1 if v.type != "Real" else 1.0])
    if case == "doStep after terminate":
        r.step(0)
        r.call(fmu.terminate)
        return r.step(1)
    h = {"h = 0": 0.0, "h < 0": -system.DT, "h = 1e9 s": 1e9}.get(case)
    if h is not None:
        return r.step(0, h=h)
    if case == "step past stopTime":
        return r.step(0, h=(STEPS + 1) * system.DT)  # the stop time is STEPS steps
    if case.startswith("FMU state"):
        return _fmu_state_case(r, case, clean)
    if case == "bad input by default":
        u = r.ref.u[0].copy()
        u[0] = math.nan
        return r.step(0, u=u)
    if case in _MORE_STATE_CASES:
        try:
            return _MORE_STATE_CASES[case](r, clean)
        except RuntimeError as e:  # a step of a run that should have gone through
            return str(e)
    # h = 2 T: one communication step of two samples equals two steps of one (inputs held)
    s0 = r.step(0)
    r.runner.set(r.ins, r.ref.u[1])
    s1 = r.call(fmu.doStep, system.DT, 2 * system.DT)
    y = r.outputs()
    q = _Run(Path(r.runner.fmu.unzipDirectory), r.name, Path(r.runner.fmu.unzipDirectory))
    try:
        q.init()
        q.step(0)
        q.step(1)
        q.step(2, u=r.ref.u[1])
        same = np.array_equal(y, q.outputs())
    finally:
        q.free()
    return "OK" if (s0, s1, same) == ("OK", "OK", True) else f"two samples differ from 2 steps ({s0}, {s1})"


def _fmu_state_case(r: _Run, case: str, clean: np.ndarray) -> str:
    """A state taken after step 0, serialised: set back after step 1 it repeats step 1 bit for bit;
    with one byte flipped (or a pickle for its payload) it is refused and the run goes on as the
    undisturbed one (the status of the refusal, else what differed)."""
    fmu = r.runner.fmu
    r.step(0)
    blob = bytes(fmu.serializeFMUstate(fmu.getFMUstate()))
    r.step(1)
    if case == "FMU state: serialised round trip":
        s = r.call(fmu.setFMUstate, fmu.deSerializeFMUstate(blob))
        r.step(1)
        return s if s != "OK" or np.array_equal(r.outputs(), clean[1]) else "repeated step differs"
    bad = bytearray(blob)
    if case == "FMU state: a corrupt byte":
        bad[len(bad) // 2] ^= 0x04
    else:
        bad[4:] = pickle.dumps({"not": "a state"})  # after the bridge's 4-byte header ("GAFS")
    s = r.call(fmu.setFMUstate, fmu.deSerializeFMUstate(bytes(bad)))
    r.step(2)
    return s if np.array_equal(r.outputs(), clean[2]) else f"{s}, and the run changed"


def _run_of(r: _Run, steps: int = STEPS) -> np.ndarray:
    """The outputs of ``steps`` steps of an initialised instance on the reference inputs."""
    y = []
    for k in range(steps):
        s = r.step(k)
        if s != "OK":
            raise RuntimeError(f"step {k}: {s}: {r.message()}")
        y.append(r.outputs())
    return np.array(y)


def _same_as(clean: np.ndarray, *runs: np.ndarray) -> str:
    return "OK" if all(np.array_equal(y, clean) for y in runs) else "a run differs from the undisturbed one"


def _reset(r: _Run, clean) -> str:
    _run_of(r, STEPS // 2)
    s = r.call(r.runner.fmu.reset)
    s = s if s != "OK" else r.init()
    return s if s != "OK" else _same_as(clean, _run_of(r))


def _second(r: _Run) -> _Run:
    q = _Run(Path(r.runner.fmu.unzipDirectory), r.name, Path(r.runner.fmu.unzipDirectory))
    q.init()
    return q


def _interleaved(r: _Run, clean) -> str:
    q = _second(r)
    try:
        ys = [], []
        for k in range(STEPS):
            for run, y in zip((r, q), ys):
                run.step(k)
                y.append(run.outputs())
        return _same_as(clean, *map(np.array, ys))
    finally:
        q.free()


def _threads(r: _Run, clean) -> str:
    import concurrent.futures

    q = _second(r)
    try:
        with concurrent.futures.ThreadPoolExecutor(2) as pool:
            return _same_as(clean, *pool.map(_run_of, (r, q)))
    finally:
        q.free()


def _instantiate(r: _Run, guid: str | None = None, resources: str | None = None, fmu_type: int = 1) -> str:
    """fmi2Instantiate of a second instance with one argument changed: Error if it returns NULL."""
    from ctypes import byref

    f, md = r.runner.fmu, r.runner.md
    uri = (Path(f.unzipDirectory) / "resources").as_uri() if resources is None else resources
    c = f.fmi2Instantiate(b"second", fmu_type, (guid or md.guid).encode(), uri.encode(), byref(r.runner._cb),
                          0, 1)
    if not c:
        return "Error"
    f.fmi2FreeInstance(c)
    return "OK"


def _wrong_vr(r: _Run, clean, other_type: bool) -> str:
    vars_ = r.runner.md.modelVariables
    vr = next(v.valueReference for v in vars_ if v.type != "Real") if other_type else len(vars_) + 1000
    return r.call(r.runner.fmu.getReal, [vr])


def _null_array(r: _Run, clean) -> str:
    from fmpy.fmi2 import fmi2ValueReference

    f = r.runner.fmu
    vr = (fmi2ValueReference * 1)(r.runner.vars[r.cls.output_names()[0]].valueReference)
    return r.call(f.fmi2GetReal, f.component, vr, 1, None)


def _huge_string(r: _Run, clean) -> str:
    """A 1 MB String where the core reads it at initialisation: a named error, its message short."""
    f = r.runner.fmu
    f.reset()
    r.messages.clear()
    p = next(p for p in r.cls.PORTS if p.type == "String")
    r.call(f.setupExperiment, None, 0.0, STEPS * system.DT)
    r.call(f.enterInitializationMode)
    if p.name == "csv_path":  # read only in the csv scenario
        v = r.runner.vars["scenario"]
        f.setInteger([v.valueReference], [system.core_class(r.name).PORTS[0].item("csv")])
    f.setString([r.runner.vars[p.name].valueReference], ["x" * 1_000_000])
    s = r.call(f.exitInitializationMode)
    longest = max((len(m) for _, m in r.messages), default=0)
    return s if longest <= MESSAGE_LIMIT else f"{s}, but a message of {longest} characters"


_MORE_STATE_CASES = {
    "reset, then the same run": _reset,
    "two instances interleaved": _interleaved,
    "two instances on two threads": _threads,
    "instantiate: wrong GUID": lambda r, clean: _instantiate(r, guid="{00000000-0000-0000-0000-000000000000}"),
    "instantiate: no resources folder": lambda r, clean: _instantiate(r, resources="file:///no/such/folder/"),
    "instantiate: as Model Exchange": lambda r, clean: _instantiate(r, fmu_type=0),
    "value reference out of range": lambda r, clean: _wrong_vr(r, clean, False),
    "value reference of another type": lambda r, clean: _wrong_vr(r, clean, True),
    "NULL value array": _null_array,
    "a 1 MB String": _huge_string,
}


def worker(name: str, fmu: str, out: str) -> None:
    """Run every case of component ``name`` on ``fmu``; the rows as JSON to ``out``."""
    from fmpy import extract

    unzip = Path(extract(fmu))
    runs: dict = {}

    def clean(variant: str, steps: int) -> np.ndarray:
        if (variant, steps) not in runs:
            runs[(variant, steps)] = _undisturbed(Path(fmu), name, unzip, variant, steps)
        return runs[(variant, steps)]

    rows = [asdict(run_case(c, Path(fmu), unzip, clean)) for c in cases(name)]
    Path(out).write_text(json.dumps(rows))


def run(fmu_dir: Path, names=None, work: Path | None = None, report=print) -> list[Case]:
    """Every case of every component (default: all five), one worker process per FMU, in parallel,
    on a private copy of each FMU (rebuilt first if it is stale or missing, as validate does)."""
    import shutil
    import tempfile

    names = list(names or system.COMPONENTS)
    with tempfile.TemporaryDirectory(dir=work) as tmp:
        jobs = {}
        for n in names:
            out = Path(tmp) / f"{n}.json"
            fmu = Path(tmp) / f"{system.COMPONENTS[n]}.fmu"
            shutil.copy2(validate.ensure_current(Path(fmu_dir) / fmu.name, n, report), fmu)
            code = f"from gyroalign.validation.faults import worker; worker({n!r}, {str(fmu)!r}, {str(out)!r})"
            jobs[n] = (subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True), out)
        rows = []
        for n, (proc, out) in progress.bar(jobs.items(), total=len(jobs), desc="faults", unit="component"):
            _, err = proc.communicate()
            if proc.returncode != 0 or not out.exists():
                rows.append(Case(n, "worker", "(process)", None, "ok", status=f"exit {proc.returncode}",
                                 message=err.strip().splitlines()[-1] if err.strip() else ""))
                continue
            rows += [Case(**r) for r in json.loads(out.read_text())]
    return rows


def report(rows: list[Case]) -> str:
    """results/faults.md: a summary per FMU and kind, then every case that failed (or all of them)."""
    lines = ["# Fault injection", "",
             "Written by `python -m gyroalign faults` (gyroalign/validation/faults.py): every parameter and input of "
             "every",
             "FMU from its port declaration, the FMI state machine, step sizes, stopTime and FMU states; each",
             "case in a fresh instance through fmpy. A case passes when a bad value gets the expected status",
             "(parameter: fmi2Error at initialisation; input, with discard_bad_input: fmi2Discard, then the run",
             "continues bit for bit as if the bad input had never come; by default fmi2Error), the message names",
             "the variable, and no output is ever NaN or infinite. A value inside its range (min and max included)",
             "initialises and runs 5.5 s on the reference inputs, past the rise of `running`, in the reference's",
             "mode and in every other (each choice's other items, each Boolean switch flipped). State cases also",
             "cover reset, two instances (interleaved, on two threads), instantiation arguments, value references,",
             "NULL arrays and a 1 MB String.", "",
             "| FMU | kind | cases | passed | silently accepted | NaN/Inf out | unnamed messages | not recovered |",
             "|---|---|---|---|---|---|---|---|"]
    for n in dict.fromkeys(r.component for r in rows):
        for kind in ("parameter", "input", "state", "worker"):
            rs = [r for r in rows if r.component == n and r.kind == kind]
            if not rs:
                continue
            silent = sum(r.expect in ("error", "discard") and r.status == "OK" for r in rs)
            nan = sum(not r.finite for r in rs)
            unnamed = sum(r.status not in ("OK", "") and r.kind != "state"
                          and r.variable.split("[")[0] not in r.message for r in rs)
            lost = sum(r.recovered is False for r in rs)
            lines.append(f"| {system.COMPONENTS.get(n, n)} | {kind} | {len(rs)} | {sum(r.passed for r in rs)} | "
                         f"{silent} | {nan} | {unnamed} | {lost} |")
    bad = [r for r in rows if not r.passed]
    lines += ["", f"## Cases that did not pass: {len(bad)}", ""]
    if bad:
        lines += ["| FMU | kind | variable | value | expected | status | finite | recovered | message |",
                  "|---|---|---|---|---|---|---|---|---|"]
        lines += [f"| {r.component} | {r.kind} | `{r.variable}` | `{r.value}` | {r.expect} | {r.status} | {r.finite} "
                  f"| {r.recovered} | {r.message[:160].replace('|', '/')} |" for r in bad]
    lines += ["", "## Sample messages", ""]
    for n in dict.fromkeys(r.component for r in rows):
        for kind in ("parameter", "input", "state"):
            r = next((r for r in rows if r.component == n and r.kind == kind and r.message), None)
            if r:
                lines.append(f"- {system.COMPONENTS[n]}, `{r.variable}` = `{r.value}`: {r.status}: {r.message[:200]}")
    return "\n".join(lines) + "\n"
