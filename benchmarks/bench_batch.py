"""Batch co-simulation on Dask (gyroalign.batch), every figure measured in this one run.

- per-run overhead against one 60 s pitch_sin run, in this process: a cold run (a new master.System:
  read the .ssp, unpack and load five FMUs, instantiate, initialise), a master.simulate call after the
  first (on the System the first left idle) and a warm one (a loaded master.System: instantiate and
  initialise only — what a batch worker pays per run), stop time 0;
- throughput (simulated s per wall s) of batches of 60 s runs on a LocalCluster of 1 and of 2
  workers (batch.CLUSTER_CONFIG), of 2 with Dask's default settings and of 2 with the defaults but the
  statistical profiler (last session's), in alternating order, each
  cluster started for its batch and the only one alive (an idle cluster's event loops take CPU too),
  its workers' systems loaded first; the parallel efficiency thr(2) / (2 thr(1)) of each round; the
  CPU every thread but the runs' used during the batch and in 3 idle seconds before it (the client,
  scheduler and nannies in this process, the workers' event loops); the CPU time the workers got per
  wall second (below 1 per worker: the cores were busy elsewhere, or stolen by the hypervisor) and the
  simulated s per worker CPU s, whose 2-to-1 ratio is the efficiency the batch itself allows; the
  efficiency with each batch's throughput divided by the VM's speed about it (a plain loop alone just
  before and just after it: the speed drifts between the batches of a round); and
  before each round the machine's own ceilings: one plain CPU-bound Python loop alone against two at
  once (two vCPUs that share a physical core, its caches or its clock slow each other down), and a
  worker's work in a batch (``--runs`` × ``batch.execute``) in a plain process alone against two at
  once (no Dask: what any engine could reach with this workload on this machine);
- instead, with ``--monte-carlo N``: an N-run Monte Carlo of the 60 s pitch sine (seeds 1 … N) on the
  default cluster, rows streamed to disk: wall time, throughput, peak memory (RSS) per worker (its own
  section of the report); ``--budget`` stops it after so many minutes (at the end of a 50-run chunk)
  and projects the wall time of all N.

The load average is printed before and after each part (a shared machine), and at the start and the end
a plain Python loop's wall time (this VM's speed moves by 1.5× and more over minutes, with no steal).
``--write FILE`` puts the output into FILE's "## Batch simulations" section, a Monte Carlo's into
"## Monte Carlo …" (other sections untouched).

    python benchmarks/bench_batch.py [--stop-time 60] [--runs 3] [--repeat 3] [--monte-carlo 1000 [--budget MIN]]
                                     [--write results/benchmarks.md]
"""
from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

from gyroalign import batch
from gyroalign.batch import engine, worker
from gyroalign.cosim import master
from gyroalign.packaging import build

SECTION = "## Batch simulations (benchmarks/bench_batch.py)"
MC_SECTION = "## Monte Carlo (benchmarks/bench_batch.py --monte-carlo N)"


_STAT = [None]  # the last /proc/stat CPU counters read by load()


def steal() -> float | None:
    """The share of CPU time (%) the hypervisor stole since the last call (/proc/stat; None the first time)."""
    try:
        now = [int(x) for x in open("/proc/stat").readline().split()[1:]]
    except (OSError, ValueError):
        return None
    last, _STAT[0] = _STAT[0], now
    if last is None or len(now) <= 7 or sum(now) <= sum(last):
        return None
    return 100 * (now[7] - last[7]) / (sum(now) - sum(last))


def load(short: bool = False) -> str:
    """The load average (1 / 5 / 15 min) and the steal since the last call; ``short``: ``a / b / c, steal s %``."""
    avg, st = " / ".join(f"{x:.2f}" for x in os.getloadavg()), steal()
    if short:
        return avg + ("" if st is None else f", steal {st:.0f} %")
    return f"load average {avg} (1 / 5 / 15 min)" + ("" if st is None else f", steal {st:.0f} % since the last line")


def spread(xs, fmt="{:.3g}") -> str:
    """median [min … max] (n)."""
    return f"{fmt.format(statistics.median(xs))} [{fmt.format(min(xs))} … {fmt.format(max(xs))}] (n={len(xs)})"


