"""The speed report (issue 11): every figure measured in this one run, written to the "## Speed" section
of results/benchmarks.md (the other sections are left alone).

Per round (``--rounds``, the measurements interleaved, so a change of the machine's load hits all of them):
- each model core stepped over the inputs it sees in the 60 s pitch sine (bench_cores.step_us);
- each FMU's set / doStep / get cycle through fmpy's FMU2Slave and through the library's functions as our
  master calls them, against the bare core (bench_fmus.bench): the FMU overhead per call;
- the 60 s pitch-sine system: the monolithic chain; our master (a loaded ``master.System``) Gauss-Seidel on
  the uniform clock, Gauss-Seidel on libcosim's nanosecond clock (``time_grid="ns"``), Jacobi; OSP libcosim
  (libcosimpy, in process) on the same .ssp, its set-up (``from_ssp_file``) apart from its steps; our
  set-up: a new ``master.System`` (read the .ssp, unpack, load, instantiate, initialise, close: a process's
  first run), a ``master.simulate`` call to stop time 0 after the first (on the idle System the first left),
  and a run of a loaded ``master.System`` (instantiate, initialise: what a batch worker pays per run);
- with ``--hour-rounds`` of them: a 1 h run in a child process, streamed to CSV
  (``master.simulate(..., output=CSV, keep=False)``): wall, CPU and peak memory (the child's maximum RSS).

Wall time and CPU time of this process beside it: the machine is shared (several agents on two
cores), so the wall time includes the time others held the cores; the CPU time does not (it still grows
when the other processes share the caches). The load average is printed with every round. Every figure is
"median [min … max] (n)" over the rounds.

    python benchmarks/run_all.py [--rounds 5] [--hour-rounds 5] [--stop-time 60] [--output results/benchmarks.md]
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import bench_batch
import bench_cores
import bench_fmus
import numpy as np

from gyroalign import experiments, system
from gyroalign.cosim import chain, master, stepping
from gyroalign.packaging import build
from gyroalign_components.platform.core import TRUTH_TOL

ROOT = Path(__file__).resolve().parent.parent
SECTION = "## Speed"
EXPERIMENT = "pitch_sin"
spread = bench_batch.spread

HOUR_SCRIPT = """
import sys, time
from gyroalign.cosim import master
t = time.perf_counter()
master.simulate(sys.argv[1], stop_time=float(sys.argv[2]), output=sys.argv[3], progress=False, keep=False)
print(time.perf_counter() - t)
"""


def timed(f):
    """(result, wall s, CPU s of this process, every thread: libcosim steps in its own) of f()."""
    w, c = time.perf_counter(), time.process_time()
    r = f()
    return r, time.perf_counter() - w, time.process_time() - c


def libcosim(ssp: Path, n: int):
    """(set-up s, stepping s) wall and CPU of OSP libcosim running ``ssp`` for n steps of 10 ms."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)
    ex, w0, c0 = timed(lambda: CosimExecution.from_ssp_file(str(ssp), step_size=round(system.DT * 1e9)))
    ok, w1, c1 = timed(lambda: ex.step(n))
    if not ok:
        raise RuntimeError("libcosim: a step failed")
    return (w0, c0), (w1, c1)


