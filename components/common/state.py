"""Model states as data only: JSON of plain values and arrays, never pickle.

``encode`` turns a core's attribute tree into JSON values; ``decode`` turns them back, creating
objects only of the classes it is given (looked up by name in a table, their ``__init__`` never
called), so a state can neither import nor call anything. Node forms (a JSON object has exactly
one of these tag sets): null, true/false, an integer, a finite float (exact: ``repr``), a string,
a list; ``{"t": [...]}`` tuple; ``{"d": [[key, value], ...]}`` dict; ``{"a": dtype, "s": shape,
"v": [...]}`` NumPy array (float64, int64, bool); ``{"n": dtype, "v": x}`` NumPy scalar;
``{"q": [...], "m": maxlen}`` deque; ``{"rng": state}`` a NumPy ``Generator`` (PCG64) with its
``bit_generator.state``; ``{"o": "module:Class", "d": [[name, value], ...]}`` an object.

``check_layout`` compares a decoded tree with a template (the same core freshly built from the
same parameters): the same types, keys, lengths, dtypes and shapes everywhere, except where the
template holds None (an attribute made later); a NumPy float64 or int64 scalar counts as a float or int.
"""
from __future__ import annotations

import json
import math
from collections import deque

import numpy as np

DTYPES = {"<f8": float, "<i8": int, "|b1": bool}
BIT_GENERATORS = ("PCG64",)


class StateError(ValueError):
    """A state that cannot be applied: names where it is wrong."""


def encode(x, where: str = "state"):
    """The JSON value of ``x`` (see the module doc); StateError for anything else or a non-finite float."""
    if x is None or isinstance(x, (bool, str)) or type(x) is int:
        return x
    if type(x) is float:
        if not math.isfinite(x):
            raise StateError(f"{where}: {x!r} is not finite")
        return x
    if type(x) is list:
        return [encode(e, f"{where}[{i}]") for i, e in enumerate(x)]
    if type(x) is tuple:
        return {"t": [encode(e, f"{where}[{i}]") for i, e in enumerate(x)]}
    if type(x) is dict:
        return {"d": [[_key(k, where), encode(v, f"{where}.{k}")] for k, v in x.items()]}
    if type(x) is np.ndarray:
        if x.dtype.str not in DTYPES:
            raise StateError(f"{where}: array of dtype {x.dtype} cannot be stored")
        return {"a": x.dtype.str, "s": list(x.shape), "v": [encode(e, where) for e in x.ravel().tolist()]}
    if isinstance(x, np.generic) and x.dtype.str in DTYPES:
        return {"n": x.dtype.str, "v": encode(x.item(), where)}
    if type(x) is deque:
        return {"q": [encode(e, f"{where}[{i}]") for i, e in enumerate(x)], "m": x.maxlen}
    if type(x) is np.random.Generator:
        return {"rng": x.bit_generator.state}
    if hasattr(x, "__dict__") and not hasattr(type(x), "__slots__"):
        cls = type(x)
        return {"o": f"{_within(cls.__module__)}:{cls.__qualname__}",
                "d": [[_key(k, where), encode(v, f"{where}.{k}")] for k, v in vars(x).items()]}
    raise StateError(f"{where}: a {type(x).__name__} cannot be stored")


def _key(k, where: str):
    if type(k) is not str:
        raise StateError(f"{where}: dict key {k!r} is not a string")
    return k


def dumps(x) -> bytes:
    """``x`` encoded, as compact UTF-8 JSON."""
    return json.dumps(encode(x), allow_nan=False, separators=(",", ":")).encode()


def loads(data: bytes):
    """The JSON value in ``data``; StateError for anything that is not strict JSON (no NaN/Infinity)."""
    def constant(name):
        raise StateError(f"state: {name} is not a number a state may hold")
    try:
        return json.loads(bytes(data).decode("utf-8"), parse_constant=constant)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
        raise StateError(f"state: not a state (unreadable: {type(e).__name__})") from None


def decode(j, classes: dict, where: str = "state"):
    """The tree that ``encode`` made ``j`` from; objects only of ``classes`` ("module:Class" -> class)."""
    if j is None or isinstance(j, (bool, str)) or type(j) is int:
        return j
    if type(j) is float:
        if not math.isfinite(j):
            raise StateError(f"{where}: {j!r} is not finite")
        return j
    if type(j) is list:
        return [decode(e, classes, f"{where}[{i}]") for i, e in enumerate(j)]
    if type(j) is not dict:
        raise StateError(f"{where}: unexpected {type(j).__name__}")
    tags = tuple(sorted(j))
    if tags == ("t",) and type(j["t"]) is list:
        return tuple(decode(e, classes, f"{where}[{i}]") for i, e in enumerate(j["t"]))
    if tags == ("d",):
        return dict(_pairs(j["d"], classes, where))
    if tags == ("a", "s", "v"):
        return _array(j, where)
    if tags == ("n", "v") and j["n"] in DTYPES:
        return np.array(_scalar(j["v"], j["n"], where), dtype=j["n"])[()]
    if tags == ("m", "q") and type(j["q"]) is list and (j["m"] is None or type(j["m"]) is int and j["m"] >= 0):
        if j["m"] is not None and len(j["q"]) > j["m"]:
            raise StateError(f"{where}: {len(j['q'])} items in a deque of at most {j['m']}")
        return deque((decode(e, classes, f"{where}[{i}]") for i, e in enumerate(j["q"])), maxlen=j["m"])
    if tags == ("rng",):
        return _generator(j["rng"], where)
    if tags == ("d", "o") and type(j["o"]) is str:
        cls = classes.get(j["o"])
        if cls is None:
            raise StateError(f"{where}: {j['o']!r} is not a class of this model")
        obj = object.__new__(cls)
        obj.__dict__.update(_pairs(j["d"], classes, where))
        return obj
    raise StateError(f"{where}: unknown node with keys {list(j)[:5]}")


