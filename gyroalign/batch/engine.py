"""The batch on Dask: a LocalCluster (or a given scheduler), at most one run per worker thread in flight, the
journal a rerun resumes from, the table at the end."""
from __future__ import annotations

import asyncio
import contextlib
import errno
import io
import itertools
import json
import logging
import math
import os
import socket
import time
from pathlib import Path

import numpy as np
import pandas as pd

from gyroalign import experiments, progress
from gyroalign.batch.planning import _CONNECTORS, SEEDS, BatchError, Run, expand, plan, swept_names
from gyroalign.batch.plot import summary_plot
from gyroalign.batch.scores import SCORE_COLUMNS
from gyroalign.batch.worker import execute
from gyroalign.cosim import master
from gyroalign.files import atomic_write

# ---- the batch -----------------------------------------------------------------------------------

JOURNAL, TABLE_CSV, TABLE_PARQUET, SUMMARY, SIGNALS = "runs.jsonl", "runs.csv", "runs.parquet", "summary.png", "signals"


def default_workers() -> int:
    """One worker process per core this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


RETRIES = 1  # times the scheduler of our LocalCluster reruns a run whose worker died under it


# Dask settings of our LocalCluster: each periodic callback wakes a process's event loop, which in a
# worker takes the GIL from the run (benchmarks/bench_batch.py, psutil's per-thread CPU, 2 workers on
# 2 cores: everything but the two run threads used 10.5 % of a core with Dask's defaults, 3.0 % with these)
CLUSTER_CONFIG = {
    "distributed.scheduler.allowed-failures": RETRIES,
    "distributed.worker.profile.enabled": False,  # the statistical profiler: a stack sample every 10 ms
    "distributed.admin.tick.interval": "1s",  # the event-loop health check, every 20 ms by default
    "distributed.admin.system-monitor.interval": "5s",  # CPU/memory/IO samples, every 500 ms
    "distributed.worker.memory.monitor-interval": "1s",  # the nanny's and worker's RSS check, every 100 ms
    "distributed.scheduler.work-stealing": False,  # one run per thread in flight: nothing to steal
    "distributed.admin.system-monitor.gil.enabled": False,  # with gilknocker installed: a poll every 1 ms
}


@contextlib.contextmanager
def local_cluster(workers: int | None = None, config: dict | None = None):
    """The LocalCluster ``run`` starts: ``workers`` single-threaded worker processes (default: one per
    core) under nannies that restart a worker that dies; a run whose worker died under it is retried
    RETRIES times, then it fails with KilledWorker. CLUSTER_CONFIG: no statistical profiler (the
    dashboard's Profile tab stays empty) and fewer wake-ups of the event loops (its CPU and memory
    plots sampled every 5 s); ``config`` instead of CLUSTER_CONFIG (e.g. to measure Dask's defaults)."""
    import dask
    from dask.distributed import LocalCluster

    # dashboard_address ":0": the scheduler's HTTP server on a free port (8787 may be another cluster's)
    with dask.config.set(CLUSTER_CONFIG if config is None else config), \
            LocalCluster(n_workers=workers or default_workers(), threads_per_worker=1, processes=True,
                         dashboard_address=":0", silence_logs=logging.ERROR) as cluster:
        yield cluster


WORKER_WAIT = 30.0  # s to wait for a worker on a scheduler that has none


@contextlib.contextmanager
def client(workers: int | None = None, scheduler: str | None = None):
    """A dask.distributed Client: of the scheduler at ``scheduler`` (BatchError if it cannot be reached,
    or has no worker within WORKER_WAIT s), or of ``local_cluster(workers)``."""
    from dask.distributed import Client

    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer))
                                or workers < 1):
        raise BatchError(f"workers={workers!r}: must be an integer ≥ 1")
    if not scheduler:
        with local_cluster(workers) as cluster, Client(cluster) as c:
            yield c
        return
    from distributed.comm import parse_address, parse_host_port

    try:  # the address parsed first: a Client refused for a malformed one is left half-started
        parse_host_port(parse_address(scheduler)[1])
        c = Client(scheduler)
    except (ValueError, TypeError, OSError, ImportError, TimeoutError, asyncio.TimeoutError) as e:
        # malformed, nothing listens, a timeout, a version clash
        raise BatchError(f"cannot connect to the Dask scheduler at {scheduler!r}: {e}") from None
    with c:
        if not c.nthreads():
            try:
                c.wait_for_workers(1, timeout=WORKER_WAIT)
            except (TimeoutError, asyncio.TimeoutError):
                raise BatchError(f"the Dask scheduler at {scheduler!r} has no workers "
                                 f"(waited {WORKER_WAIT:g} s)") from None
        yield c


