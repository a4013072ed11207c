"""Build one component as an FMI 2.0 co-simulation FMU and fix its modelDescription.

Steps (``build_fmu``):
1. stage: copy ``components/__init__.py``, ``components/common/*.py`` and
   ``components/<name>/*.py`` as package ``gyroalign_fmu_<name>`` next to a
   generated slave script ``gyroalign_fmu_<name>_slave.py`` (module names
   unique per FMU, PythonFMU #228);
2. pythonfmu builds the FMU (state handling and serialisation on);
3. ``fix_model_description`` rewrites modelDescription.xml from the core's
   PORTS: UnitDefinitions (SI base-unit exponents, display units),
   unit/displayUnit and exact (repr) start on every Real, ModelStructure
   Outputs + InitialUnknowns (FMI 2.0 §2.2.8), a fresh GUID, generation tool,
   description, DefaultExperiment; the adapter's hidden local ``_init_error``
   is kept as it is;
4. linux64 only: ``compile_shim`` builds our FMI 2.0 shim
   (gyroalign/shim/fmi2_shim.c) with the system C compiler for the value
   reference of ``_init_error``; it becomes binaries/linux64/<id>.so and the
   stock pythonfmu binary moves beside it as <id>_pythonfmu.so. The shim
   forwards every FMI function and turns fmi2ExitInitializationMode into
   fmi2Error when the parameters are invalid (pythonfmu alone cannot). Without a
   C compiler (or off Linux) the stock binary stays, with a warning: the error
   is then only logged, flagged in ``_init_error`` and every doStep discards.
   The win64 binary is pythonfmu's, unchanged (pythonfmu 0.7.0 ships no
   darwin64 binary). The FMU is rezipped.

After fmi2Error from fmi2ExitInitializationMode the instance supports what FMI
2.0 §2.1.3 allows and the tests check: fmi2FreeInstance, fmi2GetXXX (the values
set, ``_init_error`` = 1), and fmi2Reset followed by a new initialisation with
valid parameters. A doStep anyway returns fmi2Discard with the same message.

``port_table`` / ``update_readme`` generate the README port tables from PORTS.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
import sysconfig
import uuid
import warnings
import xml.etree.ElementTree as ET
import zipfile
from fractions import Fraction
from pathlib import Path

from pythonfmu import FmuBuilder
from pythonfmu import __version__ as PYTHONFMU_VERSION

from gyroalign_components.common.fmu_adapter import INIT_ERROR, variability

from . import paths
from .files import atomic_write, replacing

COMPONENTS_DIR = paths.components_dir()
GENERATION_TOOL = f"gyroalign build_fmus.py (PythonFMU {PYTHONFMU_VERSION})"
DEFAULT_EXPERIMENT = {"startTime": "0.0", "stopTime": "10.0", "stepSize": "0.01"}
SHIM_DIR = paths.shim_dir()
SHIM_BINARIES = "binaries/linux64"

# -- units ----------------------------------------------------------------------
BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
# atom -> (factor to SI, {base: exponent})
ATOMS = {
    "1": (1.0, {}), "kg": (1.0, {"kg": 1}), "m": (1.0, {"m": 1}), "s": (1.0, {"s": 1}), "A": (1.0, {"A": 1}),
    "K": (1.0, {"K": 1}), "rad": (1.0, {"rad": 1}), "Hz": (1.0, {"s": -1}), "N": (1.0, {"kg": 1, "m": 1, "s": -2}),
    "V": (1.0, {"kg": 1, "m": 2, "s": -3, "A": -1}), "W": (1.0, {"kg": 1, "m": 2, "s": -3}),
    "deg": (math.pi / 180, {"rad": 1}), "h": (3600.0, {"s": 1}), "min": (60.0, {"s": 1}),
    "mm": (1e-3, {"m": 1}), "mrad": (1e-3, {"rad": 1}), "mV": (1e-3, {"kg": 1, "m": 2, "s": -3, "A": -1}),
    "ms": (1e-3, {"s": 1}), "g": (1e-3, {"kg": 1}),
}
_TOKEN = re.compile(r"\s*(sqrt\(|√|\(|\)|/|\*|·|\^-?\d+(?:/\d+)?|[²³]|-?\d+(?:\.\d+)?(?![A-Za-z])|\.|[A-Za-z]+)")


def parse_unit(unit: str) -> tuple[float, dict]:
    """``'rad/s²'``, ``'rad/s0.5'``, ``'V/(rad/s)'``, ``'rad/(s.K)'`` -> (factor to SI,
    {base: Fraction exponent}); ValueError names the unit."""
    tokens, pos = [], 0
    while pos < len(unit):
        m = _TOKEN.match(unit, pos)
        if not m:
            raise ValueError(f"unit {unit!r}: cannot parse at {unit[pos:]!r}")
        tokens.append(m.group(1))
        pos = m.end()
    tokens.append(None)
    i = 0

    def power(f, d, e):
        return f**float(e), {k: v * e for k, v in d.items()}

    def mul(a, b):
        d = dict(a[1])
        for k, v in b[1].items():
            d[k] = d.get(k, 0) + v
        return a[0] * b[0], {k: v for k, v in d.items() if v}

    def factor():
        nonlocal i
        t = tokens[i]
        i += 1
        if t in ("(", "sqrt(", "√"):
            if t == "√":
                f = factor()
            else:
                f = product()
                if tokens[i] != ")":
                    raise ValueError(f"unit {unit!r}: missing ')'")
                i += 1
            if t != "(":
                f = power(*f, Fraction(1, 2))
        elif t in ATOMS:
            f = (ATOMS[t][0], {k: Fraction(v) for k, v in ATOMS[t][1].items()})
        else:
            raise ValueError(f"unit {unit!r}: unknown unit {t!r}; known: {', '.join(ATOMS)}")
        t = tokens[i]
        if t is not None and (t[0] in "^²³" or re.fullmatch(r"-?\d+(\.\d+)?", t)):
            i += 1
            e = {"²": Fraction(2), "³": Fraction(3)}.get(t) or Fraction(t.lstrip("^"))
            f = power(*f, e)
        return f

    def product():
        nonlocal i
        f = factor()
        while tokens[i] in ("/", "*", "·", "."):
            op = tokens[i]
            i += 1
            g = factor()
            f = mul(f, power(*g, -1) if op == "/" else g)
        return f

    out = product()
    if tokens[i] is not None:
        raise ValueError(f"unit {unit!r}: unexpected {tokens[i]!r}")
    return out


def display_conversion(unit: str, display: str) -> tuple[float, float]:
    """(factor, offset) with display = factor·value + offset (FMI 2.0 DisplayUnit)."""
    if (unit, display) == ("K", "degC"):
        return 1.0, -273.15
    fu, du = parse_unit(unit)
    fd, dd = parse_unit(display)
    if du != dd:
        raise ValueError(f"display unit {display!r} is not a unit of {unit!r}")
    return fu / fd, 0.0


def unit_definitions(ports) -> ET.Element:
    """<UnitDefinitions>: every Real unit with BaseUnit exponents (when integral)
    and its display units (the unit itself plus the ports' display units)."""
    units: dict[str, set] = {}
    for p in ports:
        if p.type == "Real":
            units.setdefault(p.unit, set())
            if p.display_unit and p.display_unit != p.unit:
                units[p.unit].add(p.display_unit)
    root = ET.Element("UnitDefinitions")
    for u in sorted(units):
        el = ET.SubElement(root, "Unit", name=u)
        f, dims = parse_unit(u)
        if all(e.denominator == 1 for e in dims.values()):
            attrs = {k: str(int(dims[k])) for k in BASE if k in dims}
            if f != 1.0:
                attrs["factor"] = repr(f)
            ET.SubElement(el, "BaseUnit", attrs)
        for d in [u] + sorted(units[u]):
            factor, offset = display_conversion(u, d) if d != u else (1.0, 0.0)
            a = {"name": d}
            if factor != 1.0:
                a["factor"] = repr(factor)
            if offset != 0.0:
                a["offset"] = repr(offset)
            ET.SubElement(el, "DisplayUnit", a)
    return root


# -- modelDescription -------------------------------------------------------------
def fix_model_description(xml: bytes, core_class, description: str) -> bytes:
    """Rewrite pythonfmu's modelDescription.xml for ``core_class`` (see module doc)."""
    root = ET.fromstring(xml)
    root.set("guid", "{" + str(uuid.uuid4()) + "}")
    root.set("generationTool", GENERATION_TOOL)
    root.set("description", description)
    root.set("variableNamingConvention", "structured")
    cs = root.find("CoSimulation")
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    for tag in ("UnitDefinitions", "DefaultExperiment", "ModelStructure"):
        for el in root.findall(tag):
            root.remove(el)
    root.insert(list(root).index(cs) + 1, unit_definitions(core_class.PORTS))
    mv = root.find("ModelVariables")
    root.insert(list(root).index(mv), ET.Element("DefaultExperiment", DEFAULT_EXPERIMENT))

    scalars = {}
    for p in core_class.PORTS:
        for i, (n, s) in enumerate(zip(p.scalar_names(), p.scalar_starts())):
            scalars[n] = (p, s, i)
    outputs = []
    for index, sv in enumerate(mv.findall("ScalarVariable"), start=1):
        if sv.get("name") == INIT_ERROR:
            if (sv.get("causality"), sv.get("variability")) != ("local", "discrete"):
                raise ValueError(f"{INIT_ERROR}: must be a discrete local, is {dict(sv.attrib)}")
            continue
        p, start, i = scalars[sv.get("name")]
        if sv.get("causality") != p.causality:
            raise ValueError(f"{sv.get('name')}: causality {sv.get('causality')} != port {p.causality}")
        sv.set("variability", variability(p))
        typ = sv.find(p.type)
        if p.type == "Real":
            typ.set("unit", p.unit)
            typ.set("displayUnit", p.display_unit or p.unit)
            if typ.get("start") is not None:
                typ.set("start", repr(float(start)))
            if p.nominal is not None:
                typ.set("nominal", repr(float(p.nominal)))
        if p.type in ("Real", "Integer"):  # FMI 2.0 §2.2.7: min/max of Real and Integer variables
            for attr, bound in zip(("min", "max"), p.bounds(i)):
                if bound is not None:
                    typ.set(attr, repr(float(bound)) if p.type == "Real" else str(int(bound)))
        if p.causality == "output":
            outputs.append(index)
    ms = ET.SubElement(root, "ModelStructure")
    if outputs:
        out_el = ET.SubElement(ms, "Outputs")
        init_el = ET.SubElement(ms, "InitialUnknowns")
        for i in outputs:
            # outputs change only in doStep / exitInitializationMode: no direct feedthrough
            ET.SubElement(out_el, "Unknown", index=str(i), dependencies="")
            ET.SubElement(init_el, "Unknown", index=str(i))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _rezip(fmu: Path, files: dict[str, bytes]) -> None:
    """Rewrite ``fmu`` with ``files`` replacing or adding members."""
    with replacing(fmu) as tmp, zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        names = zin.namelist()
        for name in names:
            zout.writestr(name, files.get(name, zin.read(name)))
        for name in files.keys() - set(names):
            zout.writestr(name, files[name])


# -- the linux64 binary: our loader + bridge ---------------------------------------------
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
    cmd = shlex.split(os.environ.get("CC", "")) or [shutil.which("cc") or shutil.which("gcc") or "cc"]
    if shutil.which(cmd[0]) is None:
        warnings.warn(f"no C compiler found ({cmd[0]!r}; set CC): {stock}", stacklevel=2)
        return None
    return cmd


def python_record() -> dict:
    """The Python this build runs, as the linux64 binary will look for it: version, shared
    libpython ('' for a static build), home (sys.base_prefix) and sys.path (existing entries)."""
    lib = ""
    if sysconfig.get_config_var("Py_ENABLE_SHARED"):
        cand = Path(sysconfig.get_config_var("LIBDIR") or "") / (sysconfig.get_config_var("LDLIBRARY") or "")
        lib = str(cand.resolve()) if cand.is_file() else ""
    path = [p for p in sys.path if p and Path(p).is_absolute() and Path(p).exists()]
    return {"version": f"{sys.version_info.major}.{sys.version_info.minor}", "library": lib,
            "home": sys.base_prefix, "path": path}


def _c_string(text: str) -> str:
    """A C string literal of ``text`` (UTF-8, every non-printable byte escaped)."""
    out = []
    for b in text.encode():
        c = chr(b)
        out.append(c if 32 <= b < 127 and c not in '"\\?' else f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def bridge_config(ident: str, guid: str, module: str, py: dict) -> str:
    """The header both C files are compiled with: what the FMU is and which Python it runs."""
    paths = ", ".join(_c_string(p) for p in py["path"])
    return (f"#define GA_MODEL_IDENTIFIER {_c_string(ident)}\n#define GA_GUID {_c_string(guid)}\n"
            f"#define GA_SLAVE_MODULE {_c_string(module)}\n#define GA_PYTHON_VERSION {_c_string(py['version'])}\n"
            f"#define GA_PYTHON_LIBRARY {_c_string(py['library'])}\n#define GA_PYTHON_HOME {_c_string(py['home'])}\n"
            f"static const char *const GA_PYTHON_PATH[] = {{{paths + ', ' if paths else ''}0}};\n")


def compile_bridge(ident: str, guid: str, module: str, work: Path) -> dict[str, bytes] | None:
    """Compile the loader (``<ident>.so``) and the bridge (``<ident>_bridge.so``) for this FMU;
    {file name: bytes}, None without a compiler; RuntimeError with the compiler's message."""
    cc = c_compiler()
    if cc is None:
        return None
    work.mkdir(parents=True, exist_ok=True)
    config = work / "bridge_config.h"
    config.write_text(bridge_config(ident, guid, module, python_record()))
    common = [*cc, "-shared", "-fPIC", "-O2", "-std=gnu11", "-Wall", "-Wextra", "-Wno-unused-parameter", "-Werror",
              "-fvisibility=hidden",
              "-pthread", "-include", str(config), f"-I{SHIM_DIR}"]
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


# -- staging and building ------------------------------------------------------------
SLAVE_SCRIPT = '''"""FMU slave of {cls} (generated by gyroalign build_fmus.py; do not edit)."""
from {pkg}.common.fmu_adapter import CoreSlave
from {pkg}.{name}.{module} import {cls} as _Core

# pythonfmu 0.7.0's findClass re-executes this file on every fmi2Instantiate and then
# Py_DECREFs this module's namespace, a reference it never owned (PyModule_GetDict is
# borrowed): hold one more reference per execution, or the namespace is freed under
# the module and the next instantiation crashes the host (PythonFMU #228).
globals().setdefault("_namespace_refs", []).append(globals())


class {cls}(CoreSlave):
    CORE = _Core
    description = {description!r}
'''


def package_name(name: str) -> str:
    return f"gyroalign_fmu_{name}"


def package_files(name: str, src_root: Path = COMPONENTS_DIR) -> list[tuple[str, Path]]:
    """(folder inside the FMU's package, source file) of everything component ``name`` ships."""
    groups = (("", [src_root / "__init__.py"]), ("common", sorted((src_root / "common").glob("*.py"))),
              (name, sorted((src_root / name).glob("*.py"))),
              (f"{name}/profiles", sorted((src_root / name).glob("profiles/*.csv"))))
    return [(sub, f) for sub, files in groups for f in files]


BUILD_RECORD = "resources/gyroalign_build.json"  # {"sources": source_hash} inside every FMU


def source_hash(name: str, src_root: Path = COMPONENTS_DIR) -> str:
    """SHA-256 of everything an FMU of ``name`` is built from: its package files, the slave
    script template, this build module, the bridge sources, pythonfmu's version and the Python
    recorded for the bridge. Equal hashes: the FMU runs the current code."""
    h = hashlib.sha256()
    parts = [(f"{sub}/{f.name}", f.read_bytes()) for sub, f in package_files(name, src_root)]
    parts += [(f.name, f.read_bytes()) for f in sorted(SHIM_DIR.glob("*.[ch]"))]
    parts += [("fmu_build.py", Path(__file__).read_bytes()), ("slave", SLAVE_SCRIPT.encode()),
              ("pythonfmu", PYTHONFMU_VERSION.encode()), ("python", json.dumps(python_record()).encode())]
    for label, data in parts:
        h.update(label.encode() + b"\0" + len(data).to_bytes(8, "little") + data)
    return h.hexdigest()


def recorded_hash(fmu: Path) -> str | None:
    """The source hash an FMU was built from (None for an FMU without the record)."""
    with zipfile.ZipFile(fmu) as z:
        if BUILD_RECORD not in z.namelist():
            return None
        return json.loads(z.read(BUILD_RECORD)).get("sources")


def stage(name: str, class_name: str, work: Path, src_root: Path = COMPONENTS_DIR, module: str = "core") -> Path:
    """Write the slave script and the FMU's private copy of the cores into ``work``;
    return the script path."""
    pkg = package_name(name)
    if work.exists():
        shutil.rmtree(work)
    for sub, f in package_files(name, src_root):
        d = work / pkg / sub
        d.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, d / f.name)
    core_class = load_core(name, class_name, src_root, module)
    script = work / f"{pkg}_slave.py"
    script.write_text(SLAVE_SCRIPT.format(cls=class_name, pkg=pkg, name=name, module=module,
                                          description=describe(core_class)))
    return script


def describe(core_class) -> str:
    """First line of the core's docstring."""
    return (core_class.__doc__ or core_class.__name__).strip().splitlines()[0].strip()


def load_core(name: str, class_name: str, src_root: Path = COMPONENTS_DIR, module: str = "core"):
    """The core class, imported from the installed package when ``src_root`` is
    the project's components/, else from a throw-away package (tests)."""
    import importlib

    if src_root.resolve() == COMPONENTS_DIR:
        return getattr(importlib.import_module(f"gyroalign_components.{name}.{module}"), class_name)
    import importlib.util

    pkg = f"_gyroalign_src_{abs(hash(str(src_root.resolve())))}"
    if pkg not in sys.modules:
        spec = importlib.util.spec_from_file_location(pkg, src_root / "__init__.py",
                                                      submodule_search_locations=[str(src_root)])
        mod = importlib.util.module_from_spec(spec)
        sys.modules[pkg] = mod
        spec.loader.exec_module(mod)
    return getattr(importlib.import_module(f"{pkg}.{name}.{module}"), class_name)


def build_fmu(name: str, class_name: str, out_dir: Path, work_dir: Path, src_root: Path = COMPONENTS_DIR) -> Path:
    """Build ``out_dir/<class_name>.fmu`` for component ``name``; return its path."""
    out_dir, work = Path(out_dir), Path(work_dir) / name
    script = stage(name, class_name, work, src_root)
    pkg = package_name(name)
    try:
        fmu = Path(FmuBuilder.build_FMU(script, dest=out_dir, project_files=[work / pkg],
                                        canGetAndSetFMUstate=True, canSerializeFMUstate=True))
    finally:  # the builder imports the staged modules: forget them so this process
        # (e.g. a test that then loads the FMU) runs the FMU's own copy
        for m in [m for m in sys.modules if m == pkg or m.startswith(pkg + ".") or m == script.stem]:
            del sys.modules[m]
        while str(script.parent) in sys.path:
            sys.path.remove(str(script.parent))
    core_class = load_core(name, class_name, src_root)
    with zipfile.ZipFile(fmu) as z:
        xml = fix_model_description(z.read("modelDescription.xml"), core_class, describe(core_class))
        files = {"modelDescription.xml": xml,
                 BUILD_RECORD: json.dumps({"sources": source_hash(name, src_root)}).encode()}
        root = ET.fromstring(xml)
        ident = root.find("CoSimulation").get("modelIdentifier")
        binaries = compile_bridge(ident, root.get("guid"), script.stem, work / "bridge")
        for name, data in (binaries or {}).items():
            files[f"{SHIM_BINARIES}/{name}"] = data
    _rezip(fmu, files)
    return fmu


# -- README port tables -----------------------------------------------------------------
def _fmt(v) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, str):
        return f'"{v}"'
    return f"{v:g}" if isinstance(v, float) else str(v)


