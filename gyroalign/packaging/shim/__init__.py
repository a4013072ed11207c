"""The C sources of the FMUs' linux64 binary (compiled by gyroalign.packaging.fmu_build)."""