def failure(run: Run, e: BaseException) -> dict:
    """The row of a run whose future failed (its worker died under it, or the cluster went away): a
    worker crash (dask's KilledWorker) says so in words, anything else as ``Type: message``."""
    from dask.distributed import KilledWorker

    if isinstance(e, KilledWorker):
        worker, n = getattr(e.last_worker, "address", e.last_worker), e.allowed_failures + 1
        message = (f"KilledWorker: worker crash: the worker process died while running this run, on "
                   f"{n} attempt{'s' * (n > 1)}, the last on {worker} (killed by a signal, out of "
                   "memory, or a crash in an FMU's native code: see that worker's log); rerun the batch into "
                   "the same folder to retry it")
    else:
        message = f"{type(e).__name__}: {e}"
    return {**run.row(), "status": "error", "error": message}


def task_key(run: Run) -> str:
    """The Dask key of ``run``'s task (on the dashboard, in the scheduler's and workers' logs)."""
    return f"gyroalign-run-{run.key}"


def _slots(c) -> int:
    """Runs to keep in flight: one per worker thread the cluster has now (at least one)."""
    return max(1, sum(c.nthreads().values()))


def _clear_partial_signals(signal_dir: str, runs: list[Run]) -> None:
    """Remove the temporary signal files ``runs`` left when their worker died while writing one."""
    for r in runs:
        for tmp in Path(signal_dir).glob(f".{r.key}.parquet.*"):
            tmp.unlink(missing_ok=True)


def read_journal(out: Path) -> dict:
    """key -> row of the runs recorded in ``out``/runs.jsonl (a line cut short by an interruption is skipped)."""
    rows = {}
    path = Path(out) / JOURNAL
    if path.is_file():
        for line in path.read_text().splitlines():
            with contextlib.suppress(json.JSONDecodeError):
                row = json.loads(line)
                rows[row["key"]] = row
    return rows


def _journal(out: Path):
    """``out``/runs.jsonl opened for appending, on a line of its own (after a line cut short)."""
    f = open(out / JOURNAL, "a+")
    if f.tell() and (f.seek(f.tell() - 1), f.read(1))[1] != "\n":
        f.write("\n")
    return f


def _json(v):
    return v.item() if isinstance(v, np.generic) else str(v)


def _check_output_folder(out: Path) -> None:
    """BatchError if ``out`` is a file, or its nearest existing ancestor is not a folder this process may
    write into (checked before a cluster starts)."""
    if out.exists() and not out.is_dir():
        raise BatchError(f"output folder {str(out)!r}: a file of that name exists")
    base = out.absolute()
    while not base.exists():
        base = base.parent
    if not base.is_dir() or not os.access(base, os.W_OK | os.X_OK):
        raise BatchError(f"output folder {str(out)!r}: cannot be created in {str(base)!r} "
                         f"({'not a folder' if not base.is_dir() else 'not writable'})")


