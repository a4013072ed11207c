"""Helpers the FMU tests share: a logger callback and the init/step sequences."""
from __future__ import annotations

import numpy as np

DT = 0.01


class Log:
    """FMI logger callback collecting (status, message)."""

    def __init__(self):
        self.records = []

    def __call__(self, env, instance, status, category, message):
        self.records.append((status, message.decode().replace("%%", "%")))  # the FMU escapes text as a format

    def find(self, status, text):
        return [m for s, m in self.records if s == status and text in m]


def init(r, params=None):
    """FmuRunner.initialise (kept as a function for the tests' call sites)."""
    r.initialise(params)


def steps(r, ins, outs, u, k0, k1, n_out):
    """Steps k0 … k1−1 with inputs u[k]; the outputs after each, (k1 − k0, n_out)."""
    y = np.empty((k1 - k0, n_out))
    for k in range(k0, k1):
        r.set(ins, u[k])
        r.fmu.doStep(currentCommunicationPoint=k * DT, communicationStepSize=DT)
        r.get(outs, y[k - k0])
    return y
