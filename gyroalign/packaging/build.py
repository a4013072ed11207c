"""The one build: components → FMUs, the system → SSP archives (``gyroalign build`` and
``python build_fmus.py`` both call ``build_system``). A build writes nothing outside its
folder (gyroalign.packaging.docs regenerates the generated parts of tracked files).

``build_system(out)``: ``out/fmus/<Model>.fmu`` for every component (fmu_build.build_fmu, staged
in ``out/fmu_src``), the SSD and SSV sources generated into ``out/ssp_src`` and packed with the
FMUs into ``out/ssp/<experiment>.ssp`` (ssp_build). With ``only``, just those FMUs (an .ssp needs
all five).

Never stale: ``stale(ssp)`` says why an archive is not what a build now would pack (its SSD or a
parameter set differs from what the experiments and the calibrations give now, or an FMU was built
from other sources); ``ensure_built`` rebuilds the default build folder when one of its archives is
missing or stale (every entry point that runs an experiment by name goes through it).
"""
from __future__ import annotations

import argparse
import contextlib
import fcntl
import sys
import time
from pathlib import Path

from gyroalign import calibration, experiments, paths, system
from gyroalign.packaging import fmu_build, ssp_build


def build_fmus(out: Path, only=None) -> list[Path]:
    """The FMUs of ``only`` (default: every component) into ``out/fmus``."""
    names = list(only or system.COMPONENTS)
    unknown = sorted(set(names) - set(system.COMPONENTS))
    if unknown:
        raise ValueError(f"unknown component {unknown[0]!r}; known: {', '.join(system.COMPONENTS)}")
    out = Path(out)
    return [fmu_build.build_fmu(n, system.COMPONENTS[n], out / "fmus", out / "fmu_src") for n in names]


def build_system(out: Path, only=None) -> Path:
    """Build the FMUs and (without ``only``) every .ssp under ``out``, holding its lock; returns ``out/ssp``."""
    with locked(Path(out)):
        return _build(Path(out), only)


def _build(out: Path, only=None) -> Path:
    build_fmus(out, only)
    if not only:
        ssp_build.write_ssp_sources(out / "ssp_src")
        ssp_build.pack(out / "fmus", out / "ssp", out / "ssp_src")
    return out / "ssp"


def stale(ssp: Path) -> str | None:
    """None if ``ssp`` holds what a build from the current sources, experiments and calibrations would
    pack; else why not (an archive without a build record: 'no build record')."""
    rec = ssp_build.read_record(ssp)
    if rec is None:
        return "no build record (not built by gyroalign build)"
    exp = rec.get("experiment")
    if exp not in experiments.EXPERIMENTS:
        return f"its experiment {exp!r} is not defined any more"
    sources = {c: fmu_build.source_hash(c) for c in system.COMPONENTS}
    want = ssp_build.record(exp, ssp_build.system_members(exp), sources)
    changed = [n.removeprefix("resources/") for n, h in want["files"].items() if rec["files"].get(n) != h]
    changed += [f"the {c} FMU" for c, h in want["sources"].items() if rec["sources"].get(c) != h]
    if not changed:
        return None
    return f"{', '.join(changed)} built from other sources, experiments or calibrations than the current ones"


@contextlib.contextmanager
def locked(out: Path):
    """Hold the build folder's lock (one build of a folder at a time, across processes)."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def ensure_built(out: Path | None = None, experiment: str | None = None, report=None) -> Path:
    """The ``out/ssp`` folder (default: ./build/ssp) with every archive current: rebuilt (saying why,
    on stderr, or to ``report``) when ``experiment``'s archive (default: any) is missing or stale."""
    out = Path(out or paths.build_dir())
    say = report or (lambda text: print(text, file=sys.stderr))
    changed = calibration.changed_since_read()
    if changed:
        raise RuntimeError(f"{changed[0]} changed after this process read it (its experiments hold the old "
                           "values): run it again in a new process")
    names = [experiment] if experiment else list(experiments.EXPERIMENTS)

    def why() -> str | None:
        for n in names:
            ssp = out / "ssp" / f"{n}.ssp"
            reason = "missing" if not ssp.is_file() else stale(ssp)
            if reason:
                return f"{ssp}: {reason}"
        return None

    if why() is None:
        return out / "ssp"
    with locked(out):
        reason = why()  # another process may have rebuilt it meanwhile
        if reason:
            say(f"{reason}: rebuilding {out} (gyroalign build)")
            t0 = time.perf_counter()
            _build(out)
            say(f"built in {time.perf_counter() - t0:.1f} s")
    return out / "ssp"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gyroalign build", description="Build the FMUs and the SSP archives.")
    add_arguments(ap)
    return run(ap.parse_args(argv))


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--output", "-o", type=Path, default=paths.build_dir(), help="build folder (default: ./build)")
    ap.add_argument("--only", nargs="+", metavar="COMPONENT", help=f"subset of {', '.join(system.COMPONENTS)}")


def run(args) -> int:
    t0 = time.perf_counter()
    try:
        ssp = build_system(args.output, args.only)
    except ValueError as e:
        print(f"error: {e}")
        return 2
    for f in sorted((Path(args.output) / "fmus").glob("*.fmu")) + ([] if args.only else sorted(ssp.glob("*.ssp"))):
        print(f)
    print(f"built in {time.perf_counter() - t0:.1f} s")
    return 0
