"""The fuzzy weight controller of the intelligent EKF (thesis §3.3.2, table 3-1, eq. 3.36).

Inputs e(k) and e(k−1), each normalised to the universe [−1, 1] (beyond it they saturate), with
three triangular sets forming a partition of unity:
    μ_NS(e) = max(0, −e),  μ_ZE(e) = 1 − |e|,  μ_PS(e) = max(0, e),   e clipped to [−1, 1].
Output: five singletons NB, NS, ZE, PS, PB = −1, −0.5, 0, 0.5, 1. Simplified fuzzy-singleton
inference (rule firing strength w = min of the two memberships) and weighted-average
defuzzification C* = Σ w_i m_i / Σ w_i (eq. 3.36). The output is a convex combination of the
singletons, so it lies in [−1, 1]; Σ w_i ≥ 1/4 > 0 always (each input has a set with μ ≥ ½).
"""
from __future__ import annotations

SETS = ("NS", "ZE", "PS")
SINGLETONS = {"NB": -1.0, "NS": -0.5, "ZE": 0.0, "PS": 0.5, "PB": 1.0}

# Table 3-1 as printed: rows e(k−1), columns e(k), both in the order PS, ZE, NS.
TABLE_ORDER = ("PS", "ZE", "NS")
TABLE_3_1 = (
    ("ZE", "NS", "PB"),  # e(k−1) = PS
    ("PS", "NB", "PS"),  # e(k−1) = ZE
    ("PB", "NS", "ZE"),  # e(k−1) = NS
)
# RULES[(set of e(k−1), set of e(k))] = output set
RULES = {(r, c): TABLE_3_1[i][j] for i, r in enumerate(TABLE_ORDER) for j, c in enumerate(TABLE_ORDER)}
# The same table as singleton values, indexed [e(k−1) set][e(k) set] in SETS order (NS, ZE, PS).
_M = tuple(tuple(SINGLETONS[RULES[(r, c)]] for c in SETS) for r in SETS)


def memberships(e: float) -> tuple[float, float, float]:
    """(μ_NS, μ_ZE, μ_PS) of e, saturating outside [−1, 1]."""
    e = -1.0 if e < -1.0 else 1.0 if e > 1.0 else e
    return (-e if e < 0.0 else 0.0), 1.0 - abs(e), (e if e > 0.0 else 0.0)


def fuzzy_weight(e_k: float, e_km1: float) -> float:
    """Defuzzified output C* ∈ [−1, 1] of table 3-1 for the normalised errors e(k), e(k−1)."""
    mk, mp = memberships(e_k), memberships(e_km1)
    num = den = 0.0
    for i in range(3):
        a = mp[i]
        if a > 0.0:
            row = _M[i]
            for j in range(3):
                w = a if a < mk[j] else mk[j]
                num += w * row[j]
                den += w
    return num / den
