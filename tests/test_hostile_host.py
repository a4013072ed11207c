"""The FMUs' linux64 binary against hostile hosts and hostile neighbours.

A C host (tests/c_host/hostile_host.c) runs each attack on the toy FMU with its loader and bridge
built with AddressSanitizer + UndefinedBehaviorSanitizer (Python's objects from malloc, so that ASan
tracks them too): every call answers with a status (fmi2Error and a message for misuse), nothing
crashes, hangs or touches freed memory, and the sanitizers report nothing. Then: no planted module
runs (build folder, working folder, a relative dlopen's new working folder), fmpy's sys.path and
sys.modules are left as they were, one FMU runs twice and two builds run side by side in one
process, and the binaries name no folder but the Python installation's."""
from __future__ import annotations

import functools
import os
import re
import shutil
import site
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from gyroalign.packaging import bridge, build, fmu_build

HERE = Path(__file__).parent
CHECKOUT = HERE.parent
CC = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler: the FMUs carry no bridge either")
SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=undefined", "-fno-omit-frame-pointer", "-g")
SANITIZER_ENV = {"ASAN_OPTIONS": "detect_leaks=0:allocator_may_return_null=1:halt_on_error=1",
                 "UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1", "PYTHONMALLOC": "malloc"}
TOY_FAIL = "TOY_FAIL"  # the hostile toy's constructor fails while the file this names exists


def toy_source(root: Path, bias: float = 0.1) -> Path:
    """A components/-like tree with the toy core as component ``toy``, made hostile: its
    slave's constructor fails while the file named by $TOY_FAIL exists (a failing fmi2Reset), and its
    Integer output count is multiplied by 1e300 when gain = 7 (a stored value outside 32 bits)."""
    src = CHECKOUT / "components"
    (root / "common").mkdir(parents=True)
    shutil.copy2(src / "__init__.py", root)
    for f in (src / "common").glob("*.py"):
        shutil.copy2(f, root / "common")
    (root / "toy").mkdir()
    (root / "toy" / "__init__.py").write_text("")
    code = (HERE / "fmu_toy" / "core.py").read_text()
    code = code.replace("start=(0.1, 0.2, 0.3)", f"start=({bias}, 0.2, 0.3)")
    code = code.replace("float(self.count)", 'float(self.count) * (1e300 if self.p["gain"] == 7.0 else 1.0)')
    code += textwrap.dedent(f"""
        import os as _os

        from ..common import fmu_adapter as _adapter

        _init = _adapter.CoreSlave.__init__


        def _guarded(self, **kwargs):
            if _os.path.exists(_os.environ.get("{TOY_FAIL}", "/nonexistent")):
                raise RuntimeError("the test refuses construction (${TOY_FAIL} exists)")
            _init(self, **kwargs)


        _adapter.CoreSlave.__init__ = _guarded
        """)
    (root / "toy" / "core.py").write_text(code)
    return root


def build_toy(base: Path, bias: float = 0.1) -> Path:
    """The hostile toy FMU (``bias``: the default of bias[1])."""
    return fmu_build.build_fmu("toy", "Toy", base / "out", base / "work", toy_source(base / "src", bias))


def unzip(fmu: Path, where: Path) -> Path:
    with zipfile.ZipFile(fmu) as z:
        z.extractall(where)
    return where


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    """The toy FMU unzipped, its loader and bridge replaced by a sanitizer build: (folder, model description)."""
    base = tmp_path_factory.mktemp("toy")
    d = unzip(build_toy(base), base / "unzipped")
    md = read_model_description(str(d))
    binaries = bridge.compile_bridge(md.coSimulation.modelIdentifier, md.guid, fmu_build.package_name("toy"),
                                     f"{fmu_build.package_name('toy')}_slave", base / "asan",
                                     cflags=(*SANITIZE, "-DGA_PYTHON_MALLOC"))
    for name, data in binaries.items():
        (d / bridge.SHIM_BINARIES / name).write_bytes(data)
    return d, md


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    exe = tmp_path_factory.mktemp("hostile") / "hostile_host"
    subprocess.run([CC, "-O1", "-Wall", "-Wextra", "-Werror", *SANITIZE, "-pthread", "-o", str(exe),
                    str(HERE / "c_host" / "hostile_host.c"), "-ldl"], check=True)
    return exe


