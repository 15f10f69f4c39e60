"""Every bad input at the edges of the CLI (issue 17): one ``error:`` line naming the file or flag,
the right exit code, nothing half-written or left behind, no hang.

The table :data:`CASES` runs in-process (``dbw_bridge.cli.main``) over every subcommand and each class
of bad input: missing, directory, permission, empty, garbage, truncated, binary YAML, duplicate keys,
huge and non-finite numbers, contradictory flags and a full disk. Each case asserts the exit status,
that stderr holds exactly one line besides log records, that it names the file or flag, and that the
output folder (and the fixture folder) hold exactly what they held before: no temporary file, no empty
output folder, no partial set.

A full disk is simulated with ``RLIMIT_FSIZE`` (writes past the limit fail with EFBIG, Python ignores
SIGXFSZ), so the real write path fails. Permission cases use ``chmod`` as a non-root user; as root,
which reads everything, opening the path is made to fail with EACCES instead.

Signals and closed pipes need real processes: they are at the end, run in parallel.
"""

from __future__ import annotations

import contextlib
import errno
import gzip
import io
import logging
import os
import random
import re
import resource
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import pytest
import yaml

from paths import REFERENCE_CONFIG, REFERENCE_DBC, REPO, load_tool

from dbw_bridge import cli
from dbw_bridge.canlog import open_log

gen = load_tool("bench_replay_gen")

#: A log record as ``cli.configure_logging`` formats it (not the error line).
LOG_RECORD = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3} (DEBUG|INFO|WARNING|ERROR|CRITICAL) ")
#: The line of ref.log that the wild and backwards logs change (1-based).
ODD_LINE = 601  # a VEHICLE_SPEED_RPT frame (replay reads only configured ids)
AS_ROOT = os.geteuid() == 0


# --------------------------------------------------------------------------- the fixture folder


def _config_document() -> dict:
    document = yaml.safe_load(REFERENCE_CONFIG.read_text())
    document["dbc"] = str(REFERENCE_DBC)
    document["calibration"] = str((REFERENCE_CONFIG.parent / document["calibration"]).resolve())
    return document


def _write_config(path: Path, edit=None) -> None:
    document = _config_document()
    if edit is not None:
        edit(document)
    path.write_text(yaml.safe_dump(document, sort_keys=False))


def _retime(src: Path, dst: Path, line: int, change) -> None:
    lines = src.read_text().splitlines(keepends=True)
    assert " 100#" in lines[line - 1], "the generator changed: pick another ODD_LINE"
    stamp, rest = lines[line - 1].split(")", 1)
    lines[line - 1] = f"({change(float(stamp[1:])):.6f}){rest}"
    dst.write_text("".join(lines))


def _scenario(path: Path, **keys) -> None:
    document = {"config": str(REFERENCE_CONFIG), "duration": 2.0, **keys}
    path.write_text(yaml.safe_dump(document, sort_keys=False))


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    """Every bad (and a few good) input file the cases use."""
    return build_world(tmp_path_factory.mktemp("world"))


