"""Toy model core for the FMU machinery tests: y = gain·u + bias + noise (one of each port kind)."""
from __future__ import annotations

import numpy as np

from ..common.core import Core
from ..common.ports import AXES, Port


class Toy(Core):
    """Toy core: y = gain·u + bias + σ·w, w ~ N(0, 1) from default_rng(seed)."""

    PORTS = (
        Port("gain", "parameter", "gain", start=2.0),
        Port("bias", "parameter", "bias", unit="rad/s", display_unit="deg/h", shape=(3,), start=(0.1, 0.2, 0.3),
             labels=AXES),
        Port("M", "parameter", "mixing matrix", shape=(2, 2), start=((1.0, 0.0), (0.0, 1.0))),
        Port("sigma", "parameter", "noise std", unit="rad/s", start=1e-3),
        Port("seed", "parameter", "RNG seed", type="Integer", unit="", start=1),
        Port("mode", "parameter", "add or hold", type="String", unit="", start="add"),
        Port("T0", "parameter", "temperature", unit="K", display_unit="degC", start=293.15),
        Port("u", "input", "rate in", unit="rad/s", display_unit="deg/s", shape=(3,), start=(0, 0, 0), labels=AXES),
        Port("running", "input", "running flag", type="Boolean", unit="", start=True),
        Port("y", "output", "rate out", unit="rad/s", display_unit="deg/s", shape=(3,), start=(0, 0, 0),
             labels=AXES),
        Port("angle", "output", "integrated angle", unit="rad", display_unit="deg"),
        Port("count", "output", "steps taken", type="Integer", unit="", start=0),
        Port("held", "output", "holding", type="Boolean", unit="", start=False),
    )

    def _configure(self):
        self.require_positive("gain")
        self.require_nonnegative("sigma")
        self.require("mode", self.p["mode"] in ("add", "hold"), "must be 'add' or 'hold'")

    def reset(self):
        self.rng = np.random.default_rng(self.p["seed"])
        self.angle = 0.0
        self.count = 0
        self.y = np.concatenate([self.p["bias"], [0.0, 0.0, 0.0]])

    def step(self, t, dt, u):
        self.check_inputs(u)
        u = np.asarray(u, dtype=float)  # the adapter passes a list
        running = u[3] > 0.5
        hold = self.p["mode"] == "hold" or not running
        noise = self.p["sigma"] * self.rng.standard_normal(3)
        rate = self.y[:3] if hold else self.p["gain"] * u[:3] + self.p["bias"] + noise
        self.angle += dt * float(rate[0])
        self.count += 1
        self.y = np.concatenate([rate, [self.angle, float(self.count), float(hold)]])
        return self.y
