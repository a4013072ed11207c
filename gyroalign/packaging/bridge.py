"""Compile the FMU's linux64 binary: our loader (gyroalign/packaging/shim/fmi2_loader.c → <id>.so) for
one FMU, and the bridge (fmi2_bridge.c → <id>_bridge_cp<XY>.so) once per CPython 3.10–3.13 found on the
build machine (``pythons``), the same file in every FMU.

A Python host loads the bridge of its own version. A C host's loader finds a Python at run time
($GYROALIGN_PYTHON, the Python this build runs, python3 on PATH), each asked once with ``PROBE`` for
its version, shared libpython, home and installation import path, and whether numpy imports from that
path (see the headers of the C files). Without a C compiler, without Python.h, or off 64-bit Linux
the FMU keeps pythonfmu's stock binary, with a warning.
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import sysconfig
import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from gyroalign import paths

SHIM_DIR = paths.shim_dir()
SHIM_BINARIES = "binaries/linux64"


def c_compiler() -> list[str] | None:
    """Command of the C compiler for the linux64 binary: $CC, else cc or gcc; None (with a
    warning) when there is none, no Python.h, or the build host is not 64-bit Linux."""
    stock = ("binaries/linux64 keeps the stock pythonfmu binary (an invalid parameter is only logged, "
             "a C host needs libpython preloaded, hosts may abort at exit)")
    if platform.system() != "Linux" or sys.maxsize <= 2**32:
        warnings.warn(f"the linux64 FMI bridge needs a 64-bit Linux build host, not {platform.system()}: {stock}",
                      stacklevel=2)
        return None
    if not (Path(sysconfig.get_paths()["include"]) / "Python.h").exists():
        warnings.warn(f"no Python.h in {sysconfig.get_paths()['include']} (install the Python headers): {stock}",
                      stacklevel=2)
        return None
    cmd = compiler_command()
    if shutil.which(cmd[0]) is None:
        warnings.warn(f"no C compiler found ({cmd[0]!r}; set CC): {stock}", stacklevel=2)
        return None
    return cmd


def compiler_command() -> list[str]:
    """The C compiler's command: $CC, else cc or gcc, whichever is on PATH (cc if neither is)."""
    return shlex.split(os.environ.get("CC", "")) or [shutil.which("cc") or shutil.which("gcc") or "cc"]


SUPPORTED = ((3, 10), (3, 11), (3, 12), (3, 13))  # the CPython versions the bridge is compiled for

# Run as ``python -I -c PROBE [numpy]`` (here, and by the loader, which has this text compiled in): prints,
# one per line, the version, the shared libpython ('' for a static build), the home (sys.base_prefix), the
# include folder, whether numpy imports from the import path ('ok', the error, or '-' when not asked), then
# the installation's own import path: sysconfig's standard library, lib-dynload and site-packages (where
# numpy is; a virtual environment's, then its base's if it includes them), never sys.path as it happens to
# be (the working folder, the script's, the checkout).
PROBE = """import os, site, sys, sysconfig
lib = ''
if sysconfig.get_config_var('Py_ENABLE_SHARED'):
    lib = os.path.join(sysconfig.get_config_var('LIBDIR') or '', sysconfig.get_config_var('LDLIBRARY') or '')
    lib = os.path.realpath(lib) if os.path.isfile(lib) else ''
p = sysconfig.get_paths()
want = [p['stdlib'], sysconfig.get_config_var('DESTSHARED') or '', p['purelib'], p['platlib'], *site.getsitepackages()]
path = list(dict.fromkeys(d for d in want if d and os.path.isdir(d)))
numpy = '-'
if sys.argv[1:] == ['numpy']:
    sys.path[:] = path
    try:
        import numpy
        numpy = 'ok'
    except BaseException as e:
        numpy = ' '.join(f'{type(e).__name__}: {e}'.split())
print('%d.%d' % sys.version_info[:2], lib, sys.base_prefix, p['include'], numpy, *path, sep='\\n')
"""


def _probe_command(executable: str, numpy: bool = False) -> list[str]:
    return [executable, "-I", "-c", PROBE, *(["numpy"] if numpy else [])]


