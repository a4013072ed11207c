"""The base of every model core: validated parameters, explicit state, ``step``.

Contract (all five cores follow it, the FMU adapter and the monolithic chain
rely on it):

- ``Core(**params)``: keyword names are the parameter ports; a missing one takes
  its declared start; an unknown name, a wrong shape, a NaN/inf or a value the
  core's ``_configure`` rejects raises ``ParameterError`` naming it.
- ``reset()``: back to the just-constructed state (RNG reseeded); sets ``y``,
  the outputs at t = 0 for the inputs' start values.
- ``step(t, dt, u) -> y``: advance from t to t + dt with the flat input vector
  ``u`` held over the step; returns (and keeps in ``self.y``) the flat output
  vector at t + dt.
- ``get_state() -> bytes`` / ``set_state(bytes)``: the whole state, RNG
  included (the instance ``__dict__`` as data: common/state.py, never pickle).
  ``set_state`` checks everything before it changes anything: the parameters in
  the state build a core (its own checks), whose layout the state must have, and
  ``check_state`` (the core's own invariants) must pass.
"""
from __future__ import annotations

import math
import sys

import numpy as np

from . import ports as _ports
from . import state as _state


class _BadValue(ValueError):
    """``<kind> name=value: reason``; picklable, so that it crosses a process pool whole (with the
    default pickling of an exception, the three-argument __init__ fails in the receiving process)."""

    kind = "value"

    def __init__(self, name: str, value, reason: str):
        self.name, self.value, self.reason = name, value, reason
        super().__init__(f"{self.kind} {name}={_show(value)}: {_cut(reason, REASON_LIMIT)}")

    def __reduce__(self):
        return type(self), (self.name, self.value, self.reason)


class ParameterError(_BadValue):
    """A parameter has a value the model cannot use."""

    kind = "parameter"


class InputError(_BadValue):
    """An input signal has a value the model cannot use (NaN, inf, out of range)."""

    kind = "input"


def _same(a, b) -> bool:
    """Whether two parameter values are equal (strings, numbers, arrays; bit for bit)."""
    if isinstance(a, str) or isinstance(b, str):
        return type(a) is type(b) and a == b
    return np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float))


SHOW_LIMIT = 200  # characters of a value shown in a message


REASON_LIMIT = 1000  # characters of a reason shown (an OS error repeats the file name it was given)


def _cut(text: str, limit: int) -> str:
    """``text``, cut after ``limit`` characters with its length said."""
    return text if len(text) <= limit else f"{text[:limit]}… ({len(text)} characters)"


def _show(value) -> str:
    """``value`` for a message: an array to 6 digits; any text longer than SHOW_LIMIT cut, with its length."""
    text = np.array2string(value, precision=6, separator=", ") if isinstance(value, np.ndarray) else repr(value)
    return _cut(text, SHOW_LIMIT)


def parse_params(ports, given: dict) -> dict:
    """Validate keyword parameters against the parameter ports; fill defaults.

    Real -> float or float ndarray of the port's shape (finite); Integer -> int;
    Boolean -> bool; Enumeration -> its choice (given by name, or by FMI item number); String -> str.
    """
    decl = {p.name: p for p in _ports.of(ports, "parameter")}
    unknown = sorted(set(given) - set(decl))
    if unknown:
        raise ParameterError(unknown[0], given[unknown[0]], f"unknown parameter; known: {', '.join(sorted(decl))}")
    out = {}
    for name, p in decl.items():
        v = given.get(name, p.start)
        out[name] = _coerce(p, v)
    return out


def _coerce(p, v):
    if p.type == "Enumeration":
        if isinstance(v, str) and v in p.choices:
            return v
        if not isinstance(v, (str, bool, np.bool_)) and _whole(v) in range(1, len(p.choices) + 1):
            return p.choices[_whole(v) - 1]
        raise ParameterError(p.name, v, f"must be {p.range_text()}")
    if p.type == "String":
        if not isinstance(v, str):
            raise ParameterError(p.name, v, "must be a string")
        return v
    if p.type == "Boolean":
        if isinstance(v, (bool, np.bool_)) or v in (0, 1):
            return bool(v)
        raise ParameterError(p.name, v, "must be a boolean")
    if p.type == "Integer":
        try:
            iv = int(v)
        except (TypeError, ValueError, OverflowError):
            raise ParameterError(p.name, v, "must be an integer") from None
        if iv != v:
            raise ParameterError(p.name, v, "must be an integer")
        if not p.contains(iv):
            raise ParameterError(p.name, iv, f"out of range: must be in {p.range_text()}")
        return iv
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        what = f"a real array of shape {p.shape}" if p.shape else "a real number"
        raise ParameterError(p.name, v, f"must be {what}") from None
    if a.shape != tuple(p.shape):
        raise ParameterError(p.name, v, f"shape {a.shape}, expected {tuple(p.shape)}")
    for i, (name, x) in enumerate(zip(p.scalar_names(), a.ravel().tolist())):
        if not p.contains(x, i):
            raise ParameterError(name, x, "must be finite" if not math.isfinite(x)
                                 else f"out of range: must be in {p.range_text(i)}")
    return float(a) if not p.shape else a