def cpu_seconds() -> float:
    return time.process_time()


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def overhead(ssp: Path, stop_time: float, repeat: int) -> None:
    cold, pooled, warm, full = [], [], [], []
    with master.System(ssp) as s:
        master.simulate(ssp, stop_time=0.0, progress=False)  # the call that leaves its System idle
        for _ in range(repeat):
            t = time.perf_counter()
            with master.System(ssp) as new:
                new.simulate(0.0, progress=False)
            cold.append(time.perf_counter() - t)
            t = time.perf_counter()
            master.simulate(ssp, stop_time=0.0, progress=False)
            pooled.append(time.perf_counter() - t)
            t = time.perf_counter()
            s.simulate(0.0, progress=False)
            warm.append(time.perf_counter() - t)
            t = time.perf_counter()
            s.simulate(stop_time, progress=False)
            full.append(time.perf_counter() - t)

    def share(xs):
        return spread([100 * x / f for x, f in zip(xs, full)])
    print(f"per-run overhead against one {stop_time:g} s run (in this process, alternating):")
    print(f"  {stop_time:g} s run (loaded system)              : {spread(full)} s")
    print(f"  a new System, stop time 0 (read, unpack, load): {spread(cold)} s = {share(cold)} %")
    print(f"  master.simulate, stop time 0 (its idle System): {spread(pooled)} s = {share(pooled)} %")
    print(f"  warm run, stop time 0 (loaded System)         : {spread(warm)} s = {share(warm)} %")


def thread_cpu(pids) -> dict:
    """(pid, thread id) -> CPU s so far, of every thread of the processes ``pids``."""
    import psutil

    out = {}
    for pid in pids:
        with contextlib.suppress(psutil.Error):
            out.update({(pid, t.id): t.user_time + t.system_time for t in psutil.Process(pid).threads()})
    return out


def cluster_pids(c) -> list[int]:
    """This process's pid (the client, and a LocalCluster's scheduler and nannies), then the workers' of ``c``."""
    return [os.getpid(), *c.run(os.getpid).values()]


def idle_cpu(c, seconds: float) -> float:
    """The CPU an idle cluster (the workers of client ``c``, and this process) uses, in % of one core."""
    pids = cluster_pids(c)
    before = thread_cpu(pids)
    time.sleep(seconds)
    return 100 * sum(v - before.get(k, 0.0) for k, v in thread_cpu(pids).items()) / seconds


def timed_batch(ssp: Path, c, seeds, stop_time: float) -> tuple[float, float, float, object]:
    """(wall s, CPU s the workers used, CPU s of every other thread, table) of one batch on the cluster
    of client ``c``. The other threads: this process's (the client, and a LocalCluster's scheduler and
    nannies) and the workers' threads but the one that ran the batch (the one that used the most CPU)."""
    runs = batch.plan(ssp, seeds=seeds, stop_time=stop_time)
    pids = cluster_pids(c)
    cpu0, threads0 = sum(c.run(cpu_seconds).values()), thread_cpu(pids)
    t = time.perf_counter()
    table = batch.run(runs, scheduler=c.scheduler.address, show_progress=False)
    wall = time.perf_counter() - t
    cpu, threads = sum(c.run(cpu_seconds).values()) - cpu0, thread_cpu(pids)
    used = {k: v - threads0.get(k, 0.0) for k, v in threads.items()}
    run_threads = sum(max(v for k, v in used.items() if k[0] == pid) for pid in pids[1:])
    if (table["status"] != "ok").any():
        raise RuntimeError(f"runs failed: {table.loc[table['status'] != 'ok', 'error'].tolist()}")
    return wall, cpu, sum(used.values()) - run_threads, table


SPIN = 2_000_000  # the loop about each batch: 0.13–0.2 s on this VM


def spin(n: int = 10_000_000) -> float:
    """Wall s of n iterations of a plain CPU-bound Python loop (no memory traffic to speak of)."""
    t, x = time.perf_counter(), 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t


def speed() -> str:
    """The machine's speed now, to compare runs made at other times: a plain Python loop's wall time."""
    return f"a 10M-iteration Python loop {spin():.2f} s"


def plain_run(run, n: int = 1) -> float:
    """Wall s of ``n`` × ``batch.execute(run)`` in this plain process: what a worker does in a batch
    of n runs (the system loaded by the first call, which is not timed)."""
    worker._system(run)
    t = time.perf_counter()
    for _ in range(n):
        batch.execute(run)
    return time.perf_counter() - t


def ceiling(pool, task, *args) -> float:
    """The machine's own parallel efficiency for ``task``, in %: in one process of ``pool`` alone and
    in both at once, the one's wall time over the pair's mean."""
    alone = pool.submit(task, *args).result()
    pair = [f.result() for f in [pool.submit(task, *args) for _ in range(2)]]
    return 100 * alone / statistics.mean(pair)


def preload(run) -> None:
    """Load ``run``'s system in this worker (what its first run would pay)."""
    worker._system(run)


