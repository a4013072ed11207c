"""Command line: ``python -m gyroalign <command>`` (also the ``gyroalign`` script).

Each command is one function ``cmd_<name>(sub)`` that adds its sub-parser to the
argparse sub-parsers ``sub`` and sets ``func`` (args -> exit code); adding a
command is writing one such function and listing it in ``COMMANDS``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gyroalign import paths

BUILD_FMUS = paths.build_dir() / "fmus"


def cmd_validate(sub) -> None:
    """validate: rerun every FMU against its reference CSV (exit 1 on a difference)."""
    p = sub.add_parser("validate", help="rerun each FMU (rebuilt if stale) against its 60 s references "
                       "(components/<name>/reference_*.csv.gz)")
    p.add_argument("--fmu-dir", type=Path, default=BUILD_FMUS, help="where the FMUs are (default: build/fmus)")
    p.add_argument("--only", nargs="+", metavar="COMPONENT", help="subset of the components")
    p.add_argument("--record", action="store_true",
                   help="first rewrite the reference CSVs from the model cores (monolithic chain)")

    def run(args) -> int:
        from gyroalign import system
        from gyroalign.validation import validate

        unknown = sorted(set(args.only or ()) - set(system.COMPONENTS))
        if unknown:
            print(f"error: unknown component {unknown[0]!r}; known: {', '.join(system.COMPONENTS)}", file=sys.stderr)
            return 2
        if args.record:
            for path in validate.record_references(args.only):
                print(f"recorded {path}")
        result = validate.validate(args.fmu_dir, args.only)
        return 1 if validate.failed(result) else 0

    p.set_defaults(func=run)


def cmd_reference(sub) -> None:
    """reference: a component's reference as plain CSV files and the fmpy command that reproduces it."""
    from gyroalign import system
    from gyroalign.validation import validate

    p = sub.add_parser("reference", help="write a component's reference as plain <name>_<experiment>_in.csv and "
                       "_out.csv and print the `fmpy simulate` command that reproduces it")
    p.add_argument("component", choices=list(system.COMPONENTS))
    p.add_argument("--experiment", choices=validate.REFERENCE_EXPERIMENTS, default=validate.REFERENCE_EXPERIMENT)
    p.add_argument("--output", "-o", type=Path, default=Path("."), help="folder (default: here)")

    def run(args) -> int:
        from gyroalign.packaging import build

        for f in validate.write_plain(args.component, args.experiment, args.output):
            print(f"wrote {f}")
        build.ensure_built()  # ./build/fmus, built if missing or stale
        fmu = Path("build") / "fmus" / f"{system.COMPONENTS[args.component]}.fmu"
        print("reproduce its outputs with:")
        print(f"  {validate.fmpy_command(args.component, fmu, args.experiment, args.output)}")
        return 0

    p.set_defaults(func=run)