def _output_folder(out: Path) -> None:
    """Create ``out`` (and its parents); BatchError naming the path if that cannot be done."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise BatchError(f"output folder {str(out)!r}: a file of that name exists") from None
    except OSError as e:
        raise BatchError(f"output folder {str(out)!r}: {e.strerror or e}") from None


def append_line(f, line: str) -> None:
    """Append ``line`` to the open file ``f`` whole or not at all (a short write is cut back off);
    BatchError naming the file if it cannot be written (a full disk: a rerun computes the row again)."""
    f.flush()
    fd, data = f.fileno(), line.encode()
    end = os.lseek(fd, 0, os.SEEK_END)
    try:
        if os.write(fd, data) != len(data):
            raise OSError(errno.ENOSPC, "short write (disk full?)")
    except OSError as e:
        with contextlib.suppress(OSError):
            os.ftruncate(fd, end)
        raise BatchError(f"journal {f.name}: {e.strerror or e}: the row of this run is not recorded (a rerun "
                         f"computes it again)") from None


LOCK = ".sweep.lock"  # in the output folder while a sweep owns it: {"pid", "host", "since"}


class _FolderLock:
    """One sweep at a time in an output folder: ``take`` creates LOCK (O_EXCL) or raises BatchError
    saying which sweep holds it (a lock of a process that no longer runs on this host is taken
    over); ``release`` removes it. Taken at most once."""

    def __init__(self, out: Path):
        self.path, self.held = out / LOCK, False

    def take(self) -> None:
        if self.held:
            return
        me = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%d %H:%M:%S %Z")}
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                holder = self._holder()
                if holder.get("host") == me["host"] and not _alive(holder.get("pid")):
                    self.path.unlink(missing_ok=True)  # its sweep is gone
                    continue
                raise BatchError(f"output folder {str(self.path.parent)!r} is in use by another sweep (pid "
                                 f"{holder.get('pid')} on {holder.get('host')}, since {holder.get('since')}); "
                                 f"wait for it to end, or delete {str(self.path)!r} if it is gone") from None
            except OSError as e:
                raise BatchError(f"output folder {str(self.path.parent)!r}: {e.strerror or e}") from None
            with os.fdopen(fd, "w") as f:
                json.dump(me, f)
            self.held = True
            return
        raise BatchError(f"output folder {str(self.path.parent)!r}: could not take {LOCK}")

    def _holder(self) -> dict:
        try:
            d = json.loads(self.path.read_text())
            return d if isinstance(d, dict) else {}
        except (OSError, ValueError):
            return {}

    def release(self) -> None:
        if self.held:
            self.path.unlink(missing_ok=True)
            self.held = False


def _alive(pid) -> bool:
    """Whether process ``pid`` runs on this host (True when it cannot be told)."""
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def check_signals(runs: list[Run], signals: list[str]) -> list[str]:
    """The scalar connector names ``signals`` ask for (``name[*]``: every element), BatchError with
    the close names for one that the runs' systems do not have."""
    names = {}
    for ssp, guids in dict.fromkeys((r.ssp, r.guids) for r in runs):
        if _CONNECTORS.get(ssp, (None,))[0] != guids:  # not planned in this process, or rebuilt since
            with master.System(ssp) as s:
                _CONNECTORS[ssp] = tuple(sorted(s.guids.items())), s.connector_names()
        names.update(expand(signals, _CONNECTORS[ssp][1], "signal"))
    return list(dict.fromkeys(n for ns in names.values() for n in ns))


def _uniform(table: pd.DataFrame, columns) -> None:
    """Columns holding values of several types (a swept number list with a text value in it) as text,
    so that the table can be written as Parquet; missing values stay missing."""
    def missing(v) -> bool:
        return v is None or (isinstance(v, float) and math.isnan(v))

    for c in columns:
        if len({type(v) for v in table[c] if not missing(v)}) > 1:
            table[c] = [v if missing(v) else str(v) for v in table[c]]


def run(runs: list[Run], out: str | os.PathLike | None = None, signals: list[str] | None = None,
        workers: int | None = None, scheduler: str | None = None, show_progress: bool | None = None) -> pd.DataFrame:
    """Co-simulate ``runs`` on Dask (see the module doc); the table, one row per run in ``runs``' order.
    ``out``: the folder for the journal (resume), the table, the summary plot and the signal files,
    created once the cluster is reached. BatchError (nothing run, nothing written) for an output path
    that is a file, a signal no system has, or a cluster that cannot be reached."""
    out = Path(out) if out is not None else None
    if signals and out is None:
        raise BatchError("signals need an output folder")
    if out is not None:
        _check_output_folder(out)
    signals = check_signals(runs, signals) if signals else None
    lock = _FolderLock(out) if out is not None else None
    try:
        if out is not None and out.is_dir():
            lock.take()  # before the journal is read: a second sweep cannot start on the same runs
        return _run_locked(runs, out, signals, workers, scheduler, show_progress, lock)
    finally:
        if lock is not None:
            lock.release()