def build_world(w: Path) -> Path:
    """Write the fixture folder into ``w``."""
    ref = w / "ref.log"
    gen.generate_reference_log(ref, 3.0, start=1000.0, frames_per_second=400)
    messages = [f.to_message() for f in open_log(ref)]
    for suffix in (".asc", ".blf", ".trc"):
        with can.Logger(str(w / f"ref{suffix}")) as writer:
            for msg in messages:
                writer.on_message_received(msg)
        data = (w / f"ref{suffix}").read_bytes()
        (w / f"cut{suffix}").write_bytes(data[: len(data) * 2 // 3 + 7])  # cut inside a frame
    rng = random.Random(17)
    (w / "empty.blf").write_bytes(b"")
    (w / "garbage.blf").write_bytes(rng.randbytes(300))
    (w / "garbage.log.gz").write_bytes(rng.randbytes(300))
    packed = gzip.compress(ref.read_bytes())
    (w / "cut.log.gz").write_bytes(packed[: len(packed) // 2])
    _retime(ref, w / "wild.log", ODD_LINE, lambda t: 99999999999.0)
    _retime(ref, w / "back.log", ODD_LINE, lambda t: t - 100.0)
    (w / "logdir.log").mkdir()
    shutil.copy(ref, w / "denied.log")
    (w / "empty.yaml").write_text("")
    (w / "binary.yaml").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + rng.randbytes(64))
    (w / "latin1.yaml").write_bytes(b"# r\xe9glage\ncycle_time: 0.01\n")
    (w / "binary.csv").write_bytes(b"speed_mps,accel_mps2,command_pct\n\x00\x01\x02" + rng.randbytes(32))
    text = yaml.safe_dump(_config_document(), sort_keys=False)
    (w / "dup.yaml").write_text(text + "cycle_time: 0.02\n")
    shutil.copy(w / "dup.yaml", w / "denied.yaml")
    _write_config(w / "bitrate.yaml", lambda d: d["bus"].update(bitrate=-1))
    _write_config(w / "no_inputs.yaml", lambda d: d.pop("inputs"))
    _write_config(w / "throttle_on_input.yaml", lambda d: d["outputs"]["throttle"].update(
        message="VEHICLE_SPEED_RPT", command="VEH_SPEED", enable="SPEED_VALID"))
    _write_config(w / "same_message.yaml", lambda d: d["outputs"].update(
        brake={"message": "THROTTLE_CMD", "command": "THROTTLE_PEDAL_CMD", "enable": "THROTTLE_ENABLE"}))
    dbc = REFERENCE_DBC.read_text(encoding="cp1252").replace("BO_ 257 GEAR_RPT", "BO_ 256 GEAR_RPT")
    (w / "dupid.dbc").write_text(dbc, encoding="cp1252")
    _write_config(w / "dupid.yaml", lambda d: d.update(dbc=str(w / "dupid.dbc")))
    _write_config(w / "calib_binary.yaml", lambda d: d.update(calibration=str(w / "binary.csv")))
    shutil.copy(REFERENCE_CONFIG.parent / "calibration_reference.csv", w / "denied.csv")
    _write_config(w / "calib_denied.yaml", lambda d: d.update(calibration=str(w / "denied.csv")))
    _scenario(w / "soon.yaml", driver=[{"start": "soon", "end": 2.0, "brake_pct": 30}])
    _scenario(w / "lots.yaml", vehicle={"params": {"params": {"mass_kg": "lots"}}})
    _scenario(w / "byte99.yaml", faults=[{"kind": "corrupt", "message": "VEHICLE_SPEED_RPT", "byte_index": 99}])
    _scenario(w / "inf.yaml")
    (w / "inf.yaml").write_text((w / "inf.yaml").read_text().replace("duration: 2.0", "duration: .inf"))
    _scenario(w / "dup_scenario.yaml")
    (w / "dup_scenario.yaml").write_text((w / "dup_scenario.yaml").read_text() + "duration: 3.0\n")
    (w / "dup_params.yaml").write_text("calibration_fit:\n  delay_s: 0.1\n  delay_s: 0.2\n")
    # a small calibration drive that fits (for the full disk during --report)
    from dbw_bridge.sim.calibration_drive import DriveProgramme, run_calibration_drive

    programme = DriveProgramme(speeds_mps=(5.0, 11.0), commands_pct=(10.0, -10.0, 20.0, -20.0),
                               hold_s=3.0, settle_s=1.0)
    run_calibration_drive(w / "drive.log", seed=7, programme=programme)
    return w


# --------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class Case:
    """One bad input: ``argv`` (``{w}`` the fixture folder, ``{o}`` the case's output folder, ``{cfg}``
    the reference config) and what must happen."""

    id: str
    argv: str
    names: str  #: the error line must contain this (formatted like argv)
    problem: str = ""  #: ... and this
    code: int = 2
    files: tuple[str, ...] = ()  #: files to create in {o} first (they must survive unchanged)
    dirs: tuple[str, ...] = ()  #: folders to create in {o} first
    deny: str = ""  #: a path whose opening fails with EACCES (formatted like argv)
    fsize: int | None = None  #: RLIMIT_FSIZE during the run: a full disk after this many bytes per file


REPLAY = "replay --config {cfg} --out {o}/r --no-progress"
BUS = "--to-bus --interface virtual --channel issue17"
CAL = "calibrate --config {cfg} --out {o}/table.csv"
BENCH = "bench --out {o}/b --no-report --progress never"
DRIVE = "sim calibrate-drive --out {o}/d --speeds 8 --commands 10 --hold 1 --no-noise"
TUNE = "tune --vehicle {v} --out {{o}}/t --jobs 1 --no-progress"

CASES: tuple[Case, ...] = (
    # ---- check-config: the config file and what it points at
    Case("check-config/missing", "check-config {w}/nope.yaml", "{w}/nope.yaml"),
    Case("check-config/directory", "check-config {w}/logdir.log", "{w}/logdir.log", "directory"),
    Case("check-config/permission", "check-config {w}/denied.yaml", "{w}/denied.yaml", "ermission",
         deny="{w}/denied.yaml"),
    Case("check-config/empty", "check-config {w}/empty.yaml", "{w}/empty.yaml"),
    Case("check-config/binary", "check-config {w}/binary.yaml", "{w}/binary.yaml", "byte"),
    Case("check-config/not-utf8", "check-config {w}/latin1.yaml", "{w}/latin1.yaml", "line 1"),
    Case("check-config/duplicate-key", "check-config {w}/dup.yaml", "{w}/dup.yaml", "cycle_time"),
    Case("check-config/bitrate", "check-config {w}/bitrate.yaml", "bus.bitrate", "-1"),
    Case("check-config/no-inputs", "check-config {w}/no_inputs.yaml", "inputs"),
    Case("check-config/output-on-input", "check-config {w}/throttle_on_input.yaml", "outputs.throttle.message",
         "VEHICLE_SPEED_RPT"),
    Case("check-config/two-outputs-one-message", "check-config {w}/same_message.yaml", "outputs.brake.message",
         "THROTTLE_CMD"),
    Case("check-config/duplicate-frame-id", "check-config {w}/dupid.yaml", "{w}/dupid.dbc", "0x100"),
    Case("check-config/calibration-binary", "check-config {w}/calib_binary.yaml", "{w}/binary.csv"),
    Case("check-config/calibration-permission", "check-config {w}/calib_denied.yaml", "{w}/denied.csv",
         deny="{w}/denied.csv"),
    Case("check-config/dbc-missing", "check-config {cfg} --dbc {w}/nope.dbc", "--dbc"),
    Case("check-config/dbc-binary", "check-config {cfg} --dbc {w}/binary.yaml", "{w}/binary.yaml"),
    # ---- decode: the log, and --out
    Case("decode/missing", "decode {w}/nope.log --config {cfg} --out {o}/x.csv", "{w}/nope.log", "no such file"),
    Case("decode/directory", "decode {w}/logdir.log --config {cfg} --out {o}/x.csv", "{w}/logdir.log", "directory"),
    Case("decode/permission", "decode {w}/denied.log --config {cfg} --out {o}/x.csv", "{w}/denied.log",
         "ermission", deny="{w}/denied.log"),
    Case("decode/empty-blf", "decode {w}/empty.blf --config {cfg} --out {o}/x.csv", "{w}/empty.blf"),
    Case("decode/garbage-blf", "decode {w}/garbage.blf --config {cfg} --out {o}/x.csv", "{w}/garbage.blf"),
    Case("decode/garbage-gz", "decode {w}/garbage.log.gz --config {cfg} --out {o}/x.csv", "{w}/garbage.log.gz"),
    Case("decode/truncated-gz", "decode {w}/cut.log.gz --config {cfg} --out {o}/x.csv", "{w}/cut.log.gz",
         "truncated"),
    Case("decode/truncated-asc", "decode {w}/cut.asc --config {cfg} --out {o}/x.csv", "{w}/cut.asc", "truncated"),
    Case("decode/truncated-trc", "decode {w}/cut.trc --config {cfg} --out {o}/x.csv", "{w}/cut.trc", "truncated"),
    Case("decode/truncated-blf", "decode {w}/cut.blf --config {cfg} --out {o}/x.csv", "{w}/cut.blf", "truncated"),
    Case("decode/time-gap", "decode {w}/wild.log --config {cfg} --out {o}/x.csv", f"{{w}}/wild.log:{ODD_LINE}",
         "--allow-time-gaps"),
    Case("decode/out-is-a-directory", "decode {w}/ref.log --config {cfg} --out {o}/x.csv", "--out", "directory",
         dirs=("x.csv",)),
    Case("decode/out-parent-missing", "decode {w}/ref.log --config {cfg} --out {o}/no/x.csv", "--out"),
    Case("decode/out-empty", "decode {w}/ref.log --config {cfg} --out ''", "--out"),
    Case("decode/out-read-only", "decode {w}/ref.log --config {cfg} --out {o}/ro/x.csv", "{o}/ro",
         "ermission", dirs=("ro",), deny="{o}/ro"),
    Case("decode/full-disk", "decode {w}/ref.log --config {cfg} --out {o}/x.csv", "{o}/x.csv", fsize=0),
    Case("decode/config-binary", "decode {w}/ref.log --config {w}/binary.yaml", "{w}/binary.yaml"),
    # ---- run: flags (the daemon's bus and SIGTERM are tests/runtime's)
    Case("run/stats-interval-nan", "run --config {cfg} --interface virtual --stats-interval nan",
         "--stats-interval"),
    Case("run/bitrate", "run --config {cfg} --interface virtual --bitrate -1", "--bitrate"),
    Case("run/config-missing", "run --config {w}/nope.yaml --interface virtual", "{w}/nope.yaml"),
    Case("run/config-duplicate-key", "run --config {w}/dup.yaml --interface virtual", "{w}/dup.yaml"),
    # ---- replay: logs, flags, numbers, outputs
    Case("replay/missing", REPLAY + " {w}/nope.log", "{w}/nope.log", "no such file"),
    Case("replay/directory", REPLAY + " {w}/logdir.log", "{w}/logdir.log", "directory"),
    Case("replay/permission", REPLAY + " {w}/denied.log", "{w}/denied.log", "ermission", deny="{w}/denied.log"),
    Case("replay/missing-second-log", REPLAY + " {w}/ref.log {w}/nope.log", "{w}/nope.log"),
    Case("replay/garbage-blf", REPLAY + " {w}/garbage.blf", "{w}/garbage.blf"),
    Case("replay/truncated-gz", REPLAY + " {w}/cut.log.gz", "{w}/cut.log.gz", "truncated"),
    Case("replay/truncated-asc", REPLAY + " {w}/cut.asc", "{w}/cut.asc", "truncated"),
    Case("replay/time-gap", REPLAY + " {w}/wild.log", f"{{w}}/wild.log:{ODD_LINE}", "--allow-time-gaps"),
    Case("replay/start-after-end", REPLAY + " {w}/ref.log --start 1002 --end 1001", "--start"),
    Case("replay/start-nan", REPLAY + " {w}/ref.log --start nan", "--start"),
    Case("replay/tolerance", REPLAY + " {w}/ref.log --compare --tolerance -1", "--tolerance"),
    Case("replay/tx-channel", REPLAY + " {w}/ref.log --tx-channel 'a b'", "--tx-channel"),
    Case("replay/no-inputs", "replay {w}/ref.log --config {w}/no_inputs.yaml --out {o}/r", "inputs"),
    Case("replay/config-not-utf8", "replay {w}/ref.log --config {w}/latin1.yaml --out {o}/r", "{w}/latin1.yaml"),
    Case("replay/out-is-a-file", REPLAY + " {w}/ref.log", "--out", "not a directory", files=("r",)),
    Case("replay/out-under-a-file", "replay {w}/ref.log --config {cfg} --out {o}/f/r", "--out", files=("f",)),
    Case("replay/out-empty", "replay {w}/ref.log --config {cfg} --out ''", "--out"),
    Case("replay/out-read-only", "replay {w}/ref.log --config {cfg} --out {o}/ro/r", "{o}/ro", "ermission",
         dirs=("ro",), deny="{o}/ro"),
    Case("replay/full-disk", REPLAY + " {w}/ref.log", "{o}/r", fsize=0),
    Case("replay/to-bus-missing", "replay {w}/nope.log " + BUS, "{w}/nope.log"),
    Case("replay/to-bus-rate-negative", "replay {w}/ref.log --rate -1 " + BUS, "--rate"),
    Case("replay/to-bus-rate-zero", "replay {w}/ref.log --rate 0 " + BUS, "--rate"),
    Case("replay/to-bus-rate-nan", "replay {w}/ref.log --rate nan " + BUS, "--rate"),
    Case("replay/to-bus-only-ids", "replay {w}/ref.log --only-ids 800 " + BUS, "--only-ids", "0x800"),
    Case("replay/to-bus-and-decode-only", "replay {w}/ref.log --decode-only " + BUS, "--to-bus", "--decode-only"),
    Case("replay/to-bus-and-compare", "replay {w}/ref.log --compare " + BUS, "--to-bus", "--compare"),
    Case("replay/to-bus-interface", "replay {w}/ref.log --to-bus --interface nosuchbus --channel x", "--interface"),
    Case("replay/bus-flag-offline", REPLAY + " {w}/ref.log --rate 2", "--rate", "--to-bus"),
    # ---- calibrate
    Case("calibrate/missing", CAL + " {w}/nope.log", "{w}/nope.log", "no such file"),
    Case("calibrate/directory", CAL + " {w}/logdir.log", "{w}/logdir.log", "directory"),
    Case("calibrate/permission", CAL + " {w}/denied.log", "{w}/denied.log", "ermission", deny="{w}/denied.log"),
    Case("calibrate/empty-blf", CAL + " {w}/empty.blf", "{w}/empty.blf"),
    Case("calibrate/truncated-blf", CAL + " {w}/cut.blf", "{w}/cut.blf", "truncated"),
    Case("calibrate/time-gap", CAL + " {w}/wild.log", f"{{w}}/wild.log:{ODD_LINE}", "--allow-time-gaps"),
    Case("calibrate/out-is-a-directory", CAL + " {w}/drive.log", "--out", "directory", dirs=("table.csv",)),
    Case("calibrate/out-parent-missing", "calibrate {w}/drive.log --config {cfg} --out {o}/no/t.csv", "--out"),
    Case("calibrate/out-empty", "calibrate {w}/drive.log --config {cfg} --out ''", "--out"),
    Case("calibrate/report-is-a-file", CAL + " {w}/drive.log --report {o}/rep", "--report", files=("rep",)),
    Case("calibrate/params-binary", CAL + " {w}/drive.log --params {w}/binary.yaml", "{w}/binary.yaml"),
    Case("calibrate/params-duplicate-key", CAL + " {w}/drive.log --params {w}/dup_params.yaml",
         "{w}/dup_params.yaml", "delay_s"),
    Case("calibrate/delay-nan", CAL + " {w}/drive.log --delay nan", "--delay"),
    Case("calibrate/full-disk-in-report", CAL + " {w}/drive.log --report {o}/rep", "{o}/", fsize=20_000),
    # ---- bench
    Case("bench/duration-inf", BENCH + " --duration inf", "--duration"),
    Case("bench/duration-nan", BENCH + " --duration nan", "--duration"),
    Case("bench/duration-negative", BENCH + " --duration -1", "--duration"),
    Case("bench/scenario-missing", BENCH + " --scenario {w}/nope.yaml", "{w}/nope.yaml"),
    Case("bench/scenario-binary", BENCH + " --scenario {w}/binary.yaml", "{w}/binary.yaml"),
    Case("bench/scenario-duplicate-key", BENCH + " --scenario {w}/dup_scenario.yaml", "{w}/dup_scenario.yaml",
         "duration"),
    Case("bench/scenario-duration-inf", BENCH + " --scenario {w}/inf.yaml", "duration"),
    Case("bench/scenario-start-soon", BENCH + " --scenario {w}/soon.yaml", "driver[0].start", "number"),
    Case("bench/scenario-vehicle-lots", BENCH + " --scenario {w}/lots.yaml", "mass_kg", "number"),
    Case("bench/scenario-byte-index", BENCH + " --scenario {w}/byte99.yaml", "faults[0].byte_index", "8"),
    Case("bench/cycle-missing", BENCH + " --cycle {w}/nope.csv", "{w}/nope.csv"),
    Case("bench/out-is-a-file", BENCH, "--out", files=("b",)),
    Case("bench/out-empty", "bench --out '' --no-report", "--out"),
    Case("bench/full-disk", BENCH + " --duration 2", "{o}/b", fsize=0),
    # ---- sim
    Case("sim/interface", "sim --interface nosuchbus --duration 1", "--interface", "nosuchbus"),
    Case("sim/duration-nan", "sim --interface virtual --duration nan", "--duration"),
    Case("sim/duration-inf", "sim --interface virtual --duration inf", "--duration"),
    Case("sim/scenario-binary", "sim --interface virtual --scenario {w}/binary.yaml", "{w}/binary.yaml"),
    Case("sim/bitrate", "sim --interface virtual --bitrate -5 --duration 1", "--bitrate"),
    # ---- sim calibrate-drive
    Case("calibrate-drive/hold-inf", "sim calibrate-drive --out {o}/d --hold inf", "--hold"),
    Case("calibrate-drive/grade-nan", "sim calibrate-drive --out {o}/d --grade nan", "--grade"),
    Case("calibrate-drive/speeds", "sim calibrate-drive --out {o}/d --speeds 8,nan", "--speeds"),
    Case("calibrate-drive/out-is-a-file", DRIVE, "--out", files=("d",)),
    Case("calibrate-drive/out-empty", "sim calibrate-drive --out '' --quick", "--out"),
    Case("calibrate-drive/full-disk", DRIVE, "{o}/d", fsize=0),
    # ---- tune: the twin, the base config, the search's flags, --out
    Case("tune/twin-missing", TUNE.format(v="{w}/nope.yaml"), "{w}/nope.yaml", "no such vehicle file"),
    Case("tune/twin-binary", TUNE.format(v="{w}/binary.yaml"), "{w}/binary.yaml"),
    Case("tune/twin-empty", TUNE.format(v="{w}/empty.yaml"), "{w}/empty.yaml", "vehicle"),
    Case("tune/config-bitrate", TUNE.format(v="slow_actuators") + " --config {w}/bitrate.yaml", "bus.bitrate"),
    Case("tune/jobs-zero", TUNE.format(v="slow_actuators").replace("--jobs 1", "--jobs 0"), "--jobs"),
    Case("tune/keys-unknown", TUNE.format(v="slow_actuators") + " --keys max_jerkk", "--keys", "max_jerkk"),
    Case("tune/params-duplicate-key", TUNE.format(v="slow_actuators") + " --params {w}/dup_params.yaml",
         "{w}/dup_params.yaml"),
    Case("tune/out-is-a-file", TUNE.format(v="slow_actuators"), "--out", files=("t",)),
    # ---- the parser itself
    Case("parser/unknown-flag", "replay {w}/ref.log --bogus", "--bogus"),
    Case("parser/no-command", "", "COMMAND"),
)

SUBCOMMANDS = ("check-config", "decode", "run", "replay", "calibrate", "bench", "sim", "calibrate-drive", "tune")


# --------------------------------------------------------------------------- running one case


def _tree(root: Path) -> dict[str, bytes | None]:
    """Every file (with its content) and folder under ``root``."""
    result: dict[str, bytes | None] = {}
    for path in sorted(root.rglob("*")):
        rel = str(path.relative_to(root))
        result[rel] = None if path.is_dir() else path.read_bytes()
    return result


@contextlib.contextmanager
def _denied(prefix: str, monkeypatch) -> Iterator[None]:
    """Opening ``prefix`` or anything under it fails with EACCES: ``chmod`` as a user, a patched open as root."""
    if not prefix:
        yield
        return
    path = Path(prefix)
    if not AS_ROOT:
        mode = path.stat().st_mode
        path.chmod(0o500 if path.is_dir() else 0o000)
        try:
            yield
        finally:
            path.chmod(mode)
        return

    def refuse(target) -> None:
        text = os.fsdecode(target) if isinstance(target, (str, bytes, os.PathLike)) else ""
        if text == prefix or text.startswith(prefix + os.sep):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), text)

    real_open, real_os_open, real_mkdir = io.open, os.open, os.mkdir

    def fake_open(file, *args, **kwargs):
        refuse(file)
        return real_open(file, *args, **kwargs)

    def fake_os_open(file, *args, **kwargs):
        refuse(file)
        return real_os_open(file, *args, **kwargs)

    def fake_mkdir(target, *args, **kwargs):
        refuse(target)
        return real_mkdir(target, *args, **kwargs)

    monkeypatch.setattr("builtins.open", fake_open)
    monkeypatch.setattr(io, "open", fake_open)
    monkeypatch.setattr(os, "open", fake_os_open)
    monkeypatch.setattr(os, "mkdir", fake_mkdir)
    try:
        yield
    finally:
        monkeypatch.undo()


@contextlib.contextmanager
def _file_size_limit(limit: int | None) -> Iterator[None]:
    """A full disk for this process: writing a file beyond ``limit`` bytes fails with EFBIG."""
    if limit is None:
        yield
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


@contextlib.contextmanager
def _deadline(seconds: float) -> Iterator[None]:
    """A hang fails the case instead of blocking the suite."""

    def expired(signum, frame):
        raise TimeoutError(f"no result after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture
def _restore_process_state():
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    handlers_before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    root.handlers[:] = handlers
    root.setLevel(level)
    for s, h in handlers_before.items():
        signal.signal(s, h)


def _error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if not LOG_RECORD.match(line)]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case: Case, world: Path, tmp_path: Path, capsys, monkeypatch, _restore_process_state):
    out = tmp_path / "out"
    out.mkdir()
    for name in case.dirs:
        (out / name).mkdir()
    for name in case.files:
        (out / name).write_text("keep me\n")

    def fmt(text: str) -> str:
        return text.format(w=world, o=out, cfg=REFERENCE_CONFIG)

    argv = shlex.split(fmt(case.argv))
    before_out, before_world = _tree(out), _tree(world)
    monkeypatch.chdir(tmp_path)
    with _denied(fmt(case.deny), monkeypatch), _file_size_limit(case.fsize), _deadline(60.0):
        code = cli.main(argv)
    err = capsys.readouterr().err
    lines = _error_lines(err)
    assert code == case.code, err
    assert "Traceback" not in err, err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert fmt(case.names) in lines[0], lines[0]
    assert fmt(case.problem) in lines[0], lines[0]
    assert _tree(out) == before_out, "outputs left behind or changed"
    assert _tree(world) == before_world, "the inputs changed"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"], "something written into the working folder"


