"""An interrupt that lands as the temporary file or staging folder is being made leaves nothing behind.

The temporary file of :func:`atomic_write` (and the staging folder of :class:`OutputDir`) exists from
inside ``mkstemp`` (``mkdtemp``) on, but its name is known only once the call returns: a SIGINT or
SIGTERM handled in between (a user's Ctrl-C the moment ``decode --out`` starts) used to leave
``.x.csv.*.tmp`` behind (seen once in CI, tests/test_cli_bad_input.py). The signal is made to arrive
in exactly that window here: sent from inside the call, after the file is made.
"""

from __future__ import annotations

import os
import signal
import tempfile

import pytest

from dbw_bridge.fileio import OutputDir, atomic_write


class Interrupted(BaseException):
    """What the test's SIGTERM handler raises (as the CLI's handlers end the programme)."""


def _interrupt(signum, frame):
    raise Interrupted


@pytest.fixture
def sigterm_raises():
    old = signal.signal(signal.SIGTERM, _interrupt)
    yield
    signal.signal(signal.SIGTERM, old)


def _then_signal(real):
    def make(*args, **kwargs):
        made = real(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGTERM)  # handled at the next chance: before the caller has the name
        return made

    return make


def test_a_signal_as_the_temporary_file_is_made_leaves_no_file(tmp_path, monkeypatch, sigterm_raises):
    monkeypatch.setattr(tempfile, "mkstemp", _then_signal(tempfile.mkstemp))
    with pytest.raises(Interrupted):
        with atomic_write(tmp_path / "x.csv") as handle:
            handle.write("speed\n")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("existing", [False, True], ids=["new-folder", "existing-folder"])
def test_a_signal_as_the_staging_folder_is_made_leaves_no_folder(tmp_path, monkeypatch, sigterm_raises, existing):
    target = tmp_path / "out"
    if existing:
        target.mkdir()
    monkeypatch.setattr(tempfile, "mkdtemp", _then_signal(tempfile.mkdtemp))
    with pytest.raises(Interrupted):
        with OutputDir(target) as staging:
            (staging.path / "a.csv").write_text("x\n")
    assert list(tmp_path.rglob("*")) == ([target] if existing else [])