def _run_locked(runs, out, signals, workers, scheduler, show_progress, lock) -> pd.DataFrame:
    """``run`` with the output folder's lock held (or taken as soon as the folder is made)."""
    done = {k: row for k, row in (read_journal(out) if out else {}).items() if row.get("status") == "ok"}
    todo = [r for r in runs if r.key not in done]
    rows = dict(done)
    if todo:
        with client(workers, scheduler) as c:
            signal_dir = str(out / SIGNALS) if signals else None
            if out is not None:
                _output_folder(out)
                lock.take()
            if signal_dir:
                os.makedirs(signal_dir, exist_ok=True)
                _clear_partial_signals(signal_dir, todo)
            with _journal(out) if out else contextlib.nullcontext() as journal:
                _run_all(c, todo, signals, signal_dir, journal, rows, show_progress)
    table = pd.DataFrame([rows[r.key] for r in runs], columns=_columns(runs))
    table[[*SEEDS, "pid"]] = table[[*SEEDS, "pid"]].astype("Int64")  # missing (own seeds, crashed worker): empty
    _uniform(table, swept_names(runs))
    if out is not None:
        _output_folder(out)  # made above, or read from; but not yet for a batch of no runs
        lock.take()
        buf = io.BytesIO()
        table.to_parquet(buf, index=False)
        for name, data in ((TABLE_CSV, table.to_csv(index=False)), (TABLE_PARQUET, buf.getvalue()),
                           (SUMMARY, summary_plot(table, swept_names(runs)))):
            try:
                atomic_write(out / name, data)
            except OSError as e:
                raise BatchError(f"{out / name}: {e.strerror or e} (the runs are in {out / JOURNAL}: a rerun "
                                 f"writes the tables)") from None
    return table


def _run_all(c, todo: list[Run], signals, signal_dir, journal, rows: dict, show_progress) -> None:
    """Submit ``todo`` to client ``c``, one run per worker thread in flight, the next as one finishes
    (dask counts a dying worker against every run it holds, so queued runs would share the blame of
    a crash); each row into ``rows`` and the journal as it arrives."""
    from dask.distributed import as_completed

    waiting, futures, done_futures, lost = iter(todo), {}, as_completed(), []

    def top_up():
        if lost:
            return
        try:
            free = _slots(c) - len(futures)
        except Exception as e:  # the scheduler went away: the runs not yet submitted fail with it
            lost.append(e)
            return
        for r in itertools.islice(waiting, max(0, free)):
            fut = c.submit(execute, r, signals, signal_dir, key=task_key(r))
            futures[fut] = r
            done_futures.add(fut)

    def record(row):
        rows[row["key"]] = row
        if journal:
            append_line(journal, json.dumps(row, default=_json) + "\n")

    top_up()
    for fut in progress.bar(done_futures, total=len(todo), desc="runs", enabled=show_progress):
        r = futures.pop(fut)
        try:
            row = fut.result()
        except Exception as e:  # the worker died under it (KilledWorker) or the cluster went away
            row = failure(r, e)
        fut.release()
        top_up()
        record(row)
    if lost:
        for r in waiting:
            record(failure(r, lost[0]))



def _columns(runs: list[Run]) -> list[str]:
    return ["key", "experiment", *swept_names(runs), *SEEDS, "status", "error", *SCORE_COLUMNS, "wall_s", "pid"]


def sweep(experiment=experiments.DEFAULT, grid: dict | None = None, zipped: dict | None = None, seeds=None,
          stop_time: float | None = None, master_name: str = "gauss-seidel", **run_options) -> pd.DataFrame:
    """``run(plan(…))``: the table of a sweep (``run_options``: out, signals, workers, scheduler, show_progress)."""
    return run(plan(experiment, grid, zipped, seeds, stop_time, master_name), **run_options)
