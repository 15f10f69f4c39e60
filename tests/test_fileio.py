"""Atomic output: complete or absent, with the mode a plain open() would give."""

from __future__ import annotations

import os
import stat

import pytest

from dbw_bridge.fileio import atomic_write


def test_written_on_success_with_umask_mode(tmp_path):
    old = os.umask(0o022)
    try:
        target = tmp_path / "out.csv"
        with atomic_write(target) as handle:
            handle.write("a,b\n")
        assert target.read_text() == "a,b\n"
        assert stat.S_IMODE(target.stat().st_mode) == 0o644
    finally:
        os.umask(old)


def test_nothing_written_and_old_file_kept_on_error(tmp_path):
    target = tmp_path / "out.csv"
    target.write_text("old\n")
    with pytest.raises(RuntimeError):
        with atomic_write(target) as handle:
            handle.write("half")
            raise RuntimeError("boom")
    assert target.read_text() == "old\n"
    assert os.listdir(tmp_path) == ["out.csv"]
