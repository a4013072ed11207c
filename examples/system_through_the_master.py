"""The whole system through the master: the pitch sine (the thesis's chain and its fuzzy EKF) co-simulated
from its SSP archive, then each attitude estimate scored against the truth.

    python examples/system_through_the_master.py [STOP_TIME]
"""
import sys

from gyroalign import batch
from gyroalign.cosim import master

stop = float(sys.argv[1]) if len(sys.argv) > 1 else 20.0
r = master.simulate("pitch_sin", stop_time=stop)  # ./build/ssp/pitch_sin.ssp, built if missing or stale
print(f"{len(r) - 1} steps of 10 ms, {len(r.dtype.names) - 1} signals")
scores = batch.score_row(r)
for est in batch.ESTIMATES:
    rms = " / ".join(f"{scores[batch.score_column(est, 'rms', a)]:.4f}" for a in ("roll", "pitch", "yaw"))
    print(f"{est:<22} RMS roll / pitch / yaw {rms} deg")
