"""The reference vehicle with a changed DBC: for tests of a DBC that disagrees with the bridge.

:func:`variant_document` writes the reference DBC with one piece of its text replaced into a
temporary folder and returns configs/reference.yaml as a mapping that points at it.
"""

from __future__ import annotations

from pathlib import Path

from paths import REFERENCE_DBC
from reference_car import reference_document


def variant_document(tmp_path: Path, old: str, new: str, name: str = "variant.dbc") -> dict:
    """The reference config document on the reference DBC with ``old`` (which must be in it) replaced by ``new``."""
    text = REFERENCE_DBC.read_text(encoding="ascii")
    assert old in text, f"not in the reference DBC: {old!r}"
    dbc = tmp_path / name
    dbc.write_text(text.replace(old, new), encoding="ascii")
    doc = reference_document()
    doc["dbc"] = str(dbc)
    return doc