def cmd_simulate(sub) -> None:
    """simulate: co-simulate a scenario (experiment name or .ssp) and write a CSV."""
    from gyroalign import experiments

    p = sub.add_parser("simulate", help="co-simulate a scenario through the SSP system")
    p.add_argument("experiment", nargs="?", metavar="EXPERIMENT", default=experiments.DEFAULT,
                   help=f"experiment ({', '.join(experiments.EXPERIMENTS)}) or an .ssp path")
    p.add_argument("--stop-time", type=float, help="s (default: the experiment's)")
    p.add_argument("--master", choices=("gauss-seidel", "jacobi"), default="gauss-seidel",
                   help="Gauss-Seidel in data-flow order (default) or Jacobi")
    p.add_argument("--output", "-o", type=Path, help="CSV file (default: results/<scenario>.csv here)")
    p.add_argument("--ssv", type=Path, action="append", help="extra parameter set (names component.variable)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                   help="one parameter, after the .ssv sets (repeatable; NAME like gyro.arw[1], or gyro.arw[*] "
                        "for every element)")
    p.add_argument("--print-score", action="store_true",
                   help="print RMS / max / drift of every attitude estimate against the truth")
    p.add_argument("--stream", action="store_true",
                   help="write the rows to the CSV as they are computed, holding 1 %% of the run at a time "
                        "(for long runs; not with --print-score)")

    def run(args) -> int:
        from gyroalign import batch
        from gyroalign.cosim import master

        out = args.output
        if out is None:  # default: results/<scenario>.csv in the current folder, created if need be
            out = Path("results") / f"{Path(str(args.experiment)).stem}.csv"
            out.parent.mkdir(exist_ok=True)
        if args.stream and args.print_score:
            print("error: --print-score needs the run in memory: not with --stream", file=sys.stderr)
            return 2
        try:
            sets = dict(batch.parse_set(t) for t in args.sets)
            with master.System(args.experiment) as s:
                names = batch.expand(sets, s.parameter_names())
                r = s.simulate(args.stop_time, args.master, out, ssv=args.ssv,
                               parameters={n: v for given, v in sets.items() for n in names[given]},
                               keep=not args.stream)
        except (master.SimulationError, batch.BatchError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(f"streamed -> {out}" if r is None else f"{len(r) - 1} steps, {len(r.dtype.names) - 1} signals -> {out}")
        if args.print_score:
            from gyroalign import scoring

            k = scoring.start_index(r)
            if not (r["motion_profile.running"] > 0.5).any():
                print("note: motion_profile.running never rose: the scores below are of the rest before the motion; "
                      "give a longer --stop-time", file=sys.stderr)
            elif len(r) - k < 2:
                print(f"note: {len(r) - k} sample(s) from the rise of motion_profile.running at t = {r['time'][k]:g} s "
                      "to the end: the scores below say nothing; give a longer --stop-time", file=sys.stderr)
            print(score_table(batch.score_row(r)))
        return 0

    p.set_defaults(func=run)


def score_table(scores: dict) -> str:
    """The scores of ``batch.score_row`` as a text table: one line per estimate, roll / pitch / yaw."""
    from gyroalign import batch

    lines = [f"{'estimate':<20} {'RMS (deg)':<28} {'max |e| (deg)':<28} drift (deg/min)"]
    for est in batch.ESTIMATES:
        cols = [" / ".join(f"{scores[batch.score_column(est, stat, a)]:.4g}" for a in ("roll", "pitch", "yaw"))
                for stat in batch.STATS]
        lines.append(f"{est:<20} {cols[0]:<28} {cols[1]:<28} {cols[2]}")
    return "\n".join(lines)


def cmd_sweep(sub) -> None:
    """sweep: a batch of co-simulations on Dask (parameters × seeds × experiments), table + plot in a folder."""
    from gyroalign import experiments

    p = sub.add_parser("sweep", help="batch co-simulation: parameter sweep / Monte Carlo on Dask")
    p.add_argument("experiments", nargs="+", metavar="EXPERIMENT",
                   help=f"experiment(s) ({', '.join(experiments.EXPERIMENTS)}) or .ssp paths")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=V1,V2,…",
                   help="a swept parameter and its values (repeatable; gyro.arw[*] sets every element)")
    how = p.add_mutually_exclusive_group()
    how.add_argument("--grid", dest="zip", action="store_false", help="cross the --set lists (default)")
    how.add_argument("--zip", dest="zip", action="store_true", help="take the --set lists together")
    p.set_defaults(zip=False)  # crossed: both actions share the destination, so its default is said once here
    p.add_argument("--seeds", help="seeds, e.g. 1-20 or 1,3,5: gyro, platform and motion seed each "
                                   "(default: the experiment's own)")
    p.add_argument("--stop-time", type=float, help="s (default: the experiment's)")
    p.add_argument("--master", choices=("gauss-seidel", "jacobi"), default="gauss-seidel")
    p.add_argument("--workers", type=int, help="worker processes of the local cluster, ≥ 1 (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="use this Dask scheduler instead of a local cluster")
    p.add_argument("--signals", nargs="+", metavar="NAME", help="also write these signals per run "
                                                                 "(signals/<key>.parquet)")
    p.add_argument("--output", "-o", type=Path, required=True,
                   help="folder: runs.csv, runs.parquet, summary.png; rerunning into it skips the runs done")

    def run(args) -> int:
        from gyroalign import batch
        from gyroalign.cosim import master

        try:
            runs = sweep_runs(args)
            recorded = batch.read_journal(args.output)
            done = sum(recorded.get(r.key, {}).get("status") == "ok" for r in runs)
            print(f"{len(runs)} runs, {done} of them done already in {args.output}")
            others = len(set(recorded) - {r.key for r in runs})
            if others:
                print(f"note: {args.output}/runs.jsonl also holds {others} runs of another batch: it keeps them, "
                      f"runs.csv and runs.parquet will hold this batch's {len(runs)}", file=sys.stderr)
            table = batch.run(runs, args.output, args.signals, args.workers, args.scheduler)
        except (master.SimulationError, batch.BatchError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            journal = args.output / batch.JOURNAL
            print("\ninterrupted" + (f": the runs finished so far are in {journal}; the same command again "
                                     "runs only the others" if journal.is_file() else " before any run finished"),
                  file=sys.stderr)
            return 130
        failed = table[table["status"] != "ok"]
        for _, row in failed.head(5).iterrows():
            print(f"failed: {row['key']}: {row['error']}", file=sys.stderr)
        swept = batch.swept_names(runs) or ["experiment"]
        rms = [batch.score_column("fuzzy_ekf.att_est", "rms", a) for a in ("roll", "pitch", "yaw")]
        print(table.groupby(swept, dropna=False)[rms].agg(["mean", "std"]).to_string(float_format="%.4g"))
        print(f"{len(table) - len(failed)} ok, {len(failed)} failed -> {args.output}/runs.csv, runs.parquet, "
              "summary.png")
        return 1 if len(failed) else 0

    p.set_defaults(func=run)


def sweep_runs(args) -> list:
    """The runs of ``gyroalign sweep``'s arguments: the --set lists crossed (or with --zip, taken together)
    × seeds × experiments."""
    from gyroalign import batch

    values = {}
    for text in args.sets:
        name, value = batch.parse_set(text)
        values[name] = [batch.parse_value(v) for v in value.split(",")]
    seeds = batch.parse_seeds(args.seeds) if args.seeds else None
    return batch.plan(args.experiments, grid=None if args.zip else values, zipped=values if args.zip else None,
                      seeds=seeds, stop_time=args.stop_time, master_name=args.master)


def cmd_figures(sub) -> None:
    """figures: rerun every chapter-4 experiment through the co-simulation, write results/."""
    p = sub.add_parser("figures", help="rerun the chapter-4 experiments, write figures and summary to results/")
    p.add_argument("--output", "-o", type=Path, default=paths.results_dir(),
                   help="output folder (default: ./results)")

    def run(args) -> int:
        from gyroalign.cosim import master
        from gyroalign.thesis import figures

        try:
            for path in figures.make_all(args.output):
                print(path)
        except master.SimulationError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        return 0

    p.set_defaults(func=run)


def cmd_main(sub) -> None:
    """main: build the FMUs and the .ssp archives, co-simulate pitch_sin (fuzzy EKF), write results/."""
    p = sub.add_parser("main", help="build FMUs + SSPs, co-simulate the default scenario, write results and plots")

    def run(args) -> int:
        from gyroalign import experiments, files
        from gyroalign.cosim import master
        from gyroalign.packaging import build
        from gyroalign.thesis import chapter4, figures, plots

        ssp = build.build_system(paths.build_dir())
        name = experiments.DEFAULT
        results = paths.results_dir()
        results.mkdir(exist_ok=True)
        r = master.simulate(ssp / f"{name}.ssp", output=results / f"{name}.csv")
        fig = next(f for f, (e, _, _) in chapter4.FIGURES.items() if e == name)
        files.atomic_write(results / plots.figure_file(fig), plots.plot(fig, r))
        print(f"RMS error against the true attitude of this one run of {name} (its own seeds); the tables in "
              "docs/thesis.md are means over five seed pairs (`gyroalign figures`)")
        print(figures.table_md(chapter4.summary_rows({name: r})))
        print(f"wrote results/{name}.csv and results/{plots.figure_file(fig)}; `python -m gyroalign figures` for all")
        return 0

    p.set_defaults(func=run)


def add_calibration_output(p) -> None:
    """--output DIR (default ./calibrations) and --replace-shipped, for the commands that write calibrations."""
    p.add_argument("--output", "-o", type=Path, default=Path("calibrations"),
                   help="folder for the .ssv (default: ./calibrations; use it with simulate --ssv)")
    p.add_argument("--replace-shipped", action="store_true",
                   help="instead, replace the shipped calibration the experiments use (gyroalign/calibrations)")


def calibration_path(args, shipped: Path) -> Path:
    """Where a command writes the calibration whose shipped file is ``shipped``."""
    return shipped if args.replace_shipped else args.output / shipped.name


def wrote_calibration(path: Path, args) -> None:
    print(path)
    if args.replace_shipped:
        print(f"note: replaced the shipped calibration {path.name}: every experiment that uses it runs with it "
              "now (and ./build is rebuilt on next use)", file=sys.stderr)


def cmd_calibrate(sub) -> None:
    """calibrate: the offline static calibration from many rest runs (thesis §3.2.1), written as an .ssv."""
    from gyroalign import calibration
    from gyroalign.thesis import static_calibration

    p = sub.add_parser("calibrate", help="offline static calibration: mean rest rate of many gyro switch-ons")
    first, last = static_calibration.SEEDS[0], static_calibration.SEEDS[-1]
    p.add_argument("--seeds", default=f"{first}-{last}", help="gyro seeds of the rest runs, one run each, at least "
                   "two (default: %(default)s)")
    p.add_argument("--stop-time", type=float, default=static_calibration.STOP_TIME, help="s per run")
    add_calibration_output(p)

    def run(args) -> int:
        from gyroalign import batch
        from gyroalign.scoring import RAD_TO_DEG

        try:
            seeds = batch.parse_seeds(args.seeds)
        except batch.BatchError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        if len(seeds) < 2:
            print("error: --seeds must give at least two runs (the calibration's SD needs two)", file=sys.stderr)
            return 2
        cal = static_calibration.calibrate(seeds, args.stop_time)
        for label, v in (("bias", cal.bias), ("run-to-run SD", cal.sd), ("standard error", cal.se)):
            print(f"{label} (x, y, z): {', '.join(f'{x * RAD_TO_DEG:.4f}' for x in v)} °/s")
        wrote_calibration(static_calibration.write(cal, calibration_path(args, calibration.STATIC)), args)
        return 0

    p.set_defaults(func=run)


def cmd_align(sub) -> None:
    """align: the alignment experiment (roll, pitch, yaw sines) and its least-squares fit (thesis §3.1)."""
    from gyroalign import calibration
    from gyroalign.thesis import alignment

    p = sub.add_parser("align", help="identify the gyro's misalignment, scale factors and biases from roll, pitch "
                       "and yaw sines; write the compensator's align_matrix as .ssv")
    p.add_argument("--seed", type=int, default=alignment.SEED, help="gyro seed of the first run (default: %(default)s)")
    p.add_argument("--amplitude", type=float, default=alignment.AMPLITUDE_DEG, help="degrees (default: %(default)s)")
    p.add_argument("--stop-time", type=float, default=alignment.STOP_TIME, help="s per run (default: %(default)s)")
    add_calibration_output(p)

    def run(args) -> int:
        f = alignment.fit(alignment.records(args.seed, args.amplitude / alignment.RAD_TO_DEG, args.stop_time))
        print(alignment.report(f))
        for kind, shipped in (("mounting", calibration.MOUNTING), ("full", calibration.FULL)):
            wrote_calibration(alignment.write(f, kind, calibration_path(args, shipped)), args)
        return 0

    p.set_defaults(func=run)


def cmd_faults(sub) -> None:
    """faults: inject every bad parameter, input and call sequence into every FMU; write the table."""
    p = sub.add_parser("faults", help="fault injection from the port declarations; writes results/faults.md")
    p.add_argument("--fmu-dir", type=Path, default=BUILD_FMUS, help="where the FMUs are (default: build/fmus)")
    p.add_argument("--output", "-o", type=Path, default=Path("results") / "faults.md", help="the report")

    def run(args) -> int:
        from gyroalign.files import atomic_write
        from gyroalign.validation import faults

        rows = faults.run(args.fmu_dir)
        args.output.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(args.output, faults.report(rows))
        bad = [r for r in rows if not r.passed]
        print(f"{len(rows)} cases, {len(rows) - len(bad)} passed -> {args.output}")
        return 1 if bad else 0

    p.set_defaults(func=run)


def cmd_build(sub) -> None:
    """build: the FMUs and the SSP archives (what ``python build_fmus.py`` does)."""
    from gyroalign.packaging import build

    p = sub.add_parser("build", help="build the FMUs (build/fmus) and the SSP archives (build/ssp)")
    build.add_arguments(p)
    p.set_defaults(func=build.run)


def cmd_docs(sub) -> None:
    """docs: regenerate the generated parts of the source tree (README port tables, ssp/)."""
    p = sub.add_parser("docs", help="regenerate the README port tables and ssp/ from the port declarations")

    def run(args) -> int:
        from gyroalign.packaging import docs

        try:
            changed = docs.write_docs()
        except FileNotFoundError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        for f in changed:
            print(f"rewrote {f}")
        return 0

    p.set_defaults(func=run)


def cmd_study(sub) -> None:
    """study: the estimator study (gyroalign.study.estimators; ``gyroalign study --help`` for its options)."""
    p = sub.add_parser("study", help="the estimator study: our filters, FK and peers on nine motions, many seeds; "
                       "writes results/estimators.md", add_help=False)
    p.add_argument("args", nargs=argparse.REMAINDER, help="the study's own options (--tune, --ablation, …)")

    def run(args) -> int:
        import os

        os.environ.setdefault("OMP_NUM_THREADS", "1")  # one BLAS thread per worker process
        from gyroalign.study import estimators

        return estimators.main(args.args + args.extra)

    p.set_defaults(func=run)


def cmd_identify(sub) -> None:
    """identify: the mechanism from encoders and gyro (gyroalign/identify.py), written as the best chain's .ssv."""
    from gyroalign import identify

    p = sub.add_parser("identify", help="identify the platform's play, transmissions and plate modes and the gyro's "
                       "noise from encoder and gyro logs (or the alignment sines on the chain); write an .ssv")
    p.add_argument("logs", nargs="*", type=Path, help="rig logs (CSV: time, q_meas[1..6], rate[1..3]); none: run "
                   "the roll, pitch and yaw sines on the chain")
    p.add_argument("--plant", action="append", default=[], metavar="NAME=VALUE",
                   help="without logs: a Platform parameter of the simulated plant, a Python literal (repeatable; "
                   "e.g. transmission_frequency=[3.2,3.68,4.24,2.4,2.8,3.28])")
    p.add_argument("--seed", type=int, default=identify.SEED, help="without logs: gyro seed (default: %(default)s)")
    p.add_argument("--stop-time", type=float, default=identify.STOP_TIME, help="without logs: s per run")
    p.add_argument("--write-logs", type=Path, metavar="DIR", help="without logs: also write the runs' CSV logs here")
    p.add_argument("--rest", action="append", type=Path, default=[], metavar="LOG.csv",
                   help="a log of the platform standing still (>= 600 s; an hour resolves the rate random walk): "
                   "the gyro's bias instability and rate random walk by Allan deviation (repeatable)")
    p.add_argument("--rest-time", type=float, default=0.0, metavar="S",
                   help="without --rest: simulate a rest of S s on the chain for them (default: none, the filter "
                   "keeps its tuned values)")
    p.add_argument("--output", "-o", type=Path, default=Path("identified.ssv"), help="the .ssv (default: %(default)s)")

    def run(args) -> int:
        import ast

        try:
            if args.logs:
                logs = [identify.read_log(f) for f in args.logs]
            else:
                plant = {k: ast.literal_eval(v) for k, v in (t.split("=", 1) for t in args.plant)}
                logs = identify.rig_logs(plant, args.seed, args.stop_time)
                for (name, _), log in zip(identify.RUNS, logs) if args.write_logs else ():
                    args.write_logs.mkdir(parents=True, exist_ok=True)
                    print(identify.write_log(log, args.write_logs / f"{name}.csv"))
            rest = [identify.read_log(f) for f in args.rest]
            if not rest and args.rest_time > 0:
                rest = [identify.rest_log(args.rest_time)]
                if args.write_logs:
                    print(identify.write_log(rest[0], args.write_logs / "rest.csv"))
            ident = identify.identify(logs, rest=rest)
        except identify.IdentifyError as e:
            print(f"gyroalign identify: {e}", file=sys.stderr)
            return 2
        print(ident.report())
        print(identify.write(ident, args.output))
        return 0

    p.set_defaults(func=run)


COMMANDS = [cmd_build, cmd_docs, cmd_validate, cmd_reference, cmd_simulate, cmd_sweep, cmd_figures, cmd_main,
            cmd_calibrate, cmd_align, cmd_faults, cmd_identify, cmd_study]


def parser() -> argparse.ArgumentParser:
    """The command line's parser: every command of COMMANDS, and --version."""
    from gyroalign import __version__

    p = argparse.ArgumentParser(prog="gyroalign", description="gyroscope auto-alignment FMU set")
    p.add_argument("--version", action="version", version=f"gyroalign {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(sub)
    return p


def main(argv=None) -> int:
    parser_ = parser()
    args, extra = parser_.parse_known_args(argv)
    if extra and args.command != "study":  # only the study takes options this parser does not know
        parser_.error(f"unrecognized arguments: {' '.join(extra)}")
    args.extra = extra
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
