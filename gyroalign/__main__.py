"""``python -m gyroalign``: the command line (gyroalign/cli.py)."""
import sys

from gyroalign.cli import main

sys.exit(main())
