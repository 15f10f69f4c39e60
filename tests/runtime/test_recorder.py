"""The flight recorder's writer in simulated time: files, rotation, the size limit, compression,
crash recovery (kill -9 mid-write), failing writes, a full queue. No sleeps, no bus.

The writer is fed cycles as the daemon's :class:`CoreTap` commits them
(``recording_drive.synthetic_cycle``); what it wrote is read back with the
recording reader and, for the candump files, with python-can's own reader.
"""

from __future__ import annotations

import dataclasses
import errno
import gzip
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest
from recording_drive import T0_US, WALL_OFFSET_US, synthetic_cycle

import dbw_bridge.runtime.recorder as recorder_module
from dbw_bridge.canlog import Frame, format_frame_token
from dbw_bridge.errors import RecordError
from dbw_bridge.record_conf import MIB, RecordConf
from dbw_bridge.recording import FRAME, GAP, STEP, SegmentReader, from_us, list_segments
from dbw_bridge.runtime.recorder import Recorder, RecordWriter
from dbw_bridge.safety import DbwState

REPO = Path(__file__).resolve().parents[2]
CONF = RecordConf(segment_seconds=10.0, flush_interval=0.5)


def writer(directory: Path, conf: RecordConf = CONF) -> RecordWriter:
    w = RecordWriter(conf, directory, {"channel": "can0", "cycle_time": 0.01}, wall_offset_us=lambda: WALL_OFFSET_US)
    w.start()
    return w


def write(w: RecordWriter, first: int, count: int, sent: int = 3) -> None:
    for k in range(first, first + count):
        w.write_cycle(synthetic_cycle(k), sent)


def calls_of(directory: Path) -> list[tuple]:
    """Every call of every segment, as comparable tuples: (kind, t, token or tokens)."""
    out = []
    for segment in list_segments(directory):
        for call in SegmentReader(segment):
            if call[0] is FRAME:
                out.append((FRAME, call[1], format_frame_token(Frame.from_message(call[2]))))
            elif call[0] is STEP:
                out.append((STEP, call[1], tuple(call[2]), call[3]))
            else:
                out.append(call)
    return out


def expected_calls(first: int, count: int, sent: int = 3) -> list[tuple]:
    out = []
    for k in range(first, first + count):
        for call in synthetic_cycle(k):
            if call[0] is FRAME:
                out.append((FRAME, call[1], format_frame_token(Frame.from_message(call[2]))))
            else:
                out.append((STEP, call[1], tuple(format_frame_token(Frame.from_message(m)) for m in call[2]), sent))
    return out


