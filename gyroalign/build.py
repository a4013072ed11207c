"""The one build: components → FMUs, the system → SSP archives (``gyroalign build`` and
``python build_fmus.py`` both call ``build_system``). A build writes nothing outside its
folder (gyroalign.docs regenerates the generated parts of tracked files).

``build_system(out)``: ``out/fmus/<Model>.fmu`` for every component (fmu_build.build_fmu, staged
in ``out/fmu_src``), the SSD and SSV sources generated into ``out/ssp_src`` and packed with the
FMUs into ``out/ssp/<experiment>.ssp`` (ssp_build). With ``only``, just those FMUs (an .ssp needs
all five).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from . import fmu_build, paths, ssp_build, system


def build_fmus(out: Path, only=None) -> list[Path]:
    """The FMUs of ``only`` (default: every component) into ``out/fmus``."""
    names = list(only or system.COMPONENTS)
    unknown = sorted(set(names) - set(system.COMPONENTS))
    if unknown:
        raise ValueError(f"unknown component {unknown[0]!r}; known: {', '.join(system.COMPONENTS)}")
    out = Path(out)
    return [fmu_build.build_fmu(n, system.COMPONENTS[n], out / "fmus", out / "fmu_src") for n in names]


def build_system(out: Path, only=None) -> Path:
    """Build the FMUs and (without ``only``) every .ssp under ``out``; returns ``out/ssp``."""
    out = Path(out)
    build_fmus(out, only)
    if not only:
        ssp_build.write_ssp_sources(out / "ssp_src")
        ssp_build.pack(out / "fmus", out / "ssp", out / "ssp_src")
    return out / "ssp"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gyroalign build", description="Build the FMUs and the SSP archives.")
    add_arguments(ap)
    return run(ap.parse_args(argv))


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--out", type=Path, default=paths.build_dir(), help="build folder (default: ./build)")
    ap.add_argument("--only", nargs="+", metavar="COMPONENT", help=f"subset of {', '.join(system.COMPONENTS)}")


def run(args) -> int:
    t0 = time.perf_counter()
    try:
        ssp = build_system(args.out, args.only)
    except ValueError as e:
        print(f"error: {e}")
        return 2
    for f in sorted((Path(args.out) / "fmus").glob("*.fmu")) + ([] if args.only else sorted(ssp.glob("*.ssp"))):
        print(f)
    print(f"built in {time.perf_counter() - t0:.1f} s")
    return 0
