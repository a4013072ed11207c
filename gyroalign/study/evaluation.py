"""The estimator study's evaluation: every run co-simulated on the evaluation seed pairs (the oracles
first), each result cached under a digest of what the runs execute, and collected."""
from __future__ import annotations

import hashlib
import json
import pickle
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import gyroalign_components
from gyroalign import experiments, system
from gyroalign.files import atomic_write
from gyroalign.packaging import build
from gyroalign.study import peers
from gyroalign.study.runs import (
    BIAS_TIME,
    BIAS_WINDOW,
    CLEAN_GYRO,
    COSIM,
    EVAL_SEEDS,
    FIELDS,
    ORACLE_SEEDS,
    PRIMARY,
    RAW_BIAS,
    RESTEP,
    SCENARIOS,
    SKIP,
    STOP,
    WORK,
    bias_check,
    flat,
    parameters,
    raw_bias,
    scores,
    vec,
)
from gyroalign.study.tuning import ORACLE_GRIDS, oracle

_SYSTEM = None


def _cosim(task):
    """One evaluation run through the FMUs; returns (key, scores, bias check or None, series or None)."""
    global _SYSTEM
    from gyroalign.cosim import master

    scenario, seeds, run, oracle_ekf, ssp, cache = task
    done = _cached(cache, scenario, seeds, run)
    if done.exists():  # another study process has run it
        return pickle.loads(done.read_bytes())
    if _SYSTEM is None:
        _SYSTEM = master.System(ssp)
    rec = (["motion_profile.running"] + [f"{f}[{i}]" for f in FIELDS for i in (1, 2, 3)]
           + [f"{c}.{n}" for c in ("gyro", "compensator", "fuzzy_ekf") for n in system.core_class(c).output_names()])
    params = parameters(scenario, seeds, run)
    r = _SYSTEM.simulate(STOP, record=sorted(set(rec)), parameters=flat(params), progress=False)
    series = None
    if run == "bias_kf" and tuple(seeds) == EVAL_SEEDS[0] and scenario == "profile":
        series = {f: vec(r, f) for f in ("platform.att_true", "platform.att_fk", "fuzzy_ekf.att_est")}
        series["time"] = r["time"]
    bias = bias_check(r, params) if run == "bias_kf" else None
    result = (scenario, tuple(seeds), run), scores(r, run, oracle_ekf), bias, series
    atomic_write(done, pickle.dumps(result))
    return result


def evaluate(seeds=EVAL_SEEDS, scenarios=tuple(SCENARIOS), workers: int = 2, log=print, order=None,
             rebuild: bool = True) -> dict:
    """Build the system, find the oracles, co-simulate every run, seed pair by seed pair; each result
    is kept in cache_dir() (a rerun resumes; ``collect`` reads what is there). Returns ``collect``."""
    t0 = time.perf_counter()
    cache = cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    ssp = (build.build_system(WORK / "system") if rebuild else WORK / "system" / "ssp") / f"{experiments.DEFAULT}.ssp"
    reason = None if rebuild else "missing" if not ssp.is_file() else build.stale(ssp)
    if reason:  # its runs would be cached under the current code's digest
        raise RuntimeError(f"{ssp}: {reason}: run without --reuse-build")
    log(f"system built in {time.perf_counter() - t0:.0f} s")
    with ProcessPoolExecutor(workers) as pool:
        todo = [s for s in scenarios if not (cache / f"oracle_{s}.pickle").exists()]
        for s, o in zip(todo, pool.map(oracle, todo)):
            (cache / f"oracle_{s}.pickle").write_bytes(pickle.dumps(o))
        oracles = {s: pickle.loads((cache / f"oracle_{s}.pickle").read_bytes()) for s in scenarios}
        log(f"oracles ({ORACLE_SEEDS} seed pair, chain) at {time.perf_counter() - t0:.0f} s")
        tasks = [(s, seed, run, oracles[s], ssp, cache) for seed in (order or seeds) for s in scenarios for run in COSIM
                 if not _cached(cache, s, seed, run).exists()]
        for n, _ in enumerate(pool.map(_cosim, tasks), 1):
            if n % 10 == 0 or n == len(tasks):
                log(f"{n}/{len(tasks)} co-simulations, {time.perf_counter() - t0:.0f} s")
        jobs = [(s, sd) for s in RAW_BIAS[0] for sd in seeds[:RAW_BIAS[1]] if not _raw_bias_file(cache, s, sd).exists()]
        for job, result in zip(jobs, pool.map(raw_bias, jobs)):
            _raw_bias_file(cache, *job).write_bytes(pickle.dumps(result))
    return collect(seeds, scenarios, cache)


