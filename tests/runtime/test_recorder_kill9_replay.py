"""A flight recorder killed (kill -9) between or inside its two writes, closed by the next start, then
``dbw-bridge replay DIR``: the recorded commands come back byte for byte, and the frames the log has past
the sidecar's last record are accounted for, not replayed as if their cycles were known.

The kill is simulated deterministically, in simulated time: the writer's write of one flush is cut where a
SIGKILL would cut it (after the log's write, inside the log's write, inside the sidecar's write), the
process is then "gone" (nothing more is written, its files are let go), the drive goes on without it. The
oracle is what the drive's own core returned (``recording_drive.simulated_drive``), cut at the cycles whose
sidecar lines were whole on disk at the kill, as counted at the write (docs/daemon.md, "Flushes").
"""

from __future__ import annotations

import gzip
import json
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from paths import REFERENCE_CONFIG
from recording_drive import WALL_OFFSET_US, simulated_drive

import dbw_bridge.runtime.recorder as recorder_module
from dbw_bridge.canlog import CandumpReader, Frame, format_frame_token
from dbw_bridge.cli import main
from dbw_bridge.config import BridgeConfig, load_config
from dbw_bridge.record_conf import RecordConf
from dbw_bridge.recording import FRAME, list_segments
from dbw_bridge.recording_replay import replay_recording
from dbw_bridge.runtime.recorder import RecordWriter, header_meta

#: the sidecar write of this flush (counted after the header's) is where the process dies: about cycle 250,
#: the bus error of the drive (cycles 250-262), so the unrecorded tail holds a bus error and not_sent calls
KILLED_FLUSH = 5
WHERE = ["between the writes", "inside the log write", "inside the sidecar write"]


class Killed(BaseException):
    """The SIGKILL: nothing after it runs in the recorder."""


@dataclass
class Crash:
    """What the drive gave the recorder and how much of it was whole on disk at the kill."""

    stem: str = ""
    frames_per_cycle: list[int] = field(default_factory=list)  # per cycle submitted, the frames it fed
    recorded_cycles: int = 0  # cycles whose sidecar lines were whole on disk at the kill
    tail_frames: int = 0  # whole log lines past those cycles' frames (the log ahead of the sidecar)
    outputs: list = field(default_factory=list)  # what the drive's core returned, per cycle


@pytest.fixture(scope="module")
def config() -> BridgeConfig:
    return load_config(REFERENCE_CONFIG)