def throughput(ssp: Path, stop_time: float, runs: int, repeat: int) -> None:
    from concurrent.futures import ProcessPoolExecutor

    from dask.distributed import Client

    print(f"throughput: batches of {stop_time:g} s runs, {runs} runs per worker, on 1 and 2 workers with "
          "batch.CLUSTER_CONFIG, on 2 with Dask's defaults (plus our retries) and on 2 with the defaults but the "
          "profiler (last session's settings), in alternating order, each on a LocalCluster of its own, the only "
          "one alive, its workers' systems loaded before the batch:")
    retries = {"distributed.scheduler.allowed-failures": engine.RETRIES}
    setups = {"1": (1, None), "2": (2, None), "2 dask": (2, retries),
              "2 no profiler": (2, {**retries, "distributed.worker.profile.enabled": False})}
    thr, share, per_cpu, per_run, other, idle, loop = ({k: [] for k in setups} for _ in range(7))
    ceil, ceil_run = [], []
    one, warm = (batch.plan(ssp, seeds=[0], stop_time=t)[0] for t in (stop_time, 0.01))
    with ProcessPoolExecutor(2) as pool:
        seed = 1
        [f.result() for f in [pool.submit(plain_run, warm) for _ in range(4)]]  # load in both
        for _ in range(repeat):
            ceil.append(ceiling(pool, spin))
            ceil_run.append(ceiling(pool, plain_run, one, runs))  # as long as a worker's batch
            order = list(setups) if len(ceil) % 2 else list(setups)[::-1]  # drift cancels over two rounds
            for k in order:
                n, config = setups[k]
                with batch.local_cluster(n, config) as cluster, Client(cluster) as c:
                    c.run(preload, one)
                    idle[k].append(idle_cpu(c, 3.0))
                    before = spin(SPIN)
                    wall, cpu, rest, table = timed_batch(ssp, c, range(seed, seed + n * runs), stop_time)
                    loop[k].append((before + spin(SPIN)) / 2)  # the VM's speed about the batch
                seed += n * runs
                thr[k].append(n * runs * stop_time / wall)
                share[k].append(cpu / (wall * n))
                per_cpu[k].append(n * runs * stop_time / cpu)
                per_run[k] += table["wall_s"].tolist()
                other[k].append(100 * rest / wall)
            print(f"    round {len(ceil)} ({', '.join(order)} workers): "
                  + " / ".join(f"{thr[k][-1]:.1f}" for k in setups) + " simulated s per wall s"
                  f", efficiency {100 * thr['2'][-1] / (2 * thr['1'][-1]):.0f} % (machine ceiling "
                  f"{ceil[-1]:.0f} %, plain processes {ceil_run[-1]:.0f} %); {load()}")
    eff = [100 * b / (2 * a) for a, b in zip(thr["1"], thr["2"])]
    eff_cpu = [100 * b / a for a, b in zip(per_cpu["1"], per_cpu["2"])]
    eff_speed = [e * l2 / l1 for e, l1, l2 in zip(eff, loop["1"], loop["2"])]
    baselines = {"2 dask": "Dask's defaults", "2 no profiler": "Dask's defaults but the profiler"}
    for k, (n, _) in setups.items():
        label = f"{n} worker{'s' if n > 1 else ' '}" + (f", {baselines[k]}" if k in baselines else "")
        print(f"  {label}: {spread(thr[k])} simulated s / wall s; one run {spread(per_run[k])} s; CPU per worker "
              f"per wall s {spread(share[k], '{:.2f}')}; {spread(per_cpu[k])} simulated s / worker CPU s; "
              f"every thread but the runs' {spread(other[k], '{:.1f}')} % of a core; idle (3 s before the "
              f"batch) {spread(idle[k], '{:.1f}')} % of a core")
    print(f"  parallel efficiency thr(2) / (2 thr(1)): {spread(eff, '{:.0f}')} %")
    print(f"  the same, each batch's throughput divided by the VM's speed about it (a plain loop alone just before and "
          f"after): {spread(eff_speed, '{:.0f}')} %; the loop's time about the 2-worker batch / about the 1-worker "
          f"batch: {spread([b / a for a, b in zip(loop['1'], loop['2'])], '{:.3f}')}")
    print(f"  efficiency per CPU s the workers got (simulated s / CPU s, 2 workers / 1): {spread(eff_cpu, '{:.0f}')} %")
    for k, what in baselines.items():
        print(f"  2 workers, CLUSTER_CONFIG / {what}: "
              f"{spread([a / b for a, b in zip(thr['2'], thr[k])], '{:.3f}')} × the throughput")
    print(f"  the machine's ceiling (a plain CPU-bound Python loop, 1 process alone / 2 at once): "
          f"{spread(ceil, '{:.0f}')} %; the batch's efficiency / the ceiling: "
          f"{spread([100 * e / c for e, c in zip(eff, ceil)], '{:.0f}')} %")
    print(f"  plain processes ({runs} × batch.execute of one {stop_time:g} s run, a worker's work in a batch, 1 "
          f"process alone / 2 at once, no Dask): {spread(ceil_run, '{:.0f}')} %; the batch's efficiency / theirs: "
          f"{spread([100 * e / c for e, c in zip(eff, ceil_run)], '{:.0f}')} %")


