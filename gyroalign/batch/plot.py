"""The summary plot of a batch's table."""
from __future__ import annotations

import io

import pandas as pd

from gyroalign.batch.scores import ESTIMATES, score_column
from gyroalign_components.common.ports import EULER

# ---- the summary plot ----------------------------------------------------------------------------

def summary_plot(table: pd.DataFrame, swept: list[str], stat: str = "rms") -> bytes:
    """PNG: ``stat`` of each estimate against the first swept parameter (else the experiment), one
    panel per axis; a line per estimate (and value of the other swept parameters), its points the
    mean over the seeds, the bars their min … max."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = swept[0] if swept else "experiment"
    ok = table[table["status"] == "ok"]
    others = [c for c in swept[1:] + (["experiment"] if swept else []) if ok[c].nunique(dropna=False) > 1]
    numeric = pd.api.types.is_numeric_dtype(ok[x]) if len(ok) else False
    levels = sorted(ok[x].unique()) if numeric else list(dict.fromkeys(ok[x]))
    fig, axs = plt.subplots(1, 3, figsize=(13, 4), sharex=True)
    for j, axis in enumerate(EULER):
        ax = axs[j]
        for est in ESTIMATES:
            col = score_column(est, stat, axis)
            for other, g in ok.groupby(others, sort=False, dropna=False) if others else [((), ok)]:
                s = g.groupby(x, sort=False)[col].agg(["mean", "min", "max"]).reindex(
                    [v for v in levels if v in set(g[x])])
                pos = s.index.to_numpy(dtype=float) if numeric else [levels.index(v) for v in s.index]
                other = other if isinstance(other, tuple) else (other,)
                label = " ".join([est, *(f"{c}={v}" for c, v in zip(others, other))])
                ax.errorbar(pos, s["mean"], yerr=[s["mean"] - s["min"], s["max"] - s["mean"]], marker="o",
                            capsize=3, label=label)
        ax.set_title(axis)
        ax.set_xlabel(x)
        if stat != "drift":
            ax.set_yscale("log")
        if not numeric:
            ax.set_xticks(range(len(levels)), [str(v) for v in levels], rotation=30)
        elif levels and min(levels) > 0 and max(levels) > 10 * min(levels):
            ax.set_xscale("log")
    axs[0].set_ylabel(f"{stat} error against truth ({'°/min' if stat == 'drift' else '°'})")
    axs[-1].legend(fontsize=7)
    failed = len(table) - len(ok)
    fig.suptitle(f"{len(ok)} runs" + (f", {failed} failed (not drawn)" if failed else "")
                 + ("; bars: min … max over the seeds" if table["gyro.seed"].notna().any() else ""))
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