def test_a_segment_is_a_plain_candump_log_and_a_sidecar(tmp_path: Path) -> None:
    w = writer(tmp_path)
    write(w, 0, 50)
    w.close()
    [segment] = list_segments(tmp_path)
    start = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime((T0_US - 8000 + WALL_OFFSET_US) // 10**6))
    assert segment.log.name == f"dbw-{start}-000000.log" and segment.calls.suffix == ".calls"
    # python-can (an independent reader) sees exactly the received frames, in order, at wall-clock time
    frames = list(can.LogReader(segment.log))
    assert len(frames) == 200 and {m.arbitration_id for m in frames} == {0x100, 0x101, 0x102, 0x103}
    assert frames[0].timestamp == pytest.approx((T0_US - 8000 + WALL_OFFSET_US) / 1e6, abs=1e-6)
    lines = segment.calls.read_text().splitlines()
    header = json.loads(lines[0][2:])
    assert header["run"] == segment.stem and header["index"] == 0 and header["wall_offset_us"] == WALL_OFFSET_US
    assert lines[1] == f"S {T0_US} 4 3 200#0000000000000000 201#0001000000000001 202#0002000000000002"
    trailer = json.loads(lines[-1][2:])
    assert trailer["closed"] == "stopped" and trailer["cycles"] == 50 and trailer["complete"] is True
    assert calls_of(tmp_path) == expected_calls(0, 50)


def test_times_come_back_exactly_as_the_core_was_given_them(tmp_path: Path) -> None:
    w = writer(tmp_path)
    write(w, 0, 20)
    w.close()
    given = [call[1] for k in range(20) for call in synthetic_cycle(k)]
    back = [call[1] for call in calls_of(tmp_path)]
    assert back == given  # ==, not approx: the 1 us grid survives the log's six decimals and the offset


def test_rotation_by_core_time_keeps_one_run_in_order(tmp_path: Path) -> None:
    w = writer(tmp_path, dataclasses.replace(CONF, segment_seconds=1.0))
    write(w, 0, 350)  # 3.5 s of core time
    w.close()
    segments = list_segments(tmp_path)
    assert len(segments) == 4 and not any(s.is_open for s in segments)
    headers = [json.loads(s.calls.read_text().splitlines()[0][2:]) for s in segments]
    assert [h["index"] for h in headers] == [0, 1, 2, 3] and {h["run"] for h in headers} == {segments[0].stem}
    assert [h["start_us"] for h in headers] == [T0_US - 8000 + 1_000_000 * i for i in range(4)]
    assert calls_of(tmp_path) == expected_calls(0, 350)  # rotation at cycle boundaries: nothing lost or split


def test_rotation_by_size(tmp_path: Path) -> None:
    w = writer(tmp_path, RecordConf(segment_bytes=64 * 1024, segment_seconds=3600.0))
    write(w, 0, 1000)
    w.close()
    segments = list_segments(tmp_path)
    assert len(segments) >= 4
    assert all(s.size() < 64 * 1024 + 1024 for s in segments)  # rotated at the first cycle past the limit
    assert calls_of(tmp_path) == expected_calls(0, 1000)


def test_the_size_limit_deletes_the_oldest_segments_first(tmp_path: Path) -> None:
    conf = RecordConf(segment_bytes=64 * 1024, segment_seconds=3600.0, total_bytes=MIB, flush_interval=10.0)
    w = writer(tmp_path, conf)
    write(w, 0, 8000)  # about 2 MiB
    sizes = sum(s.size() for s in list_segments(tmp_path))
    assert sizes <= conf.total_bytes
    w.close()
    segments = list_segments(tmp_path)
    assert w.stats.deleted_segments > 0 and sum(s.size() for s in segments) <= conf.total_bytes
    seqs = [s.seq for s in segments]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))) and seqs[0] == w.stats.deleted_segments  # the oldest


def test_a_new_run_continues_the_sequence_and_starts_its_own_run(tmp_path: Path) -> None:
    first = writer(tmp_path)
    write(first, 0, 10)
    first.close()
    second = writer(tmp_path)
    write(second, 100, 10)
    second.close()
    a, b = list_segments(tmp_path)
    assert (a.seq, b.seq) == (0, 1)
    assert json.loads(b.calls.read_text().splitlines()[0][2:])["run"] == b.stem


def test_compressed_segments_read_back_the_same(tmp_path: Path) -> None:
    w = writer(tmp_path, dataclasses.replace(CONF, segment_seconds=1.0, compress=True))
    write(w, 0, 250)
    w.close()
    segments = list_segments(tmp_path)
    assert all(p.name.endswith(".gz") for s in segments for p in s.paths)
    assert not list(tmp_path.glob("*.part"))
    with gzip.open(segments[0].log, "rt") as log:  # plain gzip of a plain candump log
        assert log.readline().startswith("(1764999999.992000) can0 100#")
    assert calls_of(tmp_path) == expected_calls(0, 250)


def test_the_open_segment_is_readable_up_to_its_last_flush(tmp_path: Path) -> None:
    w = writer(tmp_path)  # flush every 0.5 s of core time
    write(w, 0, 120)  # flushed at 0.5 s and 1.0 s; 0.19 s buffered
    [segment] = list_segments(tmp_path)
    assert segment.is_open
    reader = SegmentReader(segment)
    calls = list(reader)
    assert reader.torn and reader.trailer is None
    steps = [c for c in calls if c[0] is STEP]
    assert len(steps) == 101  # cycles 0..100: the flush at 1.0 s came after cycle 100
    w.close()


