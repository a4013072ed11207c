"""Batch co-simulation on Dask: equal to serial runs bit for bit, failed runs recorded, a worker
killed mid-run, resume, ``--set`` equal to an .ssv, name suggestions (short runs: the motion starts
at 5 s)."""
import json
import os
import re
import signal
import threading

import numpy as np
import pandas as pd
import pytest
from dask.distributed import Client, WorkerPlugin

from gyroalign import batch, cli
from gyroalign.batch import engine
from gyroalign.cosim import master
from gyroalign.packaging import build

T = 6.0  # s: 1 s of scored motion after the 5 s rest
SCORES = batch.SCORE_COLUMNS


@pytest.fixture(scope="module")
def pitch(tmp_path_factory):
    return build.build_system(tmp_path_factory.mktemp("build")) / "pitch_sin.ssp"


@pytest.fixture(scope="module")
def scheduler():
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        yield cluster.scheduler_address


def test_a_two_worker_batch_equals_serial_runs_bit_for_bit(pitch, tmp_path):
    runs = batch.plan(pitch, grid={"gyro.arw[*]": [0.001, 0.003]}, seeds=[1, 2], stop_time=T)
    assert [dict(r.values)["gyro.arw[3]"] for r in runs] == [0.001, 0.001, 0.003, 0.003]
    signals = ["fuzzy_ekf.att_est[2]", "gyro.volts[1]"]
    table = batch.run(runs, tmp_path, signals=signals, workers=2)
    assert list(table["status"]) == ["ok"] * 4
    assert table["fuzzy_ekf.att_est.rms.pitch [deg]"].nunique() == 4  # parameters and seeds reached the FMUs
    for run, (_, row) in zip(runs, table.iterrows()):
        serial = master.simulate(pitch, stop_time=T, parameters=dict(run.values), progress=False)
        assert [row[c] for c in SCORES] == list(batch.score_row(serial).values())
        saved = pd.read_parquet(tmp_path / "signals" / f"{run.key}.parquet")
        assert all(np.array_equal(saved[n].to_numpy(), serial[n]) for n in ["time", *signals])
    on_disk = pd.read_parquet(tmp_path / "runs.parquet")
    assert on_disk[SCORES].equals(table[SCORES])
    assert pd.read_csv(tmp_path / "runs.csv")[SCORES].equals(table[SCORES])  # repr'd floats read back exactly


def test_a_failed_run_is_recorded_and_the_others_finish(pitch, scheduler, tmp_path):
    """A value the master takes but the model refuses (a derived condition: adc_max must exceed
    adc_min) fails its runs at initialisation; values no FMU would take are refused by the plan
    (tests/test_entry_values.py)."""
    runs = batch.plan(pitch, grid={"gyro.adc_min": [0.0, 5.0]}, seeds=[1, 2], stop_time=T)
    table = batch.run(runs, tmp_path, scheduler=scheduler)
    assert list(table["status"]) == ["ok", "ok", "error", "error"]
    assert table["error"].iloc[2].startswith("SimulationError: gyro: initialisation failed")
    assert "parameter adc_max=5.0: must exceed adc_min=5.0" in table["error"].iloc[3]
    assert table[SCORES].iloc[:2].notna().all().all() and table[SCORES].iloc[2:].isna().all().all()
    assert list(pd.read_parquet(tmp_path / "runs.parquet")["gyro.adc_min"]) == [0.0, 0.0, 5.0, 5.0]
    assert (tmp_path / "summary.png").is_file()


def test_a_rerun_after_an_interruption_computes_only_the_missing_runs(pitch, scheduler, tmp_path):
    runs = batch.plan(pitch, zipped={"gyro.arw[1]": [0.001, 0.002, 0.003, 0.004]}, seeds=[3], stop_time=T)
    full = batch.run(runs, tmp_path, scheduler=scheduler)
    journal = tmp_path / "runs.jsonl"
    lines = journal.read_text().splitlines(keepends=True)
    assert len(lines) == 4
    kept = [json.loads(line)["key"] for line in lines[:2]]
    journal.write_text("".join(lines[:2]) + lines[2][:40])  # interrupted while writing the third
    again = batch.run(runs, tmp_path, scheduler=scheduler)
    recomputed = [json.loads(line)["key"] for line in journal.read_text().splitlines()[3:]]
    assert sorted(recomputed) == sorted(set(full["key"]) - set(kept))
    assert again[SCORES].equals(full[SCORES])
    assert again.loc[again["key"].isin(kept), "wall_s"].equals(full.loc[full["key"].isin(kept), "wall_s"])
    assert batch.run(runs, tmp_path, scheduler="tcp://no-scheduler:1")["key"].equals(full["key"])  # all done


