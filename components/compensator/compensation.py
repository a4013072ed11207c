"""Static and dynamic gyro compensation (thesis §3.2.1, §3.2.2, figs 3-1/3-2, §4.2-4.3).

Both stages work on the filtered rate x (the thesis filters first, step 3 of figs 3-1/3-2, and
accumulates the filtered rates in step 4).

- Static: subtract a bias b_s, either ``offline`` — the mean rate error of a calibration made of
  many rest runs beforehand (§3.2.1, §4.2: "many experiments ... the mean rate error of each gyro ...
  subtracted"; gyroalign.thesis.static_calibration writes it) — or ``online``, the mean of x over this run's
  rest window before the motion starts.
- Dynamic 1 (fig. 3-1): the mean m_n of x over motion window n (N samples, one motion period)
  is the error subtracted during window n + 1 (a moving window).
- Dynamic 2 (fig. 3-2), on the non-primary axes, an error slope s_n from window n; during window
  n + 1 the line with that slope is removed. Two methods (DYN2_METHODS):
  - ``endpoints`` (the thesis): the start value x_s and end value x_e of window n (x_e is the
    sample one period after x_s, so a periodic signal gives slope 0): s_n = (x_e − x_s)/(N·dt).
    Two single samples: the slope carries √2·σ/(N·dt) of the per-sample noise σ.
  - ``window_means``: s_n = (m_n − m_{n−1})/(N·dt), the difference of consecutive window means
    (0 until two windows are complete). A periodic part cancels exactly in each mean and the
    noise is averaged over N samples, so the slope noise is about √N times smaller.
  The thesis gives no anchor for the line; it applies dyn 2 after dyn 1, so the line is anchored
  on dyn 1's window mean: together they subtract m_n + s_n·(t − t̄_n), t̄_n the centre of window
  n, which removes a linear drift exactly. Alone, dyn 2 subtracts only s_n·(t − t̄_n).
"""
from __future__ import annotations

STATIC_MODES = ("off", "offline", "online")
DYN2_METHODS = ("endpoints", "window_means")


class StaticCompensation:
    """x − b_s with b_s = 0 (off), the calibration's bias vector (offline), or the running mean of x
    over the calibration window (online; frozen when calibration ends)."""

    def __init__(self, mode: str, bias_offline):
        self.mode = mode
        self.bias_offline = [float(b) for b in bias_offline]
        self.reset()

    def reset(self) -> None:
        self.bias = list(self.bias_offline) if self.mode == "offline" else [0.0, 0.0, 0.0]
        self.total = [0.0, 0.0, 0.0]
        self.n = 0

    def apply(self, x, calibrating: bool) -> list[float]:
        """Return x − b_s; while ``calibrating`` (online mode) x first joins the mean."""
        if calibrating and self.mode == "online":
            self.n += 1
            t = self.total
            t[0] += x[0]
            t[1] += x[1]
            t[2] += x[2]
            self.bias = [t[0] / self.n, t[1] / self.n, t[2] / self.n]
        b = self.bias
        return [x[0] - b[0], x[1] - b[1], x[2] - b[2]]


class DynamicCompensation:
    """Moving-window dynamic compensation 1 (all axes) and 2 (off axes), window N samples."""

    def __init__(self, window: int, primary_axis: int, dyn1: bool, dyn2: bool, dyn2_method: str = "endpoints",
                 skip: int = 0):
        self.N = window
        self.skip = skip
        self.off = [i != primary_axis - 1 for i in range(3)]
        self.dyn1, self.dyn2 = dyn1, dyn2
        self.endpoints = dyn2_method == "endpoints"
        self.reset()

    def reset(self) -> None:
        """Start a fresh window at the next sample, with no correction yet."""
        self.i = 0  # index of the next sample within its window
        self.total = [0.0, 0.0, 0.0]
        self.start = [0.0, 0.0, 0.0]
        self.mean = [0.0, 0.0, 0.0]  # m_n of the last complete window used
        self.prev = [0.0, 0.0, 0.0]  # m_n of the last complete window
        self.windows = 0  # complete windows so far
        self.slope = [0.0, 0.0, 0.0]  # s_n of the last complete window (off axes)

    def apply(self, x, dt: float):
        """One sample: return (x − correction, bias_dyn1, slope_dyn2), the last two as applied."""
        N = self.N
        if self.i == N:  # x is the first sample of a new window: close the previous one
            mean = [s / N for s in self.total]
            n = self.windows  # the window just closed; the first `skip` ones are not used
            if n >= self.skip:
                self.mean = mean
            if self.endpoints and n >= self.skip:
                self.slope = [(x[k] - self.start[k]) / (N * dt) if self.off[k] else 0.0 for k in range(3)]
            elif not self.endpoints and n >= self.skip + 1:
                self.slope = [(mean[k] - self.prev[k]) / (N * dt) if self.off[k] else 0.0 for k in range(3)]
            self.prev = mean
            self.windows += 1
            self.i = 0
        if self.i == 0:
            self.start = list(x)
            self.total = [0.0, 0.0, 0.0]
        t = self.total
        t[0] += x[0]
        t[1] += x[1]
        t[2] += x[2]
        b1 = self.mean if self.dyn1 else (0.0, 0.0, 0.0)
        s2 = self.slope if self.dyn2 else (0.0, 0.0, 0.0)
        tau = (self.i + 0.5 * (N + 1)) * dt  # t − t̄_n: time since the centre of the last window
        self.i += 1
        out = [x[0] - b1[0] - s2[0] * tau, x[1] - b1[1] - s2[1] * tau, x[2] - b1[2] - s2[2] * tau]
        return out, list(b1), list(s2)
