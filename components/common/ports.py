"""Ports declared once, as data.

Every core lists its parameters, inputs and outputs as a tuple of ``Port``.
The FMU adapter, the modelDescription, the SSD connectors and the README port
tables are all generated from (or checked against) that one declaration.

A port may be a vector or a matrix (``shape``); at the FMI level it becomes
scalar variables with structured names ``name[i]`` / ``name[i,j]`` (1-based,
FMI 2.0 §2.2.9 "structured" naming convention).

Signals (inputs and outputs) travel between cores as flat float64 arrays: the
elements of every input (resp. output) port, in declaration order, row-major.
Integer and Boolean signals travel as floats (0.0 / 1.0) and are cast at the
FMI boundary.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

CAUSALITIES = ("parameter", "input", "output")
TYPES = ("Real", "Integer", "Boolean", "Enumeration", "String")


@dataclass(frozen=True)
class Port:
    """One port of a core.

    name: Python identifier (also the FMI base name); causality: parameter,
    input or output; type: Real, Integer, Boolean, Enumeration or String; unit: SI unit
    ("1" for dimensionless, "" for non-Real); display_unit: e.g. "deg";
    shape: () for a scalar, (n,) or (n, m); start: default value (scalar, or a
    nested sequence of the port's shape); labels: one word per element of a
    vector (e.g. ("roll", "pitch", "yaw")), used in descriptions;
    min / max: the valid range of every element (Real and Integer ports; None =
    unbounded on that side; a tuple gives one bound per element), from the physics (a stroke, a voltage rail, a
    positive covariance); checked for parameters by the core's constructor and
    for inputs by its ``step``, and written to the modelDescription as FMI
    ``min`` / ``max``; nominal: FMI ``nominal`` of a Real (None = not given);
    choices: the item names of an Enumeration parameter (its start is one of them; the
    core receives the name; at FMI it is an Integer, the item number ``item(name)``, 1-based).
    """

    name: str
    causality: str
    description: str
    unit: str = "1"
    start: object = 0.0
    type: str = "Real"
    shape: tuple = ()
    display_unit: str | None = None
    labels: tuple = field(default=())
    min: float | tuple | None = None
    max: float | tuple | None = None
    nominal: float | None = None
    choices: tuple = field(default=())

    def __post_init__(self):
        if self.causality not in CAUSALITIES:
            raise ValueError(f"port {self.name}: causality {self.causality!r} not in {CAUSALITIES}")
        if self.type not in TYPES:
            raise ValueError(f"port {self.name}: type {self.type!r} not in {TYPES}")
        if self.type != "Real" and self.shape:
            raise ValueError(f"port {self.name}: only Real ports may have a shape")
        if self.labels and len(self.labels) != self.size:
            raise ValueError(f"port {self.name}: {len(self.labels)} labels for {self.size} elements")
        if (self.type == "Enumeration") != bool(self.choices):
            raise ValueError(f"port {self.name}: an Enumeration, and only an Enumeration, has choices")
        if self.type == "Enumeration" and self.causality != "parameter":
            raise ValueError(f"port {self.name}: an Enumeration is a parameter")
        if self.choices and (len(set(self.choices)) != len(self.choices)
                             or not all(isinstance(c, str) and c.isidentifier() for c in self.choices)):
            raise ValueError(f"port {self.name}: choices {self.choices!r} must be distinct identifiers")
        if self.type == "Enumeration" and self.start not in self.choices:
            raise ValueError(f"port {self.name}: start {self.start!r} is not one of {self.choices!r}")
        if self.type in ("Boolean", "Enumeration", "String") and (self.min, self.max, self.nominal) != (None,) * 3:
            raise ValueError(f"port {self.name}: a {self.type} port has no min/max/nominal")
        for b in (self.min, self.max):
            if isinstance(b, (tuple, list)) and len(b) != self.size:
                raise ValueError(f"port {self.name}: {len(b)} bounds for {self.size} elements")
        for i in range(self.size):
            lo, hi = self.bounds(i)
            if lo is not None and hi is not None and not lo <= hi:
                raise ValueError(f"port {self.name}: min {lo!r} > max {hi!r}")
        if self.causality != "output" and self.type in ("Real", "Integer"):
            bad = [(i, s) for i, s in enumerate(self.scalar_starts()) if not self.contains(s, i)]
            if bad:
                raise ValueError(f"port {self.name}: start {bad[0][1]!r} outside {self.range_text(bad[0][0])}")

    def bounds(self, i: int = 0) -> tuple:
        """(min, max) of element ``i`` (row-major); a bound may be given per element as a tuple."""
        pick = [b[i] if isinstance(b, (tuple, list)) else b for b in (self.min, self.max)]
        return pick[0], pick[1]

    def contains(self, value, i: int = 0) -> bool:
        """True if the scalar ``value`` of element ``i`` is finite and within [min, max]."""
        lo, hi = self.bounds(i)
        return math.isfinite(value) and (lo is None or value >= lo) and (hi is None or value <= hi)

    def range_text(self, i: int = 0) -> str:
        """The valid range of element ``i`` as text, e.g. ``[0, 0.5]``, ``>= 0``, ``finite``."""
        if self.type == "Boolean":
            return "0 or 1"
        if self.type == "Enumeration":
            return "one of " + ", ".join(f"{self.item(c)} = {c}" for c in self.choices)
        lo, hi = self.bounds(i)
        if lo is not None and hi is not None:
            return f"[{lo!r}, {hi!r}]"
        if lo is not None:
            return f">= {lo!r}"
        if hi is not None:
            return f"<= {hi!r}"
        return "finite"

    def item(self, choice: str) -> int:
        """The FMI item number (1-based) of an Enumeration's ``choice``."""
        return self.choices.index(choice) + 1

    @property
    def size(self) -> int:
        n = 1
        for d in self.shape:
            n *= d
        return n

    def indices(self) -> list[tuple]:
        """Element indices, row-major, 0-based."""
        return list(itertools.product(*(range(d) for d in self.shape)))

    def scalar_names(self) -> list[str]:
        """FMI names of the elements: ``name``, ``name[i]`` or ``name[i,j]`` (1-based)."""
        if not self.shape:
            return [self.name]
        return [f"{self.name}[{','.join(str(i + 1) for i in idx)}]" for idx in self.indices()]

    def scalar_starts(self) -> list:
        """Start value of each element, row-major."""
        if not self.shape:
            return [self.start]
        flat = list(_flatten(self.start))
        if len(flat) != self.size:
            raise ValueError(f"port {self.name}: start has {len(flat)} elements, shape {self.shape}")
        return flat

    def scalar_descriptions(self) -> list[str]:
        if not self.shape:
            return [self.description]
        if self.labels:
            return [f"{self.description} ({lab})" for lab in self.labels]
        return [f"{self.description} {n[len(self.name):]}" for n in self.scalar_names()]


def _flatten(x):
    if isinstance(x, (list, tuple)) or hasattr(x, "tolist") and not isinstance(x, (str, bytes)):
        seq = x.tolist() if hasattr(x, "tolist") else x
        if isinstance(seq, (list, tuple)):
            for e in seq:
                yield from _flatten(e)
            return
        yield seq
        return
    yield x


def of(ports, causality: str) -> tuple[Port, ...]:
    """The ports of one causality, in declaration order."""
    return tuple(p for p in ports if p.causality == causality)


def signal_names(ports, causality: str) -> list[str]:
    """Flat element names of the input or output signal vector."""
    return [n for p in of(ports, causality) for n in p.scalar_names()]


def signal_slices(ports, causality: str) -> dict[str, slice]:
    """Port name -> slice of the flat input/output vector."""
    out, i = {}, 0
    for p in of(ports, causality):
        out[p.name] = slice(i, i + p.size)
        i += p.size
    return out


def signal_starts(ports, causality: str) -> list[float]:
    """Start values of the flat signal vector, as floats."""
    return [float(v) for p in of(ports, causality) for v in p.scalar_starts()]


# Angle labels used throughout: Z-Y-X Euler angles and body axes.
EULER = ("roll", "pitch", "yaw")
AXES = ("x", "y", "z")
POSE = ("x", "y", "z", "roll", "pitch", "yaw")
# An angle input carried unwrapped (an FK or estimator attitude): any angle within this many radians.
ANGLE_LIMIT = 1000.0
# Valid range of a Z-Y-X attitude parameter: pitch within ±90° (the Euler singularity); roll and yaw
# within one turn either way (estimators and FK may carry them unwrapped).
EULER_MIN = (-2.0 * math.pi, -math.pi / 2, -2.0 * math.pi)
EULER_MAX = (2.0 * math.pi, math.pi / 2, 2.0 * math.pi)
# Valid range of a plate position (its origin in the base frame): above the base, within a few metres.
PLATE_POSITION_MIN = (-5.0, -5.0, 1e-3)
PLATE_POSITION_MAX = (5.0, 5.0, 10.0)
