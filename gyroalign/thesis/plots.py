"""The figures: one PNG per thesis figure (degrees and °/s, truth drawn, the error against truth
beside the signal when the motion hides it), the component reference plots and the alignment plot.
"""
from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gyroalign import system  # noqa: E402
from gyroalign.scoring import RAD_TO_DEG, TRUTH, start_index, vec  # noqa: E402
from gyroalign.thesis import alignment
from gyroalign.thesis.chapter4 import EKF, FIGURES, FK, GYRO, moving_mean, rate_stats, score  # noqa: E402
from gyroalign_components.common.ports import AXES, EULER  # noqa: E402
from gyroalign_components.common.rotation import wrap_angle  # noqa: E402

WINDOW = 300  # samples: one 3 s period, the moving mean drawn on rate errors (what dyn 1 removes)

def _error_column(r: np.ndarray) -> bool:
    """Draw the error beside the signal when there is motion (it hides the error)."""
    return float(np.ptp(vec(r, TRUTH)[:, 1])) * RAD_TO_DEG > 1.0


def curves_of(name: str, kind: str) -> dict:
    """label -> record field of the curves drawn."""
    if kind != "ekf":
        return {f"compensator {kind}": f"compensator.{kind}"}
    curves = {"forward kinematics": FK, "fuzzy EKF": EKF}
    return {"gyro only": GYRO, **curves} if name == "multisine" else curves


def plot(fig_id: str, r: np.ndarray) -> bytes:
    """One figure as PNG bytes: the signals and the truth per axis, the numbers in the legends."""
    name, kind, title = FIGURES[fig_id]
    t, k0 = r["time"], start_index(r)
    rates = kind.startswith("rate")
    truth = vec(r, "platform.rate_true" if rates else TRUTH) * RAD_TO_DEG
    curves = curves_of(name, kind)
    err = _error_column(r)
    fig, axs = plt.subplots(3, 2 if err else 1, sharex=True, figsize=(12 if err else 8, 7.5), squeeze=False)
    unit = "°/s" if rates else "°"
    for j in range(3):
        ax = axs[j, 0]
        for c, (label, field) in enumerate(curves.items()):
            y = vec(r, field) * RAD_TO_DEG
            if rates:
                m, sd = rate_stats(r, field)
                stats = f"error mean {m[j]:.3g}, SD {sd[j]:.3g} °/s"
            else:
                s = score(r, field)[j]
                stats = f"drift {s['drift_deg_min']:.3g} °/min, RMS {s['rms_deg']:.3g}°, max {s['max_deg']:.3g}°"
            ax.plot(t, y[:, j], lw=0.7, color=f"C{c}", label=label if err else f"{label}: {stats}")
            if err:
                e = (y[:, j] - truth[:, j]) if rates else wrap_angle((y[:, j] - truth[:, j]) / RAD_TO_DEG) * RAD_TO_DEG
                axs[j, 1].plot(t, e, lw=0.5 if rates else 0.8, color=f"C{c}", alpha=0.5 if rates else 1.0,
                               label=f"{label}: {stats}")
                if rates:
                    axs[j, 1].plot(t, moving_mean(e[:, None], WINDOW)[:, 0], lw=1.4, color=f"C{c}",
                                   label="its 3 s moving mean")
        ax.plot(t, truth[:, j], lw=0.8, ls="--", color="k", label="true body rate" if rates else "true attitude")
        ax.set_ylabel(f"{AXES[j]} rate ({unit})" if rates else f"{EULER[j]} ({unit})")
        if err:
            axs[j, 1].axhline(0.0, color="k", lw=0.5)
            axs[j, 1].set_ylabel(f"{AXES[j] if rates else EULER[j]} error ({unit})")
            axs[j, 1].legend(loc="best", fontsize=7, framealpha=0.8)
        for a in axs[j]:
            a.axvline(t[k0], color="grey", ls=":", lw=0.8)
        ax.legend(loc="best", fontsize=7, framealpha=0.8)
    for a in axs[-1]:
        a.set_xlabel("time (s)")
    if err:
        axs[0, 1].set_title("error against truth (scored from the rise of running, dotted)", fontsize=9)
    label = f"Fig. {fig_id}" if fig_id[0].isdigit() else fig_id
    return png(fig, f"{label}: {title}", dpi=100)