class KillWhileRunning(WorkerPlugin):
    """On every worker (the scheduler hands it to the restarted ones too): SIGKILL the worker process
    ``delay`` s after it starts executing the task ``key``, as the kernel's OOM killer would."""

    name = "kill-while-running"

    def __init__(self, key: str, delay: float):
        self.key, self.delay = key, delay

    def transition(self, key, start, finish, **kwargs):
        if key == self.key and finish == "executing":
            threading.Timer(self.delay, os.kill, (os.getpid(), signal.SIGKILL)).start()


def _config(names):
    import dask

    return {k: dask.config.get(k) for k in names}


def _worker_callbacks(dask_worker):
    return sorted(dask_worker.periodic_callbacks)


def test_our_local_cluster_runs_its_scheduler_and_workers_with_cluster_config():
    """The nannies pass CLUSTER_CONFIG on to the worker processes they spawn, and it takes effect:
    no profiler on the workers, no work stealing on the scheduler."""
    with batch.local_cluster(1) as cluster, Client(cluster) as c:
        workers = c.run(_config, list(batch.CLUSTER_CONFIG))
        callbacks = list(c.run(_worker_callbacks).values())[0]
        extensions = c.run_on_scheduler(lambda dask_scheduler: sorted(dask_scheduler.extensions))
    assert list(workers.values()) == [batch.CLUSTER_CONFIG]
    assert "heartbeat" in callbacks and not [k for k in callbacks if k.startswith("profile")]
    assert "stealing" not in extensions and "shuffle" in extensions


def test_a_worker_killed_mid_run_fails_that_run_only_and_a_rerun_completes_it(pitch, tmp_path):
    """The victim, a 60 s run (≈2.5 s of work), has its worker killed 0.5 s into it on every attempt
    (the first and the one retry): it is recorded as a worker crash; the short runs in flight around
    it finish equal to serial runs (or, should one have been queued on a dying worker, fail with the
    same message); a rerun into the folder, on a cluster without the killer, computes only the failed."""
    short = batch.plan(pitch, zipped={"gyro.arw[1]": [0.001, 0.002, 0.003, 0.004]}, seeds=[5], stop_time=T)
    victim = batch.plan(pitch, zipped={"gyro.arw[1]": [0.009]}, seeds=[5], stop_time=60.0)[0]
    runs = [*short[:2], victim, *short[2:]]
    signals = ["fuzzy_ekf.att_est[2]"]
    with batch.local_cluster(2) as cluster, Client(cluster) as c:
        c.register_plugin(KillWhileRunning(engine.task_key(victim), delay=0.5))
        table = batch.run(runs, tmp_path, signals=signals, scheduler=cluster.scheduler_address)

    crash = (r"KilledWorker: worker crash: the worker process died while running this run, on 2 attempts, "
             r"the last on tcp://\S+ \(killed by a signal, out of memory, or a crash in an FMU's native code")
    assert list(table["key"]) == [r.key for r in runs]
    assert table.loc[2, "status"] == "error" and re.match(crash, table.loc[2, "error"])
    assert pd.isna(table.loc[2, "pid"]) and table.loc[2, SCORES].isna().all()
    failed = table[table["status"] == "error"]
    assert failed["error"].str.match(crash).all() and set(table["status"]) <= {"ok", "error"}
    serial = {r.key: master.simulate(pitch, stop_time=r.stop_time, parameters=dict(r.values), progress=False)
              for r in runs}

    def check_done(table):
        for _, row in table[table["status"] == "ok"].iterrows():
            assert [row[c] for c in SCORES] == list(batch.score_row(serial[row["key"]]).values())
            saved = pd.read_parquet(tmp_path / "signals" / f"{row['key']}.parquet")
            assert all(np.array_equal(saved[n].to_numpy(), serial[row["key"]][n]) for n in ["time", *signals])
        # no half-written outputs: a signal file per finished run only, no temporary left; the tables whole
        assert sorted(p.name for p in (tmp_path / "signals").iterdir()) == sorted(
            f"{k}.parquet" for k in table.loc[table["status"] == "ok", "key"])
        assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
        assert pd.read_parquet(tmp_path / "runs.parquet")[["key", "status", "error", *SCORES]].equals(
            table[["key", "status", "error", *SCORES]])

    check_done(table)
    journal = [json.loads(line) for line in (tmp_path / "runs.jsonl").read_text().splitlines()]
    assert sorted(row["key"] for row in journal) == sorted(r.key for r in runs)  # each run recorded once
    # a worker killed while writing a signal file leaves its temporary beside it: the rerun removes it
    (tmp_path / "signals" / f".{victim.key}.parquet.x1y2z3").write_bytes(b"PAR1 cut short")

    again = batch.run(runs, tmp_path, signals=signals, workers=2)
    recomputed = [json.loads(line)["key"] for line in (tmp_path / "runs.jsonl").read_text().splitlines()[len(runs):]]
    assert sorted(recomputed) == sorted(failed["key"])
    assert list(again["status"]) == ["ok"] * len(runs)
    check_done(again)
    ok = table["status"] == "ok"
    assert again.loc[ok, "wall_s"].equals(table.loc[ok, "wall_s"])  # the finished runs were not rerun