def _parse(executable: str, returncode: int, stdout: str) -> dict | None:
    lines = stdout.split("\n")[:-1]
    if returncode != 0 or len(lines) < 5:
        return None
    return {"version": lines[0], "library": lines[1], "home": lines[2], "include": lines[3], "numpy": lines[4],
            "path": lines[5:], "executable": executable}


def probe(executable: str, numpy: bool = False) -> dict | None:
    """What ``PROBE`` prints for the python ``executable`` ({version, library, home, include, numpy, path,
    executable}), or None if it cannot be run."""
    try:
        run = subprocess.run(_probe_command(executable, numpy), capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return _parse(executable, run.returncode, run.stdout)


def _probe_all(executables: list[str]) -> list[dict | None]:
    """``probe`` of each executable, all run at once."""
    procs = []
    for exe in executables:
        try:
            procs.append(subprocess.Popen(_probe_command(exe), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                          text=True))
        except OSError:
            procs.append(None)
    out = []
    for exe, proc in zip(executables, procs):
        try:
            stdout = proc.communicate(timeout=60)[0] if proc else ""
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            stdout = ""
        out.append(_parse(exe, proc.returncode if proc else 1, stdout))
    return out


@functools.cache
def python_record() -> dict:
    """The Python this build runs, as a C host's loader will find it when it is the recorded one."""
    rec = probe(sys.executable)
    if rec is None:
        raise RuntimeError(f"{sys.executable} -I -c <probe> failed: the build's own Python cannot be asked")
    return rec


def _candidates() -> list[str]:
    """Python executables to ask: this one, the pythons on PATH, pyenv's versions, /usr/bin's."""
    names = ["python3", "python", *(f"python{a}.{b}" for a, b in SUPPORTED)]
    found = []
    for folder in os.environ.get("PATH", "").split(os.pathsep):
        found += [str(Path(folder) / n) for n in names]
    pyenv = Path(os.environ.get("PYENV_ROOT") or Path.home() / ".pyenv") / "versions"
    found += [str(p) for p in sorted(pyenv.glob("*/bin/python3"))]
    found += [f"/usr/bin/{n}" for n in names]
    return [f for f in dict.fromkeys(found) if os.access(f, os.X_OK) and "/shims/" not in f]


@functools.cache
def pythons() -> tuple[dict, ...]:
    """One Python per supported version found on this machine with Python.h and a shared libpython (the
    build's own for its version), by version: what the bridges are compiled against."""
    others, seen = [], {os.path.realpath(sys.executable)}
    for exe in _candidates():
        if os.path.realpath(exe) not in seen:
            seen.add(os.path.realpath(exe))
            others.append(exe)
    by_version: dict[str, dict] = {}
    for rec in (python_record(), *_probe_all(others)):
        if (rec is None or rec["version"] in by_version or tuple(map(int, rec["version"].split("."))) not in SUPPORTED
                or not rec["library"] or not (Path(rec["include"]) / "Python.h").is_file()):
            continue
        by_version[rec["version"]] = rec
    return tuple(by_version[v] for v in sorted(by_version, key=lambda v: tuple(map(int, v.split(".")))))


def _c_string(text: str) -> str:
    """A C string literal of ``text`` (UTF-8, every non-printable byte escaped)."""
    out = []
    for b in text.encode():
        c = chr(b)
        out.append(c if 32 <= b < 127 and c not in '"\\?' else f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def loader_config(ident: str, guid: str, package: str, module: str, versions: list[str]) -> str:
    """The header the loader is compiled with: what the FMU is (its private package and slave module in
    resources/), which bridges it carries, the Python recorded at build time and ``PROBE``."""
    return (f"#define GA_MODEL_IDENTIFIER {_c_string(ident)}\n#define GA_GUID {_c_string(guid)}\n"
            f"#define GA_PACKAGE {_c_string(package)}\n#define GA_SLAVE_MODULE {_c_string(module)}\n"
            f"#define GA_BRIDGE_VERSIONS {_c_string(', '.join(versions))}\n"
            f"#define GA_PYTHON_EXECUTABLE {_c_string(python_record()['executable'])}\n"
            f"#define GA_PROBE {_c_string(PROBE)}\n")


def _command(cc: list[str], cflags: tuple[str, ...]) -> list[str]:
    # NDEBUG and the prefix map: no source path in the binary (Python's macros assert with __FILE__)
    return [*cc, "-shared", "-fPIC", "-O2", "-std=gnu11", "-Wall", "-Wextra", "-Wno-unused-parameter", "-Werror",
            "-fvisibility=hidden", "-DNDEBUG", f"-ffile-prefix-map={SHIM_DIR}=gyroalign/packaging/shim", "-pthread",
            *cflags, f"-I{SHIM_DIR}"]


_BRIDGES: dict[str, bytes] = {}  # compiled bridges of this process, by hash of source, command and Python


def _bridge_key(cmd: list[str], py: dict) -> str:
    h = hashlib.sha256()
    for part in [*(f.read_bytes() for f in sorted(SHIM_DIR.glob("*.[ch]"))), " ".join(cmd).encode(),
                 json.dumps(py, sort_keys=True).encode(), (Path(py["include"]) / "patchlevel.h").read_bytes()]:
        h.update(len(part).to_bytes(8, "little") + part)
    return h.hexdigest()


def _run_all(jobs: dict[Path, list[str]]) -> None:
    """Run the compiler commands at once; RuntimeError with the first failure's message."""
    procs = {out: (cmd, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
             for out, cmd in jobs.items()}
    failed = []
    for cmd, proc in procs.values():
        _, err = proc.communicate()
        if proc.returncode != 0:
            failed.append(f"compiling the FMI bridge failed: {shlex.join(cmd)}\n{err}")
    if failed:
        raise RuntimeError(failed[0])


def compile_bridge(ident: str, guid: str, package: str, module: str, work: Path,
                   cflags: tuple[str, ...] = ()) -> dict[str, bytes] | None:
    """Compile the loader (``<ident>.so``) and take the bridges (``<ident>_bridge_cp<XY>.so``, one per
    Python in ``pythons()``, compiled once per process) for this FMU, with ``cflags`` added (the tests'
    sanitizer build); {file name: bytes}, None without a compiler; RuntimeError with the compiler's
    message."""
    cc = c_compiler()
    pys = pythons()
    if cc is None:
        return None
    if not pys:
        warnings.warn("no CPython 3.10-3.13 with Python.h and a shared libpython found: binaries/linux64 keeps the "
                      "stock pythonfmu binary", stacklevel=2)
        return None
    work.mkdir(parents=True, exist_ok=True)
    config = work / "loader_config.h"
    config.write_text(loader_config(ident, guid, package, module, [py["version"] for py in pys]))
    common = _command(cc, cflags)
    jobs = {work / f"{ident}.so": [*common, f"-ffile-prefix-map={work}=build", "-include", str(config), "-o",
                                   str(work / f"{ident}.so"), str(SHIM_DIR / "fmi2_loader.c"), "-ldl"]}
    bridges = {}
    for py in pys:
        tag = "cp" + py["version"].replace(".", "")
        cmd = [*common, f"-I{py['include']}", str(SHIM_DIR / "fmi2_bridge.c"), "-lm", "-ldl"]
        key = _bridge_key(cmd, py)
        bridges[f"{ident}_bridge_{tag}.so"] = key
        if key not in _BRIDGES:
            jobs[work / f"bridge_{tag}.so"] = [*cmd, "-o", str(work / f"bridge_{tag}.so")]
    _run_all(jobs)
    for out in jobs:
        if out.name.startswith("bridge_"):
            tag = out.name[len("bridge_"):-3]
            _BRIDGES[bridges[f"{ident}_bridge_{tag}.so"]] = out.read_bytes()
    return {f"{ident}.so": (work / f"{ident}.so").read_bytes(), **{n: _BRIDGES[k] for n, k in bridges.items()}}


def has_bridge(fmu: Path) -> bool:
    """True if ``fmu``'s linux64 binary is our loader + bridge (not the stock pythonfmu binary)."""
    with zipfile.ZipFile(fmu) as z:
        ident = ET.fromstring(z.read("modelDescription.xml")).find("CoSimulation").get("modelIdentifier")
        return any(n.startswith(f"{SHIM_BINARIES}/{ident}_bridge_cp") for n in z.namelist())
