"""Journal lines are written whole or not at all, and a disk that cannot take them is one line
naming the file (gyroalign.batch.engine.append_line)."""
from __future__ import annotations

import os

import pytest

from gyroalign import batch
from gyroalign.batch import engine


def test_a_short_write_is_cut_back_off(tmp_path, monkeypatch):
    (tmp_path / batch.JOURNAL).write_text('{"key": "a"}\n')
    real = os.write
    monkeypatch.setattr(engine.os, "write", lambda fd, data: real(fd, data[: len(data) // 2]))
    with engine._journal(tmp_path) as f, pytest.raises(batch.BatchError, match=r"journal .*runs\.jsonl: short write"):
        engine.append_line(f, '{"key": "b", "status": "ok"}\n')
    monkeypatch.undo()
    assert (tmp_path / batch.JOURNAL).read_text() == '{"key": "a"}\n'
    assert set(batch.read_journal(tmp_path)) == {"a"}


def test_a_full_disk_is_one_line():
    with open("/dev/full", "a+") as f, pytest.raises(batch.BatchError, match="No space left on device"):
        engine.append_line(f, "x\n")
