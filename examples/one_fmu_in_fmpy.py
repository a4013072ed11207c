"""One FMU in another tool: the Gyro FMU alone in fmpy, driven by its reference inputs from a plain CSV,
against its reference outputs.

    python examples/one_fmu_in_fmpy.py [COMPONENT]

builds the FMU (build/fmus, if missing or stale), writes <component>_pitch_sin_in.csv / _out.csv here,
prints the equivalent `fmpy simulate` command, runs fmpy.simulate_fmu on the same files and compares.
"""
import sys

import numpy as np
from fmpy import read_csv, simulate_fmu

from gyroalign import paths, system
from gyroalign.packaging import build
from gyroalign.validation import validate

name = sys.argv[1] if len(sys.argv) > 1 else "gyro"
build.ensure_built()  # ./build, built if missing or stale
fmu = paths.build_dir() / "fmus" / f"{system.COMPONENTS[name]}.fmu"
inputs, outputs = validate.write_plain(name)
print(validate.fmpy_command(name, fmu.resolve()))
cls = system.core_class(name)
r = simulate_fmu(str(fmu), stop_time=validate.REFERENCE_STOP_TIME, output_interval=system.DT,
                 input=read_csv(str(inputs)) if cls.input_names() else None,
                 start_values=validate.scalar_params(name, validate.reference_params(name)),
                 output=cls.output_names())
expected = np.loadtxt(outputs, delimiter=",", skiprows=1, ndmin=2)
y = np.column_stack([r[n] for n in cls.output_names()]).astype(float)
comparisons = validate.compare(name, expected[:, 0], expected[:, 1:], y)
print(f"{name} in fmpy, {len(y)} points: {validate.summary(comparisons)}")
sys.exit(validate.outcome(comparisons) == validate.DIFFERS)
