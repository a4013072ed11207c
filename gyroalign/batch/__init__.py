"""Batch co-simulation: parameter sweeps and Monte Carlo of the SSP system on dask.distributed.

A batch (``plan``) is every combination of the ``grid`` values (crossed) with each position of the
``zipped`` lists (taken together), times the seeds, times the experiments. Parameters are SSP names
``component.variable`` (``gyro.arw[1]``, ``fuzzy_ekf.weighting``); ``name[*]`` sets every element
of a vector to the same value. A seed ``s`` sets gyro, platform and motion-profile seeds to ``s``;
a triple sets them to (gyro, platform, motion).

``run`` co-simulates each run through the FMUs on a Dask cluster: a LocalCluster of single-threaded
worker processes (one per core by default) or the scheduler at ``scheduler`` (its workers must see
the same files). Each worker keeps one loaded ``master.System`` per scenario for all its runs (the
FMUs are unpacked and loaded once). A run that fails — a bad parameter value, an FMU error, a
crashed worker — becomes a row with status ``error`` and its message; the others go on. At most one
run per worker thread is in flight, so a worker that dies (killed, out of memory, a crash in an FMU's
native code) takes only the run it was executing with it: the scheduler retries that run on another
worker (once on our LocalCluster; ``distributed.scheduler.allowed-failures`` on a cluster of one's own)
and then records it as a worker crash (``KilledWorker: …``); a rerun into the same folder retries it.

The table: one row per run — ``experiment``, the swept parameters, the seeds, ``status``,
``error``, ``<estimate>.<rms|max|drift>.<axis>`` of every attitude estimate against the truth
(gyroalign/scoring.py: RMS and max |e| in °, drift in °/min), ``wall_s`` and the worker's ``pid``.
One sweep at a time owns an output folder (``.sweep.lock`` while it runs; a second is refused, naming
the first's pid and host). With an output folder each finished row is appended to ``runs.jsonl`` as
it arrives; a rerun into that folder skips the runs already there with status ok (the key: a hash
of the run and the FMUs' GUIDs). At the end: ``runs.csv``, ``runs.parquet``, ``summary.png``; with ``signals``,
``signals/<key>.parquet`` per run.
"""
from gyroalign.batch.engine import (
    CLUSTER_CONFIG,
    JOURNAL,
    SIGNALS,
    SUMMARY,
    TABLE_CSV,
    TABLE_PARQUET,
    check_signals,
    client,
    default_workers,
    local_cluster,
    read_journal,
    run,
    sweep,
)
from gyroalign.batch.planning import (
    SEEDS,
    BatchError,
    Run,
    expand,
    parse_seeds,
    parse_set,
    parse_value,
    plan,
    points,
    run_key,
    swept_names,
)
from gyroalign.batch.plot import summary_plot
from gyroalign.batch.scores import ESTIMATES, SCORE_COLUMNS, SCORED, STATS, score_column, score_row
from gyroalign.batch.worker import execute

__all__ = ["CLUSTER_CONFIG", "ESTIMATES", "JOURNAL", "SCORED", "SCORE_COLUMNS", "SEEDS", "SIGNALS", "STATS",
           "SUMMARY", "TABLE_CSV", "TABLE_PARQUET", "BatchError", "Run", "check_signals", "client",
           "default_workers", "execute", "expand", "local_cluster", "parse_seeds", "parse_set", "parse_value",
           "plan", "points", "read_journal", "run", "run_key", "score_column", "score_row", "summary_plot", "sweep",
           "swept_names"]