def _ssv(path, name, value):
    path.write_text('<?xml version="1.0" encoding="UTF-8"?>\n<ssv:ParameterSet version="1.0" name="x" '
                    'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"><ssv:Parameters>'
                    f'<ssv:Parameter name="{name}"><ssv:Real value="{value}"/></ssv:Parameter>'
                    '</ssv:Parameters></ssv:ParameterSet>\n')
    return path


def test_set_on_simulate_equals_the_same_value_through_an_ssv_bit_for_bit(pitch, tmp_path):
    common = ["simulate", str(pitch), "--stop-time", "1"]
    assert cli.main(common + ["--set", "gyro.arw[2]=0.004", "-o", str(tmp_path / "set.csv")]) == 0
    ssv = _ssv(tmp_path / "p.ssv", "gyro.arw[2]", 0.004)
    assert cli.main(common + ["--ssv", str(ssv), "-o", str(tmp_path / "ssv.csv")]) == 0
    assert cli.main(common + ["-o", str(tmp_path / "default.csv")]) == 0
    assert (tmp_path / "set.csv").read_bytes() == (tmp_path / "ssv.csv").read_bytes()
    assert (tmp_path / "set.csv").read_bytes() != (tmp_path / "default.csv").read_bytes()


def test_sweep_zips_the_set_lists_from_the_command_line(pitch, scheduler, tmp_path):
    rc = cli.main(["sweep", str(pitch), "--set", "gyro.arw[1]=0.001,0.003", "--set", "fuzzy_ekf.weighting=fixed,ratio",
                   "--zip", "--seeds", "4", "--stop-time", str(T), "--scheduler", scheduler, "-o", str(tmp_path)])
    assert rc == 0
    table = pd.read_parquet(tmp_path / "runs.parquet")
    assert list(zip(table["gyro.arw[1]"], table["fuzzy_ekf.weighting"])) == [(0.001, "fixed"), (0.003, "ratio")]
    assert list(table["gyro.seed"]) == [4, 4]