def png(fig, title: str, dpi: int) -> bytes:
    """The figure with its title, laid out, as PNG bytes (and closed)."""
    fig.suptitle(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


def plot_reference(name: str, ref) -> bytes:
    """PNG of a component's reference result (components/<name>/reference.csv): one panel per
    signal port, inputs then outputs, in display units; Integer/Boolean signals share a panel."""
    from gyroalign.units import display_conversion

    cls = system.core_class(name)
    cols = {n: ref.u[:, i] for i, n in enumerate(ref.input_names)}
    cols.update({n: ref.y[:, i] for i, n in enumerate(ref.output_names)})
    signals = [p for c in ("input", "output") for p in cls.PORTS if p.causality == c]
    real = [p for p in signals if p.type == "Real"]
    discrete = [p for p in signals if p.type != "Real"]
    n = len(real) + bool(discrete)
    fig, axs = plt.subplots((n + 1) // 2, 2, figsize=(11, 2.3 * ((n + 1) // 2)), sharex=True, squeeze=False)
    for ax, p in zip(axs.flat, real):
        disp = p.display_unit or p.unit
        k, off = display_conversion(p.unit, disp) if disp != p.unit else (1.0, 0.0)
        for label, col in zip(p.labels or p.scalar_names(), p.scalar_names()):
            ax.plot(ref.time, k * cols[col] + off, lw=0.8, label=label)
        ax.set_ylabel(f"{p.name} ({disp})", fontsize=8)
        ax.set_title(f"{p.causality}: {p.description}", fontsize=8)
        if p.size > 1:
            ax.legend(fontsize=6, loc="upper right")
    if discrete:
        ax = axs.flat[len(real)]
        for p in discrete:
            ax.step(ref.time, cols[p.name], where="post", lw=0.8, label=f"{p.causality} {p.name}")
        ax.set_title("Integer / Boolean signals", fontsize=8)
        ax.legend(fontsize=6, loc="upper right")
    for ax in axs.flat[n:]:
        ax.set_visible(False)
    for ax in axs[-1]:
        ax.set_xlabel("time (s)")
    return png(fig, f"{cls.__name__}: reference result ({len(ref.time) - 1} steps of pitch_sin at 10 ms)", dpi=90)


def figure_file(fig_id: str) -> str:
    return f"fig{fig_id}.png" if fig_id[0].isdigit() else f"{fig_id}.png"


def plot_alignment(fit: alignment.Fit, acc: list[dict]) -> bytes:
    """The alignment figure: estimated against true M and ε (± 2 SE), and the accuracy against amplitude and
    run length with the 1/(A·√T) line through the longest, largest run."""
    K = alignment.true_K()
    M, eps = K / np.diag(K)[:, None] - np.eye(3), np.diag(K) - 1.0
    off = [(i, j) for i in range(3) for j in range(3) if i != j]
    fig, axs = plt.subplots(1, 3, figsize=(14, 4.2))
    names = [f"ε_{AXES[j]}" for j in range(3)] + [f"M_{AXES[i]}{AXES[j]}" for i, j in off]
    true = list(eps) + [M[i, j] for i, j in off]
    est = list(fit.scale_error) + [fit.misalignment[i, j] for i, j in off]
    se = list(np.diag(fit.K_se)) + [fit.misalignment_se[i, j] for i, j in off]
    x = np.arange(len(names))
    axs[0].bar(x - 0.2, true, 0.4, label="Gyro's true value")
    axs[0].errorbar(x + 0.2, est, yerr=2 * np.array(se), fmt="o", color="C1", label="estimated ± 2 SE")
    axs[0].set_xticks(x, names, rotation=45, fontsize=8)
    axs[0].set_title(f"alignment fit, gyro seed {alignment.SEED}", fontsize=9)
    axs[0].legend(fontsize=8)
    ref = next(a for a in acc if a["amplitude_deg"] == max(b["amplitude_deg"] for b in acc)
               and a["stop_time"] == max(b["stop_time"] for b in acc))
    for ax, key, other in ((axs[1], "amplitude_deg", "stop_time"), (axs[2], "stop_time", "amplitude_deg")):
        rows = sorted((a for a in acc if a[other] == ref[other]), key=lambda a: a[key])
        v = np.array([a[key] for a in rows])
        for c, (err, sek, label) in enumerate((("misalignment_rms", "misalignment_se", "M̂"),
                                               ("scale_rms", "scale_se", "ε̂"))):
            ax.loglog(v, [a[err] for a in rows], "o-", color=f"C{c}", label=f"RMS error of {label}")
            ax.loglog(v, [a[sek] for a in rows], "x:", color=f"C{c}", label=f"mean SE of {label}")
        expo = 1.0 if key == "amplitude_deg" else 0.5
        ax.loglog(v, ref["misalignment_se"] * (v / ref[key]) ** -expo, "k--", lw=0.8,
                  label=f"∝ {'1/amplitude' if expo == 1.0 else '1/√run length'}")
        ax.set_xlabel("sine amplitude (°)" if key == "amplitude_deg" else "run length (s)")
        ax.set_title(f"at {ref[other]:g} {'s' if other == 'stop_time' else '°'}, gyro seeds 1–3", fontsize=9)
        ax.legend(fontsize=7)
    return png(fig, "Gyro alignment (§3.1): least squares on roll, pitch and yaw sines", dpi=100)
