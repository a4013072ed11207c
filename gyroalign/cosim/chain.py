"""The monolithic reference chain: profile → platform → gyro → compensator →
fuzzy EKF stepped in one process at 10 ms, Gauss-Seidel in data-flow order.

It uses the same cores the FMUs ship, and the same order and initial exchange
as the co-simulation master, so the two agree bit for bit.
"""
from __future__ import annotations

import numpy as np

from gyroalign import system


def build(params: dict | None = None) -> dict:
    """Instantiate every core; ``params`` maps component -> {parameter: value}."""
    params = params or {}
    unknown = sorted(set(params) - set(system.COMPONENTS))
    if unknown:
        raise KeyError(f"unknown component {unknown[0]!r} in params; known: {', '.join(system.COMPONENTS)}")
    return {name: system.core_class(name)(**params.get(name, {})) for name in system.COMPONENTS}


def run_chain(params: dict | None = None, stop_time: float = 60.0, dt: float = system.DT) -> np.ndarray:
    """Run the chain from t = 0 to ``stop_time``; return every output of every
    component (and ``time``) as a NumPy structured array, one row per step,
    the first row at t = 0 (outputs after initialisation).

    Field names are ``<component>.<FMI name>``, e.g. ``platform.att_true[2]``.
    """
    if not dt > 0:
        raise ValueError(f"dt={dt!r}: must be > 0")
    if not stop_time >= 0:
        raise ValueError(f"stop_time={stop_time!r}: must be >= 0")
    cores = build(params)
    n_steps = int(round(stop_time / dt))
    ys = _gauss_seidel(cores, {n: np.tile(core.input_starts(), (n_steps, 1)) for n, core in cores.items()},
                       n_steps, dt)
    rec = np.column_stack([np.arange(n_steps + 1) * dt] + [ys[n] for n in cores])
    fields = ["time"] + [f"{n}.{s}" for n, core in cores.items() for s in core.output_names()]
    return _structured(rec, fields)


def _gauss_seidel(cores: dict, inputs: dict, n_steps: int, dt: float) -> dict:
    """Step ``cores`` (name -> core, data-flow order) ``n_steps`` times, Gauss-Seidel: core n's
    input at step k is ``inputs[n][k]`` with every wire from another of ``cores`` overwritten by
    that core's latest output. Returns name -> outputs (n_steps + 1, n_out), row 0 at t = 0."""
    conns = system.scalar_connections()
    plan = []
    for n, core in cores.items():
        by_src = {}
        for c in conns:
            if c.dst == n and c.src in cores:
                d, s = by_src.setdefault(c.src, ([], []))
                d.append(c.dst_index)
                s.append(c.src_index)
        ys = np.empty((n_steps + 1, len(core.y)))
        ys[0] = core.y
        plan.append((n, core, inputs[n], [(src, np.array(d), np.array(s)) for src, (d, s) in by_src.items()], ys))
    y = {n: core.y for n, core in cores.items()}
    for k in range(n_steps):
        t = k * dt  # step k runs from k·dt to (k+1)·dt; the master uses the same times
        for n, core, u, sources, ys in plan:
            uk = u[k]
            for src, di, si in sources:
                uk[di] = y[src][si]
            y[n] = ys[k + 1] = core.step(t, dt, uk)
    return {n: ys for n, *_, ys in plan}


def _structured(rec: np.ndarray, fields: list[str]) -> np.ndarray:
    out = np.empty(rec.shape[0], dtype=[(f, float) for f in fields])
    for i, f in enumerate(fields):
        out[f] = rec[:, i]
    return out


def chain_inputs(rec: np.ndarray, name: str) -> np.ndarray:
    """The input rows u_k of component ``name`` in a ``run_chain`` record: a source
    earlier in data-flow order has already stepped (its y(t_k+1) is used), a
    later one has not (y(t_k)); unconnected inputs keep their start values."""
    order = list(system.COMPONENTS)
    n = rec.shape[0]
    u = np.tile(system.core_class(name).input_starts(), (n, 1))
    for c in system.scalar_connections():
        if c.dst != name:
            continue
        col = rec[f"{c.src}.{c.src_name}"]
        if order.index(c.src) < order.index(name):
            u[:-1, c.dst_index] = col[1:]
            u[-1, c.dst_index] = col[-1]
        else:
            u[:, c.dst_index] = col
    return u


def rerun(rec: np.ndarray, params: dict, names=("compensator", "fuzzy_ekf")) -> np.ndarray:
    """``rec`` (a run_chain record) with the components ``names`` re-stepped with ``params``, fed
    from the record by the others: run_chain's result bit for bit, as long as ``names`` feed nothing
    upstream (a faster way to vary downstream parameters on the same upstream run)."""
    rank = {n: i for i, n in enumerate(system.COMPONENTS)}
    order = [n for n in system.COMPONENTS if n in names]
    conns = system.scalar_connections()
    for c in conns:
        if (c.src in order) != (c.dst in order) and (c.dst not in order or rank[c.src] > rank[c.dst]):
            raise ValueError(f"rerun {names}: {c.src} -> {c.dst} feeds back into the recorded part")
    out, n_steps, dt = rec.copy(), len(rec) - 1, float(rec["time"][1] - rec["time"][0])
    cores = {n: system.core_class(n)(**params.get(n, {})) for n in order}
    ys = _gauss_seidel(cores, {n: chain_inputs(rec, n)[:-1] for n in order}, n_steps, dt)
    for n, core in cores.items():
        for j, s in enumerate(core.output_names()):
            out[f"{n}.{s}"] = ys[n][:, j]
    return out