def _range(p) -> str:
    """The port's valid range as the table shows it: one range, or one per element."""
    if p.type in ("Boolean", "String"):
        return ""
    texts = [p.range_text(i) for i in range(p.size)]
    return texts[0] if len(set(texts)) == 1 else "; ".join(texts)


def port_table(core_class) -> str:
    """Markdown table of the FMU variables of ``core_class`` (one row per port)."""
    rows = ["| Variable | Start | Unit | Display unit | Range | Causality | Variability | Description |",
            "|---|---|---|---|---|---|---|---|"]
    for c in ("parameter", "input", "output"):
        for p in core_class.PORTS:
            if p.causality != c:
                continue
            name = p.name + ("" if not p.shape else "[" + ",".join(f"1..{d}" for d in p.shape) + "]")
            starts = p.scalar_starts()
            start = "" if c == "output" else (
                _fmt(starts[0]) if len(set(map(repr, starts))) == 1 else ", ".join(_fmt(s) for s in starts))
            unit = p.unit if p.type == "Real" else ""
            disp = (p.display_unit or p.unit) if p.type == "Real" else ""
            rng = "" if c == "output" else _range(p)
            desc = p.description + (f" ({', '.join(p.labels)})" if p.labels else "")
            rows.append(f"| `{name}` | {start} | {unit} | {disp} | {rng} | {c} | {variability(p)} | "
                        f"{desc.replace('|', '/')} |")
    return "\n".join(rows)


MARK_BEGIN, MARK_END = "<!-- ports -->", "<!-- /ports -->"


def update_readme(readme: Path, core_class) -> bool | None:
    """Replace the block between the port markers (a lone opening marker is a
    placeholder: the table and the closing marker go right after it); True if
    changed, None if the README or the marker is missing."""
    if not readme.exists():
        return None
    text = readme.read_text()
    a = text.find(MARK_BEGIN)
    if a < 0:
        return None
    b = text.find(MARK_END, a)
    rest = text[b:] if b >= 0 else MARK_END + text[a + len(MARK_BEGIN):]
    new = text[: a + len(MARK_BEGIN)] + "\n" + port_table(core_class) + "\n" + rest
    if new != text:
        atomic_write(readme, new)
    return new != text
