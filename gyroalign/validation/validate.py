"""Component-wise validation: each FMU alone, driven by recorded inputs, against
its reference results ``components/<name>/reference_<experiment>.csv.gz``.

Each component has one reference per experiment in ``REFERENCE_EXPERIMENTS``
(``components/<name>/reference_<experiment>.csv.gz``, 60 s: long enough for every
stage to act — both dynamic compensations with nonzero estimates, the fuzzy
weighting away from its floor, the transmissions ringing). A reference holds one
row per communication point t_k = k·dt: ``time``, the component's inputs u_k
(FMI names; held over [t_k, t_k+1]; the last row is not used) and its outputs
y(t_k) (row 0: after initialisation), written with 17 significant digits so
every double round-trips exactly (gzip, no timestamp, no file name: the same bytes for the
same numbers). The inputs are recorded from the monolithic chain
(``gyroalign.cosim.chain.run_chain``), i.e. what the upstream cores feed the
component; the FMU gets that experiment's parameter values too.

"Validated" means: every output of the FMU, run alone on this machine, is identical to its reference or
within that signal's stated tolerance (``ULPS``: what the last bits of another CPU's and math library's
kernels can accumulate), never further. References can be recorded on any machine: two machines'
recordings are within tolerance of each other. Within one machine the claims stay bit for bit (FMU
against core, co-simulation against chain, C hosts against fmpy).
"""
from __future__ import annotations

import csv
import gzip
import shlex
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gyroalign import experiments, paths, ssv, system
from gyroalign.cosim import chain
from gyroalign.files import atomic_write, replacing

COMPONENTS_DIR = paths.components_dir()
REFERENCE_STOP_TIME = 60.0  # s
REFERENCE_EXPERIMENTS = ("pitch_sin", "multisine")
REFERENCE_EXPERIMENT = REFERENCE_EXPERIMENTS[0]  # the one the README plots and the host tests replay


def reference_params(name: str, experiment: str = REFERENCE_EXPERIMENT) -> dict:
    """The reference experiment's parameter values of component ``name`` (port names)."""
    return experiments.get(experiment).params.get(name, {})


def scalar_params(name: str, params: dict) -> dict:
    """{port: value} of component ``name`` -> {FMI scalar name: value} (ssv.scalar_parameters)."""
    return {n: x for _, n, x in ssv.scalar_parameters(name, params)}


def reference_path(name: str, experiment: str = REFERENCE_EXPERIMENT) -> Path:
    return COMPONENTS_DIR / name / f"reference_{experiment}.csv.gz"


# -- recording -----------------------------------------------------------------------
def record_references(names=None, stop_time: float = REFERENCE_STOP_TIME, dt: float = system.DT) -> list[Path]:
    """Rerun the chain and rewrite the references of ``names`` (default: all) for every reference
    experiment, and the README plots."""
    names = list(names or system.COMPONENTS)
    paths = []
    for experiment in REFERENCE_EXPERIMENTS:
        rec = chain.run_chain(experiments.get(experiment).params, stop_time=stop_time, dt=dt)
        for name in names:
            cls = system.core_class(name)
            y = np.column_stack([rec[f"{name}.{s}"] for s in cls.output_names()])
            write_reference(reference_path(name, experiment), rec["time"], cls.input_names(),
                            chain.chain_inputs(rec, name), cls.output_names(), y)
            paths.append(reference_path(name, experiment))
    return paths + [plot_reference(name) for name in names]


def reference_plot_path(name: str) -> Path:
    return reference_path(name).with_name("reference.png")


def plot_reference(name: str) -> Path:
    """Write components/<name>/reference.png from its reference CSV (the README shows it)."""
    from gyroalign.thesis import plots

    path = reference_plot_path(name)
    atomic_write(path, plots.plot_reference(name, read_reference(reference_path(name), system.core_class(name))))
    return path


def write_reference(path: Path, time, in_names, u, out_names, y) -> None:
    data = np.column_stack([time, u, y]) if len(in_names) else np.column_stack([time, y])
    header = ",".join(["time", *in_names, *out_names])
    with replacing(path) as tmp, open(tmp, "wb") as raw, \
            gzip.GzipFile(filename="", fileobj=raw, mode="wb", mtime=0) as f:  # no name, no time in the header
        np.savetxt(f, data, fmt="%.17g", delimiter=",", header=header, comments="")


@dataclass
class Reference:
    time: np.ndarray
    u: np.ndarray  # (rows, inputs)
    y: np.ndarray  # (rows, outputs)
    input_names: list
    output_names: list


