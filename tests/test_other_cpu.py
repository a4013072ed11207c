"""Another CPU, on this one: `gyroalign validate` passes with numpy's SIMD dispatch narrowed to its
baseline (every feature numpy found beyond it disabled) and with OpenBLAS's kernels for other cores
(OPENBLAS_CORETYPE Haswell, Sandybridge, and none: its own choice). The references hold on machines
other than the one that recorded them, each signal within its stated tolerance (validate.ULPS)."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from gyroalign.packaging import build
from gyroalign.validation import validate

FOUND = ("try:\n import numpy._core._multiarray_umath as m\n"  # numpy 2
         "except ImportError:\n import numpy.core._multiarray_umath as m\n"  # numpy 1.x
         "print(' '.join(f for f in m.__cpu_dispatch__ if m.__cpu_features__.get(f)))")


def dispatch_found() -> str:
    """The SIMD features numpy dispatches to on this machine beyond its baseline."""
    return subprocess.run([sys.executable, "-c", FOUND], capture_output=True, text=True, check=True).stdout.strip()


def variants() -> dict[str, dict]:
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES")}
    found = dispatch_found()
    out = {"numpy-baseline": {**env, "NPY_DISABLE_CPU_FEATURES": found} if found else None}
    out |= {f"openblas-{c}": {**env, "OPENBLAS_CORETYPE": c} for c in ("Haswell", "Sandybridge")}
    out["openblas-unset"] = env
    return out


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("build")
    build.build_fmus(out)
    return out / "fmus"


def test_the_narrowed_environment_is_another_cpu():
    """What the variants change is real: with the dispatch narrowed numpy reports none of its
    features beyond the baseline (where it found any)."""
    env = variants()["numpy-baseline"]
    if env is None:
        pytest.skip("numpy found no SIMD feature beyond its baseline here: the baseline is this machine")
    r = subprocess.run([sys.executable, "-c", FOUND], capture_output=True, text=True, env=env, check=True)
    assert r.stdout.strip() == ""


def test_validate_passes_on_other_cpus(fmu_dir):
    """Each variant in its own process, two at a time: exit 0, every component and reference OK."""
    runs = [(name, env) for name, env in variants().items() if env is not None]
    done = {}
    for i in range(0, len(runs), 2):
        procs = [(name, subprocess.Popen([sys.executable, "-m", "gyroalign", "validate", "--fmu-dir", str(fmu_dir)],
                                         env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
                 for name, env in runs[i:i + 2]]
        try:
            for name, p in procs:
                out, err = p.communicate(timeout=900)
                done[name] = (p.returncode, out, err)
        finally:
            for _, p in procs:
                p.kill()
    for name, (rc, out, err) in done.items():
        assert rc == 0, f"{name}: {out[-3000:]}{err[-2000:]}"
        assert out.count(": OK, ") == 5 * len(validate.REFERENCE_EXPERIMENTS), f"{name}: {out}"


@pytest.mark.parametrize("name", list(validate.ULPS))
def test_a_relative_change_of_1e_9_is_beyond_every_tolerance(name):
    """Tolerances of ~1e-10 of a port's scale at most: the largest Real output of every component,
    changed by a factor 1 + 1e-9, differs."""
    cls = validate.system.core_class(name)
    ref = validate.read_reference(validate.reference_path(name), cls)
    real = [n for p in cls.PORTS if p.causality == "output" and p.type == "Real" for n in p.scalar_names()]
    j = max((cls.output_names().index(n) for n in real), key=lambda j: np.abs(ref.y[:, j]).max())
    y = ref.y.copy()
    y[:, j] *= 1 + 1e-9
    (line,) = validate.differences(name, ref.time, ref.y, y)
    assert line.startswith(f"{cls.output_names()[j]}: differs")