def hour_run(ssp: Path, stop_time: float) -> dict:
    """A ``stop_time`` run in a child process writing every signal to a CSV: wall, CPU, peak RSS, CSV size."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.csv"
        t = time.perf_counter()
        p = subprocess.Popen([sys.executable, "-c", HOUR_SCRIPT, str(ssp), str(stop_time), str(out)],
                             stdout=subprocess.PIPE, text=True)
        _, status, use = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t
        if status != 0:
            raise RuntimeError(f"the {stop_time:g} s run failed (status {status})")
        return {"wall": wall, "cpu": use.ru_utime + use.ru_stime, "rss": use.ru_maxrss / 1024,
                "csv": out.stat().st_size / 2**20, "sim": float(p.stdout.read())}


def per_call_us(f, n: int = 20000) -> float:
    """Mean CPU µs of one call of f() over n calls."""
    c = time.process_time()
    for _ in range(n):
        f()
    return (time.process_time() - c) / n * 1e6


def platform_floor(params: dict, u: np.ndarray) -> dict:
    """What one Platform step is made of: Newton iterations (residual evaluations) and linearisations
    per step of the two solves (truth, FK) over ``u``, and the CPU µs of each primitive at a typical
    pose: one iteration (Φ, ΔX = Φ_X⁻¹Φ, its size), one linearisation (analytic Φ_X and its inverse), the IK."""
    from gyroalign_components.platform import kinematics as kin

    core = system.core_class("platform")(**params.get("platform", {}))
    count = {"truth": [0, 0], "fk": [0, 0]}  # [iterations, linearisations]
    for which, c in count.items():
        fk = getattr(core, which)
        solve, linearise = fk.solve, fk.linearise

        def counted_solve(q, X0, solve=solve, c=c):
            X, it, ok = solve(q, X0)
            c[0] += it
            return X, it, ok

        def counted_linearise(X, q, linearise=linearise, c=c):
            c[1] += 1
            linearise(X, q)

        fk.solve, fk.linearise = counted_solve, counted_linearise
    for k, x in enumerate(u.tolist()):
        core.step(k * system.DT, system.DT, x)
    g, X = core.nominal, [0.001, -0.002, 0.5, 0.02, 0.05, -0.01]
    q = kin.inverse_kinematics(g, X)
    J_inv = kin.inverse(kin.jacobian_analytic(g, X, q))
    out = {f"{w}_{k}": v / len(u) for w, (i, j) in count.items() for k, v in (("iter", i), ("lin", j))}
    out["iteration"] = per_call_us(lambda: kin.size(kin.times(J_inv, kin.residual(g, X, q))))
    out["linearisation"] = per_call_us(lambda: kin.inverse(kin.jacobian_analytic(g, X, q)))
    out["ik"] = per_call_us(lambda: kin.inverse_kinematics(g, X))
    a, b, v = 1.1, 2.2, np.array([1.0, 2.0, 3.0])
    out["flop"] = per_call_us(lambda: a * b + a) - per_call_us(lambda: a)  # one multiply-add, call cost removed
    out["numpy"] = per_call_us(lambda: v.sum())
    return out


def fmi_floor(sim: master.System) -> dict:
    """Foreign calls per step of our master (memmoves, fmi2Set/Get, fmi2DoStep) and the CPU µs of one
    (a ctypes call of memmove, 8 bytes)."""
    steppers = stepping.connect(sim.instances, master.record_plan(sim.instances, sim.feeds, None), 2, "gauss-seidel")
    buf = np.zeros(2)
    a = buf.ctypes.data
    return {"calls": sum(len(s.copies) + len(s.sets) + len(s.gets) + 1 for s in steppers),
            "call": per_call_us(lambda: stepping.MEMMOVE(a, a + 8, 8))}


def new_system(ssp: Path) -> None:
    """A new master.System (read .ssp, unpack, load), one run to stop time 0, closed (files removed)."""
    with master.System(ssp) as s:
        s.simulate(0.0, progress=False)


def one_round(ssp: Path, sim: master.System, params: dict, T: float, u: dict, fmus: Path, first: bool) -> dict:
    """Every measurement once; {name: value}."""
    n = int(round(T / system.DT))
    m = {}
    for name in system.COMPONENTS:
        m[f"core.{name}"], m[f"core_cpu.{name}"] = bench_cores.step_us(name, u[name], system.DT)
    for name, cls in system.COMPONENTS.items():
        m[f"cycle.{name}"] = bench_fmus.bench(name, fmus / f"{cls}.fmu", u[name])
    ref, m["chain"], m["chain_cpu"] = timed(lambda: chain.run_chain(params, T))
    runs = {"gs": ("gauss-seidel", "uniform", True), "ns": ("gauss-seidel", "ns", True),
            "jacobi": ("jacobi", "uniform", True), "gs_py": ("gauss-seidel", "uniform", False)}
    out = {}
    run = stepping.run
    for key, (how, grid, native) in runs.items():
        stepping.run = lambda *a, native=native, **k: run(*a, native=native, **k)
        try:
            out[key], m[key], m[f"{key}_cpu"] = timed(lambda how=how, grid=grid: sim.simulate(
                T, master=how, progress=False, time_grid=grid))
        finally:
            stepping.run = run
    (m["cosim_setup"], m["cosim_setup_cpu"]), (m["cosim"], m["cosim_cpu"]) = libcosim(ssp, n)
    _, m["setup"], m["setup_cpu"] = timed(lambda: master.simulate(ssp, stop_time=0.0, progress=False))
    _, m["new"], m["new_cpu"] = timed(lambda: new_system(ssp))
    _, m["warm"], m["warm_cpu"] = timed(lambda: sim.simulate(0.0, progress=False))
    for k, v in {**platform_floor(params, u["platform"]), **fmi_floor(sim)}.items():
        m[f"floor.{k}"] = v
    if first:
        m["same_chain"] = all(np.array_equal(ref[f], out["gs"][f]) for f in ref.dtype.names)
        m["same_ns"] = all(np.array_equal(out["gs"][f], out["ns"][f]) for f in ref.dtype.names if f != "time")
    return m


def report(rounds: list[dict], hours: list[dict], T: float, loads: list[str], args) -> str:
    """The section's Markdown."""
    n = int(round(T / system.DT))
    col = {k: [r[k] for r in rounds] for k in rounds[0] if not k.startswith("same")}
    us = {k: [1e6 * x / n for x in v] for k, v in col.items() if not k.startswith(("core", "cycle"))}
    one = rounds[0]
    lines = [
        f"`python benchmarks/run_all.py --rounds {args.rounds} --hour-rounds {args.hour_rounds}`, "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores, Python "
        f"{sys.version.split()[0]}, numpy {np.__version__}. Every figure: median [min … max] (n) over "
        f"{len(rounds)} interleaved rounds. The machine is shared by several agents: wall time includes the time "
        "the others held the two cores, CPU time (this process's) does not, so both are given.",
        "",
        "Load average (1 / 5 / 15 min) at the start and after each round, with the share of the CPU time the "
        "hypervisor stole during the round (/proc/stat): " + "; ".join(loads) + ".",
        "",
        "### Model cores and FMU cycles (µs per 10 ms step, 60 s pitch sine inputs)",
        "",
        "| component | core step, median wall | core step, mean CPU | fmpy cycle (overhead) | our master's cycle "
        "(overhead) |",
        "|---|---|---|---|---|",
    ]
    for name in system.COMPONENTS:
        core, fm, di = ([c[i] for c in col[f"cycle.{name}"]] for i in range(3))
        lines.append(f"| {name} | {spread(col[f'core.{name}'])} | {spread(col[f'core_cpu.{name}'])} | "
                     f"{spread(fm)} ({spread([a - b for a, b in zip(fm, core)])}) | "
                     f"{spread(di)} ({spread([a - b for a, b in zip(di, core)])}) |")
    cores = [sum(r[f"core_cpu.{c}"] for c in system.COMPONENTS) for r in rounds]
    lines.append(f"| **sum of the cores** | | {spread(cores)} | | |")
    lines += [
        "",
        "A cycle is fmi2SetXXX of the inputs, fmi2DoStep, fmi2GetXXX of the outputs (median of the calls); "
        "the overhead is the cycle minus the bare core's median step.",
        "",
        f"### The {T:g} s pitch-sine system ({n} steps, five FMUs)",
        "",
        "| run | wall s | CPU s | µs per step (CPU) | × real time (wall) |",
        "|---|---|---|---|---|",
    ]
    rows = (("monolithic chain (same cores, no FMI)", "chain", True),
            ("our master, Gauss-Seidel, uniform clock", "gs", True),
            ("the same with the Python loop (no C compiler)", "gs_py", True),
            ("our master, Gauss-Seidel, libcosim's ns clock", "ns", True),
            ("our master, Jacobi, uniform clock", "jacobi", True),
            ("OSP libcosim (Jacobi, ns clock), its steps", "cosim", True),
            ("OSP libcosim, its set-up (from_ssp_file)", "cosim_setup", False),
            ("our set-up, a new master.System (read .ssp, unpack, load, instantiate, initialise, close)",
             "new", False),
            ("our set-up per master.simulate call (the idle System of the first: instantiate, initialise)",
             "setup", False),
            ("our set-up of a loaded master.System (instantiate, initialise)", "warm", False))
    for label, k, run in rows:
        lines.append(f"| {label} | {spread(col[k])} | {spread(col[k + '_cpu'])} | "
                     + (f"{spread(us[k + '_cpu'], '{:.1f}')} | {spread([T / x for x in col[k]], '{:.1f}')} |"
                        if run else " | |"))

    def ratio(a, b, i=""):
        return spread([x / y for x, y in zip(col[a + i], col[b + i])], "{:.2f}")

    over_w = [a - b for a, b in zip(us["gs"], us["chain"])]
    over_c = [a - b for a, b in zip(us["gs_cpu"], us["chain_cpu"])]
    lines += [
        "",
        f"- co-simulation / chain: {ratio('gs', 'chain')} wall, {ratio('gs', 'chain', '_cpu')} CPU; "
        f"master + adapter overhead (co-simulation − chain, per step): {spread(over_w, '{:.1f}')} µs wall, "
        f"{spread(over_c, '{:.1f}')} µs CPU (target ≤ 30)",
        f"- ns-clock penalty, Gauss-Seidel ns / uniform: {ratio('ns', 'gs')} wall, {ratio('ns', 'gs', '_cpu')} CPU "
        "(target ≤ 1.1)",
        f"- libcosim's steps / our Jacobi: {ratio('cosim', 'jacobi')} wall, {ratio('cosim', 'jacobi', '_cpu')} CPU "
        "(our speed relative to libcosim's; target ≥ 1.5)",
        f"- set-up per run (target ≤ 30 ms): {spread([1e3 * x for x in col['setup']], '{:.0f}')} ms wall per "
        f"master.simulate call, {spread([1e3 * x for x in col['warm']], '{:.0f}')} ms per run of a loaded System; "
        f"the first run in a process, a new System: {spread([1e3 * x for x in col['new']], '{:.0f}')} ms",
        f"- target 100× real time (≤ {T / 100:g} s): co-simulation {spread(col['gs'])} s wall",
        f"- bit for bit (first round): co-simulation = chain {one['same_chain']}; ns clock = uniform clock "
        f"{one['same_ns']} (libcosim = our Jacobi: tests/test_master.py)",
    ]
    f = {k.removeprefix("floor."): v for k, v in col.items() if k.startswith("floor.")}
    newton = [(a + b) * c + (d + e) * g for a, b, c, d, e, g in
              zip(f["truth_iter"], f["fk_iter"], f["iteration"], f["truth_lin"], f["fk_lin"], f["linearisation"])]
    fmi = [a * b for a, b in zip(f["calls"], f["call"])]
    loop_gain = [a - b for a, b in zip(us["gs_py_cpu"], us["gs_cpu"])]
    lines += [
        "",
        "### Floors: what a step is made of (CPU µs)",
        "",
        f"- Platform, per step: {spread(f['truth_iter'], '{:.2f}')} Newton iterations of the real mechanism "
        f"(tolerance {TRUTH_TOL:g}) and {spread(f['fk_iter'], '{:.2f}')} of the FK, "
        f"{spread(f['truth_lin'], '{:.2f}')} + "
        f"{spread(f['fk_lin'], '{:.3f}')} linearisations (analytic Φ_X and its inverse: the truth's at every "
        f"solution, for the rate of eq. 2.8). One iteration (Φ, Φ_X⁻¹Φ, its size) {spread(f['iteration'])} µs, "
        f"one linearisation {spread(f['linearisation'])} µs, the IK {spread(f['ik'])} µs: the solves alone "
        f"{spread(newton)} µs of the core's {spread(col['core_cpu.platform'])} µs.",
        f"- Plain Python: one float multiply-add {spread(f['flop'], '{:.3f}')} µs; one numpy call on 3 elements "
        f"(ndarray.sum) {spread(f['numpy'], '{:.2f}')} µs. An iteration is about 150 float operations.",
        f"- FMI: our master makes {f['calls'][0]:.0f} calls per step (memmoves of the wiring, fmi2Set/GetXXX per "
        f"type and FMU, fmi2DoStep). From Python each would cost {spread(f['call'], '{:.2f}')} µs through ctypes "
        f"({spread(fmi, '{:.0f}')} µs per step); the C loop (gyroalign/cosim/cosim_loop.c) makes them without: "
        f"Python loop − C loop {spread(loop_gain, '{:.1f}')} µs per step (CPU).",
        f"- 100× real time leaves {1e4 / 100:g} µs per step for five cores and the master. The Platform's two "
        f"Newton solves and its linearisation alone cost {spread(newton, '{:.0f}')} µs at the iteration counts above; "
        f"the cores together {spread(cores, '{:.0f}')} µs. In plain Python an iteration (≈150 float operations "
        f"and their list handling) is {spread(f['iteration'])} µs and a numpy call is no cheaper on 3 or 6 "
        "elements, so the cores stay above 100 µs without compiled model code; the master is not the limit.",
    ]
    if hours:
        h = {k: [x[k] for x in hours] for k in hours[0]}
        lines += [
            "",
            f"### A {args.hour:g} s run (child process, every signal streamed to CSV: keep=False)",
            "",
            f"- wall {spread(h['wall'])} s (simulate + CSV {spread(h['sim'])} s), CPU {spread(h['cpu'])} s; "
            f"{spread([args.hour / x for x in h['wall']], '{:.1f}')} × real time",
            f"- peak memory (max RSS) {spread(h['rss'], '{:.0f}')} MiB; CSV {spread(h['csv'], '{:.0f}')} MiB",
        ]
    lines += ["", f"This process's peak RSS: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB."]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds (default 5)")
    ap.add_argument("--hour-rounds", type=int, default=5, help="of those, rounds with a 1 h run (default 5)")
    ap.add_argument("--stop-time", type=float, default=60.0, help="s of the system runs (default 60)")
    ap.add_argument("--hour", type=float, default=3600.0, help="s of the long run (default 3600)")
    ap.add_argument("--output", "-o", type=Path, default=ROOT / "results" / "benchmarks.md")
    args = ap.parse_args(argv)
    T = args.stop_time
    params = experiments.get(EXPERIMENT).params
    rec = chain.run_chain(params, T)
    u = {name: chain.chain_inputs(rec, name)[:-1] for name in system.COMPONENTS}
    loads, rounds, hours = [bench_batch.load(short=True)], [], []
    with tempfile.TemporaryDirectory() as tmp:
        ssp = build.build_system(Path(tmp)) / f"{EXPERIMENT}.ssp"  # the FMUs of these sources
        with master.System(ssp) as sim:
            master.simulate(ssp, stop_time=0.0, progress=False)  # the first call: the one that loads its System
            for i in range(args.rounds):
                rounds.append(one_round(ssp, sim, params, T, u, Path(tmp) / "fmus", i == 0))
                if i < args.hour_rounds:
                    hours.append(hour_run(ssp, args.hour))
                loads.append(bench_batch.load(short=True))
                print(f"round {i + 1}/{args.rounds}: co-simulation {rounds[-1]['gs']:.2f} s, chain "
                      f"{rounds[-1]['chain']:.2f} s; load average {loads[-1]}", file=sys.stderr)
    text = report(rounds, hours, T, loads, args)
    print(text)
    bench_batch.write_section(args.output, text, SECTION, block=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