def read_reference(path: Path, core_class) -> Reference:
    """Read a reference CSV; its columns must be exactly time, the core's inputs, its outputs."""
    with gzip.open(path, "rt", newline="") as f:
        header = next(csv.reader(f))
    ins, outs = core_class.input_names(), core_class.output_names()
    if header != ["time", *ins, *outs]:
        raise ValueError(f"{path}: columns {header} do not match time + inputs + outputs of {core_class.__name__}")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return Reference(data[:, 0], data[:, 1 : 1 + len(ins)], data[:, 1 + len(ins) :], ins, outs)


def write_plain(name: str, experiment: str = REFERENCE_EXPERIMENT, folder: Path = Path(".")) -> tuple[Path, Path]:
    """The reference of component ``name`` as two plain CSV files any tool reads as they are:
    ``<name>_<experiment>_in.csv`` (time and the inputs by FMI name: an fmpy input file) and
    ``<name>_<experiment>_out.csv`` (time and the outputs)."""
    ref = read_reference(reference_path(name, experiment), system.core_class(name))
    folder = Path(folder)
    paths = folder / f"{name}_{experiment}_in.csv", folder / f"{name}_{experiment}_out.csv"
    for path, names, values in zip(paths, (ref.input_names, ref.output_names), (ref.u, ref.y)):
        with replacing(path) as tmp:
            np.savetxt(tmp, np.column_stack([ref.time, values]), fmt="%.17g", delimiter=",",
                       header=",".join(["time", *names]), comments="")
    return paths


def fmpy_command(name: str, fmu: Path, experiment: str = REFERENCE_EXPERIMENT, folder: Path = Path(".")) -> str:
    """The ``fmpy simulate`` command that reproduces the reference ``write_plain`` wrote into ``folder``
    (its inputs as the input file, the experiment's parameters as start values, a 10 ms output interval:
    without it fmpy picks its own)."""
    starts = " ".join(f"{shlex.quote(n)} {shlex.quote(str(x))}"
                      for n, x in scalar_params(name, reference_params(name, experiment)).items())
    inputs = f" --input-file {Path(folder) / f'{name}_{experiment}_in.csv'}" if system.core_class(name).input_names() \
        else ""
    return (f"fmpy simulate {fmu}{inputs} --output-interval {system.DT!r} --stop-time {REFERENCE_STOP_TIME!r}"
            + (f" --start-values {starts}" if starts else "")
            + f" --output-file {Path(folder) / f'{name}_{experiment}_fmpy.csv'}")


# -- running ---------------------------------------------------------------------------
def run_core(core_class, u: np.ndarray, dt: float, params: dict | None = None) -> np.ndarray:
    """Outputs (rows = len(u)) of the bare core driven by input rows ``u``."""
    core = core_class(**(params or {}))
    y = np.empty((len(u), len(core.y)))
    y[0] = core.y
    for k in range(len(u) - 1):
        y[k + 1] = core.step(k * dt, dt, u[k])
    return y


class FmuRunner:
    """One FMU instance in fmpy, addressed by the core's flat input/output order."""

    def __init__(self, fmu: Path, instance_name: str = "instance", logger=None, unzip_dir: Path | None = None,
                 logging_on: bool | None = None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.md = read_model_description(str(fmu))
        self._own_dir = unzip_dir is None
        self.unzip_dir = extract(str(fmu)) if unzip_dir is None else unzip_dir
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        self._cb = None  # keep the ctypes callbacks alive as long as the instance
        if logger is not None:
            from fmpy import calloc, free
            from fmpy.fmi2 import (
                fmi2CallbackAllocateMemoryTYPE,
                fmi2CallbackFreeMemoryTYPE,
                fmi2CallbackFunctions,
                fmi2CallbackLoggerTYPE,
            )

            self._cb = fmi2CallbackFunctions()
            self._cb.logger = fmi2CallbackLoggerTYPE(logger)
            self._cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            self._cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu.instantiate(loggingOn=logger is not None if logging_on is None else logging_on, callbacks=self._cb)

    def groups(self, names):
        """[(type, vrs, positions)] for FMI names, grouped by type."""
        by = {}
        for i, n in enumerate(names):
            v = self.vars[n]
            by.setdefault(v.type, ([], []))
            by[v.type][0].append(v.valueReference)
            by[v.type][1].append(i)
        return [(t, vrs, np.array(pos)) for t, (vrs, pos) in by.items()]

    def initialise(self, params: dict | None = None) -> None:
        """setupExperiment(t = 0), enter initialisation, set ``params`` (FMI scalar names), exit."""
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set_params(params or {})
        self.fmu.exitInitializationMode()

    def set_params(self, params: dict) -> None:
        for n, value in params.items():
            v = self.vars[n]
            getattr(self.fmu, f"set{v.type}")([v.valueReference], [value])

    def set(self, groups, values) -> None:
        for t, vrs, pos in groups:
            vals = values[pos]
            if t == "Real":
                self.fmu.setReal(vrs, vals.tolist())
            elif t == "Boolean":
                self.fmu.setBoolean(vrs, (vals > 0.5).tolist())
            else:
                self.fmu.setInteger(vrs, vals.astype(int).tolist())

    def get(self, groups, out) -> None:
        for t, vrs, pos in groups:
            out[pos] = getattr(self.fmu, f"get{t}")(vrs)

    def free(self) -> None:
        self.fmu.freeInstance()
        if self._own_dir:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)