def test_a_torn_last_line_is_not_read_and_is_cut_at_the_next_start(tmp_path: Path) -> None:
    w = writer(tmp_path)
    write(w, 0, 60)
    w.flush()
    stem = w.stem
    log_path, calls_path = tmp_path / f"{stem}.open.log", tmp_path / f"{stem}.open.calls"
    with open(log_path, "ab") as f:  # a power cut in the middle of a line: half a frame
        f.write(b"(1765000001.234567) can0 100#0011")
    with open(calls_path, "ab") as f:
        f.write(b"S 12345")
    w.abandon()  # the process is gone: nothing more is written
    [segment] = list_segments(tmp_path)
    reader = SegmentReader(segment)
    assert calls_of(tmp_path) == expected_calls(0, 60) and reader.header["index"] == 0
    after = writer(tmp_path)  # the next start closes it
    after.close()
    [segment] = list_segments(tmp_path)
    assert not segment.is_open and after.stats.recovered_segments == 1
    assert segment.log.read_bytes().endswith(b"\n") and b"100#0011\n" not in segment.log.read_bytes()
    reader = SegmentReader(segment)
    assert [c for c in calls_of(tmp_path)] == expected_calls(0, 60)
    list(reader)
    assert reader.trailer["closed"] == "recovered" and reader.trailer["cycles"] == 60


CHILD = """
import sys
sys.path[:0] = [{tests!r}, {repo!r}]
from recording_drive import WALL_OFFSET_US, synthetic_cycle
from dbw_bridge.record_conf import RecordConf
from dbw_bridge.runtime.recorder import RecordWriter
w = RecordWriter(RecordConf(flush_interval=0.05, segment_seconds=3600.0), {directory!r}, {{"channel": "can0"}},
                 wall_offset_us=lambda: WALL_OFFSET_US)
w.start()
k = 0
while True:
    w.write_cycle(synthetic_cycle(k), 3)
    if k == 100:
        print("running", flush=True)
    k += 1
"""


def test_kill_9_mid_write_leaves_a_readable_prefix_that_the_next_start_closes(tmp_path: Path) -> None:
    """A real crash: the recorder process is SIGKILLed while it writes; what is on disk is a prefix of what it
    was given, readable, and the next start closes the segment without losing any of it."""
    code = CHILD.format(tests=str(REPO / "tests"), repo=str(REPO), directory=str(tmp_path))
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline() == "running\n"
        deadline = time.monotonic() + 60
        while sum(s.size() for s in list_segments(tmp_path)) < 400_000:  # a few thousand cycles in
            assert child.poll() is None and time.monotonic() < deadline
            time.sleep(0.01)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    [segment] = list_segments(tmp_path)
    assert segment.is_open
    before = calls_of(tmp_path)
    cycles = sum(1 for c in before if c[0] is STEP)
    assert cycles > 1000
    # a prefix, nothing wrong, nothing reordered, up to the last step; the log's lines and the sidecar's go
    # to the kernel in two writes, so a kill between them leaves the log ahead: frames whose steps never
    # reached the sidecar (docs/daemon.md, "After a crash"), each the next frame of what was given
    last = max(i for i, call in enumerate(before) if call[0] is STEP)
    expected = expected_calls(0, cycles + 100)
    assert before[:last + 1] == expected[:last + 1]
    assert before[last + 1:] == [c for c in expected[last + 1:] if c[0] is FRAME][:len(before) - last - 1]
    recovered = writer(tmp_path)
    recovered.close()
    [segment] = list_segments(tmp_path)
    assert not segment.is_open
    assert calls_of(tmp_path) == before  # closing it kept every complete line


def test_a_leftover_half_compressed_segment_is_cleaned_up(tmp_path: Path) -> None:
    w = writer(tmp_path)
    write(w, 0, 20)
    w.close()
    [segment] = list_segments(tmp_path)
    (tmp_path / f"{segment.log.name}.gz.part").write_bytes(b"\x1f\x8b half")  # killed while compressing
    w = writer(tmp_path)
    w.close()
    assert not list(tmp_path.glob("*.part")) and calls_of(tmp_path) == expected_calls(0, 20)


