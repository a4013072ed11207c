"""Compile the FMU's linux64 binary: our loader (gyroalign/packaging/shim/fmi2_loader.c → <id>.so) and
bridge (fmi2_bridge.c → <id>_bridge.so), for one FMU and the Python this build runs.

The loader finds that Python (its shared libpython, home and sys.path are compiled in:
``python_record``) and loads the bridge, which drives the pythonfmu slave in resources/ (see the
headers of the C files). Without a C compiler, without Python.h, or off 64-bit Linux the FMU
keeps pythonfmu's stock binary, with a warning.
"""
from __future__ import annotations

import os
import platform
import shlex
import shutil
import site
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


def python_record() -> dict:
    """The Python this build runs, as the linux64 binary will look for it: version, shared
    libpython ('' for a static build), home (sys.base_prefix) and the installation's own import path
    (sysconfig's standard library, lib-dynload, the user's and the environment's site-packages, where
    numpy is): never sys.path as it happens to be (the working folder, the script's folder, the
    checkout), so the record is the same however and wherever the build runs."""
    lib = ""
    if sysconfig.get_config_var("Py_ENABLE_SHARED"):
        cand = Path(sysconfig.get_config_var("LIBDIR") or "") / (sysconfig.get_config_var("LDLIBRARY") or "")
        lib = str(cand.resolve()) if cand.is_file() else ""
    paths = sysconfig.get_paths()
    user = [site.getusersitepackages()] if site.ENABLE_USER_SITE else []
    wanted = [paths["stdlib"], sysconfig.get_config_var("DESTSHARED") or "", *user, paths["purelib"], paths["platlib"]]
    path = list(dict.fromkeys(p for p in wanted if p and Path(p).is_dir()))
    return {"version": f"{sys.version_info.major}.{sys.version_info.minor}", "library": lib,
            "home": sys.base_prefix, "path": path}


def _c_string(text: str) -> str:
    """A C string literal of ``text`` (UTF-8, every non-printable byte escaped)."""
    out = []
    for b in text.encode():
        c = chr(b)
        out.append(c if 32 <= b < 127 and c not in '"\\?' else f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def bridge_config(ident: str, guid: str, package: str, module: str, py: dict) -> str:
    """The header both C files are compiled with: what the FMU is (its private package and slave
    module in resources/) and which Python it runs."""
    paths = ", ".join(_c_string(p) for p in py["path"])
    return (f"#define GA_MODEL_IDENTIFIER {_c_string(ident)}\n#define GA_GUID {_c_string(guid)}\n"
            f"#define GA_PACKAGE {_c_string(package)}\n"
            f"#define GA_SLAVE_MODULE {_c_string(module)}\n#define GA_PYTHON_VERSION {_c_string(py['version'])}\n"
            f"#define GA_PYTHON_LIBRARY {_c_string(py['library'])}\n#define GA_PYTHON_HOME {_c_string(py['home'])}\n"
            f"static const char *const GA_PYTHON_PATH[] = {{{paths + ', ' if paths else ''}0}};\n")


def compile_bridge(ident: str, guid: str, package: str, module: str, work: Path,
                   cflags: tuple[str, ...] = ()) -> dict[str, bytes] | None:
    """Compile the loader (``<ident>.so``) and the bridge (``<ident>_bridge.so``) for this FMU, with
    ``cflags`` added (the tests' sanitizer build); {file name: bytes}, None without a compiler;
    RuntimeError with the compiler's message."""
    cc = c_compiler()
    if cc is None:
        return None
    work.mkdir(parents=True, exist_ok=True)
    config = work / "bridge_config.h"
    config.write_text(bridge_config(ident, guid, package, module, python_record()))
    # NDEBUG and the prefix map: no source path in the binary (Python's macros assert with __FILE__)
    common = [*cc, "-shared", "-fPIC", "-O2", "-std=gnu11", "-Wall", "-Wextra", "-Wno-unused-parameter", "-Werror",
              "-fvisibility=hidden", "-DNDEBUG", f"-ffile-prefix-map={SHIM_DIR}=gyroalign/packaging/shim",
              f"-ffile-prefix-map={work}=build",
              "-pthread", *cflags, "-include", str(config), f"-I{SHIM_DIR}"]
    jobs = {f"{ident}.so": [str(SHIM_DIR / "fmi2_loader.c"), "-ldl"],
            f"{ident}_bridge.so": [f"-I{sysconfig.get_paths()['include']}", str(SHIM_DIR / "fmi2_bridge.c"), "-lm"]}
    out = {}
    for name, args in jobs.items():
        cmd = [*common, "-o", str(work / name), *args]
        run = subprocess.run(cmd, capture_output=True, text=True)
        if run.returncode != 0:
            raise RuntimeError(f"compiling the FMI bridge failed: {shlex.join(cmd)}\n{run.stderr}")
        out[name] = (work / name).read_bytes()
    return out


def has_bridge(fmu: Path) -> bool:
    """True if ``fmu``'s linux64 binary is our loader + bridge (not the stock pythonfmu binary)."""
    with zipfile.ZipFile(fmu) as z:
        ident = ET.fromstring(z.read("modelDescription.xml")).find("CoSimulation").get("modelIdentifier")
        return f"{SHIM_BINARIES}/{ident}_bridge.so" in z.namelist()
