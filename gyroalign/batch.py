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
from __future__ import annotations

import asyncio
import contextlib
import errno
import hashlib
import io
import itertools
import json
import logging
import math
import os
import re
import socket
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from gyroalign_components.common.ports import EULER

from . import experiments, master, progress, scoring, ssp_system, system
from .files import atomic_write, replacing

SEEDS = ("gyro.seed", "platform.seed", "motion_profile.seed")
ESTIMATES = {"gyro": "compensator.att_gyro", "fk": "platform.att_fk", "ekf": "fuzzy_ekf.att_est"}
STATS = ("rms", "max", "drift")
SCORED = ["motion_profile.running"] + [f"{f}[{i}]" for f in (scoring.TRUTH, *ESTIMATES.values()) for i in (1, 2, 3)]
JOURNAL, TABLE_CSV, TABLE_PARQUET, SUMMARY, SIGNALS = "runs.jsonl", "runs.csv", "runs.parquet", "summary.png", "signals"


class BatchError(ValueError):
    """The batch cannot be planned as asked (unknown parameter, lists of unequal length, …)."""


@dataclass(frozen=True)
class Run:
    """One co-simulation of a batch. ``swept``: (name as given, value) pairs; ``values``: the scalar
    parameters handed to the master (the swept ones expanded, then the seeds)."""

    experiment: str
    swept: tuple
    seeds: tuple | None  # (gyro, platform, motion) or None: the experiment's own
    stop_time: float | None
    master_name: str
    values: tuple
    guids: tuple  # ((component, FMU GUID), …) of the system planned on
    key: str
    ssp: str  # the experiment's .ssp, resolved where the batch was planned (workers may run elsewhere)

    def row(self) -> dict:
        """The run's identity columns."""
        seeds = dict(zip(SEEDS, self.seeds)) if self.seeds else dict.fromkeys(SEEDS)
        return {"key": self.key, "experiment": self.experiment, **dict(self.swept), **seeds}


def run_key(experiment: str, values: dict, stop_time, master_name: str, guids: dict) -> str:
    """Hash of what determines a run's result: experiment, scalar parameters, stop time, master, FMU GUIDs."""
    doc = {"experiment": experiment, "values": sorted((k, repr(v)) for k, v in values.items()),
           "stop_time": repr(stop_time), "master": master_name, "guids": sorted(guids.items())}
    return hashlib.sha256(json.dumps(doc).encode()).hexdigest()[:16]


def expand(names, known: list[str], what: str = "parameter") -> dict:
    """Given name -> the scalar SSP names it sets (``name[*]``: every element); BatchError naming
    the close known names for an unknown one (``what``: the kind of name, for the message)."""
    out = {}
    for name in names:
        if name.endswith("[*]"):
            out[name] = [k for k in known if k.startswith(name[:-2])]
        else:
            out[name] = [name] if name in known else []
        if not out[name]:
            hint = ssp_system.suggest(name.removesuffix("[*]"), known)
            if name.removesuffix("[*]") + "[1]" in known:
                hint += f" (or {name}[*] for every element)"
            raise BatchError(f"unknown {what} {name!r}{hint}")
    return out


def _as_list(v) -> list:
    return list(v) if isinstance(v, (list, tuple, np.ndarray, range)) else [v]


def points(grid: dict | None = None, zipped: dict | None = None) -> list[dict]:
    """Every combination of the ``grid`` values (crossed) with each position of the ``zipped``
    lists (all of one length): a list of {name: value}."""
    grid = {k: _as_list(v) for k, v in (grid or {}).items()}
    zipped = {k: _as_list(v) for k, v in (zipped or {}).items()}
    if len({len(v) for v in zipped.values()}) > 1:
        raise BatchError("zipped lists of unequal length: " + ", ".join(f"{k} ({len(v)})" for k, v in zipped.items()))
    both = set(grid) & set(zipped)
    if both:
        raise BatchError(f"{sorted(both)[0]!r} is both in the grid and in the zipped lists")
    crossed = [dict(zip(grid, vs)) for vs in itertools.product(*grid.values())]
    together = [dict(zip(zipped, vs)) for vs in zip(*zipped.values())] if zipped else [{}]
    return [{**g, **z} for g in crossed for z in together]


def _seed_triple(s) -> tuple:
    """(gyro, platform, motion) seeds from an int or a triple of ints (never cut or wrapped; the
    range is the FMU variables', checked in ``plan``)."""
    def whole(x) -> bool:
        return isinstance(x, (int, np.integer)) and not isinstance(x, bool)
    if whole(s):
        return (int(s),) * 3
    if isinstance(s, (str, bytes)) or not hasattr(s, "__len__") or len(s) != 3 or not all(map(whole, s)):
        raise BatchError(f"seed {s!r}: an int or a (gyro, platform, motion) triple of ints")
    return tuple(int(x) for x in s)


