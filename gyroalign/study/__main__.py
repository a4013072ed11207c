"""``python -m gyroalign.study``: the estimator study (gyroalign.study.estimators; also ``gyroalign study``)."""
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")

from gyroalign.study.estimators import main  # noqa: E402  (after the thread count, which numpy reads at import)

sys.exit(main())
