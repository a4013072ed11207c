"""A batch: the gyro's angle random walk at two values x two seeds, crossed, on two Dask workers; the
fuzzy EKF's pitch RMS per value.

    python examples/a_sweep.py [OUTPUT_FOLDER]
"""
import sys

from gyroalign import batch

if __name__ == "__main__":  # Dask starts its workers by spawning: they import this file
    out = sys.argv[1] if len(sys.argv) > 1 else "runs/arw"
    table = batch.sweep("pitch_sin", grid={"gyro.arw[*]": [0.001, 0.004]}, seeds=[1, 2], stop_time=10.0,
                        out=out, workers=2)
    col = batch.score_column("fuzzy_ekf.att_est", "rms", "pitch")
    print(table.groupby("gyro.arw[*]")[col].agg(["mean", "min", "max", "count"]).to_string(float_format="%.4f"))
    print(f"{len(table)} runs -> {out}/runs.csv")