def plan(experiment=experiments.DEFAULT, grid: dict | None = None, zipped: dict | None = None, seeds=None,
         stop_time: float | None = None, master_name: str = "gauss-seidel") -> list[Run]:
    """The runs of a sweep: experiment(s) (names or .ssp paths) × grid/zipped points × seeds."""
    exps = [experiment] if isinstance(experiment, (str, os.PathLike)) else list(experiment)
    pts = points(grid, zipped)
    if not pts:
        raise BatchError("nothing to run: a grid list is empty")
    seed_list = [None] if seeds is None else [_seed_triple(s) for s in seeds]
    if not seed_list:
        raise BatchError("nothing to run: no seeds")
    if stop_time is not None and not (isinstance(stop_time, (int, float)) and 0 < stop_time < math.inf):
        raise BatchError(f"stop_time={stop_time!r}: must be a finite number > 0")
    if stop_time is not None:
        _checked(master.step_count, stop_time, system.DT)
    runs = []
    for exp in map(str, exps):
        with master.System(exp) as s:
            known, guids, ssp = s.parameter_names(), s.guids, str(s.ssp.resolve())
            guid_key = tuple(sorted(guids.items()))
            _CONNECTORS[ssp] = guid_key, s.connector_names()
            names = expand(pts[0], known)
            given = {(n, repr(v)): (n, v) for pt in pts for g, v in pt.items() for n in names[g]}
            given.update({(n, repr(v)): (n, v) for sd in seed_list for n, v in zip(SEEDS, sd or ())})
            for n, v in given.values():  # every value as the FMU takes it, before any run
                _checked(ssp_system.parameter_values, s.instances, None, {n: v})
        scalars = [n for ns in names.values() for n in ns] + (list(SEEDS) if seeds is not None else [])
        twice = sorted({n for n in scalars if scalars.count(n) > 1})
        if twice:
            raise BatchError(f"{twice[0]} is set twice (by two swept names, or swept and set by seeds)")
        for pt in pts:
            for sd in seed_list:
                values = {n: v for given, v in pt.items() for n in names[given]}
                values.update(zip(SEEDS, sd or ()))
                key = run_key(exp, values, stop_time, master_name, guids)
                runs.append(Run(exp, tuple(pt.items()), sd, stop_time, master_name, tuple(values.items()),
                                guid_key, key, ssp))
    seen = set()
    for r in runs:
        if r.key in seen:
            raise BatchError(f"run {r.row()} appears twice")
        seen.add(r.key)
    return runs


def _checked(f, *args):
    """f(*args), its SimulationError as a BatchError with the same message."""
    try:
        return f(*args)
    except ssp_system.SimulationError as e:
        raise BatchError(str(e)) from None


def parse_value(text: str):
    """A command-line value: an int, else a float, else the text itself (the master converts it to
    the FMU variable's type)."""
    for typ in (int, float):
        try:
            return typ(text)
        except ValueError:
            pass
    return text


def parse_set(text: str) -> tuple[str, str]:
    """``name=value`` -> (name, value text); BatchError otherwise."""
    name, eq, value = text.partition("=")
    if not eq or not name.strip():
        raise BatchError(f"--set {text!r}: expected component.variable=value")
    return name.strip(), value.strip()


def parse_seeds(text: str) -> list[int]:
    """``1-20``, ``1,3,5``, ``1-3,7`` -> the seeds (each range from low to high)."""
    out = []
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise BatchError(f"--seeds {text!r}: expected integers ≥ 0 and ranges such as 1-20,25")
        lo, hi = int(m[1]), int(m[2] or m[1])
        if hi < lo:
            raise BatchError(f"--seeds {text!r}: the range {part.strip()} runs backwards (write {hi}-{lo})")
        out += range(lo, hi + 1)
    return out


# ---- one run, on a worker ------------------------------------------------------------------------

_SYSTEMS: dict = {}  # .ssp path -> master.System: this process's loaded systems, kept across runs
_CONNECTORS: dict = {}  # .ssp path -> (its FMUs' GUIDs, its connector names), from plan


def _system(run: Run) -> master.System:
    """This process's loaded system of ``run``'s scenario, reloaded if its FMUs changed since: its .ssp
    as resolved where the batch was planned, or, on a worker that does not see that path, the
    experiment as named (the GUID check below refuses other FMUs)."""
    s = _SYSTEMS.get(run.ssp)
    if s is None or tuple(sorted(s.guids.items())) != run.guids:
        if s is not None:
            s.close()
        s = _SYSTEMS[run.ssp] = master.System(run.ssp if os.path.isfile(run.ssp) else run.experiment)
        if tuple(sorted(s.guids.items())) != run.guids:
            raise master.SimulationError("the FMUs changed since the batch was planned (rebuilt?): plan it again")
    return s


