"""The runs of a batch: every combination of grid values (crossed) and zipped lists (together) × seeds ×
experiments, each with the key a rerun recognises it by; the command line's value, --set and --seeds parsing."""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import re
from dataclasses import dataclass

import numpy as np

from gyroalign import experiments, system
from gyroalign.cosim import master, ssp_system

SEEDS = ("gyro.seed", "platform.seed", "motion_profile.seed")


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



_CONNECTORS: dict = {}  # .ssp path -> (its FMUs' GUIDs, its connector names), from plan


def swept_names(runs: list[Run]) -> list[str]:
    """The swept parameter names (as given), in order of first appearance."""
    return list(dict.fromkeys(n for r in runs for n, _ in r.swept))
