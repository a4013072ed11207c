"""The generated parts of tracked files: each component README's port table (from PORTS) and
ssp/ (the .ssd and every .ssv). ``gyroalign docs`` rewrites them; tests check they are current;
a build never touches them."""
from __future__ import annotations

from pathlib import Path

from gyroalign import paths, system
from gyroalign.files import atomic_write
from gyroalign.packaging import ssp_build
from gyroalign_components.common.fmu_adapter import variability

SOURCE_ROOT = paths.components_dir().parent  # the source checkout (components/, ssp/)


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
            start = "" if c == "output" else f"{p.item(p.start)} ({p.start})" if p.type == "Enumeration" else (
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


def write_docs(root: Path = SOURCE_ROOT) -> list[Path]:
    """Regenerate the generated parts of the source tree ``root``: each component README's port
    table and ssp/; returns the files that changed."""
    if not (Path(root) / "components").is_dir() or not (Path(root) / "ssp").is_dir():
        raise FileNotFoundError(f"{root}: not a source checkout (no components/ and ssp/ beside the package): "
                                "`gyroalign docs` rewrites the generated parts of a checkout")
    changed = []
    for name in system.COMPONENTS:
        readme = Path(root) / "components" / name / "README.md"
        if update_readme(readme, system.core_class(name)):
            changed.append(readme)
    stale = set(ssp_build.stale_files(Path(root) / "ssp"))
    changed += [p for p in ssp_build.write_ssp_sources(Path(root) / "ssp")
                if p.relative_to(Path(root) / "ssp").as_posix() in stale]
    return changed