def foreign_env(**extra) -> dict:
    """A C host's environment: nothing of our Python's (no PYTHONPATH/HOME, no virtualenv, no Python on
    PATH), the sanitizers' options."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("LD_PRELOAD", "LD_LIBRARY_PATH", "PYTHONHOME", "PYTHONPATH", "VIRTUAL_ENV")}
    return {**env, "PATH": "/usr/bin:/bin", **SANITIZER_ENV, **extra}


def vrs(md) -> list[str]:
    by_name = {v.name: v.valueReference for v in md.modelVariables}
    return [str(by_name[n]) for n in ("gain", "u[1]", "count", "mode", "running")]


def run(host, toy, case: str, arg: str = "", lib: str | None = None, cwd=None, **env):
    """Run ``case``; its printed statuses {name: int} (the last line END), stdout and stderr."""
    d, md = toy
    lib = lib or str(d / bridge.SHIM_BINARIES / f"{md.coSimulation.modelIdentifier}.so")
    r = subprocess.run([str(host), lib, md.guid, (d / "resources").as_uri(), case, *vrs(md), *([arg] if arg else [])],
                       capture_output=True, text=True, errors="replace", env=foreign_env(**env), cwd=cwd, timeout=280)
    assert r.returncode == 0, f"{case}: exit {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-5000:]}"
    assert "ERROR: AddressSanitizer" not in r.stderr and "runtime error" not in r.stderr, r.stderr[-5000:]
    assert r.stdout.rstrip().endswith("END"), r.stdout[-2000:]
    statuses = {}
    for line in r.stdout.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[1].lstrip("-").isdigit():
            statuses[parts[0]] = int(parts[1])
    return statuses, r.stdout, r.stderr


def log_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("LOG ")]


# -- callbacks that cannot hurt ------------------------------------------------------------------------
def test_a_logger_that_calls_back_gets_each_message_once(host, toy):
    """The logger calls fmi2GetString on the instance for every message: each message reaches it once
    (the queue is emptied before the host is called), every re-entry answers OK with the value."""
    st, out, err = run(host, toy, "reentrant")
    assert st["get-bad-vr"] == 3 and st["set-mode"] == 0 and st["exit-init"] == 3
    logs = log_lines(err)
    assert len(logs) == len(set(logs)) >= 2, logs
    assert any("value reference 100000 is not a Real variable" in m for m in logs)
    assert any("'bogus'" in m for m in logs)
    reentries = [line for line in err.splitlines() if line.startswith("REENTRY")]
    assert len(reentries) == len(logs) and all(line.startswith("REENTRY 0 ") for line in reentries), reentries


def test_a_logger_that_frees_the_instance(host, toy):
    """The logger frees the instance during the call's message: the call ends cleanly, later calls on
    the handle are fmi2Error with a message, no use after free."""
    st, out, err = run(host, toy, "free-in-logger")
    assert st == {"get-bad-vr": 3, "after-free-get": 3, "after-free-step": 3, "freed-twice": 0}
    assert err.count("is not a live instance of this FMU") == 3


def test_a_logger_lock_held_around_another_instances_step_cannot_deadlock(host, toy):
    """Thread 1 holds the host's lock around doStep of instance B; thread 2's doSteps of A each
    discard with a message, and the logger takes the same lock: the logger is called without the GIL,
    so both threads finish (the old bridge deadlocked in 6 of 6 runs)."""
    st, out, err = run(host, toy, "logger-lock")
    assert "locked-step" not in st
    messages = int(out.split("logger-lock done messages ")[1].split()[0])
    assert messages >= 300


def test_a_logger_whose_calls_fail_nests_a_bounded_depth(host, toy):
    """Each re-entry from the logger fails and logs, which re-enters again: the nesting stops at 8 calls
    (8 messages, the ninth call refused on stderr), no stack overflow."""
    st, out, err = run(host, toy, "reentrant-errors")
    assert st["get-bad-vr"] == 3
    assert "messages 8 reentries 8" in out, out
    assert "more than 8 FMI calls nested through the logger" in err


def test_fork_while_another_thread_runs_python(host, toy):
    """Five forks while another thread steps (its logger sleeps 1 ms): the fork is prepared as os.fork
    does (the GIL taken first), so each child steps and gets with fmi2OK and exits 0 (the old binary's
    child hung at its first call in 8 of 9 runs); the parent goes on."""
    st, out, err = run(host, toy, "fork")
    for k in range(5):
        assert f"child {k} step 0 get 0" in out and f"child {k} exit 0" in out, out
    assert st["parent-step"] == 0


def test_one_instance_called_from_two_threads(host, toy):
    """Two threads call one instance at once (FMI 2.0 forbids it): a call that finds the instance busy on
    the other thread is fmi2Error on stderr, nothing crashes, the instance stays usable."""
    st, out, err = run(host, toy, "same-instance-threads")
    assert st["get-after"] == 0
    assert "errors" in out and "is in a call on another thread" in err


# -- every argument and state checked ------------------------------------------------------------------
def test_null_arrays_are_errors(host, toy):
    st, out, err = run(host, toy, "null-arrays")
    assert st.pop("get-real-none") == 0 and st.pop("instantiate-null-callbacks") == 0
    assert st and set(st.values()) == {3}, st
    assert "NULL value array with 1 values" in err and "NULL value reference array with 1 values" in err


def test_freed_unknown_and_stale_handles_are_errors(host, toy):
    """A second free, calls on a freed instance (also after its slot is reused), made-up handles and
    states: fmi2Error with a message, never a use after free. An FMU state passed to fmi2FreeFMUstate
    by value (fmusim 0.0.39's --final-fmu-state-file does): freed with a warning, never read through."""
    st, out, err = run(host, toy, "double-free")
    ok = {"free-state", "free-state-null", "alive-get"}
    assert st.pop("free-state-by-value") == 0, st  # done as meant, with a warning message
    assert {k for k, v in st.items() if v == 0} == ok, st
    assert all(v == 3 for k, v in st.items() if k not in ok)
    assert "is not a live instance of this FMU" in err and "is not a live FMU state of this FMU" in err
    assert "fmi2FreeFMUstate was given an FMU state instead of its address (fmi2FMUstate *): freed it" in err


def test_calls_after_a_failed_reset(host, toy, tmp_path):
    """fmi2Reset fails (the slave cannot be constructed): every call but free and reset is fmi2Error
    naming the reason; a later reset that succeeds brings the instance back."""
    flag = tmp_path / "refuse"
    st, out, err = run(host, toy, "reset-fail", str(flag), **{TOY_FAIL: str(flag)})
    assert st["get-state"] == 0 and st["reset"] == 3
    after = {k: v for k, v in st.items() if k.startswith("after-")}
    assert after.pop("after-free-state") == 0 and after.pop("after-state-size") == 0, st  # the state is data
    assert set(after.values()) == {3}, st
    assert st["reset-again"] == 0 and st["initialise"] == 0 and st["step"] == 0
    assert "the test refuses construction" in err and "its fmi2Reset failed" in err


def test_calls_after_the_host_finalised_python(host, toy):
    """A host that embeds Python finalises it with the instance alive: freeing the state and the
    instance return, every other call (and a new instantiate) is fmi2Error, nothing touches Python."""
    libpython = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("LDLIBRARY")
    st, out, err = run(host, toy, "finalize", str(libpython), PYTHONHOME=sys.base_prefix)
    assert "HOST PYTHON" in out
    assert [st[k] for k in ("host-python", "initialise", "step", "get-state", "finalize")] == [0] * 5
    assert [st[k] for k in ("after-step", "after-get-real", "after-get-string", "after-reset")] == [3] * 4
    assert st["after-free-state"] == 0 and st["after-free"] == 0 and st["after-instantiate"] == 0
    assert "the host has finalised Python" in err


def test_calls_after_the_host_finalised_and_restarted_python(host, toy):
    """The host finalises Python with the instance alive and starts it again: every call on the old
    instance is fmi2Error naming the finalised interpreter (its objects belong to it), freeing returns."""
    libpython = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("LDLIBRARY")
    st, out, err = run(host, toy, "reinit", str(libpython), PYTHONHOME=sys.base_prefix)
    assert "HOST PYTHON AGAIN" in out
    before = ("host-python", "initialise", "step", "get-state", "finalize", "host-python-again")
    assert [st[k] for k in before] == [0] * 6
    assert [st[k] for k in ("after-step", "after-get-real", "after-get-string", "after-reset")] == [3] * 4
    assert st["after-free-state"] == 0 and st["after-free"] == 0
    assert err.count("the Python interpreter this instance was made in has been finalised") == 4


def test_a_host_that_runs_python_after_the_fmu_started_it(host, toy):
    """The FMU started Python in a C host; the host then runs Python code the documented way
    (Py_Initialize does nothing, PyGILState_Ensure takes the GIL): it runs, and the FMU steps on."""
    st, out, err = run(host, toy, "python-after")
    assert "HOST PYTHON 3." in out
    assert [st[k] for k in ("initialise", "step", "host-python", "step-after")] == [0] * 4


def test_any_byte_string_is_a_name_and_messages_keep_their_reason(host, toy):
    """A Latin-1 name instantiates and runs; with a 100 kB name the bridge's message still says why."""
    st, out, err = run(host, toy, "names")
    assert st == {"latin1-initialise": 0, "latin1-bad-vr": 3, "long-bad-vr": 3}
    long_logs = [m for m in log_lines(err) if "N" * 100000 in m]
    assert long_logs and all("value reference 100000 is not a Real variable" in m for m in long_logs)


def test_integer_get_of_an_out_of_range_value_is_an_error(host, toy):
    st, out, err = run(host, toy, "integer-range")
    assert st == {"initialise": 0, "step": 0, "get-integer": 3}
    assert "count holds 1.0000000000000001e+300, outside the range of a 32-bit Integer" in err


def test_huge_deserialize_sizes_leave_nothing_behind(host, toy):
    """Sizes too large to hold are fmi2Error; no Python exception is left set: the next step is OK."""
    st, out, err = run(host, toy, "deserialize")
    assert st["deserialize-max"] == 3 and st["deserialize-huge"] == 3
    assert [st[k] for k in ("get-state", "serialize", "step-after", "deserialize", "set-state", "step")] == [0] * 6
    assert "MemoryError" in err or "larger than any state" in err


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_call_sequences(host, toy, seed):
    """1500 random calls (two instances, their states, stale and made-up handles, NULL and bad
    arguments, corrupt serialised states) under ASan and UBSan: no report, every status 0-4."""
    st, out, err = run(host, toy, "fuzz", f"{seed} 1500")
    line = next(x for x in out.splitlines() if x.startswith("fuzz "))
    counts = dict(zip(line.split(":")[1].split()[::2], map(int, line.split(":")[1].split()[1::2])))
    assert counts["other"] == 0 and counts["ok"] > 100 and counts["error"] > 100, line


# -- no planted code runs --------------------------------------------------------------------------------
PLANT = "open({marker!r}, 'a').write({what!r} + '\\n')\n"


def plant_modules(folder: Path, marker: Path, names) -> None:
    for name in names:
        (folder / f"{name}.py").write_text(PLANT.format(marker=str(marker), what=f"{folder}/{name}"))


PLANTED = ("pickle", "numpy", "pythonfmu", "fractions", "gyroalign_components_toy_slave", "gyroalign_components_toy")


def test_modules_planted_in_the_build_and_working_folders_never_run(host, tmp_path):
    """The toy built with the working folder X; X then holds pickle.py, numpy.py, pythonfmu.py and
    the FMU's own module names: a C host run from X imports none of them (the old binary imported X's
    pickle.py first)."""
    work = tmp_path / "X"
    work.mkdir()
    code = (f"import sys; sys.path.insert(1, {str(HERE)!r}); import pathlib; import test_hostile_host as t; "
            f"print(t.build_toy(pathlib.Path({str(tmp_path)!r})))")
    r = subprocess.run([sys.executable, "-c", code], cwd=work, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    fmu = Path(r.stdout.split()[-1])
    d = unzip(fmu, tmp_path / "unzipped")
    marker = tmp_path / "planted-ran"
    plant_modules(work, marker, PLANTED)
    st, out, err = run(host, (d, read_model_description(str(d))), "integer-range", cwd=work)
    assert st["initialise"] == 0 and not marker.exists()


def test_a_relative_dlopen_then_chdir_loads_the_fmus_own_bridge(host, toy, tmp_path):
    """dlopen('binaries/linux64/<id>.so') from the FMU's folder, then chdir to a folder with a
    planted binaries/linux64/<id>_bridge_cp<XY>.so: the FMU still loads its own bridge (resolved when the
    library was loaded) and runs; the planted one is never loaded."""
    d, md = toy
    ident = md.coSimulation.modelIdentifier
    evil = tmp_path / "evil"
    (evil / bridge.SHIM_BINARIES).mkdir(parents=True)
    marker = tmp_path / "planted-bridge-ran"
    src = tmp_path / "plant.c"
    src.write_text(f'#include <stdio.h>\n__attribute__((constructor)) static void p(void) '
                   f'{{ FILE *f = fopen("{marker}", "w"); if (f) fclose(f); }}\n')
    for py in bridge.pythons():
        planted = evil / bridge.SHIM_BINARIES / f"{ident}_bridge_cp{py['version'].replace('.', '')}.so"
        subprocess.run([CC, "-shared", "-fPIC", "-o", str(planted), str(src)], check=True)
    st, out, err = run(host, toy, "chdir", str(evil), lib=f"{bridge.SHIM_BINARIES}/{ident}.so", cwd=d)
    assert st == {"initialise": 0, "step": 0} and not marker.exists()


FMPY_TWICE = textwrap.dedent("""
    import json, sys
    from fmpy import simulate_fmu
    path, modules = list(sys.path), set(sys.modules)
    runs = [simulate_fmu(f, stop_time=0.05, output_interval=0.01, output=["y[1]", "count"]) for f in sys.argv[1:]]
    new = sorted(set(sys.modules) - modules)
    print(json.dumps({"y": [r["y[1]"].tolist() for r in runs], "path_same": sys.path == path,
                      "fixed": [m for m in new if m.startswith("gyroalign_components_toy") and
                                not m.startswith("gyroalign_components_toy_")],
                      "new": [m for m in new if m.startswith("gyroalign_components")]}))
""")


@functools.cache
def _toy_pair(base: str) -> tuple[Path, Path]:
    """Two builds of the same toy component, differing only in the default of bias[1] (0.1 and 0.4)."""
    return build_toy(Path(base) / "a", 0.1), build_toy(Path(base) / "b", 0.4)


def fmpy_runs(tmp_path, *fmus):
    import json

    script = tmp_path / "twice.py"
    script.write_text(FMPY_TWICE)
    r = subprocess.run([sys.executable, str(script), *map(str, fmus)], capture_output=True, text=True, timeout=300,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.splitlines()[-1])


def test_fmpy_runs_one_fmu_again_and_leaves_sys_path_and_modules(tmp_path_factory, tmp_path):
    """simulate_fmu three times on one FMU in one process (fmpy deletes each extracted copy): the runs
    give the same numbers; sys.path is unchanged; the only new modules are the FMU's own, under a
    name unique to the copy (none under the fixed package name), and only the last copy's are kept
    (a deleted copy's modules are dropped at the next instantiation)."""
    a, _ = _toy_pair(str(tmp_path_factory.mktemp("pair")))
    got = fmpy_runs(tmp_path, a, a, a)
    assert got["y"][0] == got["y"][1] == got["y"][2] and got["path_same"] and got["fixed"] == []
    roots = {m.split(".")[0] for m in got["new"]}
    assert len(roots) == 1 and all(re.fullmatch(r"gyroalign_components_toy_[0-9a-f]{32}_[0-9a-f]{16}", m)
                                   for m in roots), roots


def test_two_builds_of_one_fmu_in_one_process_each_run_their_own_code(tmp_path_factory, tmp_path):
    """Builds A (bias[1] 0.1) and B (0.4) of the same component in one fmpy process, in both orders:
    each gives the numbers it gives alone (the old binary ran the first build's code for both)."""
    a, b = _toy_pair(str(tmp_path_factory.mktemp("pair")))
    alone_a, alone_b = fmpy_runs(tmp_path, a)["y"][0], fmpy_runs(tmp_path, b)["y"][0]
    assert alone_a != alone_b
    assert fmpy_runs(tmp_path, a, b)["y"] == [alone_a, alone_b]
    assert fmpy_runs(tmp_path, b, a)["y"] == [alone_b, alone_a]


def test_a_missing_resources_folder_is_an_error_naming_it(tmp_path_factory, tmp_path):
    """fmuResourceLocation that does not exist, is relative or not a file: URI, in a fresh process and
    after an instance of the same FMU imported its code: NULL instance, the message names it."""
    a, _ = _toy_pair(str(tmp_path_factory.mktemp("pair")))
    d = unzip(a, tmp_path / "unzipped")
    md = read_model_description(str(d))
    script = tmp_path / "missing.py"
    script.write_text(textwrap.dedent(f"""
        from ctypes import byref
        from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CoSimulation
        f = FMU2Slave(guid={md.guid!r}, unzipDirectory={str(d)!r}, modelIdentifier="Toy", instanceName="m")
        def make(where):
            return f.fmi2Instantiate(b"m", fmi2CoSimulation, {md.guid!r}.encode(), where.encode(),
                                     byref(defaultCallbacks), 0, 0)
        gone = {(tmp_path / 'gone').as_uri()!r}
        print("FRESH", "INSTANCE" if make(gone) else "REFUSED", flush=True)
        good = make({(d / 'resources').as_uri()!r})
        for where in (gone, "relative/resources", "http://example.com/r"):
            print("AFTER", "INSTANCE" if make(where) else "REFUSED", where, flush=True)
        f.fmi2FreeInstance(good)
    """))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "FRESH REFUSED" in r.stdout and r.stdout.count("AFTER REFUSED") == 3, r.stdout + r.stderr[-3000:]
    assert r.stdout.count(f"no such folder {tmp_path / 'gone'}") == 2
    assert "'relative/resources' is not a file: URI or an absolute path" in r.stdout
    assert "'http://example.com/r' is not a file: URI or an absolute path" in r.stdout


FMPY_FORK_AND_EXIT = textwrap.dedent("""
    import atexit, os, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(sys.argv[1])
    d = extract(sys.argv[1])
    def make(name):
        f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="Toy", instanceName=name)
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        return f
    f = make("parent")
    f.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    pid = os.fork()  # the forking thread holds the GIL, as multiprocessing's workers are made
    if pid == 0:
        f.doStep(currentCommunicationPoint=0.01, communicationStepSize=0.01)
        g = make("child")
        g.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
        print("CHILD", f.getReal([0])[0], flush=True)
        os._exit(0)
    print("CHILD EXIT", os.waitpid(pid, 0)[1], flush=True)
    at_exit = make("freed at exit")
    atexit.register(at_exit.freeInstance)
    kept = make("never freed")  # alive when Python finalises: the process exits cleanly
""")


def test_a_python_host_forks_and_exits_with_live_instances(tmp_path_factory, tmp_path):
    """In fmpy: os.fork (the GIL held) leaves the FMU usable in the child (old and new instances);
    an instance freed by an atexit handler and one never freed: exit code 0."""
    a, _ = _toy_pair(str(tmp_path_factory.mktemp("pair")))
    script = tmp_path / "fork.py"
    script.write_text(FMPY_FORK_AND_EXIT)
    for _ in range(3):
        r = subprocess.run([sys.executable, str(script), str(a)], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-3000:]
        assert "CHILD 2.0" in r.stdout and "CHILD EXIT 0" in r.stdout, r.stdout + r.stderr[-2000:]


# -- what the binaries record -------------------------------------------------------------------------------
def test_the_binaries_name_nothing_but_the_python_installation(tmp_path_factory):
    """Every absolute path in the strings of every built FMU's linux64 binaries (the loader and every
    bridge) lies under the Python installation (sys.prefix, sys.base_prefix, the user site); none names
    the checkout, the build or temporary folder, or the working folder."""
    out = tmp_path_factory.mktemp("strings-build")
    fmus = build.build_fmus(out)
    roots = [sys.prefix, sys.base_prefix, site.getusersitepackages()]
    allowed = roots + [str(Path(p).resolve()) for p in roots] + ["/dev/null"]  # the probe's stderr goes there
    forbidden = {str(CHECKOUT), str(out), os.getcwd(), str(Path(os.environ.get("TMPDIR", "/tmp")).resolve())}
    # a folder that holds the Python installation itself (a virtual environment under /tmp) is no leak
    forbidden = {f for f in forbidden if not any(a.startswith(f + "/") or a == f for a in allowed)}
    found = {}
    for fmu in fmus:
        with zipfile.ZipFile(fmu) as z:
            for name in z.namelist():
                if name.startswith(bridge.SHIM_BINARIES) and name.endswith(".so"):
                    text = [s.decode() for s in re.findall(rb"[\x20-\x7e]{4,}", z.read(name))]
                    paths = [p for s in text for p in re.findall(r"(?<![\w.])/[\w.+-]+(?:/[\w.+-]+)+", s)]
                    found[f"{fmu.name}:{name}"] = paths
                    assert all(any(p.startswith(a) for a in allowed) for p in paths), (name, paths)
                    assert not [s for s in text for f in forbidden if f in s], (name, forbidden)
    # each FMU's loader and its bridge for every Python found, some path named
    assert len(found) == (1 + len(bridge.pythons())) * len(fmus) and any(found.values())