def run_fmu(fmu: Path, core_class, u: np.ndarray, dt: float, params: dict | None = None) -> np.ndarray:
    """Outputs of the FMU alone driven by input rows ``u`` (same protocol as ``run_core``);
    ``params`` maps FMI scalar names to values."""
    r = FmuRunner(fmu)
    try:
        ins, outs = r.groups(core_class.input_names()), r.groups(core_class.output_names())
        r.initialise(params)
        y = np.empty((len(u), len(core_class.output_names())))
        r.get(outs, y[0])
        for k in range(len(u) - 1):
            r.set(ins, u[k])
            r.fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
            r.get(outs, y[k + 1])
        r.fmu.terminate()
    finally:
        r.free()
    return y


# -- comparing ---------------------------------------------------------------------------
# A reference recorded on one machine cannot be bit-exact on all: numpy picks its sin/cos/exp kernels
# by CPU (SIMD or not), OpenBLAS its BLAS kernels (OPENBLAS_CORETYPE), glibc its libm variant. Each
# operation then rounds differently in the last bit, and the cores carry that on. So a comparison with a
# shipped reference has three outcomes: identical, within tolerance, differs; only the last fails.
# The tolerance of an output port is ULPS[component] units in the last place of the port's scale (its
# largest magnitude over the run, every element: a vector's zero elements are rounding noise about 0 on
# the scale of the others); Integer and Boolean ports must be identical.
EPS = float(np.finfo(float).eps)
ULPS = {
    # closed form in t (a smooth step, sines, an interpolated table): a few roundings per sample,
    # which SIMD and libm kernels differ in by at most a few ulp of the value each
    "motion_profile": 64,
    # recursive (integrators, filters, Newton solves started from the last solution, a Kalman filter):
    # every rounding of a step is carried by the states for the rest of the run; a stable recursion
    # accumulates at most (steps x roundings per step) ulp: 6000 x ~100 < 2**20 (2.3e-10 of the scale)
    "platform": 2**20, "gyro": 2**20, "compensator": 2**20, "fuzzy_ekf": 2**20,
}
IDENTICAL, WITHIN, DIFFERS = "identical", "within tolerance", "differs"


@dataclass
class Comparison:
    """One output signal against its reference: ``outcome`` (IDENTICAL, WITHIN or DIFFERS), the largest
    |difference| ``worst`` at time ``t_worst``, the tolerance ``tol``, the port's ``scale``, the count of
    points that are not bit-identical (``n``) and that differ by more than ``tol`` (``n_over``)."""

    signal: str
    outcome: str
    worst: float
    t_worst: float
    tol: float
    scale: float
    n: int
    n_over: int
    points: int
    expected: float  # the reference and the value at the first point over tol (else at the worst)
    actual: float

    def text(self) -> str:
        ulps = f" ({self.worst / (EPS * self.scale):.3g} ulp of its scale {self.scale:.3g})" if self.scale else ""
        if self.outcome == DIFFERS:
            return (f"{self.signal}: differs at {self.n_over} of {self.points} points by more than {self.tol:.3g}, "
                    f"first at t={round(self.t_worst, 9)!r}: reference {self.expected!r}, FMU {self.actual!r} "
                    f"(max |diff| {self.worst:.3g}{ulps})")
        return (f"{self.signal}: max |diff| {self.worst:.3g}{ulps} at t={round(self.t_worst, 9)!r}, "
                f"tolerance {self.tol:.3g}")


def tolerances(core_class, name: str, expected: np.ndarray) -> np.ndarray:
    """The tolerance of every output signal (columns of ``expected``): ULPS[name] ulp of its port's scale,
    0 for Integer and Boolean ports."""
    tol, j = np.zeros(expected.shape[1]), 0
    for p in core_class.PORTS:
        if p.causality != "output":
            continue
        cols = slice(j, j + p.size)
        if p.type == "Real":
            block = np.abs(expected[:, cols])
            scale = float(block[np.isfinite(block)].max(initial=0.0))
            tol[cols] = ULPS[name] * EPS * scale
        j += p.size
    return tol