def crashed_recording(config: BridgeConfig, directory: Path, where: str, monkeypatch,
                      conf: RecordConf = RecordConf(flush_interval=0.5), killed_flush: int = KILLED_FLUSH) -> Crash:
    """Record the simulated drive; at the sidecar write of flush ``killed_flush`` the recorder dies ``where``."""
    crash = Crash()
    writer = RecordWriter(conf, directory, header_meta(config, config.bus), wall_offset_us=lambda: WALL_OFFSET_US)
    writer.start()
    real_write = recorder_module._write_all
    flushes = 0
    dead = False
    on_disk = 0  # cycles whose sidecar lines are on disk

    def write_all(fd: int, data: bytes) -> None:
        nonlocal flushes, on_disk
        if fd == writer._calls_fd and data.startswith(b"H "):  # a segment's header: not a flush of cycles
            real_write(fd, data)
            return
        killing = flushes + 1 == killed_flush
        if fd == writer._log_fd:
            if killing and where == "inside the log write":
                cut = data.index(b"\n", len(data) // 2) - 5  # in the middle of a line
                real_write(fd, data[:cut])
                crash.tail_frames = data[:cut].count(b"\n")
                crash.recorded_cycles = on_disk
                raise Killed
            real_write(fd, data)
            if killing:
                crash.tail_frames = data.count(b"\n")
            return
        assert fd == writer._calls_fd
        flushes += 1
        if not killing:
            real_write(fd, data)
            # a rotation's closing flush (it ends in the trailer) comes before the cycle that rotates is buffered
            on_disk = len(crash.frames_per_cycle) - (1 if data.rsplit(b"\n", 2)[-2].startswith(b"C ") else 0)
            return
        if where == "inside the sidecar write":  # three cycles' lines whole, then half a line
            lines = data.splitlines(keepends=True)
            steps = [i for i, line in enumerate(lines) if line.startswith(b"S ")]
            whole = b"".join(lines[:steps[2] + 1])
            real_write(fd, whole + lines[steps[2] + 1][:7])
            on_disk += 3
            cycle_frames = crash.frames_per_cycle
            crash.tail_frames -= sum(cycle_frames[on_disk - 3:on_disk])  # those three cycles' frames are claimed
        crash.recorded_cycles = on_disk
        raise Killed

    def submit(calls, sent: int) -> None:
        nonlocal dead
        if dead:
            return
        crash.frames_per_cycle.append(sum(1 for call in calls if call[0] is FRAME))
        try:
            writer.write_cycle(calls, sent)
        except Killed:
            dead = True
            crash.stem = writer.stem
            writer.abandon()  # the kernel closes a killed process's files; nothing more is written

    monkeypatch.setattr(recorder_module, "_write_all", write_all)
    drive = simulated_drive(config, submit, cycles=600)
    monkeypatch.setattr(recorder_module, "_write_all", real_write)
    assert dead and crash.recorded_cycles > 100 and crash.tail_frames > 0
    crash.outputs = drive.outputs
    return crash


def tokens(frames) -> list[str]:
    return [format_frame_token(Frame.from_message(m)) for m in frames]


def log_tokens(path: Path) -> list[str]:
    with CandumpReader(path) as log:
        return [format_frame_token(f._replace(channel=None)) for f in log]


def next_start(directory: Path, conf: RecordConf = RecordConf()) -> RecordWriter:
    """The daemon's next start on the folder: it closes the segment the crash left open (and records nothing)."""
    writer = RecordWriter(conf, directory, {"channel": "can0"}, wall_offset_us=lambda: WALL_OFFSET_US)
    writer.start()
    writer.close()
    return writer


def assert_replay_is_the_recorded_prefix(summary: dict, out: Path, crash: Crash) -> None:
    expected = [t for out_frames in crash.outputs[:crash.recorded_cycles] for t in tokens(out_frames)]
    comparison = summary["comparison"]
    assert comparison["identical"] and comparison["frames_different"] == 0 and comparison["first_difference"] is None
    assert comparison["frames"] == len(expected)  # nothing claimed for cycles the sidecar does not have
    assert log_tokens(out / "commands.log") == expected
    assert summary["cycles"] == crash.recorded_cycles
    with open(out / "signals.csv") as f:
        assert sum(1 for _ in f) == 1 + crash.recorded_cycles
    # the core was given the recorded calls and nothing else: the tail is counted, not fed
    assert summary["frames"]["fed"] == sum(crash.frames_per_cycle[:crash.recorded_cycles])
    assert summary["frames"]["after_last_record"] == crash.tail_frames
    [run] = summary["runs"]
    assert run["frames_after_last_record"] == crash.tail_frames
    notes = [c for c in summary["caveats"] if crash.stem in c and "no record" in c]
    assert len(notes) == 1 and f"{crash.tail_frames} frames" in notes[0], summary["caveats"]


@pytest.mark.parametrize("where", WHERE)
def test_a_recovered_segment_replays_its_recorded_commands_and_accounts_for_the_log_ahead(
        config, tmp_path, monkeypatch, where) -> None:
    crash = crashed_recording(config, tmp_path / "rec", where, monkeypatch)
    [segment] = list_segments(tmp_path / "rec")
    assert segment.is_open and segment.stem == crash.stem

    before = replay_recording(tmp_path / "rec", config, tmp_path / "open").summary  # as the crash left it
    assert_replay_is_the_recorded_prefix(before, tmp_path / "open", crash)

    assert next_start(tmp_path / "rec").stats.recovered_segments == 1
    [segment] = list_segments(tmp_path / "rec")
    assert not segment.is_open
    after = replay_recording(tmp_path / "rec", config, tmp_path / "out").summary
    assert_replay_is_the_recorded_prefix(after, tmp_path / "out", crash)
    [run] = after["runs"]
    assert run["recovered_segments"] == [crash.stem] and not run["open_segments"]
    assert any(crash.stem in c and "recovered" in c for c in after["caveats"])
    assert log_tokens(tmp_path / "out" / "commands.log") == log_tokens(tmp_path / "open" / "commands.log")


def test_a_crash_in_a_later_segment_ends_the_run_there_and_the_closed_segments_replay_whole(
        config, tmp_path, monkeypatch) -> None:
    """Rotation every 1 s of core time (a flush every 0.5 s and one at each closing): the kill comes at the
    seventh flush, in the third segment; the next start closes and gzips it."""
    conf = RecordConf(flush_interval=0.5, segment_seconds=1.0)
    crash = crashed_recording(config, tmp_path / "rec", "between the writes", monkeypatch, conf, killed_flush=7)
    next_start(tmp_path / "rec", RecordConf(compress=True))
    segments = list_segments(tmp_path / "rec")
    assert len(segments) == 3 and segments[-1].stem == crash.stem and not segments[-1].is_open
    assert all(p.name.endswith(".gz") for p in segments[-1].paths)
    summary = replay_recording(tmp_path / "rec", config, tmp_path / "out").summary
    assert_replay_is_the_recorded_prefix(summary, tmp_path / "out", crash)
    [run] = summary["runs"]
    assert run["segments"] == [s.stem for s in segments] and run["recovered_segments"] == [crash.stem]
    trailer = json.loads(gzip.decompress(segments[-1].calls.read_bytes()).decode().splitlines()[-1][2:])
    closed_frames = sum(json.loads(s.calls.read_text().splitlines()[-1][2:])["frames"] for s in segments[:2])
    assert trailer["closed"] == "recovered"  # its frames: every line of its log, the tail included
    assert summary["frames"]["fed"] + summary["frames"]["after_last_record"] == closed_frames + trailer["frames"]


def test_the_cli_on_a_recovered_recording_says_what_it_compared_and_what_it_left(
        config, tmp_path, monkeypatch, capsys) -> None:
    crash = crashed_recording(config, tmp_path / "rec", "between the writes", monkeypatch)
    next_start(tmp_path / "rec")
    code = main(["replay", str(tmp_path / "rec"), "--config", str(REFERENCE_CONFIG), "--out", str(tmp_path / "out"),
                 "--compare"])
    captured = capsys.readouterr()
    assert code == 0, captured  # every recorded command matched; none is claimed for the tail
    assert "Traceback" not in captured.err + captured.out
    assert "identical: the" in captured.out and "DIFFERENT" not in captured.out
    notes = [line for line in captured.out.splitlines() if line.startswith("  note:") and crash.stem in line]
    assert any("recovered" in line for line in notes) and any(f"{crash.tail_frames} frames" in line for line in notes)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert_replay_is_the_recorded_prefix(summary, tmp_path / "out", crash)
    with open(tmp_path / "out" / "differences.csv") as f:
        assert f.read().count("\n") == 1  # the header: no difference claimed for the cycles never recorded


def test_a_log_cut_shorter_than_its_sidecar_ends_the_run_at_the_last_whole_record(config, tmp_path) -> None:
    """The other way round (a power cut syncs neither file in order): the sidecar's last step record refers to
    frames the log lost. That record's frames that are there are a tail too: not given without their step."""
    per_cycle: list[int] = []
    directory = tmp_path / "rec"
    writer = RecordWriter(RecordConf(), directory, header_meta(config, config.bus), wall_offset_us=lambda: WALL_OFFSET_US)
    writer.start()

    def submit(calls, sent: int) -> None:
        per_cycle.append(sum(1 for call in calls if call[0] is FRAME))
        writer.write_cycle(calls, sent)

    drive = simulated_drive(config, submit, cycles=200, bus_down=None)  # 200 steps, then the shutdown's record
    writer.flush()
    stem = writer.stem
    writer.abandon()
    log = directory / f"{stem}.open.log"
    lines = log.read_bytes().splitlines(keepends=True)
    log.write_bytes(b"".join(lines[:-1]))  # the last cycle's last frame never reached the disk
    assert per_cycle[199] >= 2 and per_cycle[200] == 0  # cycle 199 keeps some of its frames; the shutdown has none
    next_start(directory)
    out = tmp_path / "out"
    summary = replay_recording(directory, config, out).summary
    expected = [t for frames in drive.outputs[:199] for t in tokens(frames)]
    assert summary["comparison"]["identical"] and summary["comparison"]["frames"] == len(expected)
    assert log_tokens(out / "commands.log") == expected and summary["cycles"] == 199
    assert summary["frames"]["fed"] == sum(per_cycle[:199])
    assert summary["frames"]["after_last_record"] == per_cycle[199] - 1
    assert any(stem in c and "ended early" in c for c in summary["caveats"])
