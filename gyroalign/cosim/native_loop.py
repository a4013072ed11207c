"""The master's inner loop in C (gyroalign/cosim/cosim_loop.c), for ``stepping.run``.

Compiled once per source and compiler into the user's cache folder ($XDG_CACHE_HOME/gyroalign, else
~/.cache/gyroalign, else a folder in the temporary one; written to a temporary name and renamed, so
parallel workers never load half a file; loaded only from a folder and file of this user's that no other
user can write to: ``private_folder``, ``_trusted``) and loaded with the GIL kept during its calls
(``ctypes.PyDLL``). It takes the steppers' buffers, connections and FMI function addresses as they are
and calls them as ``Stepper`` does, so its results are the Python loop's bit for bit; it removes a
foreign call per FMI call (about 1 µs each through ctypes). Without a C compiler, or if it cannot be
built or loaded, ``library()`` is None and the master runs the Python loop.
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import stat
import subprocess
import tempfile
from ctypes import POINTER, c_int, c_longlong, c_size_t, c_void_p
from pathlib import Path

from gyroalign import paths
from gyroalign.packaging import bridge

SOURCE = "cosim_loop.c"
FAILED = {1: "fmi2Set", 2: "fmi2DoStep", 3: "fmi2Get"}  # cosim_loop.c's codes of what failed


class Copy(ctypes.Structure):
    _fields_ = [("dst", c_void_p), ("dst_stride", c_longlong), ("dst_rows", c_longlong), ("src", c_void_p),
                ("src_stride", c_longlong), ("src_rows", c_longlong), ("bytes", c_size_t), ("lag", c_longlong)]


class Call(ctypes.Structure):
    _fields_ = [("f", c_void_p), ("vr", c_void_p), ("n", c_size_t), ("base", c_void_p), ("stride", c_longlong),
                ("rows", c_longlong), ("held", c_void_p)]


class Unit(ctypes.Structure):
    _fields_ = [("c", c_void_p), ("do_step", c_void_p), ("copies", POINTER(Copy)), ("sets", POINTER(Call)),
                ("gets", POINTER(Call)), ("n_copies", c_int), ("n_sets", c_int), ("n_gets", c_int)]


def cache_dirs() -> list[Path]:
    """Where the compiled loop may go: the user's cache, else a folder of this user's in the temporary one."""
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "gyroalign"
    return [home, Path(tempfile.gettempdir()) / f"gyroalign-{os.getuid()}"]


@functools.cache
def library():
    """The compiled loop with its argument types, or None (no compiler, or it failed: the Python loop runs)."""
    source = paths.loop_source_dir() / SOURCE
    cc = bridge.compiler_command()
    name = compiled_name(source, cc)
    for folder in cache_dirs():
        try:
            lib = ctypes.PyDLL(str(_compiled(cc, source, private_folder(folder) / name)))
            break
        except (OSError, subprocess.CalledProcessError):
            continue
    else:
        return None
    lib.ga_initial.argtypes = [POINTER(Unit), c_int, POINTER(c_int)]
    lib.ga_run.argtypes = [POINTER(Unit), c_int, c_void_p, c_void_p, c_longlong, c_longlong, c_int, POINTER(c_int),
                           POINTER(c_longlong)]
    return lib


def compiled_name(source: Path, cc: list[str]) -> str:
    """The cached library's file name: one per source and compiler command."""
    return f"cosim_loop-{hashlib.sha256(source.read_bytes() + ' '.join(cc).encode()).hexdigest()[:16]}.so"


def private_folder(folder: Path) -> Path:
    """``folder``, created 0700 if missing; PermissionError unless it is a real folder (not a link) of
    this user's that nobody else can write to (it is then made 0700): nothing is loaded from a folder
    another user could have put a file in."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    try:
        folder.mkdir(mode=0o700)
    except FileExistsError:
        pass
    st = os.lstat(folder)
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o022:
        raise PermissionError(f"{folder}: not a folder of user {os.getuid()} that only they can write to "
                              f"(owner {st.st_uid}, mode {stat.filemode(st.st_mode)}): the compiled loop is not "
                              "loaded from it")
    os.chmod(folder, 0o700)
    return folder


def _trusted(target: Path) -> bool:
    """True if ``target`` is a regular file of this user's that nobody else can write to."""
    try:
        st = os.lstat(target)
    except FileNotFoundError:
        return False
    return stat.S_ISREG(st.st_mode) and st.st_uid == os.getuid() and not st.st_mode & 0o022