def _whole(v) -> int | None:
    """``v`` as an int if it is a whole number (an int, or a float with no fraction), else None."""
    try:
        return int(v) if int(v) == v else None
    except (TypeError, ValueError, OverflowError):
        return None


_BOUNDS: dict = {}
_BIG = sys.float_info.max


def _input_elements(cls) -> list[tuple]:
    """(FMI name, port, element index in the port, index into u) of every input element of ``cls``."""
    flat = [(n, p, j) for p in _ports.of(cls.PORTS, "input") for j, n in enumerate(p.scalar_names())]
    return [(n, p, j, i) for i, (n, p, j) in enumerate(flat)]


def _input_bounds(cls) -> tuple[list, list]:
    """Lower and upper bound of every input element of ``cls`` (±float max where unbounded;
    a Boolean is [0, 1] and must be 0 or 1: an integer-valued float in that range)."""
    if cls not in _BOUNDS:
        lo, hi = [], []
        for p in _ports.of(cls.PORTS, "input"):
            for j in range(p.size):
                a, b = (0.0, 1.0) if p.type == "Boolean" else p.bounds(j)
                lo.append(-_BIG if a is None else float(a))  # finite: an infinite input fails too
                hi.append(_BIG if b is None else float(b))
        _BOUNDS[cls] = lo, hi
    return _BOUNDS[cls]


class Core:
    """Base class of a model core; subclasses set ``PORTS`` and implement
    ``_configure`` (checks, constants), ``reset`` and ``step``."""

    PORTS: tuple = ()

    def __init__(self, **params):
        self.p = parse_params(self.PORTS, params)
        self._configure()
        self.reset()

    # -- helpers for subclasses ------------------------------------------------
    def _configure(self) -> None:
        """Check parameter values beyond type/shape; precompute constants."""

    def require(self, name: str, ok: bool, reason: str) -> None:
        """Raise ParameterError for parameter ``name`` unless ``ok``."""
        if not ok:
            raise ParameterError(name, self.p[name], reason)

    def require_positive(self, *names: str) -> None:
        for n in names:
            self.require(n, bool(np.all(np.asarray(self.p[n]) > 0)), "must be > 0")

    def require_nonnegative(self, *names: str) -> None:
        for n in names:
            self.require(n, bool(np.all(np.asarray(self.p[n]) >= 0)), "must be >= 0")

    def check_inputs(self, u) -> None:
        """Raise InputError naming the first input element that is not finite or outside its
        port's [min, max] (a Boolean: 0 or 1). ``u``: a list (or array) of the flat inputs; a
        plain loop of comparisons (a NaN fails them), so it costs well under a microsecond."""
        lo, hi = _input_bounds(type(self))
        for x, a, b in zip(u, lo, hi):
            if not a <= x <= b:
                break
        else:
            return
        for n, p, j, v in _input_elements(type(self)):
            x = float(u[v])
            if not math.isfinite(x):
                raise InputError(n, x, "must be finite")
            if not lo[v] <= x <= hi[v]:
                raise InputError(n, x, f"out of range: must be {p.range_text(j)}" if p.type == "Boolean"
                                 else f"out of range: must be in {p.range_text(j)}")

    # -- the contract ----------------------------------------------------------
    def reset(self) -> None:
        raise NotImplementedError

    def step(self, t: float, dt: float, u: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def get_state(self) -> bytes:
        """The whole state as JSON data (common/state.py)."""
        return _state.dumps(self.__dict__)

    def set_state(self, state: bytes) -> None:
        """Replace the whole state by ``state`` (from ``get_state``), or raise StateError (or the
        ParameterError of its parameters) and change nothing."""
        self.__dict__ = self.checked_state(_state.loads(state))

    @classmethod
    def checked_state(cls, data, params: dict | None = None) -> dict:
        """The attribute dict encoded in the JSON value ``data``, checked as ``set_state`` says;
        ``params`` (keyword parameters as the constructor takes them): the state's must equal them
        as the constructor reads them (an Enumeration's item number is its choice)."""
        classes = _state.package_classes(cls.__module__.split(".")[0], sys.modules)
        d = _state.decode(data, classes)
        if type(d) is not dict or type(d.get("p")) is not dict:
            raise _state.StateError("state: not a state of a model core (no parameters)")
        for name, v in (parse_params(cls.PORTS, params) if params else {}).items():
            if name not in d["p"] or not _same(v, d["p"][name]):
                raise _state.StateError(f"parameter {name}: the value {_show(v)} is not the model's "
                                        f"{_show(d['p'].get(name))}")
        template = cls(**d["p"])
        _state.check_layout(d, template.__dict__)
        template.__dict__ = d
        template.check_state()
        return d

    def check_state(self) -> None:
        """Raise StateError unless the core's own invariants hold; called on a state that has the
        layout of a core built from its parameters, every number finite. The base has none."""

    @classmethod
    def input_names(cls) -> list[str]:
        return _ports.signal_names(cls.PORTS, "input")

    @classmethod
    def output_names(cls) -> list[str]:
        return _ports.signal_names(cls.PORTS, "output")

    @classmethod
    def input_starts(cls) -> np.ndarray:
        return np.array(_ports.signal_starts(cls.PORTS, "input"))
