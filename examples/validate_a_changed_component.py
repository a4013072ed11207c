"""Component-wise validation of a changed component: a copy of the model cores with one number of the
Gyro's analogue stage changed, built into its own FMU, run alone against the shipped references.

    python examples/validate_a_changed_component.py

The unchanged FMU validates (identical, or within tolerance on another machine); the changed one differs,
and validate names the signal, the time and the values.
"""
import shutil
import sys
import tempfile
from pathlib import Path

from gyroalign import system
from gyroalign.packaging import fmu_build
from gyroalign.validation import validate

NAME, FILE = "gyro", "gyro/core.py"
OLD = 'p["self_heating"] * (1.0 - math.exp('
NEW = 'p["self_heating"] * (1.01 - math.exp('  # 1 % more self-heating

with tempfile.TemporaryDirectory() as tmp:
    tmp = Path(tmp)
    src = tmp / "components"
    shutil.copytree(fmu_build.COMPONENTS_DIR, src, ignore=shutil.ignore_patterns("*.gz", "*.png", "__pycache__"))
    text = (src / FILE).read_text()
    if text.count(OLD) != 1:
        sys.exit(f"{FILE}: the line to change is not there any more")
    outcomes = {}
    for label, code in (("as shipped", text), ("changed", text.replace(OLD, NEW))):
        (src / FILE).write_text(code)
        fmu = fmu_build.build_fmu(NAME, system.COMPONENTS[NAME], tmp / label / "fmus", tmp / label / "work", src)
        comparisons = validate.check(fmu, NAME)
        outcomes[label] = validate.outcome(comparisons)
        print(f"{NAME} {label}: {validate.summary(comparisons)}")
        for line in [c.text() for c in comparisons if c.outcome == validate.DIFFERS][:3]:
            print(f"  {line}")
sys.exit(not (outcomes["as shipped"] != validate.DIFFERS and outcomes["changed"] == validate.DIFFERS))
