"""Logs, sweep files and output comparisons for the fleet tests (import as ``from fleet_helpers import ...``)."""

from __future__ import annotations

import random
from pathlib import Path

from paths import REFERENCE_CONFIG, REFERENCE_DBC, load_tool

from dbw_bridge.codec import DbcCodec

gen = load_tool("bench_replay_gen")
CONFIG = REFERENCE_CONFIG
CODEC = DbcCodec.from_file(REFERENCE_DBC)
SPEED_ID = CODEC.message("VEHICLE_SPEED_RPT").frame_id


def make_log(path: Path, seconds: float, seed: int = 1, start: float = 1000.0) -> Path:
    """A generated reference-vehicle candump log (valid E2E, a scripted drive, a little filler)."""
    gen.generate_reference_log(path, seconds, start=start, seed=seed, frames_per_second=450.0)
    return path


def corrupt_speed_frames(path: Path, times: list[float]) -> int:
    """Flip a payload bit of the VEHICLE_SPEED_RPT frame nearest after each of ``times`` (log time);
    the number of frames changed (each is then a BAD_CHECKSUM)."""
    lines = path.read_text().splitlines(keepends=True)
    head = f"{SPEED_ID:03X}#"
    wanted = sorted(times)
    changed = 0
    for i, line in enumerate(lines):
        if not wanted:
            break
        stamp = float(line[1:line.index(")")])
        if head in line and stamp >= wanted[0]:
            stamp_text, channel, token = line.split()
            frame_id, data = token.split("#")
            payload = bytearray.fromhex(data)
            payload[0] ^= 0x01
            lines[i] = f"{stamp_text} {channel} {frame_id}#{payload.hex().upper()}\n"
            wanted.pop(0)
            changed += 1
    path.write_text("".join(lines))
    return changed


def add_bad_lines(path: Path, count: int, seed: int = 1) -> None:
    """Insert ``count`` malformed lines of a configured id (each one a bad line), in time order."""
    rng = random.Random(seed)
    lines = path.read_text().splitlines(keepends=True)
    for _ in range(count):
        i = rng.randrange(1, len(lines) - 1)
        stamp = lines[i][: lines[i].index(")") + 1]
        lines.insert(i, f"{stamp} can0 {SPEED_ID:03X}#ZZ\n")
    path.write_text("".join(lines))


def drop_speed(path: Path) -> None:
    """Remove every VEHICLE_SPEED_RPT frame: the speed input never arrives."""
    head = f" {SPEED_ID:03X}#"
    path.write_text("".join(line for line in path.read_text().splitlines(keepends=True) if head not in line))


def tree_bytes(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` by relative path (hidden files included: none may be left over)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _png_difference(a: bytes, b: bytes) -> str:
    """Where two PNGs differ, in pixels (or their sizes, without matplotlib to read them)."""
    try:
        import io

        import matplotlib.image as mpimg
        import numpy as np
    except ImportError:
        return f"{len(a)} against {len(b)} bytes"
    x, y = mpimg.imread(io.BytesIO(a)), mpimg.imread(io.BytesIO(b))
    if x.shape != y.shape:
        return f"{x.shape[1]}x{x.shape[0]} against {y.shape[1]}x{y.shape[0]} pixels"
    rows, cols = np.nonzero(np.abs(x - y).sum(axis=2))
    if not len(rows):
        return "the same pixels, other bytes"
    return f"{len(rows)} pixels, in x {cols.min()}..{cols.max()}, y {rows.min()}..{rows.max()}"


def assert_same_files(actual: dict[str, object], expected: dict[str, object]) -> None:
    """The same files with the same contents (``tree_bytes``, maybe with some files parsed): the data first,
    the pictures last (drawn from the data, a picture differs alone only if its drawing does), each
    difference named by its file and, for a text file, its first differing line."""
    assert sorted(actual) == sorted(expected), "not the same files"
    for name in sorted(expected, key=lambda n: (n.endswith(".png"), n)):
        a, b = actual[name], expected[name]
        if a == b:
            continue
        if isinstance(a, bytes) and isinstance(b, bytes) and name.endswith(".png"):
            raise AssertionError(f"{name} differs, every other file is the same: {_png_difference(a, b)}")
        if isinstance(a, bytes) and isinstance(b, bytes):
            lines_a, lines_b = a.decode("utf-8", "replace").splitlines(), b.decode("utf-8", "replace").splitlines()
            i = next((i for i, (la, lb) in enumerate(zip(lines_a, lines_b)) if la != lb), min(len(lines_a), len(lines_b)))
            got = lines_a[i] if i < len(lines_a) else "<end>"
            wanted = lines_b[i] if i < len(lines_b) else "<end>"
            raise AssertionError(f"{name} differs from line {i + 1}: {got!r} against {wanted!r}")
        raise AssertionError(f"{name} differs: {a!r} against {b!r}")
