"""The system: which components, in which data-flow order, wired how.

One declaration, used by the monolithic chain, the SSD writer and the
co-simulation master.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass

from gyroalign_components.common import ports as _ports

# Data-flow order (Gauss-Seidel order): component name -> its core class (in components/<name>/core.py).
COMPONENTS = {
    "motion_profile": "MotionProfile",
    "platform": "Platform",
    "gyro": "Gyro",
    "compensator": "Compensator",
    "fuzzy_ekf": "FuzzyEKF",
}

# (source component, output port) -> (destination component, input port); whole ports.
CONNECTIONS = (
    ("motion_profile", "pos_cmd", "platform", "pos_cmd"),
    ("motion_profile", "att_cmd", "platform", "att_cmd"),
    ("platform", "rate_true", "gyro", "rate_true"),
    ("platform", "att_true", "gyro", "att_true"),
    ("gyro", "volts", "compensator", "volts"),
    ("motion_profile", "running", "compensator", "running"),
    ("compensator", "rate_comp", "fuzzy_ekf", "rate"),
    ("platform", "att_fk", "fuzzy_ekf", "att_meas"),
    ("motion_profile", "running", "fuzzy_ekf", "running"),
)

DT = 0.01  # communication step, s (the thesis samples at 100 Hz)


def core_class(name: str):
    """The model-core class of component ``name``."""
    if name not in COMPONENTS:
        raise KeyError(f"unknown component {name!r}; known: {', '.join(COMPONENTS)}")
    module = importlib.import_module(f"gyroalign_components.{name}.core")
    return getattr(module, COMPONENTS[name])


def port(name: str, port_name: str) -> _ports.Port:
    """The Port ``port_name`` of component ``name``."""
    for p in core_class(name).PORTS:
        if p.name == port_name:
            return p
    raise KeyError(f"component {name!r} has no port {port_name!r}")


@dataclass(frozen=True)
class ScalarConnection:
    """One scalar wire: element ``src_index`` of ``src``'s outputs to element
    ``dst_index`` of ``dst``'s inputs; names are FMI structured names."""

    src: str
    src_name: str
    src_index: int
    dst: str
    dst_name: str
    dst_index: int


def scalar_connections() -> list[ScalarConnection]:
    """CONNECTIONS expanded to scalar elements, with flat-vector indices."""
    out = []
    for src, sp, dst, dp in CONNECTIONS:
        ps, pd = port(src, sp), port(dst, dp)
        if (ps.causality, pd.causality) != ("output", "input"):
            raise ValueError(f"{src}.{sp} -> {dst}.{dp}: must connect an output to an input")
        if (ps.type, ps.unit, ps.shape) != (pd.type, pd.unit, pd.shape):
            raise ValueError(
                f"{src}.{sp} -> {dst}.{dp}: type/unit/shape mismatch "
                f"({ps.type}, {ps.unit!r}, {ps.shape}) vs ({pd.type}, {pd.unit!r}, {pd.shape})"
            )
        s0 = _ports.signal_slices(core_class(src).PORTS, "output")[sp].start
        d0 = _ports.signal_slices(core_class(dst).PORTS, "input")[dp].start
        for k, (ns, nd) in enumerate(zip(ps.scalar_names(), pd.scalar_names())):
            out.append(ScalarConnection(src, ns, s0 + k, dst, nd, d0 + k))
    return out