def test_grids_cross_lists_zip_and_seeds_expand():
    assert len(batch.points({"a": [1, 2, 3], "b": [4, 5]})) == 6
    assert batch.points(zipped={"a": [1, 2], "b": [4, 5]}) == [{"a": 1, "b": 4}, {"a": 2, "b": 5}]
    assert len(batch.points({"c": [7, 8]}, {"a": [1, 2], "b": [4, 5]})) == 4
    with pytest.raises(batch.BatchError, match=re.escape("unequal length: a (2), b (3)")):
        batch.points(zipped={"a": [1, 2], "b": [4, 5, 6]})
    assert batch.parse_seeds("1-3,7") == [1, 2, 3, 7] == batch.parse_seeds(" 1 - 3 , 7")
    for typo, says in (("5-1", "runs backwards (write 1-5)"), ("1--3", "expected integers"),
                       ("1_20", "expected integers"), ("-3", "expected integers"), ("1,,3", "expected integers")):
        with pytest.raises(batch.BatchError, match=re.escape(says)):
            batch.parse_seeds(typo)
    assert [batch.parse_value(v) for v in ("3", "0.01", "ratio")] == [3, 0.01, "ratio"]


def test_unknown_names_suggest_the_close_ones(pitch, tmp_path, capsys):
    elements = "did you mean gyro.bias[1], gyro.bias[2], gyro.bias[3]?"
    with pytest.raises(batch.BatchError, match=re.escape(f"'gyro.bias'; {elements} (or gyro.bias[*]")):
        batch.plan(pitch, grid={"gyro.bias": [0.0]})
    with pytest.raises(batch.BatchError, match=re.escape("did you mean gyro.arw[1]")):
        batch.plan(pitch, grid={"gyro.arww[1]": [0.0]})
    with pytest.raises(batch.BatchError, match=re.escape("gyro.arw[2] is set twice")):
        batch.plan(pitch, grid={"gyro.arw[*]": [0.001], "gyro.arw[2]": [0.002]})
    with pytest.raises(master.SimulationError, match=re.escape(elements)):
        master.simulate(pitch, stop_time=0.1, parameters={"gyro.bias": 0.0}, progress=False)
    assert cli.main(["sweep", str(pitch), "--set", "gyro.bias=0,1", "-o", str(tmp_path)]) == 2
    assert cli.main(["simulate", str(pitch), "--set", "gyro.bias=0", "-o", str(tmp_path / "r.csv")]) == 2
    assert list(tmp_path.iterdir()) == []
    assert capsys.readouterr().err.count(elements) == 2


def test_signal_names_are_checked_on_what_plan_read_without_loading_the_system_again(pitch, monkeypatch):
    runs = batch.plan(pitch, seeds=[1, 2], stop_time=T)
    monkeypatch.setattr(master, "System", None)  # any load from here on fails
    assert batch.check_signals(runs, ["platform.att_true[*]"]) == [f"platform.att_true[{i}]" for i in (1, 2, 3)]
    with pytest.raises(batch.BatchError, match=re.escape("did you mean platform.att_true[1]")):
        batch.check_signals(runs, ["platform.att_tru[1]"])