def test_a_folder_that_cannot_be_used_is_a_start_error(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(RecordError, match="rec: cannot record into this folder: not a directory"):
        writer(tmp_path / "file" / "rec")
    first = writer(tmp_path / "rec")
    with pytest.raises(RecordError, match="another recorder uses it"):
        writer(tmp_path / "rec")
    first.close()


# ---------------------------------------------------------------- the thread: failures and a full queue


class Control:
    """Stands in for the daemon's control thread: commits synthetic cycles through a recorder."""

    def __init__(self, recorder: Recorder) -> None:
        self.recorder = recorder
        self.k = 0

    def cycles(self, count: int) -> None:
        for _ in range(count):
            self.recorder.submit(synthetic_cycle(self.k), 3)
            self.k += 1


def wait_for(predicate, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def test_a_full_disk_stops_the_recording_loudly_and_nothing_else(tmp_path: Path, monkeypatch, caplog) -> None:
    written = [0]

    def write(fd: int, data) -> int:
        if written[0] > 50_000:
            raise OSError(errno.ENOSPC, "No space left on device")
        written[0] += len(data)
        return os.write(fd, data)

    monkeypatch.setattr(recorder_module, "_os_write", write)
    recorder = Recorder(RecordConf(flush_interval=0.1), tmp_path, {"channel": "can0"},
                        wall_offset_us=lambda: WALL_OFFSET_US).start()
    control = Control(recorder)
    with caplog.at_level(logging.INFO, logger="dbw_bridge.runtime.recorder"):
        control.cycles(300)  # 3 s of core time: about 70 kB
        assert wait_for(lambda: recorder.failure is not None)
        control.cycles(100)  # the control thread goes on; its cycles are counted, not queued
        recorder.report(1000.0)
        recorder.report(1001.0)  # rate-limited: once a minute
        recorder.close()
    assert "No space left on device" in recorder.failure and recorder.status_text() == "rec FAILED"
    status = recorder.status()
    assert status["state"] == "failed" and status["unrecorded_cycles"] >= 100
    errors = [r for r in caplog.records if r.levelno == logging.ERROR]
    assert errors[0].getMessage().startswith("recording STOPPED: OSError: [Errno 28] No space left on device")
    assert len([r for r in errors if "recording stopped since" in r.getMessage()]) == 1
    # what was written before the failure reads back (a prefix), and the next start closes it
    monkeypatch.setattr(recorder_module, "_os_write", os.write)
    before = calls_of(tmp_path)
    assert before and before == expected_calls(0, 400)[:len(before)]
    writer(tmp_path).close()
    assert all(not s.is_open for s in list_segments(tmp_path)) and calls_of(tmp_path) == before


def test_failing_fsync_stops_the_recording(tmp_path: Path, monkeypatch) -> None:
    def fsync(fd: int) -> None:
        raise OSError(errno.EIO, "Input/output error")

    recorder = Recorder(CONF, tmp_path, {"channel": "can0"}, wall_offset_us=lambda: WALL_OFFSET_US).start()
    monkeypatch.setattr(recorder_module, "_os_fsync", fsync)
    Control(recorder).cycles(100)
    assert wait_for(lambda: recorder.failure is not None)
    recorder.close()
    assert "Input/output error" in recorder.failure


def test_a_full_queue_drops_whole_cycles_counts_them_and_marks_the_gap(tmp_path: Path, monkeypatch, caplog) -> None:
    entered, release = threading.Event(), threading.Event()
    recorder = Recorder(RecordConf(queue_cycles=10), tmp_path, {"channel": "can0"},
                        wall_offset_us=lambda: WALL_OFFSET_US)
    real = recorder.writer.write_cycle

    def slow_write(calls, sent, dropped_before=0):
        if not release.is_set():  # the first cycle blocks the writer (a disk that stalls)
            entered.set()
            release.wait(10)
        real(calls, sent, dropped_before)

    monkeypatch.setattr(recorder.writer, "write_cycle", slow_write)
    recorder.start()
    control = Control(recorder)
    with caplog.at_level(logging.WARNING, logger="dbw_bridge.runtime.recorder"):
        control.cycles(1)
        assert entered.wait(10)
        control.cycles(15)  # 10 fit in the queue, 5 are dropped; the control thread never waits
        assert recorder.dropped_cycles == 5 and recorder.status()["dropped_cycles"] == 5
        release.set()
        assert wait_for(lambda: recorder.backlog == 0)
        control.cycles(4)  # the first of these carries the gap
        recorder.close()
    calls = calls_of(tmp_path)
    assert (GAP, 5) in calls
    steps = [c[1] for c in calls if c[0] is STEP]
    kept = list(range(11)) + list(range(16, 20))
    assert steps == [from_us(T0_US + 10_000 * k) for k in kept]
    [segment] = list_segments(tmp_path)
    trailer = json.loads(segment.calls.read_text().splitlines()[-1][2:])
    assert trailer["complete"] is False and trailer["dropped_cycles"] == 5
    assert any("recording queue full: 5 cycle(s) dropped" in r.getMessage() for r in caplog.records)


def test_records_off_the_microsecond_grid_are_flagged(tmp_path: Path, caplog) -> None:
    w = writer(tmp_path)
    calls = synthetic_cycle(0)
    calls[-1] = (STEP, 1234.0000001, calls[-1][2])
    with caplog.at_level(logging.WARNING, logger="dbw_bridge.runtime.recorder"):
        w.write_cycle(calls, 3)
    w.close()
    [segment] = list_segments(tmp_path)
    assert json.loads(segment.calls.read_text().splitlines()[-1][2:])["exact_times"] is False
    assert any("not on the 1 us grid" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("renamed", ["neither", "calls only"])
def test_a_crash_while_closing_is_finished_at_the_next_start(tmp_path: Path, renamed: str) -> None:
    """Closing writes the trailer, then renames the sidecar, then the log: a crash between any two steps."""
    w = writer(tmp_path)
    write(w, 0, 30)
    w.close()
    [segment] = list_segments(tmp_path)
    os.replace(segment.log, tmp_path / f"{segment.stem}.open.log")
    if renamed == "neither":
        os.replace(segment.calls, tmp_path / f"{segment.stem}.open.calls")
    w = writer(tmp_path, dataclasses.replace(CONF, compress=True))
    w.close()
    [segment] = list_segments(tmp_path)
    assert not segment.is_open and all(p.name.endswith(".gz") for p in segment.paths)  # recovered, then gzipped
    reader = SegmentReader(segment)
    assert [c[1] for c in reader] and reader.trailer["closed"] == "stopped"  # the original trailer, not a second
    assert calls_of(tmp_path) == expected_calls(0, 30)


def test_a_segment_cut_before_its_first_newline_is_emptied_not_misread(tmp_path: Path) -> None:
    w = writer(tmp_path)
    write(w, 0, 5)
    w.flush()
    stem = w.stem
    w.abandon()
    (tmp_path / f"{stem}.open.log").write_bytes(b"(1765000000.000001) can0 100#00")  # no newline at all
    writer(tmp_path).close()
    [segment] = list_segments(tmp_path)
    assert segment.log.read_bytes() == b"" and SegmentReader(segment).header["index"] == 0
    assert list(SegmentReader(segment)) == []  # the sidecar's records point past the log's end: read up to there


def test_an_argument_json_cannot_hold_is_written_as_its_repr(tmp_path: Path) -> None:
    """Whatever a later core takes besides the frame, recording it must never stop the recorder."""
    w = writer(tmp_path)
    calls = synthetic_cycle(0)
    _, t, msg, _, _ = calls[0]
    calls[0] = (FRAME, t, msg, (DbwState.READY, b"\x01"), {})
    w.write_cycle(calls, 3)
    w.close()
    [segment] = list_segments(tmp_path)
    extras = [line for line in segment.calls.read_text().splitlines() if line.startswith("F ")]
    assert extras == ['F 0 {"args": [1, "b\'\\\\x01\'"]}']