def test_every_subcommand_has_bad_input_cases():
    covered = {c.id.split("/")[0] for c in CASES}
    assert set(SUBCOMMANDS) <= covered
    for name in SUBCOMMANDS:
        kinds = {c.id.split("/", 1)[1] for c in CASES if c.id.startswith(name + "/")}
        assert len(kinds) >= 4, (name, kinds)


# --------------------------------------------------------------------------- the rules behind the errors


def _main(argv: list[str]) -> int:
    return cli.main([str(a) for a in argv])


def test_backwards_time_is_clamped_reported_and_changes_nothing_else(world, tmp_path, capsys,
                                                                     _restore_process_state):
    """One frame 100 s early (back.log) is replayed at the previous frame's time: the drive is the
    drive without it, not a speed timeout; the count and the first line are reported."""
    assert _main(["replay", world / "ref.log", "--config", REFERENCE_CONFIG, "--out", tmp_path / "a",
                  "--no-progress"]) == 0
    assert _main(["replay", world / "back.log", "--config", REFERENCE_CONFIG, "--out", tmp_path / "b",
                  "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert f"{world / 'back.log'}: 1 frame(s) earlier than the frame before (first at {world / 'back.log'}:{ODD_LINE})" \
        in out
    import json

    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    report = b["time"]["logs"][str(world / "back.log")]
    assert report["backwards"] == 1 and report["first"] == f"{world / 'back.log'}:{ODD_LINE}"
    assert report["max_step_back_s"] == pytest.approx(100.0, abs=0.01)  # from the frame before it that replay reads
    assert a["time"]["logs"][str(world / "ref.log")]["backwards"] == 0
    assert b["transitions"] == a["transitions"] and b["final_state"] == a["final_state"]
    assert b["timeouts"] == a["timeouts"]
    # decode shows the frame at the time it was used
    assert _main(["decode", world / "back.log", "--config", REFERENCE_CONFIG, "--out", tmp_path / "d.csv"]) == 0
    stamps = [float(line.split(",", 1)[0]) for line in (tmp_path / "d.csv").read_text().splitlines()[1:]]
    assert stamps == sorted(stamps)


def _shifted_copy(src: Path, dst: Path, after_line: int, shift: float) -> None:
    """``src`` with every line after ``after_line`` moved ``shift`` seconds later."""
    lines = src.read_text().splitlines(keepends=True)
    for i in range(after_line, len(lines)):
        stamp, rest = lines[i].split(")", 1)
        lines[i] = f"({float(stamp[1:]) + shift:.6f}){rest}"
    dst.write_text("".join(lines))


def test_a_long_silence_runs_a_bounded_number_of_cycles_on_the_same_grid(world, tmp_path, capsys,
                                                                         _restore_process_state):
    import json

    from dbw_bridge.replay import MAX_SILENCE_S

    log = tmp_path / "pause.log"
    _shifted_copy(world / "ref.log", log, 700, 5000.0)  # 5000 s of silence: < a day, so no error
    assert _main(["replay", log, "--config", REFERENCE_CONFIG, "--out", tmp_path / "r", "--no-progress"]) == 0
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["time"]["silences_skipped"] == 1
    assert summary["cycles"] <= 3.0 / 0.01 + MAX_SILENCE_S / 0.01 + 10  # not 500,000 cycles of silence
    times = [float(line.split(",", 1)[0]) for line in (tmp_path / "r" / "signals.csv").read_text().splitlines()[1:]]
    t0 = summary["log_time"]["first"]
    assert all(abs((t - t0) / 0.01 - round((t - t0) / 0.01)) < 1e-3 for t in times)  # one grid throughout
    assert max(b - a for a, b in zip(times, times[1:])) > 4000  # the silence's remaining cycles skipped
    assert summary["log_time"]["last"] > 5000


def test_allow_time_gaps_accepts_the_gap_and_stays_bounded(world, tmp_path, capsys, _restore_process_state):
    import json

    log = tmp_path / "two_days.log"
    _shifted_copy(world / "ref.log", log, 700, 2 * 86400.0)
    assert _main(["replay", log, "--config", REFERENCE_CONFIG, "--out", tmp_path / "no", "--no-progress"]) == 2
    assert f"{log}:701: time jumps" in capsys.readouterr().err
    assert _main(["replay", log, "--config", REFERENCE_CONFIG, "--out", tmp_path / "r", "--no-progress",
                  "--allow-time-gaps"]) == 0
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["time"]["silences_skipped"] == 1 and summary["cycles"] < 7000


def test_calibrate_across_a_two_day_gap_allocates_by_data_not_by_time(world, tmp_path, capsys,
                                                                      _restore_process_state):
    """The fit of a drive split by two days of silence: as fast as the drive itself (no 17M-sample grid)."""
    log = tmp_path / "split_drive.log"
    lines = (world / "drive.log").read_text().count("\n")
    _shifted_copy(world / "drive.log", log, lines // 2, 2 * 86400.0)
    argv = ["calibrate", log, "--config", REFERENCE_CONFIG, "--out", tmp_path / "t.csv"]
    assert _main(argv) == 2
    assert "--allow-time-gaps" in capsys.readouterr().err
    started = time.process_time()
    assert _main(argv + ["--allow-time-gaps"]) == 0
    assert time.process_time() - started < 30  # a grid over the gap would need 8.6 million samples per series
    assert (tmp_path / "t.csv").read_text().startswith("speed_mps,accel_mps2,command_pct\n")


def test_a_cut_last_frame_is_a_counted_bad_line_with_skip_bad_lines(world, tmp_path, capsys, _restore_process_state):
    import json

    assert _main(["replay", world / "cut.asc", "--config", REFERENCE_CONFIG, "--out", tmp_path / "r",
                  "--no-progress", "--skip-bad-lines"]) == 0
    assert "truncated: line" in capsys.readouterr().err
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["frames"]["bad_lines_skipped"] == 1


def test_a_failing_report_write_leaves_the_old_report_set_and_table_untouched(world, tmp_path, capsys,
                                                                             _restore_process_state):
    """--report into a folder holding an earlier report: a full disk halfway keeps the earlier set whole."""
    rep, table = tmp_path / "rep", tmp_path / "t.csv"
    argv = ["calibrate", world / "drive.log", "--config", REFERENCE_CONFIG, "--out", table, "--report", rep]
    assert _main(argv) == 0
    before = _tree(tmp_path)
    with _file_size_limit(20_000):
        assert _main(argv) == 2
    assert _tree(tmp_path) == before


def test_outputs_of_an_earlier_run_are_replaced_as_a_set(world, tmp_path, capsys, _restore_process_state):
    out = tmp_path / "r"
    assert _main(["replay", world / "ref.log", "--config", REFERENCE_CONFIG, "--out", out, "--no-progress"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["commands.log", "signals.csv", "summary.json"]
    assert _main(["replay", world / "ref.log", "--config", REFERENCE_CONFIG, "--out", out, "--no-progress",
                  "--decode-only"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["signals.csv", "summary.json"]  # commands.log is stale


def test_readme_lists_every_exit_code():
    text = (REPO / "README.md").read_text()
    paragraph = text[text.index("`python -m dbw_bridge` is the same command."):]
    paragraph = paragraph[:paragraph.index("\n\n")]
    for code, meaning in cli.EXIT_CODES.items():
        assert f"{code} {meaning}" in " ".join(paragraph.split()), (code, meaning)


# --------------------------------------------------------------------------- real processes: signals and pipes

#: One invocation per subcommand that runs for a while (a signal at start-up interrupts its imports).
STARTUP = {
    "check-config": "check-config {cfg}",
    "decode": "decode {w}/ref.log --config {cfg}",
    "run": "run --config {cfg} --interface virtual --status never",
    "replay": "replay {w}/ref.log --config {cfg} --out {o}/r --no-progress",
    "calibrate": "calibrate {w}/drive.log --config {cfg} --out {o}/t.csv",
    "bench": "bench --out {o}/b --no-report --progress never",
    "sim": "sim --interface virtual --duration 5",
    "calibrate-drive": "sim calibrate-drive --quick --out {o}/d",
    "tune": "tune --vehicle slow_actuators --out {o}/d --jobs 1 --no-progress",
}

#: Long runs interrupted mid-way, and the temporary file whose appearance means "mid-way".
MIDRUN = {
    "replay": ("replay {big} --config {cfg} --out {o}/r --no-progress", ".commands.log.*.tmp"),
    "decode": ("decode {big} --config {cfg} --out {o}/x.csv", ".x.csv.*.tmp"),
    "bench": ("bench --out {o}/b --no-report --progress never --duration 900", ".bus.log.*.tmp"),
    "calibrate-drive": ("sim calibrate-drive --quick --out {o}/d", ".bus.log.*.tmp"),
}


def _spawn(command: str, cwd: Path, **fmt) -> subprocess.Popen:
    argv = [sys.executable, "-m", "dbw_bridge", *shlex.split(command.format(cfg=REFERENCE_CONFIG, **fmt))]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(argv, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _handlers_installed(pid: int) -> bool:
    """Whether the process catches SIGTERM yet (``cli.main`` installs that before its heavy imports)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = int(next(line for line in status.splitlines() if line.startswith("SigCgt:")).split()[1], 16)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def _wait_for(predicate, timeout: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.002)
    return False


def _leftovers(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*.tmp"))


@pytest.fixture(scope="module")
def big_log(world) -> Path:
    path = world.parent / "big.log"
    gen.generate_reference_log(path, 60.0, start=1000.0)
    return path


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc to see when the handlers are in")
def test_signals_at_start_up_and_mid_run(world, big_log, tmp_path):
    """SIGINT and SIGTERM, sent to real processes once the handlers are in (during the imports) and
    once the outputs are being written: exit 130 / 143, one line, no traceback, nothing left behind."""
    runs = []
    for name, command in STARTUP.items():
        for sig in (signal.SIGINT, signal.SIGTERM):
            out = tmp_path / f"start-{name}-{sig.name}"
            out.mkdir()
            runs.append(("start-up", name, sig, out, _spawn(command, out, w=world, o=out), None))
    for name, (command, marker) in MIDRUN.items():
        for sig in (signal.SIGINT, signal.SIGTERM):
            out = tmp_path / f"mid-{name}-{sig.name}"
            out.mkdir()
            runs.append(("mid-run", name, sig, out, _spawn(command, out, w=world, o=out, big=big_log), marker))
    problems = []

    def ready(out: Path, proc: subprocess.Popen, marker: str | None) -> bool:
        if marker is None:
            return _handlers_installed(proc.pid)
        return bool(list(out.rglob(marker)))

    pending, signalled = list(runs), []
    deadline = time.monotonic() + 120.0
    while pending and time.monotonic() < deadline:  # every process watched at once: signal at the moment
        for run in list(pending):
            when, name, sig, out, proc, marker = run
            if proc.poll() is not None:
                problems.append(f"{when} {name} {sig.name}: ended (exit {proc.returncode}) before the signal")
                pending.remove(run)
            elif ready(out, proc, marker):
                proc.send_signal(sig)
                signalled.append(run)
                pending.remove(run)
        time.sleep(0.002)
    for when, name, sig, out, proc, marker in pending:
        problems.append(f"{when} {name} {sig.name}: never got to the point of the signal")
        proc.kill()
        proc.wait()
    for when, name, sig, out, proc, marker in signalled:
        try:
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
            problems.append(f"{when} {name} {sig.name}: still running 60 s after the signal")
            continue
        text = err.decode(errors="replace")
        lines = _error_lines(text)
        expected = 128 + sig
        stops_cleanly = name in ("run", "sim") and proc.returncode == 0  # their own handlers: a clean stop
        if proc.returncode != expected and not stops_cleanly:
            problems.append(f"{when} {name} {sig.name}: exit {proc.returncode}, expected {expected}: {text[-300:]}")
        if "Traceback" in text or len(lines) > 1:
            problems.append(f"{when} {name} {sig.name}: stderr {lines[-5:]}")
        if _leftovers(out):
            problems.append(f"{when} {name} {sig.name}: left {_leftovers(out)}")
        for folder in ("b", "d"):
            if (out / folder).exists():
                problems.append(f"{when} {name} {sig.name}: {folder}/ exists after the interrupt")
        summary = out / "r" / "summary.json"
        if summary.exists() and '"partial": true' not in summary.read_text():
            problems.append(f"{when} {name} {sig.name}: an interrupted replay's summary is not marked partial")
    assert problems == []


@pytest.mark.parametrize("command", ["check-config {cfg}", "decode {w}/ref.log --config {cfg}"])
def test_a_closed_stdout_ends_quietly(world, tmp_path, command):
    """``dbw-bridge check-config x.yaml | head -1``: the reader has gone; no traceback, exit 141."""
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the first write
    argv = [sys.executable, "-m", "dbw_bridge", *shlex.split(command.format(cfg=REFERENCE_CONFIG, w=world))]
    try:
        proc = subprocess.run(argv, stdout=write_end, stderr=subprocess.PIPE, timeout=120,
                              env={**os.environ, "PYTHONPATH": str(REPO)})
    finally:
        os.close(write_end)
    err = proc.stderr.decode(errors="replace")
    assert proc.returncode == cli.EXIT_BROKEN_PIPE, err
    assert _error_lines(err) == [], err


def test_an_unexpected_error_is_one_line_exit_1_and_debug_shows_it(monkeypatch, capsys, _restore_process_state):
    import dbw_bridge.cli.check_config as check_config

    def broken(args):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(check_config, "_run", broken)
    assert cli.main(["check-config", str(REFERENCE_CONFIG)]) == 1
    lines = _error_lines(capsys.readouterr().err)
    assert lines == ["error: internal error: ZeroDivisionError: a bug (run with --debug for the traceback)"]
    with pytest.raises(ZeroDivisionError):
        cli.main(["--debug", "check-config", str(REFERENCE_CONFIG)])


def test_an_os_error_no_layer_named_still_names_its_file(monkeypatch, capsys, _restore_process_state):
    import dbw_bridge.cli.check_config as check_config

    def unreadable(args):
        raise PermissionError(errno.EACCES, "Permission denied", "/some/where.yaml")

    monkeypatch.setattr(check_config, "_run", unreadable)
    assert cli.main(["check-config", str(REFERENCE_CONFIG)]) == 2
    assert _error_lines(capsys.readouterr().err) == ["error: /some/where.yaml: permission denied"]