def _raw_bias_file(cache: Path, scenario: str, seeds) -> Path:
    return cache / f"rawbias_{scenario}_{seeds[0]}_{seeds[1]}.pickle"


# the modules of gyroalign the study's runs execute (tests/test_study.py checks them against the imports)
RUN_MODULES = ("calibration", "cosim.chain", "cosim.master", "cosim.native_loop", "cosim.result_csv",
               "cosim.ssp_system", "cosim.stepping", "experiments", "files", "packaging.bridge", "packaging.build",
               "packaging.fmu_build", "packaging.model_description", "packaging.ssp_build", "paths", "scoring",
               "ssv", "study.evaluation", "study.fusion_bound", "study.peers", "study.runs", "study.tuning", "system",
               "thesis.alignment", "units")


def cache_dir() -> Path:
    """WORK/cache/<digest> of the study's settings and of what its runs execute or read: RUN_MODULES,
    the C sources and the calibrations of gyroalign, the sources and profiles of its components. Another
    tuning, setting or run code never reads this cache's runs; the report's code (study.report,
    study.estimators) can change."""
    settings = [SCENARIOS, COSIM, RESTEP, ORACLE_GRIDS, RAW_BIAS, STOP, SKIP, ORACLE_SEEDS, BIAS_TIME, BIAS_WINDOW,
                CLEAN_GYRO, PRIMARY, FIELDS, peers.TUNED]
    h = hashlib.sha256(json.dumps(settings, sort_keys=True).encode())
    pkg, comp = Path(__file__).parent.parent, Path(gyroalign_components.__file__).parent
    files = ([pkg / f"{m.replace('.', '/')}.py" for m in RUN_MODULES] + sorted(pkg.rglob("*.[ch]"))
             + sorted((pkg / "calibrations").glob("*.ssv"))
             + sorted(f for f in comp.rglob("*") if f.suffix in (".py", ".csv") and "__pycache__" not in f.parts))
    for f in files:
        h.update((f.relative_to(pkg) if f.is_relative_to(pkg) else f.relative_to(comp.parent)).as_posix().encode()
                 + f.read_bytes())
    return WORK / "cache" / h.hexdigest()[:16]


def _cached(cache: Path, scenario: str, seeds, run: str) -> Path:
    return cache / f"{scenario}_{seeds[0]}_{seeds[1]}_{run}.pickle"


def collect(seeds=EVAL_SEEDS, scenarios=tuple(SCENARIOS), cache: Path | None = None) -> dict:
    """The cached results (in ``cache``, default cache_dir()) of the seed pairs complete for every
    scenario and run."""
    cache = cache or cache_dir()
    if not (cache / f"oracle_{scenarios[0]}.pickle").exists():
        raise FileNotFoundError(f"no study runs for this code, these settings and tunings in {cache}: run "
                                "`gyroalign study` (without --report-only)")
    done = [sd for sd in seeds if all(_cached(cache, s, sd, r).exists() for s in scenarios for r in COSIM)]
    raw = {"oracles": {s: pickle.loads((cache / f"oracle_{s}.pickle").read_bytes()) for s in scenarios},
           "scores": {}, "bias": {}, "series": None, "seeds": [tuple(x) for x in done],
           "scenarios": list(scenarios)}
    for sd in done:
        for s in scenarios:
            for run in COSIM:
                key, sc, bias, series = pickle.loads(_cached(cache, s, sd, run).read_bytes())
                raw["scores"][key] = sc
                if bias is not None:
                    raw["bias"][key] = bias
                if series is not None:
                    raw["series"] = series
    raw["raw_bias"] = [pickle.loads(f.read_bytes()) for f in sorted(cache.glob("rawbias_*.pickle"))]
    return raw
