"""An interrupt that lands as a temporary file or staging folder is being made leaves nothing behind.

A temporary output (the file of :func:`atomic_write`, the staging folder of :class:`OutputDir`, the
file of :class:`~dbw_bridge.canlog.CandumpWriter`) exists from inside the call that makes it on. With
``tempfile.mkstemp``/``mkdtemp`` its name was known only once that call returned, so a SIGINT or
SIGTERM handled in between (a user's Ctrl-C the moment ``decode --out`` starts) left ``.x.csv.*.tmp``
behind (seen in CI twice). Holding the signals off with the thread's signal mask did not close it: with
another thread alive (a Dask client, the daemon's), the kernel gives that thread the signal and Python
runs the handler in the main thread all the same (seen in CI once more). The name is now chosen before
the file or folder is made. The signal is sent here from inside the call that makes it, with a second
thread alive.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator

import pytest

from dbw_bridge.canlog import CandumpWriter
from dbw_bridge.fileio import OutputDir, atomic_write


class Interrupted(BaseException):
    """What the test's SIGTERM handler raises (as the CLI's handlers end the programme)."""


def _interrupt(signum, frame):
    raise Interrupted


@pytest.fixture
def sigterm_raises() -> Iterator[None]:
    old = signal.signal(signal.SIGTERM, _interrupt)
    yield
    signal.signal(signal.SIGTERM, old)


@pytest.fixture
def another_thread() -> Iterator[None]:
    """A second thread that does not block the signals, as a Dask client's or the daemon's would be."""
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait, daemon=True)
    thread.start()
    yield
    stop.set()
    thread.join()


def _signal_after(monkeypatch, name: str, marker: str) -> None:
    """``os.<name>`` of a path containing ``marker`` sends SIGTERM to this process once it has made it."""
    real = getattr(os, name)

    def make(path, *args, **kwargs):
        made = real(path, *args, **kwargs)
        if marker in os.fspath(path):
            os.kill(os.getpid(), signal.SIGTERM)  # handled at the next chance: before the caller goes on
        return made

    monkeypatch.setattr(os, name, make)


def test_a_signal_as_the_temporary_file_is_made_leaves_no_file(tmp_path, monkeypatch, sigterm_raises,
                                                                 another_thread):
    _signal_after(monkeypatch, "open", ".x.csv.")
    with pytest.raises(Interrupted):
        with atomic_write(tmp_path / "x.csv") as handle:
            handle.write("speed\n")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("existing", [False, True], ids=["new-folder", "existing-folder"])
def test_a_signal_as_the_staging_folder_is_made_leaves_no_folder(tmp_path, monkeypatch, sigterm_raises,
                                                                 another_thread, existing):
    target = tmp_path / "out"
    if existing:
        target.mkdir()
    _signal_after(monkeypatch, "mkdir", ".staging." if existing else ".out.")
    with pytest.raises(Interrupted):
        with OutputDir(target) as staging:
            (staging.path / "a.csv").write_text("x\n")
    assert list(tmp_path.rglob("*")) == ([target] if existing else [])


def test_a_signal_as_the_candump_writer_makes_its_file_leaves_no_file(tmp_path, monkeypatch, sigterm_raises,
                                                                      another_thread):
    _signal_after(monkeypatch, "open", ".bus.log.")
    with pytest.raises(Interrupted):
        CandumpWriter(tmp_path / "bus.log")
    assert list(tmp_path.iterdir()) == []


def test_the_signal_is_not_lost(tmp_path, monkeypatch, sigterm_raises, another_thread):
    """The interrupt still ends the write: nothing is written to the target either."""
    _signal_after(monkeypatch, "open", ".x.csv.")
    (tmp_path / "x.csv").write_text("old\n")
    with pytest.raises(Interrupted):
        with atomic_write(tmp_path / "x.csv") as handle:
            handle.write("new\n")
    assert (tmp_path / "x.csv").read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["x.csv"]