def test_a_batch_that_cannot_start_says_why_and_writes_nothing(pitch, tmp_path, monkeypatch):
    """Refused before any run, and no output folder left behind: an output path that is a file or
    cannot be made, a signal no system has, a bad worker count, a scheduler that is not there or has
    no workers; refused at planning: no seeds, a stop time ≤ 0."""
    import dask
    from dask.distributed import LocalCluster

    runs = batch.plan(pitch, seeds=[1], stop_time=T)
    assert os.path.isabs(runs[0].ssp) and os.path.isfile(runs[0].ssp)  # resolved here, not on a worker
    out = tmp_path / "out"
    (tmp_path / "a.csv").write_text("x")
    for kwargs, says in (
            ({"out": tmp_path / "a.csv"}, "a file of that name exists"),
            ({"out": tmp_path / "a.csv" / "sub"}, f"cannot be created in {str(tmp_path / 'a.csv')!r} (not a folder)"),
            ({"out": out, "signals": ["fuzzy_ekf.att_estt[2]"]}, "unknown signal 'fuzzy_ekf.att_estt[2]'; did you "
                                                                 "mean fuzzy_ekf.att_est[2]"),
            ({"out": out, "signals": ["platform.att_true"]}, "(or platform.att_true[*] for every element)"),
            ({"out": out, "workers": -1}, "workers=-1: must be an integer ≥ 1"),
            ({"out": out, "workers": 0}, "workers=0: must be an integer ≥ 1"),
            ({"out": out, "workers": True}, "workers=True: must be an integer ≥ 1"),
            ({"out": out, "scheduler": "notanaddress"}, "cannot connect to the Dask scheduler at 'notanaddress'"),
            ({"out": out, "scheduler": "tcp://127.0.0.1:9"}, "cannot connect to the Dask scheduler at 'tcp://127.0.0.1:9'")):
        with dask.config.set({"distributed.comm.timeouts.connect": "2s"}), \
                pytest.raises(batch.BatchError, match=re.escape(says)):
            batch.run(runs, **kwargs)
        assert not out.exists()
    monkeypatch.setattr(engine, "WORKER_WAIT", 1.0)
    with LocalCluster(n_workers=0, dashboard_address=":0") as empty, \
            pytest.raises(batch.BatchError, match="has no workers \\(waited 1 s\\)"):
        batch.run(runs, out, scheduler=empty.scheduler_address)
    assert not out.exists()
    # the signals of a vector by [*]: every element, checked before any run
    assert batch.check_signals(runs, ["platform.att_true[*]"]) == [f"platform.att_true[{i}]" for i in (1, 2, 3)]
    with pytest.raises(batch.BatchError, match="nothing to run: no seeds"):
        batch.plan(pitch, seeds=[])
    for bad in (-2.0, 0.0, float("inf"), float("nan"), "60"):
        with pytest.raises(batch.BatchError, match=re.escape(f"stop_time={bad!r}: must be a finite number > 0")):
            batch.plan(pitch, seeds=[1], stop_time=bad)


def test_an_interrupted_sweep_says_how_to_resume_and_the_rerun_runs_the_rest(pitch, tmp_path, monkeypatch, capsys):
    """Ctrl-C after the first of two runs was recorded: exit 130 and how to resume; the rerun runs
    only the second."""
    run_all = engine._run_all

    def interrupted(c, todo, signals, signal_dir, journal, rows, show_progress):
        run_all(c, todo[:1], signals, signal_dir, journal, rows, show_progress)
        raise KeyboardInterrupt
    args = ["sweep", str(pitch), "--set", "gyro.arw[1]=0.001,0.002", "--seeds", "1", "--stop-time", str(T),
            "--workers", "1", "-o", str(tmp_path)]
    monkeypatch.setattr(engine, "_run_all", interrupted)
    assert cli.main(args) == 130
    assert f"interrupted: the runs finished so far are in {tmp_path / batch.JOURNAL}" in capsys.readouterr().err
    first = [json.loads(line)["key"] for line in (tmp_path / batch.JOURNAL).read_text().splitlines()]
    monkeypatch.setattr(engine, "_run_all", run_all)
    assert cli.main(args) == 0
    assert "2 runs, 1 of them done already" in capsys.readouterr().out
    keys = [json.loads(line)["key"] for line in (tmp_path / batch.JOURNAL).read_text().splitlines()]
    assert len(first) == 1 and keys[:1] == first and len(keys) == 2 and keys[1] != first[0]


def test_sweep_crosses_the_set_lists_by_default_and_zips_them_when_asked(pitch):
    """Two lists of 2 and 2 seeds: 8 runs crossed (the default, as the help says), 4 with --zip; lists of 3
    and 2 cross to 6 (zipped they are refused as unequal)."""
    sets = ["--set", "gyro.arw[*]=0.001,0.003", "--set", "compensator.lowpass=0,1"]

    def count(*extra):
        args = cli.parser().parse_args(["sweep", str(pitch), *sets, "--seeds", "1-2", "-o", "x", *extra])
        return len(cli.sweep_runs(args))

    assert (count(), count("--grid"), count("--zip")) == (8, 8, 4)
    text = cli.parser()._subparsers._group_actions[0].choices["sweep"].format_help()
    assert re.search(r"--grid\s+cross the --set lists \(default\)", text)
    sets[1] = "gyro.arw[*]=0.001,0.002,0.003"
    assert count() == 12
    with pytest.raises(batch.BatchError, match="unequal length"):
        count("--zip")
