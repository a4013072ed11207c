"""The runs a rig makes for ``gyroalign identify`` and their logs: the alignment sines on the chain, CSV
logs (documented columns, units, 10 ms sample time) written and read, and the checks that name what is wrong
with a bad or short log."""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gyroalign import system
from gyroalign.cosim import chain, result_csv
from gyroalign.thesis import alignment

DT = system.DT


class IdentifyError(ValueError):
    """Bad input to the identification: names the signal or term, its value and what is wrong."""

    def __init__(self, name: str, value, reason: str):
        self.name, self.value, self.reason = name, value, reason
        super().__init__(f"{name}={value!r}: {reason}")


@dataclass(frozen=True)
class Log:
    """One run as a rig records it: time (n,) s, encoders q_meas (n, 6) m, the gyro's rate (n, 3) rad/s."""

    time: np.ndarray
    q_meas: np.ndarray
    rate: np.ndarray


RUNS = alignment.RUNS  # the §3.1 alignment sines (roll, pitch, yaw; 10°, 3 s), each with its 5 s rest first
SEED = 3001  # gyro seed of the identification runs (run r: SEED + r·alignment.SEED_STRIDE)
STOP_TIME = 30.0  # s per run: 5 s rest, 3 s start, 22 s of sine (17 reversals of every joint it moves)
COLUMNS = ("time", *(f"q_meas[{i}]" for i in range(1, 7)), *(f"rate[{i}]" for i in range(1, 4)))
UNITS = {"time": "s", **{c: "m" for c in COLUMNS[1:7]}, **{c: "rad/s" for c in COLUMNS[7:]}}
COSIM = {"q_meas": "platform.q_meas", "rate": "compensator.rate_raw"}  # the co-simulation's names of the columns
MIN_TIME = 10.0  # s: the shortest log
WARMUP = 1800.0  # s: rest_log's unlogged warm-up (6 of the gyro's warm-up time constants)
MIN_REST = 1.0  # s: the rest at a log's start the gyro's noise is measured on


def rig_logs(platform: dict | None = None, seed: int = SEED, stop_time: float = STOP_TIME,
             platform_seed: int = 0) -> list[Log]:
    """The alignment sines on the chain with the plant ``platform`` (Platform parameters: a variant), its FK
    uncompensated, as a rig logs them: time, encoders, the gyro's rate (compensator.rate_raw)."""
    logs = []
    for r, (_, scenario) in enumerate(RUNS):
        p = alignment.run_params(scenario)
        p["gyro"] = {"seed": seed + r * alignment.SEED_STRIDE}
        p["platform"] = {**(platform or {}), "seed": platform_seed}
        logs.append(log_of(chain.run_chain(p, stop_time)))
    return logs


def rest_log(stop_time: float, seed: int = SEED + 99, platform: dict | None = None, warmup: float = WARMUP) -> Log:
    """The platform standing still (the static scenario) on the chain, as a rig logs it: ``stop_time`` s after
    ``warmup`` s that are not logged (the gyro's warm-up drift, 6 K over τ 300 s at its temperature coefficient,
    is a bias change of up to 0.06 °/s that an Allan fit reads as rate random walk: a rig records its rest with
    the gyro warm, too). The rest the bias instability and rate random walk are measured on (identify(rest=))."""
    p = {"motion_profile": {"scenario": "static"}, "compensator": {"static_mode": "off"}, "gyro": {"seed": seed},
         "platform": {**(platform or {}), "seed": 0}}
    rec = log_of(chain.run_chain(p, warmup + stop_time))
    keep = rec.time >= warmup - 1e-9
    return Log(rec.time[keep], rec.q_meas[keep], rec.rate[keep])


def log_of(rec: np.ndarray) -> Log:
    """The rig's signals of a chain or co-simulation record."""
    def vec(name, n):
        return np.column_stack([rec[f"{name}[{i}]"] for i in range(1, n + 1)])
    return Log(np.asarray(rec["time"], float), vec(COSIM["q_meas"], 6), vec(COSIM["rate"], 3))


def write_log(log: Log, path) -> Path:
    """The log as CSV: a header ``name [unit]`` (COLUMNS, UNITS), one row per 10 ms sample."""
    rows = np.column_stack([log.time, log.q_meas, log.rate])
    result = np.empty(len(rows), dtype=[(c, float) for c in COLUMNS])
    for i, c in enumerate(COLUMNS):
        result[c] = rows[:, i]
    result_csv.write_csv(result, UNITS, path)
    return Path(path)


def read_log(path) -> Log:
    """A rig's CSV log: columns time (s), q_meas[1..6] (m: the encoders, legs l1–l3 and sliders s1–s3) and
    rate[1..3] (rad/s: the gyro's rate, volts → rate with its nominal null and scale factor), a header of names
    with or without ``[unit]``; the co-simulation's names (platform.q_meas[i], compensator.rate_raw[i]) too.
    Sampled every 10 ms. IdentifyError names a missing column, a wrong sample time, a bad value, a short log."""
    path = Path(path)
    if not path.is_file():
        raise IdentifyError("log", str(path), "no such file")
    with open(path, newline="") as f:
        header = [h.split(" [")[0].strip() for h in next(csv.reader(f), [])]
    aliases = {c: c for c in COLUMNS}
    aliases.update({f"{COSIM[c.split('[')[0]]}[{c.split('[')[1]}": c for c in COLUMNS[1:]})
    where = {aliases[h]: i for i, h in enumerate(header) if h in aliases}
    missing = [c for c in COLUMNS if c not in where]
    if missing:
        raise IdentifyError(f"{path.name}: column {missing[0]}", header, f"missing; a log has {', '.join(COLUMNS)}")
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, usecols=[where[c] for c in COLUMNS], ndmin=2)
    except ValueError as e:
        raise IdentifyError(f"{path.name}", str(path), f"not numbers: {e}") from None
    bad = np.argwhere(~np.isfinite(data))
    if len(bad):
        k, c = bad[0]
        raise IdentifyError(f"{path.name}: {COLUMNS[c]}", float(data[k, c]), f"row {k + 1}: not finite")
    log = Log(data[:, 0], data[:, 1:7], data[:, 7:10])
    check_log(log, path.name)
    return log


def check_log(log: Log, name: str = "log") -> None:
    """IdentifyError if the log is not sampled every 10 ms, is shorter than MIN_TIME or has no MIN_REST rest
    at its start (the encoders constant: where the gyro's noise is measured)."""
    t = np.asarray(log.time, float)
    if len(t) < 2:
        raise IdentifyError(f"{name}: time", len(t), "fewer than two samples")
    steps = np.diff(t)
    worst = int(np.argmax(np.abs(steps - DT)))
    if abs(steps[worst] - DT) > 1e-6:
        raise IdentifyError(f"{name}: time", float(steps[worst]), f"sample time at row {worst + 2}: must be {DT} s")
    if t[-1] - t[0] < MIN_TIME:
        raise IdentifyError(f"{name}: time", float(t[-1] - t[0]), f"the log is too short: needs >= {MIN_TIME} s")
    if rest_samples(log) * DT < MIN_REST:
        raise IdentifyError(f"{name}: q_meas", rest_samples(log) * DT,
                            f"s of rest at the start: the gyro's noise needs >= {MIN_REST} s with the encoders still")


def rest_samples(log: Log) -> int:
    """The samples at the log's start before any encoder moves."""
    moved = np.any(log.q_meas != log.q_meas[0], axis=1)
    return int(np.argmax(moved)) if moved.any() else len(moved)