def monte_carlo(ssp: Path, stop_time: float, n: int, budget: float | None, chunk: int = 50) -> None:
    """The first ``n`` seeds, in chunks of ``chunk`` runs into one folder on one cluster (a chunk resumes
    the batch: its workers keep their loaded systems); no new chunk once ``budget`` s have passed."""
    runs = batch.plan(ssp, seeds=range(1, n + 1), stop_time=stop_time)
    workers = batch.default_workers()
    with tempfile.TemporaryDirectory() as out, batch.client() as c:
        cpu0 = sum(c.run(cpu_seconds).values())
        t = time.perf_counter()
        done = 0
        while done < n and (budget is None or time.perf_counter() - t < budget):
            done = min(done + chunk, n)
            table = batch.run(runs[:done], out, scheduler=c.cluster.scheduler_address, show_progress=True)
        wall = time.perf_counter() - t
        cpu = sum(c.run(cpu_seconds).values()) - cpu0
        rss = sorted(c.run(peak_rss_mib).values())
    ok = int((table["status"] == "ok").sum())
    print(f"Monte Carlo: {done} of {n} runs of {stop_time:g} s pitch_sin (seeds 1 … {done}), {workers} workers, "
          f"rows streamed to disk" + (f"; stopped by the time budget of {budget / 60:g} min" if done < n else "") + ":")
    print(f"  wall {wall:.0f} s ({wall / 60:.1f} min), {ok} ok / {done - ok} failed, "
          f"{done * stop_time / wall:.1f} simulated s per wall s, one run {spread(table['wall_s'].tolist())} s")
    if done < n:
        print(f"  all {n} runs at this rate: {n / done * wall / 60:.0f} min")
    print(f"  CPU per worker per wall s {cpu / (wall * workers):.2f}; {done * stop_time / cpu:.1f} simulated s per "
          "worker CPU s")
    print(f"  peak RSS per worker: {', '.join(f'{x:.0f}' for x in rss)} MiB; this process {peak_rss_mib():.0f} MiB")
    ekf = table[[batch.score_column("fuzzy_ekf.att_est", "rms", a) for a in ("roll", "pitch", "yaw")]]
    print("  fuzzy EKF RMS (deg) over the seeds, roll / pitch / yaw: mean "
          + " / ".join(f"{x:.4g}" for x in ekf.mean()) + ", SD " + " / ".join(f"{x:.2g}" for x in ekf.std()))


def write_section(path: Path, text: str, section: str = SECTION, block: bool = True) -> None:
    """Replace (or append) the section headed ``section`` of ``path``, leaving the other sections alone;
    ``text`` as a code block (``block``) or as Markdown."""
    old = path.read_text() if path.is_file() else "# Benchmarks\n\nEach section is written by the script it names.\n"
    body = f"{section}\n\n```\n{text.rstrip()}\n```\n" if block else f"{section}\n\n{text.rstrip()}\n"
    pattern = re.compile(rf"^{re.escape(section)}\n.*?(?=^## |\Z)", re.S | re.M)
    new = pattern.sub(lambda _: body + "\n", old) if pattern.search(old) else old.rstrip("\n") + "\n\n" + body
    path.write_text(new.rstrip("\n") + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=60.0, help="s per run (default 60)")
    ap.add_argument("--runs", type=int, default=3, help="runs per worker in each throughput batch")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions (overhead: 2 × this)")
    ap.add_argument("--monte-carlo", type=int, metavar="N", help="instead: an N-run Monte Carlo (e.g. 1000)")
    ap.add_argument("--budget", type=float, metavar="MIN", help="stop the Monte Carlo after this many minutes")
    ap.add_argument("--write", type=Path, metavar="FILE", help="also write the output into FILE's section")
    args = ap.parse_args(argv)
    buf = io.StringIO()
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(Tee(sys.stdout, buf)):
        ssp = build.build_system(Path(tmp)) / "pitch_sin.ssp"
        print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores, {load()}; "
              f"{speed()}")
        if args.monte_carlo:
            monte_carlo(ssp, args.stop_time, args.monte_carlo, args.budget and 60 * args.budget)
        else:
            overhead(ssp, args.stop_time, 2 * args.repeat)
            print(f"  {load()}")
            throughput(ssp, args.stop_time, args.runs, args.repeat)
        print(f"end: {load()}; {speed()}")
    if args.write:
        write_section(args.write, buf.getvalue(), MC_SECTION if args.monte_carlo else SECTION)
    return 0


class Tee(io.TextIOBase):
    """Writes to several streams."""

    def __init__(self, *streams):
        self.streams = streams

    def write(self, s: str) -> int:
        for st in self.streams:
            st.write(s)
            st.flush()
        return len(s)


if __name__ == "__main__":
    raise SystemExit(main())
