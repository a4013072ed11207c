"""Where things are, for any install (editable, wheel, ``--target``).

Shipped data is read through ``importlib.resources`` from the installed packages:
``gyroalign_components`` (the model cores, their README, reference results and
profiles), ``gyroalign.packaging.shim`` (the FMU binary's C sources), ``gyroalign.cosim`` (the master's C loop) and
``gyroalign/calibrations`` (the shipped calibration parameter sets). What the
tools make goes under a folder the user chooses, by default the current
directory: ``build/`` (FMUs, SSP archives) and ``results/``.
"""
from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path


def package_dir(package: str) -> Path:
    """The folder of an installed package (its data files live there)."""
    return Path(str(files(package)))


def components_dir() -> Path:
    return package_dir("gyroalign_components")


def shim_dir() -> Path:
    """The C sources of the FMUs' linux64 binary."""
    return package_dir("gyroalign.packaging.shim")


def loop_source_dir() -> Path:
    """The C source of the master's inner loop."""
    return package_dir("gyroalign.cosim")


CALIBRATIONS_ENV = "GYROALIGN_CALIBRATIONS"


def calibrations_dir() -> Path:
    """The calibrations the experiments take: the folder $GYROALIGN_CALIBRATIONS names (one holding
    static_offline.ssv, alignment_mounting.ssv and alignment_full.ssv, e.g. what ``gyroalign align`` and
    ``calibrate`` wrote), else the shipped ones."""
    return Path(os.environ[CALIBRATIONS_ENV]) if os.environ.get(CALIBRATIONS_ENV) else shipped_calibrations_dir()


def shipped_calibrations_dir() -> Path:
    return package_dir("gyroalign") / "calibrations"


def build_dir() -> Path:
    """Build products (FMUs, SSP archives) by default: ./build."""
    return Path.cwd() / "build"


def results_dir() -> Path:
    """Results by default: ./results."""
    return Path.cwd() / "results"