def compare(name: str, ref_time, expected: np.ndarray, actual: np.ndarray) -> list[Comparison]:
    """Every output signal of component ``name``: ``actual`` against ``expected`` (NaN equals NaN)."""
    cls = system.core_class(name)
    tol, out = tolerances(cls, name, expected), []
    for j, signal in enumerate(cls.output_names()):
        a, b = expected[:, j], actual[:, j]
        same = (a == b) | (np.isnan(a) & np.isnan(b))
        diff = np.where(same, 0.0, np.abs(a - b))
        diff = np.where(np.isnan(diff), np.inf, diff)  # NaN against a number: over any tolerance
        over = diff > tol[j]
        k = int(np.argmax(over)) if over.any() else int(np.argmax(diff))
        outcome = DIFFERS if over.any() else WITHIN if (~same).any() else IDENTICAL
        scale = tol[j] / (ULPS[name] * EPS)
        out.append(Comparison(signal, outcome, float(diff.max()), float(ref_time[k]), float(tol[j]), scale,
                              int((~same).sum()), int(over.sum()), len(a), float(a[k]), float(b[k])))
    return out


def outcome(comparisons: list[Comparison]) -> str:
    """The outcome of a whole comparison: the worst of its signals'."""
    kinds = {c.outcome for c in comparisons}
    return DIFFERS if DIFFERS in kinds else WITHIN if WITHIN in kinds else IDENTICAL


def differences(name: str, ref_time, expected: np.ndarray, actual: np.ndarray) -> list[str]:
    """One line per signal that differs from its reference by more than its tolerance."""
    return [c.text() for c in compare(name, ref_time, expected, actual) if c.outcome == DIFFERS]


def ensure_current(fmu: Path, name: str, report=print) -> Path:
    """Build ``fmu`` for component ``name`` if it is missing or was built from other sources than
    the current ones (fmu_build.source_hash), saying so; the FMU that runs the current code."""
    import os
    import tempfile

    from gyroalign.packaging import build, fmu_build

    def current() -> bool:
        return fmu.exists() and fmu_build.recorded_hash(fmu) == fmu_build.source_hash(name)

    if current():
        return fmu
    with build.locked(fmu.parent.parent):  # one build of the folder at a time (ensure_built holds the same lock)
        if not current():
            report(f"{name}: {fmu} {'is stale (built from other sources)' if fmu.exists() else 'not found'}: "
                   "building it")
            fmu.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=fmu.parent, prefix=".building-") as work:  # same file system
                built = fmu_build.build_fmu(name, system.COMPONENTS[name], Path(work) / "out", Path(work) / "src")
                os.replace(built, fmu)  # whole or not at all: never a half-written FMU where others read it
    return fmu


def check(fmu: Path, name: str, experiment: str = REFERENCE_EXPERIMENT) -> list[Comparison]:
    """``fmu`` (component ``name``) against its reference of ``experiment``, signal by signal."""
    cls = system.core_class(name)
    ref = read_reference(reference_path(name, experiment), cls)
    dt = float(ref.time[1] - ref.time[0]) if len(ref.time) > 1 else system.DT
    y = run_fmu(fmu, cls, ref.u, dt, scalar_params(name, reference_params(name, experiment)))
    return compare(name, ref.time, ref.y, y)


def summary(comparisons: list[Comparison]) -> str:
    """One line: the outcome, and for a tolerance the worst signal against its tolerance."""
    kind = outcome(comparisons)
    if kind == IDENTICAL:
        return "OK, identical to the reference (bit for bit)"
    if kind == DIFFERS:
        return f"DIFFERS ({sum(c.outcome == DIFFERS for c in comparisons)} signals beyond their tolerance)"
    w = max((c for c in comparisons if c.outcome == WITHIN), key=lambda c: c.worst / c.tol)
    return (f"OK, within tolerance ({sum(c.outcome == WITHIN for c in comparisons)} signals not bit-identical; "
            f"worst {w.text()})")


def validate(fmu_dir: Path, names=None, report=print) -> dict[str, dict[str, list[Comparison]]]:
    """Rerun every FMU (rebuilt first if stale) against each of its references; component ->
    experiment -> its signals' comparisons (``outcome`` of each list: IDENTICAL, WITHIN or DIFFERS)."""
    result = {}
    for name in names or system.COMPONENTS:
        fmu = ensure_current(Path(fmu_dir) / f"{system.COMPONENTS[name]}.fmu", name, report)
        result[name] = {}
        for experiment in REFERENCE_EXPERIMENTS:
            cs = result[name][experiment] = check(fmu, name, experiment)
            report(f"{name} ({experiment}, {REFERENCE_STOP_TIME:g} s): {summary(cs)}")
            for c in cs:
                if c.outcome == DIFFERS:
                    report(f"  {c.text()}")
    return result


def failed(result: dict) -> bool:
    """Whether any comparison of ``validate``'s result differs."""
    return any(outcome(cs) == DIFFERS for by in result.values() for cs in by.values())
