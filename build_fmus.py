"""Build the five components as FMI 2.0 co-simulation FMUs and the SSP archives into build/.

    python build_fmus.py [--output build] [--only platform gyro]

The same as ``gyroalign build`` (gyroalign/packaging/build.py): build/fmus/<Model>.fmu and
build/ssp/<experiment>.ssp. Nothing outside build/ is written; ``gyroalign docs``
regenerates the README port tables and ssp/.
"""
import sys

from gyroalign.packaging.build import main

if __name__ == "__main__":
    sys.exit(main())