def _compiled(cc: list[str], source: Path, target: Path) -> Path:
    """``target`` compiled from ``source`` unless it is already there and trusted (written under a
    temporary name, then renamed over whatever was there)."""
    if not _trusted(target):
        fd, tmp = tempfile.mkstemp(suffix=".so", dir=target.parent)
        os.close(fd)
        try:
            subprocess.run([*cc, "-shared", "-fPIC", "-O2", "-std=c11", "-Wall", "-Wextra", "-Werror",
                            "-fvisibility=hidden", "-o", tmp, str(source)], capture_output=True, check=True)
            os.chmod(tmp, 0o700)
            os.replace(tmp, target)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return target


def check_rings(stepper) -> None:
    """ValueError naming the stepper unless every ring has a row and every connection's lag is 0 or 1
    (cosim_loop.c reads row (r − lag) mod rows with r ≥ 1, which must not be negative)."""
    rows = [dn for _, _, dn, *_ in stepper.copies] + [sn for _, _, _, _, _, sn, _, _ in stepper.copies]
    rows += [call[5] for call in stepper.sets + stepper.gets]
    lags = [lag for *_, lag in stepper.copies]
    if any(r < 1 for r in rows) or any(lag not in (0, 1) for lag in lags):
        raise ValueError(f"{stepper.inst.name}: the compiled loop needs rings of at least one row and lags 0 or 1, "
                         f"not rows {sorted(set(rows))}, lags {sorted(set(lags))}")


class Loop:
    """The steppers (stepping.Stepper, connected, in data-flow order) as cosim_loop.c's units."""

    def __init__(self, lib, steppers):
        self.lib, self.steppers, self._keep = lib, steppers, []
        self.units = (Unit * len(steppers))()
        for s in steppers:
            check_rings(s)
        for u, s in zip(self.units, steppers):
            copies = (Copy * max(len(s.copies), 1))(*[Copy(*c) for c in s.copies])
            sets = (Call * max(len(s.sets), 1))(*[self._call(f, vr, n, base, stride, rows, discrete)
                                                  for f, vr, n, base, stride, rows, discrete in s.sets])
            gets = (Call * max(len(s.gets), 1))(*[self._call(*g, False) for g in s.gets])
            self._keep += [copies, sets, gets]
            u.c, u.do_step = s.c, ctypes.cast(s.do_step, c_void_p).value
            u.copies, u.sets, u.gets = copies, sets, gets
            u.n_copies, u.n_sets, u.n_gets = len(s.copies), len(s.sets), len(s.gets)

    def _call(self, f, vr, n, base, stride, rows, discrete) -> Call:
        held = ctypes.create_string_buffer(stride) if discrete else None
        self._keep.append(held)
        return Call(ctypes.cast(f, c_void_p).value, vr, n, base, stride, rows,
                    ctypes.addressof(held) if held is not None else None)

    def initial(self):
        """The initial exchange (outputs at t = 0, then every input of row 0); None, or what failed:
        (FMI function, stepper, t)."""
        unit = c_int()
        what = self.lib.ga_initial(self.units, len(self.units), ctypes.byref(unit))
        return (FAILED[what], self.steppers[unit.value], 0.0) if what else None

    def run(self, times, hs, k0: int, k1: int, jacobi: bool):
        """Steps k0 … k1 − 1 (``times``, ``hs``: float64 arrays of t_k and h_k); None, or what failed."""
        unit, step = c_int(), c_longlong()
        what = self.lib.ga_run(self.units, len(self.units), times.ctypes.data, hs.ctypes.data, k0, k1, int(jacobi),
                               ctypes.byref(unit), ctypes.byref(step))
        return (FAILED[what], self.steppers[unit.value], float(times[step.value])) if what else None
