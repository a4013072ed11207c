"""One run, on a worker: this process's loaded systems, kept across its runs, and the run's row."""
from __future__ import annotations

import os
import time
from pathlib import Path

import pandas as pd

from gyroalign.batch.planning import Run
from gyroalign.batch.scores import SCORED, score_row
from gyroalign.cosim import master
from gyroalign.files import replacing

_SYSTEMS: dict = {}  # .ssp path -> master.System: this process's loaded systems, kept across runs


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