def score_row(r: np.ndarray) -> dict:
    """``<estimate>.<stat>.<axis>`` of every estimate in ESTIMATES against the truth (scoring.score)."""
    out = {}
    for est, field in ESTIMATES.items():
        sc = scoring.score(r, field)
        for stat in STATS:
            out.update({f"{est}.{stat}.{axis}": float(x) for axis, x in zip(EULER, getattr(sc, stat))})
    return out


def execute(run: Run, signals: list[str] | None = None, signal_dir: str | None = None) -> dict:
    """Co-simulate ``run`` on this process's loaded system: its row, status ``ok`` with the scores or
    ``error`` with the message. ``signals`` (with ``signal_dir``): written to ``<key>.parquet`` there."""
    t0 = time.perf_counter()
    row = {**run.row(), "status": "ok", "error": ""}
    try:
        record = list(dict.fromkeys(SCORED + list(signals or ())))
        r = _system(run).simulate(run.stop_time, run.master_name, record=record, parameters=dict(run.values),
                                  progress=False)
        row.update(score_row(r))
        if signals:
            table = pd.DataFrame({n: r[n] for n in ["time", *signals]})
            with replacing(Path(signal_dir) / f"{run.key}.parquet") as tmp:
                table.to_parquet(tmp, index=False)
    except Exception as e:  # the run failed: recorded, the batch goes on
        row.update(status="error", error=f"{type(e).__name__}: {e}")
    row["wall_s"] = time.perf_counter() - t0
    row["pid"] = os.getpid()
    return row


# ---- the batch -----------------------------------------------------------------------------------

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


def swept_names(runs: list[Run]) -> list[str]:
    """The swept parameter names (as given), in order of first appearance."""
    return list(dict.fromkeys(n for r in runs for n, _ in r.swept))


def _columns(runs: list[Run]) -> list[str]:
    scores = [f"{e}.{s}.{a}" for e in ESTIMATES for s in STATS for a in EULER]
    return ["key", "experiment", *swept_names(runs), *SEEDS, "status", "error", *scores, "wall_s", "pid"]


def sweep(experiment=experiments.DEFAULT, grid: dict | None = None, zipped: dict | None = None, seeds=None,
          stop_time: float | None = None, master_name: str = "gauss-seidel", **run_options) -> pd.DataFrame:
    """``run(plan(…))``: the table of a sweep (``run_options``: out, signals, workers, scheduler, show_progress)."""
    return run(plan(experiment, grid, zipped, seeds, stop_time, master_name), **run_options)


# ---- the summary plot ----------------------------------------------------------------------------

def summary_plot(table: pd.DataFrame, swept: list[str], stat: str = "rms") -> bytes:
    """PNG: ``stat`` of each estimate against the first swept parameter (else the experiment), one
    panel per axis; a line per estimate (and value of the other swept parameters), its points the
    mean over the seeds, the bars their min … max."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = swept[0] if swept else "experiment"
    ok = table[table["status"] == "ok"]
    others = [c for c in swept[1:] + (["experiment"] if swept else []) if ok[c].nunique(dropna=False) > 1]
    numeric = pd.api.types.is_numeric_dtype(ok[x]) if len(ok) else False
    levels = sorted(ok[x].unique()) if numeric else list(dict.fromkeys(ok[x]))
    fig, axs = plt.subplots(1, 3, figsize=(13, 4), sharex=True)
    for j, axis in enumerate(EULER):
        ax = axs[j]
        for est in ESTIMATES:
            col = f"{est}.{stat}.{axis}"
            for other, g in ok.groupby(others, sort=False, dropna=False) if others else [((), ok)]:
                s = g.groupby(x, sort=False)[col].agg(["mean", "min", "max"]).reindex(
                    [v for v in levels if v in set(g[x])])
                pos = s.index.to_numpy(dtype=float) if numeric else [levels.index(v) for v in s.index]
                other = other if isinstance(other, tuple) else (other,)
                label = " ".join([est, *(f"{c}={v}" for c, v in zip(others, other))])
                ax.errorbar(pos, s["mean"], yerr=[s["mean"] - s["min"], s["max"] - s["mean"]], marker="o",
                            capsize=3, label=label)
        ax.set_title(axis)
        ax.set_xlabel(x)
        if stat != "drift":
            ax.set_yscale("log")
        if not numeric:
            ax.set_xticks(range(len(levels)), [str(v) for v in levels], rotation=30)
        elif levels and min(levels) > 0 and max(levels) > 10 * min(levels):
            ax.set_xscale("log")
    axs[0].set_ylabel(f"{stat} error against truth ({'°/min' if stat == 'drift' else '°'})")
    axs[-1].legend(fontsize=7)
    failed = len(table) - len(ok)
    fig.suptitle(f"{len(ok)} runs" + (f", {failed} failed (not drawn)" if failed else "")
                 + ("; bars: min … max over the seeds" if table["gyro.seed"].notna().any() else ""))
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
