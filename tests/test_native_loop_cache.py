"""The master's compiled loop is loaded only from a folder and a file of this user's that nobody else
can write to (native_loop.private_folder, _trusted): a library planted under the cache's predictable
name is never loaded."""
from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from gyroalign import paths
from gyroalign.cosim import native_loop
from gyroalign.packaging import bridge

CC = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler: the Python loop runs")

PLANT = """
#include <stdio.h>
__attribute__((constructor)) static void planted(void) { FILE *f = fopen("%s", "w"); if (f) fclose(f); }
int ga_initial(void) { return 0; }
int ga_run(void) { return 0; }
"""


def plant(folder, marker):
    """A library under the loop's cache name in ``folder`` that creates ``marker`` when loaded."""
    src = folder.parent / f"plant-{folder.name}.c"
    src.write_text(PLANT % marker)
    name = native_loop.compiled_name(paths.loop_source_dir() / native_loop.SOURCE, bridge.compiler_command())
    subprocess.run([CC, "-shared", "-fPIC", "-o", str(folder / name), str(src)], check=True)
    return folder / name


@pytest.fixture
def fresh(monkeypatch):
    native_loop.library.cache_clear()
    yield monkeypatch
    native_loop.library.cache_clear()


@pytest.mark.parametrize("case", ["folder writable by others", "file writable by others", "folder is a link"])
def test_a_planted_loop_is_never_loaded(tmp_path, fresh, case):
    """A planted library in a folder others can write to, writable itself, or behind a symlinked
    folder: not loaded (the marker its constructor writes is absent); the loop is compiled afresh
    in a private folder and loads."""
    marker = tmp_path / "planted-ran"
    bad, good = tmp_path / "bad", tmp_path / "good"
    if case == "folder is a link":
        real = tmp_path / "real"
        real.mkdir(mode=0o700)
        bad.symlink_to(real)
        plant(real, marker)
    else:
        bad.mkdir()
        planted = plant(bad, marker)
        os.chmod(bad, 0o777 if case == "folder writable by others" else 0o700)
        os.chmod(planted, 0o777 if case == "file writable by others" else 0o700)
    fresh.setattr(native_loop, "cache_dirs", lambda: [bad, good])
    lib = native_loop.library()
    assert lib is not None and not marker.exists()
    where = bad if case == "file writable by others" else good
    assert os.path.dirname(lib._name) == str(where)
    assert oct(os.stat(where).st_mode & 0o777) == "0o700"


def test_an_own_private_cache_is_reused(tmp_path, fresh):
    """A library of this user's in a 0700 folder is loaded as it is (not recompiled)."""
    folder = tmp_path / "cache"
    fresh.setattr(native_loop, "cache_dirs", lambda: [folder])
    first = native_loop.library()._name
    mtime = os.stat(first).st_mtime_ns
    native_loop.library.cache_clear()
    assert native_loop.library()._name == first and os.stat(first).st_mtime_ns == mtime
    assert oct(os.stat(folder).st_mode & 0o777) == "0o700"


def test_private_folder_names_what_is_wrong(tmp_path):
    folder = tmp_path / "open"
    folder.mkdir()
    os.chmod(folder, 0o777)
    with pytest.raises(PermissionError, match=r"open: not a folder of user \d+ that only they can write to"):
        native_loop.private_folder(folder)


class _Stepper:
    """What check_rings reads of a stepping.Stepper."""

    def __init__(self, rows=2, lag=1):
        self.inst = type("Inst", (), {"name": "gyro"})()
        self.copies = [(0, 8, rows, 0, 8, 2, 8, lag)]
        self.sets, self.gets = [(0, 0, 1, 0, 8, rows, False)], [(0, 0, 1, 0, 8, 2)]


@pytest.mark.parametrize("rows, lag", [(0, 1), (2, 2), (2, -1)])
def test_rings_the_compiled_loop_cannot_index_are_refused(rows, lag):
    """A ring without rows (a division by zero in C) or a lag other than 0/1 (a negative row): ValueError
    naming the instance, before any call."""
    with pytest.raises(ValueError, match=r"gyro: the compiled loop needs rings of at least one row and lags 0 or 1"):
        native_loop.check_rings(_Stepper(rows, lag))
    native_loop.check_rings(_Stepper())