def _pairs(pairs, classes, where):
    if type(pairs) is not list or not all(type(p) is list and len(p) == 2 and type(p[0]) is str for p in pairs):
        raise StateError(f"{where}: malformed name/value pairs")
    return [(k, decode(v, classes, f"{where}.{k}")) for k, v in pairs]


def _scalar(v, dtype: str, where: str):
    kind = DTYPES[dtype]
    ok = type(v) is bool if kind is bool else (type(v) is int if kind is int else type(v) in (int, float))
    if not ok or kind is float and not math.isfinite(v) or kind is int and not -2**63 <= v < 2**63:
        raise StateError(f"{where}: {v!r} is not a finite {np.dtype(dtype)}")
    return v


def _array(j, where):
    dtype, shape, values = j["a"], j["s"], j["v"]
    if dtype not in DTYPES or type(shape) is not list or not all(type(d) is int and d >= 0 for d in shape) \
            or type(values) is not list or len(values) != math.prod(shape):
        raise StateError(f"{where}: malformed array")
    return np.array([_scalar(v, dtype, where) for v in values], dtype=dtype).reshape(shape)


def _generator(state, where):
    if type(state) is not dict or state.get("bit_generator") not in BIT_GENERATORS:
        raise StateError(f"{where}: not a state of a {' or '.join(BIT_GENERATORS)} generator")
    bg = getattr(np.random, state["bit_generator"])()
    try:
        bg.state = state  # numpy checks the fields
    except (TypeError, ValueError, KeyError, OverflowError) as e:
        raise StateError(f"{where}: bad generator state ({e})") from None
    return np.random.Generator(bg)


def _within(module: str) -> str:
    """A module's name within its model package (``gyro.noise``): the same in every copy of the FMU,
    whatever name the copy's package is imported under."""
    return module.partition(".")[2] or module


def package_classes(package: str, modules: dict) -> dict:
    """"module:Class" (the module named within the package) -> class of every class defined in the
    already imported modules of
    ``package`` (``modules``: sys.modules) whose instances ``decode`` may create: plain classes
    (object's own ``__new__``, no ``__slots__``, not exceptions)."""
    out = {}
    for name, mod in list(modules.items()):
        if name != package and not name.startswith(package + "."):
            continue
        for cls in list(vars(mod).values()):
            if isinstance(cls, type) and cls.__module__ == name and cls.__new__ is object.__new__ \
                    and not hasattr(cls, "__slots__") and not issubclass(cls, BaseException):
                out[f"{_within(name)}:{cls.__qualname__}"] = cls
    return out


def _kind(x) -> type:
    """The type ``check_layout`` compares: a NumPy float64 or int64 scalar counts as a float or int."""
    t = type(x)
    return float if t is np.float64 else int if t is np.int64 else t


def check_layout(got, template, where: str = "state") -> None:
    """StateError unless ``got`` has ``template``'s layout (module doc)."""
    if template is None:
        return
    if _kind(got) is not _kind(template):
        raise StateError(f"{where}: a {type(got).__name__} where the model holds a {type(template).__name__}")
    if isinstance(template, np.ndarray):
        if got.dtype != template.dtype or got.shape != template.shape:
            raise StateError(f"{where}: array {got.dtype}{list(got.shape)}, the model's is "
                             f"{template.dtype}{list(template.shape)}")
    elif isinstance(template, deque):
        if got.maxlen != template.maxlen:
            raise StateError(f"{where}: deque of at most {got.maxlen}, the model's holds {template.maxlen}")
    elif isinstance(template, (list, tuple)):
        if len(got) != len(template):
            raise StateError(f"{where}: {len(got)} elements, the model's has {len(template)}")
        for i, (g, t) in enumerate(zip(got, template)):
            check_layout(g, t, f"{where}[{i}]")
    elif isinstance(template, np.random.Generator):
        return
    elif isinstance(template, dict) or hasattr(template, "__dict__"):
        g, t = (got, template) if isinstance(template, dict) else (vars(got), vars(template))
        if g.keys() != t.keys():
            missing, extra = sorted(t.keys() - g.keys()), sorted(g.keys() - t.keys())
            raise StateError(f"{where}: names differ from the model's (missing {missing[:5]}, extra {extra[:5]})")
        for k in t:
            check_layout(g[k], t[k], f"{where}.{k}")
