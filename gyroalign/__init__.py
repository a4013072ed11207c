"""gyroalign tooling: building the FMUs and SSP archives (``packaging``), the co-simulation engine and the
monolithic chain (``cosim``), the thesis's procedures and report (``thesis``), the estimator study
(``study``), validation and fault injection (``validation``), batch runs (``batch``) and the CLI. The model
cores are the package ``gyroalign_components`` (the repository's ``components/`` folder)."""
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("gyroalign")
except PackageNotFoundError:  # a source tree that is not installed
    __version__ = "unknown"
