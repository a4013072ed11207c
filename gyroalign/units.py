"""Unit algebra for the modelDescription and the SSD: a unit string → (factor to SI, SI base-unit
exponents), and display-unit conversions (FMI 2.0 §2.2.2 UnitDefinitions, SSP 1.0 Units)."""
from __future__ import annotations

import math
import re
from fractions import Fraction

BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
# atom -> (factor to SI, {base: exponent})
ATOMS = {
    "1": (1.0, {}), "kg": (1.0, {"kg": 1}), "m": (1.0, {"m": 1}), "s": (1.0, {"s": 1}), "A": (1.0, {"A": 1}),
    "K": (1.0, {"K": 1}), "rad": (1.0, {"rad": 1}), "Hz": (1.0, {"s": -1}), "N": (1.0, {"kg": 1, "m": 1, "s": -2}),
    "V": (1.0, {"kg": 1, "m": 2, "s": -3, "A": -1}), "W": (1.0, {"kg": 1, "m": 2, "s": -3}),
    "deg": (math.pi / 180, {"rad": 1}), "h": (3600.0, {"s": 1}), "min": (60.0, {"s": 1}),
    "mm": (1e-3, {"m": 1}), "mrad": (1e-3, {"rad": 1}), "mV": (1e-3, {"kg": 1, "m": 2, "s": -3, "A": -1}),
    "ms": (1e-3, {"s": 1}), "g": (1e-3, {"kg": 1}),
}
_TOKEN = re.compile(r"\s*(sqrt\(|√|\(|\)|/|\*|·|\^-?\d+(?:/\d+)?|[²³]|-?\d+(?:\.\d+)?(?![A-Za-z])|\.|[A-Za-z]+)")


def parse_unit(unit: str) -> tuple[float, dict]:
    """``'rad/s²'``, ``'rad/s0.5'``, ``'V/(rad/s)'``, ``'rad/(s.K)'`` -> (factor to SI,
    {base: Fraction exponent}); ValueError names the unit."""
    tokens, pos = [], 0
    while pos < len(unit):
        m = _TOKEN.match(unit, pos)
        if not m:
            raise ValueError(f"unit {unit!r}: cannot parse at {unit[pos:]!r}")
        tokens.append(m.group(1))
        pos = m.end()
    tokens.append(None)
    i = 0

    def power(f, d, e):
        return f**float(e), {k: v * e for k, v in d.items()}

    def mul(a, b):
        d = dict(a[1])
        for k, v in b[1].items():
            d[k] = d.get(k, 0) + v
        return a[0] * b[0], {k: v for k, v in d.items() if v}

    def factor():
        nonlocal i
        t = tokens[i]
        i += 1
        if t in ("(", "sqrt(", "√"):
            if t == "√":
                f = factor()
            else:
                f = product()
                if tokens[i] != ")":
                    raise ValueError(f"unit {unit!r}: missing ')'")
                i += 1
            if t != "(":
                f = power(*f, Fraction(1, 2))
        elif t in ATOMS:
            f = (ATOMS[t][0], {k: Fraction(v) for k, v in ATOMS[t][1].items()})
        else:
            raise ValueError(f"unit {unit!r}: unknown unit {t!r}; known: {', '.join(ATOMS)}")
        t = tokens[i]
        if t is not None and (t[0] in "^²³" or re.fullmatch(r"-?\d+(\.\d+)?", t)):
            i += 1
            e = {"²": Fraction(2), "³": Fraction(3)}.get(t) or Fraction(t.lstrip("^"))
            f = power(*f, e)
        return f

    def product():
        nonlocal i
        f = factor()
        while tokens[i] in ("/", "*", "·", "."):
            op = tokens[i]
            i += 1
            g = factor()
            f = mul(f, power(*g, -1) if op == "/" else g)
        return f

    out = product()
    if tokens[i] is not None:
        raise ValueError(f"unit {unit!r}: unexpected {tokens[i]!r}")
    return out


def display_conversion(unit: str, display: str) -> tuple[float, float]:
    """(factor, offset) with display = factor·value + offset (FMI 2.0 DisplayUnit)."""
    if (unit, display) == ("K", "degC"):
        return 1.0, -273.15
    fu, du = parse_unit(unit)
    fd, dd = parse_unit(display)
    if du != dd:
        raise ValueError(f"display unit {display!r} is not a unit of {unit!r}")
    return fu / fd, 0.0
