"""`dbw-bridge run` on a real vcan interface, against `dbw-bridge sim` and a scripted vehicle.

Runs inside the tools/test-socketcan VM; skipped elsewhere (see conftest.py).
One daemon, one candump and one `dbw-bridge sim --planner` for the whole
module (a dbw-bridge process costs 20-50 s to start under emulation); the
tests run in file order against them:

1. the sim's vehicle and planner drive tests/socketcan/data/vcan_drive.yaml
   (engage at 1 s, 6 m/s cruise, stop, the planner disengages at 35 s);
   while it cruises, other ids are flooded (kernel filters) and bad frames
   injected (rejected and counted, the bridge stays ENGAGED);
2. after the sim has ended: the drive's tracking, every recorded frame
   against the spec (cantools and a CRC written in vcan_tools.py, not the
   project's codec), command timing from candump's kernel timestamps;
3. a vehicle and planner written by hand in this process (HandVehicle) take
   over for what needs driver inputs on demand: error frames, `ip link set
   vcan0 down`/`up` while ENGAGED (SAFE_STOP with FAULT_FLAGS bit 8, the
   daemon reopens the bus; SAFE_STOP stays latched until the driver brakes:
   OFF, then READY and ENGAGED again, same process), and SIGTERM (final
   ENABLE = 0 / OFF frames, exit 0).
4. the daemon ran with its flight recorder (``--record``) all along: the
   recording's sent frames are candump's frames of the bridge's ids, byte for
   byte, and ``dbw-bridge replay`` of the recording gives them back.

The whole setup runs SCALE times slower than the reference: 5 (a 50 ms
cycle) when the guest runs at full speed, more when a CPU probe at the start
finds it slower (a busy host), and every wait stretches with it (see SCALE,
SLOW and vcan_tools.scaled_setup, docs/socketcan-vm.md). Artifacts (candump.log,
daemon.log, sim.log, timing.json, the scaled config and scenario) go to
``$DBW_SOCKETCAN_OUT/daemon-vcan/``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import pytest
import vcan_tools as vt

pytestmark = pytest.mark.socketcan

REPO = Path(__file__).resolve().parents[2]
DBC = REPO / "dbc" / "dbw_reference.dbc"
SCENARIO = Path(__file__).parent / "data" / "vcan_drive.yaml"
#: Every period of the setup (the bridge's 10 ms cycle and its input timeouts, the vehicle's
#: reports and command timeout, the planner's target) is this many times longer than the
#: reference's: under software emulation a 100 Hz daemon alone takes ~60 % of the VM's CPU and
#: with the sim running too the bridge never sees fresh inputs (docs/socketcan-vm.md).
#: How much slower than at full speed the guest runs right now (a CPU probe when the module is
#: loaded in the VM; 1 elsewhere, where the module is only collected and skipped).
PROBE_S = vt.cpu_probe(rounds=15, quantile=0.75) if os.environ.get("DBW_SOCKETCAN") else vt.PROBE_REFERENCE_S
SLOW = vt.slowness(PROBE_S)
SCALE = float(os.environ.get("DBW_VCAN_TIME_SCALE", 0)) or vt.time_scale(SLOW)
CYCLE = 0.01 * SCALE  # [s] the bridge's control period here
#: Every wait for an effect stretches by this (the guest's slowness, bounded).
WAIT = min(SLOW, 6.0)
SIM_SECONDS = 37.0  # the scenario's duration
ENGAGED_SECONDS = 34.0  # engage_at 1 s, the planner drops ENGAGE_REQUEST at 35 s
CRUISE = (10.0, 25.0)  # [s] after the engagement: the profile holds 6 m/s
CRUISE_SPEED = 6.0
START_TIMEOUT = 90.0 * WAIT  # [s] a dbw-bridge process under emulation: 6-36 s measured at full speed
STATE_CODE = {name: code for code, name in vt.STATES.items()}
INPUT_IDS = vt.VEHICLE_IDS + vt.PLANNER_IDS
PROBE_ID = 0x7FF
RECORDING = "flight-recording"  # the daemon's --record folder, in the module's tmp folder


def _state(f: vt.Frame) -> str | None:
    if f.can_id != vt.DBW_STATUS or f.error or f.extended or len(f.data) != 8:
        return None
    return vt.STATES.get(f.data[0] & 0x0F)


def _fault_flags(f: vt.Frame) -> int:
    return f.data[1] | f.data[2] << 8


def _is(can_id: int) -> Callable[[vt.Frame], bool]:
    return lambda f: f.can_id == can_id and not (f.error or f.extended or f.remote) and len(f.data) == 8


def _status_is(*names: str, flags: Callable[[int], bool] = lambda _: True) -> Callable[[vt.Frame], bool]:
    return lambda f: _state(f) in names and flags(_fault_flags(f))


def _enable(f: vt.Frame) -> int:
    return f.data[2] & 0x01  # THROTTLE_ENABLE / BRAKE_ENABLE: bit 16


def _pct(f: vt.Frame) -> float:
    return (f.data[0] | f.data[1] << 8) * 0.01


@dataclass
class Rig:
    """The module's processes, the growing candump recording and what the tests found."""

    vcan: str
    tmp: Path
    out: Path
    rec: vt.Recording
    db: Any
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    logs: dict[str, Path] = field(default_factory=dict)
    json_logs: dict[str, vt.JsonLog] = field(default_factory=dict)
    marks: dict[str, float] = field(default_factory=dict)  # wall-clock times of what happened
    injected: list[tuple[float, str]] = field(default_factory=list)  # (time sent, cansend text)
    results: dict[str, Any] = field(default_factory=dict)
    vehicle: Any = None

    # --- processes

    def start(self, name: str, *argv: str) -> subprocess.Popen:
        log = self.tmp / f"{name}.log"
        with open(log, "wb") as out:
            proc = subprocess.Popen(list(argv), stdout=out, stderr=subprocess.STDOUT, cwd=REPO)
        self.procs[name] = proc
        self.logs[name] = log
        return proc

    def daemon_log(self) -> vt.JsonLog:
        if "daemon" not in self.json_logs:
            self.json_logs["daemon"] = vt.JsonLog(self.logs["daemon"])
        return self.json_logs["daemon"]

    def log_text(self, name: str) -> str:
        return self.logs[name].read_text(errors="replace")

    def alive(self, name: str) -> None:
        proc = self.procs[name]
        assert proc.poll() is None, f"{name} exited with {proc.returncode}:\n{self.log_text(name)[-3000:]}"

    # --- the recording

    def wait(self, predicate: Callable[[vt.Frame], bool], what: str, after: float,
             timeout: float = 10.0, sender: str | None = None) -> vt.Frame:
        """The first recorded frame at or after ``after`` that satisfies ``predicate``
        (fails at once if the process ``sender`` exits meanwhile)."""
        timeout *= WAIT
        deadline = time.monotonic() + timeout
        index = None
        while True:
            self.rec.update()
            frames = self.rec.frames
            if index is None:
                index = next((i for i in range(len(frames) - 1, -1, -1) if frames[i].t < after), -1) + 1
            while index < len(frames):
                frame = frames[index]
                index += 1
                if predicate(frame):
                    return frame
            if sender is not None:
                self.alive(sender)
            if time.monotonic() > deadline:
                last = next((f for f in reversed(frames) if _state(f)), None)
                seen = f"last DBW_STATUS {_state(last)} flags {_fault_flags(last):#x} at {last.t:.3f}" if last else \
                    "no DBW_STATUS at all"
                pytest.fail(f"no {what} within {timeout} s after {after:.3f} ({seen}, now {time.time():.3f})")
            time.sleep(0.1)

    def last(self, predicate: Callable[[vt.Frame], bool]) -> vt.Frame | None:
        self.rec.update()
        return next((f for f in reversed(self.rec.frames) if predicate(f)), None)

    def frames(self, t0: float = -math.inf, t1: float = math.inf) -> list[vt.Frame]:
        self.rec.update()
        return [f for f in self.rec.frames if t0 <= f.t <= t1]

    def without_injected(self, frames: list[vt.Frame]) -> list[vt.Frame]:
        """``frames`` minus the ones this module injected (each one's first copy on the bus after it was sent).

        ``sent`` is taken before the send, so the injected copy's kernel timestamp is later; a
        replayed frame's genuine original was received before it, so it is never taken instead.
        """
        drop: set[int] = set()
        for sent, text in self.injected:
            for i, f in enumerate(frames):
                if i not in drop and f.t >= sent and f.text() == text:
                    drop.add(i)
                    break
        return [f for i, f in enumerate(frames) if i not in drop]

    # --- the daemon's statistics

    def stats_after(self, t: float, timeout: float = 10.0) -> dict:
        """The first statistics record logged at or after ``t``."""
        timeout *= WAIT
        deadline = time.monotonic() + timeout
        while True:
            for record in self.daemon_log().stats():
                if record["time"] >= t:
                    return record
            self.alive("daemon")
            if time.monotonic() > deadline:
                pytest.fail(f"no statistics line after {t:.3f} within {timeout} s")
            time.sleep(0.1)

    def stats_before(self, t: float) -> dict:
        """The last statistics record logged at or before ``t``."""
        records = [r for r in self.daemon_log().stats() if r["time"] <= t]
        assert records, "no statistics line yet"
        return records[-1]

    def fresh_stats(self) -> dict:
        """A statistics record from the last ~1.5 s (waits for the next one if needed)."""
        return self.stats_after(time.time() - 1.5)

    def write_results(self) -> None:
        (self.out / "timing.json").write_text(json.dumps(self.results, indent=2, sort_keys=True) + "\n")


def _out_dir(tmp: Path) -> Path:
    base = os.environ.get("DBW_SOCKETCAN_OUT")
    out = Path(base) / "daemon-vcan" if base else tmp / "artifacts"
    out.mkdir(parents=True, exist_ok=True)
    return out


def _start_candump(rig: Rig) -> None:
    """candump -L of every frame and error frame, into a file (kept alive across link down with -D)."""
    path = rig.tmp / "candump.log"
    with open(path, "wb") as out:
        rig.procs["candump"] = subprocess.Popen(
            ["stdbuf", "-oL", "candump", "-L", "-D", "-r", "4194304", f"{rig.vcan},0:0,#1FFFFFFF"],
            stdout=out, stderr=subprocess.DEVNULL)
    rig.rec = vt.Recording(path)
    deadline = time.monotonic() + 20
    with can.Bus(interface="socketcan", channel=rig.vcan) as bus:
        while not any(f.can_id == PROBE_ID for f in rig.rec.update()):
            assert rig.procs["candump"].poll() is None, "candump exited"
            assert time.monotonic() < deadline, "candump did not start recording"
            bus.send(can.Message(arbitration_id=PROBE_ID, is_extended_id=False, data=b"\xdb"))
            time.sleep(0.1)


def _stop(proc: subprocess.Popen, timeout: float = 15.0) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def rig(vcan: str, tmp_path_factory) -> Iterator[Rig]:
    tmp = tmp_path_factory.mktemp("daemon-vcan")
    rig = Rig(vcan=vcan, tmp=tmp, out=_out_dir(tmp), rec=vt.Recording(tmp / "candump.log"), db=vt.load_dbc(DBC))
    config, scenario = vt.scaled_setup(tmp, SCALE, REPO, SCENARIO)
    rig.results["time_scale"] = SCALE
    rig.results["cycle_ms"] = CYCLE * 1e3
    rig.results["guest_speed"] = {"probe_s": round(PROBE_S, 4), "reference_s": vt.PROBE_REFERENCE_S,
                                  "slowness": round(SLOW, 2)}
    started = time.monotonic()
    try:
        _start_candump(rig)
        t = time.time()
        rig.start("daemon", "dbw-bridge", "run", "--config", str(config), "--interface", "socketcan",
                  "--channel", vcan, "--log-format", "json", "--stats-interval", "1", "--status", "never",
                  "--record", str(tmp / RECORDING))
        rig.wait(_is(vt.DBW_STATUS), "DBW_STATUS from the daemon", t, timeout=START_TIMEOUT, sender="daemon")
        rig.marks["daemon_up"] = time.time()
        rig.results["daemon_start_s"] = round(time.monotonic() - started, 1)
        t = time.time()
        rig.start("sim", "dbw-bridge", "sim", "--interface", "socketcan", "--channel", vcan, "--planner",
                  "--scenario", str(scenario))
        rig.marks["sim_start"] = rig.wait(_is(vt.LON_TARGET), "LON_TARGET from the sim", t,
                                          timeout=START_TIMEOUT, sender="sim").t
        rig.results["sim_start_s"] = round(time.time() - t, 1)
        rig.marks["engaged"] = rig.wait(_status_is("ENGAGED"), "ENGAGED", rig.marks["sim_start"], timeout=20).t
        yield rig
    finally:
        if rig.vehicle is not None:
            rig.vehicle.stop()
        for name in ("sim", "daemon", "candump"):
            if name in rig.procs:
                _stop(rig.procs[name])
        for path in [tmp / "candump.log", *rig.logs.values(), config, scenario]:
            if path.exists() and path.parent != rig.out:
                shutil.copy(path, rig.out / path.name)
        rig.results["module_wall_s"] = round(time.monotonic() - started, 1)
        rig.write_results()


def _cansend(rig: Rig, text: str) -> None:
    rig.injected.append((time.time(), text))
    subprocess.run(["cansend", rig.vcan, text], check=True, timeout=20)


def _flip_crc(f: vt.Frame) -> str:
    return vt.Frame(f.t, f.channel, f.can_id, f.data[:7] + bytes([f.data[7] ^ 0x5A])).text()


# ------------------------------------------------------------------------- the drive


def test_the_bridge_engages_on_the_planners_request(rig: Rig) -> None:
    rig.alive("daemon")
    rig.alive("sim")
    delay = rig.marks["engaged"] - rig.marks["sim_start"]
    assert 0.5 < delay < 5.0, f"engaged {delay:.2f} s after the sim's first LON_TARGET (planned: 1 s)"


def _kernel_filters(channel: str) -> set[tuple[int, int]]:
    text = Path("/proc/net/can/rcvlist_fil").read_text()
    return {(int(f[1], 16), int(f[2], 16)) for f in map(str.split, text.splitlines())
            if len(f) >= 3 and f[0] == channel}


OTHER_IDS = ("000#00", "0FF#0102", "104#0000000000000000", "2FF#22", "301#33",
             "00000100#0000040000000096", "123#DEADBEEF")


FLOOD = 200  # frames per cangen run


def test_kernel_filters_keep_other_ids_away_from_the_daemon(rig: Rig) -> None:
    # the daemon's socket has one exact filter per id it reads, in the kernel
    wanted = {(i, 0x800007FF) for i in INPUT_IDS}  # 11-bit exact match; CAN_EFF_FLAG in the mask
    assert wanted <= _kernel_filters(rig.vcan)
    base = rig.fresh_stats()
    t_a = time.time()
    for text in OTHER_IDS:
        _cansend(rig, text)
    # a flood: one fixed standard id, then random extended ids, 5 ms apart (the sim reads them all)
    subprocess.run(["cangen", rig.vcan, "-g", "5", "-n", str(FLOOD), "-I", "7E0", "-L", "8"], check=True, timeout=60)
    subprocess.run(["cangen", rig.vcan, "-g", "5", "-n", str(FLOOD), "-e", "-L", "8"], check=True, timeout=60)
    t_b = time.time()
    after = rig.stats_after(t_b + 0.2)
    frames = rig.frames(base["time"], after["time"])
    flood = [f for f in frames if f.can_id not in vt.SPEC_IDS + (PROBE_ID,) or f.extended]
    inputs = [f for f in frames if f.can_id in INPUT_IDS and not f.extended]
    rx = after["daemon"]["rx_frames"] - base["daemon"]["rx_frames"]
    rig.results["kernel_filter"] = {"flood_frames": len(flood), "input_frames": len(inputs), "daemon_rx": rx,
                                    "unknown_id": after["bridge"]["unknown_id"], "seconds": round(t_b - t_a, 2)}
    assert len(flood) >= 2 * FLOOD + len(OTHER_IDS), "the flood did not reach the bus"
    assert after["bridge"]["unknown_id"] == 0, after["bridge"]
    # the daemon received only the vehicle's and planner's frames of the window (+ a few at its edges)
    assert rx <= 1.1 * len(inputs) + 40, rig.results["kernel_filter"]
    assert rx >= 0.8 * len(inputs) - 40, rig.results["kernel_filter"]
    rig.alive("daemon")
    assert _state(rig.last(_is(vt.DBW_STATUS))) == "ENGAGED"


def _replay_next(rig: Rig, can_id: int, times: int, spacing: float) -> list[tuple[float, str]]:
    """Resend ``times`` genuine frames of ``can_id`` at once after receiving them (a repeated counter).

    cansend would start too late under emulation (the period is 20 ms), so
    this one listens on a socket of its own and answers within a millisecond or so.
    """
    sent = []
    with can.Bus(interface="socketcan", channel=rig.vcan,
                 can_filters=[{"can_id": can_id, "can_mask": 0x7FF, "extended": False}]) as bus:
        for _ in range(times):
            while bus.recv(timeout=0) is not None:  # drop what queued up meanwhile
                pass
            msg = bus.recv(timeout=5.0)
            assert msg is not None, f"no {can_id:#x} frame to replay"
            t = time.time()
            bus.send(can.Message(arbitration_id=can_id, is_extended_id=False, data=bytes(msg.data)))
            text = f"{can_id:03X}#{bytes(msg.data).hex().upper()}"
            sent.append((t, text))
            rig.injected.append((t, text))
            time.sleep(spacing)
    return sent


def _delta(after: dict, base: dict, key: str) -> int:
    return after["bridge"]["rejected"].get(key, 0) - base["bridge"]["rejected"].get(key, 0)


def test_injected_bad_frames_are_rejected_and_counted(rig: Rig) -> None:
    base = rig.fresh_stats()
    t0 = time.time()
    imu = rig.last(_is(vt.IMU_RPT))
    target = rig.last(_is(vt.LON_TARGET))
    _cansend(rig, "100#00000400000000")  # DLC 7
    _cansend(rig, "103#00")  # DLC 1
    _cansend(rig, _flip_crc(imu))  # a genuine frame with a wrong CHECKSUM
    _cansend(rig, _flip_crc(target))
    _cansend(rig, "100#R")  # a remote frame passes the id filter: counted, not used
    _cansend(rig, "123#DEADBEEF")  # unknown id: the kernel filter drops it
    replays = _replay_next(rig, vt.GEAR_RPT, times=3, spacing=0.3)
    after = rig.stats_after(time.time() + 0.3)
    counted = {key: _delta(after, base, key) for key in sorted(set(after["bridge"]["rejected"]))}
    rig.results["injections"] = {"rejected": counted, "seconds": round(time.time() - t0, 1),
                                 "remote_frames": after["bridge"]["remote_frames"] - base["bridge"]["remote_frames"]}
    assert counted.get("VEHICLE_SPEED_RPT:BAD_DLC") == 1, counted
    assert counted.get("DRIVER_RPT:BAD_DLC") == 1, counted
    assert counted.get("IMU_RPT:BAD_CHECKSUM") == 1, counted
    assert counted.get("LON_TARGET:BAD_CHECKSUM") == 1, counted
    # a copy sent before the next genuine frame repeats its counter (STALE_COUNTER); one that
    # comes later steps it back (COUNTER_JUMP, resynchronised by the next genuine frame)
    assert counted.get("GEAR_RPT:STALE_COUNTER", 0) + counted.get("GEAR_RPT:COUNTER_JUMP", 0) == len(replays), counted
    assert counted.get("GEAR_RPT:STALE_COUNTER", 0) >= 1, counted
    assert after["bridge"]["remote_frames"] - base["bridge"]["remote_frames"] == 1
    assert after["bridge"]["unknown_id"] == 0
    assert after["daemon"]["frame_errors"] == 0 and after["bridge"]["internal_errors"] == 0
    # single bad frames between good ones: no E2E fault, still ENGAGED (checked for the whole drive below)
    rig.alive("daemon")
    status = rig.last(_is(vt.DBW_STATUS))
    assert _state(status) == "ENGAGED" and _fault_flags(status) == 0, (_state(status), _fault_flags(status))


def test_the_drive_tracks_the_profile(rig: Rig) -> None:
    sim = rig.procs["sim"]
    remaining = rig.marks["sim_start"] + SIM_SECONDS + 60 * WAIT - time.time()
    try:
        rc = sim.wait(timeout=max(remaining, 10))
    except subprocess.TimeoutExpired:
        pytest.fail(f"dbw-bridge sim still running {SIM_SECONDS + 60 * WAIT:.0f} s after it started")
    rig.marks["sim_end"] = time.time()
    rig.results["guest_speed"]["slowness_after_drive"] = round(vt.slowness(vt.cpu_probe()), 2)
    assert rc == 0, rig.log_text("sim")[-3000:]
    frames = rig.without_injected(rig.frames(rig.marks["sim_start"], rig.marks["sim_end"]))
    statuses = vt.decode(rig.db, frames, vt.DBW_STATUS)
    states = [(t, vt.STATES[int(s["DBW_STATE"])]) for t, s in statuses]
    engaged = rig.marks["engaged"]
    left = next(((t, s) for t, s in states if t > engaged and s != "ENGAGED"), None)
    assert left is not None, "still ENGAGED at the end of the drive"
    rig.marks["disengaged"] = left[0]
    # ENGAGED -> OFF -> READY one cycle later: DBW_STATUS (every other cycle) may show either
    assert left[1] in ("OFF", "READY"), f"left ENGAGED for {left[1]} after {left[0] - engaged:.2f} s"
    assert abs(left[0] - engaged - ENGAGED_SECONDS) < 2.0, f"engaged for {left[0] - engaged:.2f} s"
    assert not [s for _, s in states if s in ("SAFE_STOP", "FAULT")]
    targets = [(t, s["TARGET_SPEED"]) for t, s in vt.decode(rig.db, frames, vt.LON_TARGET)]
    speeds = [(t, s["VEH_SPEED"] / 3.6) for t, s in vt.decode(rig.db, frames, vt.VEHICLE_SPEED_RPT)]
    errors, cruise, k = [], [], 0
    for t, v in speeds:
        while k + 1 < len(targets) and targets[k + 1][0] <= t:
            k += 1
        if engaged + 0.5 <= t <= left[0] and targets[k][0] <= t:
            errors.append(v - targets[k][1])
        if engaged + CRUISE[0] <= t <= engaged + CRUISE[1]:
            cruise.append(v)
    rmse = math.sqrt(sum(e * e for e in errors) / len(errors))
    final = [v for t, v in speeds if left[0] - 1.0 <= t <= left[0]]
    rig.results["tracking"] = {
        "rmse_mps": round(rmse, 3), "max_error_mps": round(max(map(abs, errors)), 3),
        "cruise_mean_mps": round(sum(cruise) / len(cruise), 3), "final_speed_mps": round(max(final), 3),
        "engaged_s": round(left[0] - engaged, 2), "samples": len(errors)}
    assert len(errors) > 0.5 * ENGAGED_SECONDS / CYCLE, "too few speed reports"
    assert rmse < 1.0, rig.results["tracking"]
    assert abs(sum(cruise) / len(cruise) - CRUISE_SPEED) < 0.5, rig.results["tracking"]
    assert max(final) < 0.3, rig.results["tracking"]


def test_the_recorded_frames_decode_per_the_spec(rig: Rig) -> None:
    assert "sim_end" in rig.marks, "needs the drive"
    frames = rig.without_injected(rig.frames(rig.marks["daemon_up"] - 0.5, rig.marks["sim_end"]))
    for can_id in vt.SPEC_IDS:
        assert len(vt.std(frames, can_id)) > 0.2 * SIM_SECONDS / CYCLE, f"{can_id:#x}: too few frames"
        problems = vt.e2e_problems(frames, can_id)
        assert problems == [], f"{can_id:#x}: {len(problems)} problems: {problems[:5]}"
        limits = {s.name: (-math.inf if s.minimum is None else s.minimum - 1e-9,
                           math.inf if s.maximum is None else s.maximum + 1e-9)
                  for s in rig.db.get_message_by_frame_id(can_id).signals}
        for t, sig in vt.decode(rig.db, frames, can_id):  # cantools: every frame decodes, in range
            bad = {name: v for name, v in sig.items() if not limits[name][0] <= v <= limits[name][1]}
            assert not bad, f"{t:.6f} {can_id:#x}: {bad}"
    assert {int(s["DBW_STATE"]) for _, s in vt.decode(rig.db, frames, vt.DBW_STATUS)} <= set(vt.STATES)
    assert vt.unsafe_throttle(rig.db, frames) == []
    # throttle and brake never both above 0 % in one cycle (each cycle sends THROTTLE_CMD, then BRAKE_CMD)
    thr = vt.std(frames, vt.THROTTLE_CMD)
    brk = {f.counter: f for f in vt.std(frames, vt.BRAKE_CMD)}
    both = [f.t for f in thr if f.counter in brk and abs(brk[f.counter].t - f.t) < 0.003
            and _pct(f) > 0 and _pct(brk[f.counter]) > 0]
    assert both == []
    assert max(_pct(f) for f in thr) > 5.0, "the bridge never pressed the throttle"


def _latency(frames: list[vt.Frame], cause: Callable[[vt.Frame], bool],
             effect: Callable[[vt.Frame], bool], after: float) -> float | None:
    found = vt.reaction(frames, cause, effect, after=after)
    return None if found is None else round(found[1] * 1e3, 2)


def test_command_timing_on_a_real_socket(rig: Rig, capsys) -> None:
    assert "disengaged" in rig.marks, "needs the drive"
    t0, t1 = rig.marks["engaged"], rig.marks["disengaged"]
    frames = rig.without_injected(rig.frames(rig.marks["sim_start"], rig.marks["sim_end"]))
    period = vt.summary(vt.periods(frames, vt.THROTTLE_CMD, t0, t1))
    status = vt.summary(vt.periods(frames, vt.DBW_STATUS, t0, t1))
    age = vt.summary(vt.input_age(frames, vt.VEHICLE_SPEED_RPT, vt.THROTTLE_CMD, t0, t1))
    engage = _latency(frames, lambda f: _is(vt.LON_TARGET)(f) and f.data[6] & 0x10,
                      lambda f: _is(vt.THROTTLE_CMD)(f) and _enable(f), rig.marks["sim_start"])
    disengage = _latency(frames, lambda f: _is(vt.LON_TARGET)(f) and not f.data[6] & 0x10,
                         lambda f: _is(vt.THROTTLE_CMD)(f) and not _enable(f), t0 + 5)
    stats = rig.stats_before(t1)
    rig.results["drive_timing"] = {
        "throttle_cmd_period": period, "dbw_status_period": status,
        "speed_report_to_throttle_cmd": age,
        "engage_request_to_enable_ms": engage, "disengage_request_to_enable_0_ms": disengage,
        "daemon_timing_ms": {k: round(v * 1e3, 3) for k, v in stats["timing"].items()},
        "daemon_overruns": stats["daemon"]["overruns"], "daemon_cycles": stats["daemon"]["cycles"],
    }
    rig.write_results()
    with capsys.disabled():
        print(f"\ndaemon on {rig.vcan} ({CYCLE * 1e3:.0f} ms cycle): THROTTLE_CMD period p50 {period['p50_ms']:.2f} "
              f"p99 {period['p99_ms']:.2f} max {period['max_ms']:.2f} ms (n {period['n']}); speed report -> "
              f"THROTTLE_CMD p50 {age['p50_ms']:.2f} p99 {age['p99_ms']:.2f} max {age['max_ms']:.2f} ms; "
              f"ENGAGE_REQUEST -> ENABLE {engage} ms, disengage -> ENABLE 0 {disengage} ms; "
              f"overruns {stats['daemon']['overruns']}/{stats['daemon']['cycles']}")
    # loose bounds only: software emulation, one CPU shared with the sim, candump and pytest
    cycle_ms = CYCLE * 1e3
    assert 0.9 * cycle_ms < period["p50_ms"] < 1.1 * cycle_ms, period
    assert period["p99_ms"] < 5 * cycle_ms, period
    assert period["max_ms"] < 20 * cycle_ms, period
    assert age["p99_ms"] < 5 * cycle_ms, age
    assert engage is not None and engage < 5 * cycle_ms
    assert disengage is not None and disengage < 5 * cycle_ms


# ------------------------------------------------------------------------- the hand-written vehicle


class HandVehicle:
    """The vehicle and planner at standstill, written by hand from the spec (vcan_tools.report_payloads),
    sending from a thread of this process every ``period``; ``inputs`` may change any time.

    A counter advances once per frame that went out (as the daemon's do): a send
    that fails (the link down) sends the same counter next time.
    """

    def __init__(self, channel: str, period: float) -> None:
        # a filter nothing matches: this socket only sends
        self.bus = can.Bus(interface="socketcan", channel=channel,
                           can_filters=[{"can_id": 0x1FFFFFFF, "can_mask": 0x1FFFFFFF, "extended": True}])
        self.inputs = vt.DriverInputs()
        self.period = period
        self.send_errors = 0
        self._counters: dict[int, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hand-vehicle", daemon=True)

    def start(self) -> HandVehicle:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.bus.shutdown()

    def _run(self) -> None:
        t0 = time.monotonic()
        k = 0
        while not self._stop.is_set():
            delay = t0 + k * self.period - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            for can_id, body in vt.report_payloads(k, self.inputs):
                counter = (self._counters.get(can_id, -1) + 1) % 16
                try:
                    self.bus.send(can.Message(arbitration_id=can_id, is_extended_id=False,
                                              data=vt.protect(can_id, body, counter)), timeout=self.period)
                except can.CanError:
                    self.send_errors += 1
                else:
                    self._counters[can_id] = counter
            k += 1


@pytest.fixture(scope="module")
def vehicle(rig: Rig) -> HandVehicle:
    """The hand-written vehicle and planner on the daemon's bus, from now on (after the sim)."""
    assert rig.procs["sim"].poll() is not None, "the sim must have ended"
    rig.vehicle = HandVehicle(rig.vcan, CYCLE)
    # the driver holds the brake at first: whatever state the drive left (a latched SAFE_STOP
    # too), the bridge goes OFF; releasing it then gives READY
    rig.vehicle.inputs.brake_pressed, rig.vehicle.inputs.driver_brake_pct = True, 30.0
    rig.marks["vehicle_start"] = time.time()
    rig.vehicle.start()
    rig.wait(_status_is("OFF", flags=lambda x: x & vt.FAULT_DRIVER_OVERRIDE), "OFF with the driver's brake",
             rig.marks["vehicle_start"], timeout=20)
    rig.vehicle.inputs.brake_pressed, rig.vehicle.inputs.driver_brake_pct = False, 0.0
    return rig.vehicle


ERROR_FRAME = "20000080#0000000000000000"  # CAN_ERR_FLAG | CAN_ERR_BUSERROR, DLC 8


def test_error_frames_raise_the_can_bus_fault_for_a_second(rig: Rig, vehicle) -> None:
    rig.wait(_status_is("READY", flags=lambda x: x == 0), "READY with the hand-written vehicle",
             rig.marks["vehicle_start"], timeout=20)
    base = rig.fresh_stats()
    t = time.time()
    _cansend(rig, ERROR_FRAME)
    err = rig.wait(lambda f: f.error, "the error frame in candump", t, timeout=10)
    raised = rig.wait(_status_is("OFF", flags=lambda x: x & vt.FAULT_CAN_BUS), "OFF with FAULT_FLAGS bit 8", t)
    ready = rig.wait(_status_is("READY", flags=lambda x: x == 0), "READY again", raised.t, timeout=10)
    after = rig.stats_after(ready.t)
    rig.results["error_frame"] = {"to_fault_flag_ms": round((raised.t - err.t) * 1e3, 2),
                                  "fault_held_s": round(ready.t - err.t, 3)}
    assert after["bridge"]["error_frames"] - base["bridge"]["error_frames"] == 1
    assert after["daemon"]["rx_errors"] == base["daemon"]["rx_errors"]
    # the hold (1 s) runs from the error frame's receive time, so it is measured from the error
    # frame: the first status frame after it is up to a cycle late on a loaded machine, and
    # measuring from that frame would shorten the hold by that delay. candump stamps both frames
    # on one clock; the daemon receives the error frame no earlier than candump stamps it.
    assert 1.0 - 0.005 <= ready.t - err.t <= 3.0 * WAIT, rig.results["error_frame"]
    rig.alive("daemon")


def _ip_link(vcan: str, state: str) -> None:
    subprocess.run(["ip", "link", "set", vcan, state], check=True, timeout=20)


def test_link_down_and_up_while_engaged(rig: Rig, vehicle) -> None:
    pid = rig.procs["daemon"].pid
    vehicle.inputs.engage_request = False
    rig.wait(_status_is("READY"), "READY", time.time(), timeout=20)
    vehicle.inputs.engage_request = True
    rig.wait(_status_is("ENGAGED"), "ENGAGED (scripted planner)", time.time(), timeout=10)
    base = rig.fresh_stats()

    rig.marks["link_down"] = time.time()
    _ip_link(rig.vcan, "down")
    time.sleep(1.0)
    rig.marks["link_up"] = time.time()
    _ip_link(rig.vcan, "up")

    # the bus fault reached the bridge: SAFE_STOP, FAULT_FLAGS bit 8 (latched), brake held, throttle 0
    first = rig.wait(_is(vt.DBW_STATUS), "DBW_STATUS after the link came up", rig.marks["link_up"], timeout=20)
    rig.marks["bus_back"] = first.t
    assert _state(first) == "SAFE_STOP" and _fault_flags(first) & vt.FAULT_CAN_BUS, (
        _state(first), hex(_fault_flags(first)))
    brake = rig.wait(_is(vt.BRAKE_CMD), "BRAKE_CMD", rig.marks["link_up"])
    assert _enable(brake) and _pct(brake) > 0
    throttle = rig.wait(_is(vt.THROTTLE_CMD), "THROTTLE_CMD", rig.marks["link_up"])
    assert _pct(throttle) == 0
    records = vt.json_records(rig.logs["daemon"])
    failures = [r["message"] for r in records if r["level"] == "ERROR" and r["time"] >= rig.marks["link_down"]]
    assert any("bus receive failed" in m or "bus send failed" in m for m in failures), failures
    # reopened (maybe while still down: a vcan socket binds to a down interface, its sends fail until `up`)
    assert any(r["message"].startswith("bus open") and r["time"] > rig.marks["link_down"] for r in records)

    # SAFE_STOP is latched until the driver takes over: brake pedal -> OFF -> READY -> ENGAGED
    time.sleep(0.5)
    assert _state(rig.last(_is(vt.DBW_STATUS))) == "SAFE_STOP"
    t = time.time()
    vehicle.inputs.brake_pressed, vehicle.inputs.driver_brake_pct = True, 30.0
    off = rig.wait(_status_is("OFF"), "OFF after the driver's brake", t)
    override = _latency(rig.frames(t - 0.1), lambda f: _is(vt.DRIVER_RPT)(f) and f.data[2] & 0x01,
                        lambda f: _is(vt.BRAKE_CMD)(f) and not _enable(f), t)
    vehicle.inputs.brake_pressed, vehicle.inputs.driver_brake_pct = False, 0.0
    vehicle.inputs.engage_request = False
    ready = rig.wait(_status_is("READY", flags=lambda x: x == 0), "READY after the override", off.t)
    vehicle.inputs.engage_request = True
    engaged = rig.wait(_status_is("ENGAGED"), "ENGAGED again", ready.t)
    rig.marks["re_engaged"] = engaged.t
    after = rig.stats_after(engaged.t)
    rig.results["link_down_up"] = {
        "down_s": round(rig.marks["link_up"] - rig.marks["link_down"], 2),
        "up_to_first_frame_ms": round((first.t - rig.marks["link_up"]) * 1e3, 1),
        "driver_brake_to_enable_0_ms": override,
        "bus_opens": after["daemon"]["bus_opens"] - base["daemon"]["bus_opens"],
        "rx_errors": after["daemon"]["rx_errors"] - base["daemon"]["rx_errors"],
        "tx_errors": after["daemon"]["tx_errors"] - base["daemon"]["tx_errors"],
        "tx_not_sent": after["daemon"]["tx_not_sent"] - base["daemon"]["tx_not_sent"],
        "bridge_bus_errors": after["bridge"]["bus_errors"] - base["bridge"]["bus_errors"],
    }
    rig.write_results()
    assert rig.procs["daemon"].pid == pid
    rig.alive("daemon")
    assert after["daemon"]["bus_opens"] > base["daemon"]["bus_opens"], rig.results["link_down_up"]
    assert after["bridge"]["bus_errors"] > base["bridge"]["bus_errors"], rig.results["link_down_up"]
    assert override is not None and override < 5 * CYCLE * 1e3


def test_sigterm_sends_enable_0_and_off_then_exits_0(rig: Rig, vehicle) -> None:
    assert _state(rig.last(_is(vt.DBW_STATUS))) == "ENGAGED"
    daemon = rig.procs["daemon"]
    rig.marks["sigterm"] = time.time()
    daemon.send_signal(signal.SIGTERM)
    rc = daemon.wait(timeout=30 * WAIT)
    time.sleep(0.3)
    log = rig.log_text("daemon")
    assert rc == 0, log[-3000:]
    frames = rig.frames(rig.marks["sigterm"] - 1.0)
    for can_id in vt.BRIDGE_IDS:
        stream = vt.std(frames, can_id)
        assert len(stream) >= 2 and vt.e2e_problems(stream, can_id) == [], f"{can_id:#x}"
    last_thr, last_brk, last_status = (vt.std(frames, i)[-1] for i in vt.BRIDGE_IDS)
    thr = rig.db.get_message_by_frame_id(vt.THROTTLE_CMD).decode(last_thr.data)
    brk = rig.db.get_message_by_frame_id(vt.BRAKE_CMD).decode(last_brk.data)
    status = rig.db.get_message_by_frame_id(vt.DBW_STATUS).decode(last_status.data, decode_choices=False)
    assert (thr["THROTTLE_ENABLE"], thr["THROTTLE_PEDAL_CMD"]) == (0, 0)
    assert (brk["BRAKE_ENABLE"], brk["BRAKE_PEDAL_CMD"]) == (0, 0)
    assert status["DBW_STATE"] == STATE_CODE["OFF"]
    # the frames before the final ones were still ENGAGED: the stop itself sent the OFF
    previous = [f for f in vt.std(frames, vt.DBW_STATUS) if f is not last_status]
    assert _state(previous[-1]) == "ENGAGED"
    assert "SIGTERM received: stopping" in log
    stopped = [r for r in vt.json_records(rig.logs["daemon"]) if r["message"].startswith("stopped after")]
    assert stopped and stopped[-1]["bridge"]["unknown_id"] == 0
    rig.results["sigterm"] = {"to_last_frame_ms": round((last_status.t - rig.marks["sigterm"]) * 1e3, 1)}


def test_the_whole_recording_is_safe_and_well_formed(rig: Rig) -> None:
    """Every bridge frame of the module, no unsafe throttle.

    Counters advance by 1 per frame, and never repeat. Across the link outage a
    frame may be missing: a send that the kernel took just as the link went down
    reached no other socket (the loopback copy of a frame is dropped once the
    device stops), so a jump is allowed there, a repeat never. Frames the daemon
    could not send give their counters back; it used to spend them, so after 15
    of them the first frame back repeated the vehicle's last counter
    (``200#0000010000000C34: COUNTER 12 -> 12``, tests/runtime/test_send_counters.py).
    """
    assert "sigterm" in rig.marks, "needs the earlier tests"
    frames = rig.without_injected(rig.frames())
    gap = [(rig.marks["link_down"] - 0.05, rig.marks["bus_back"] + 0.05)]
    for can_id in vt.BRIDGE_IDS:
        problems = vt.e2e_problems(frames, can_id, allow_gaps=gap)
        assert problems == [], f"{can_id:#x}: {problems[:5]}"
    scripted = [f for f in frames if f.t >= rig.marks["vehicle_start"]]
    for can_id in INPUT_IDS:
        problems = vt.e2e_problems(scripted, can_id, allow_gaps=gap)
        assert problems == [], f"{can_id:#x}: {problems[:5]}"
    assert vt.unsafe_throttle(rig.db, frames) == []
    rig.results["recording"] = {"frames": len(frames), "seconds": round(frames[-1].t - frames[0].t, 1)}


def test_the_flight_recording_is_what_went_onto_the_bus_and_replays_byte_for_byte(rig: Rig) -> None:
    """The daemon's own recording of the whole module: its sent frames against candump, then the replay."""
    assert "sigterm" in rig.marks, "needs the daemon to have stopped"
    from dbw_bridge.recording import SHUTDOWN, STEP, Recording, SegmentReader

    folder = rig.tmp / RECORDING
    shutil.copytree(folder, rig.out / RECORDING, dirs_exist_ok=True)
    recording = Recording(folder)
    assert len(recording.runs) == 1 and not any(s.is_open for s in recording.segments)
    sending, cycles = [], 0  # per cycle with frames: (the frames send() accepted, whether a send failed)
    for segment in recording.segments:
        reader = SegmentReader(segment)
        for call in reader:
            if call[0] is STEP or call[0] is SHUTDOWN:
                if call[2]:
                    sending.append((call[2][:call[3]], call[3] < len(call[2])))
                cycles += call[0] is STEP
        assert reader.trailer is not None and reader.trailer["complete"], reader.trailer
    # (token, accepted at the link's end: in a cycle whose sends failed, or in the one before it)
    sent = [(token, failing or (k + 1 < len(sending) and sending[k + 1][1]))
            for k, (tokens, failing) in enumerate(sending) for token in tokens]
    on_bus = [f.text() for f in rig.frames() if f.can_id in vt.BRIDGE_IDS and not (f.extended or f.error or f.remote)]
    # every frame the daemon put on vcan, in order, byte for byte (candump: the kernel's view), except that a
    # frame send() accepted just before the link went down (in the cycle whose sends then failed, or in the
    # cycle before it: vcan hands it on from a backlog that the interface going down drops, seen in CI) may
    # still be lost
    lost, j = [], 0
    for i, (token, failing) in enumerate(sent):
        if j < len(on_bus) and on_bus[j] == token:
            j += 1
        elif failing:
            lost.append(token)
        else:
            pytest.fail(f"recorded sent frame {i} {token} is not candump's frame {j} "
                        f"{on_bus[j] if j < len(on_bus) else '(none)'}")
    assert j == len(on_bus), f"candump has {len(on_bus) - j} bridge frames more than the recording: {on_bus[j:j + 5]}"
    rig.results["flight_recording"] = {"cycles": cycles, "sent_frames": len(sent), "candump_frames": len(on_bus),
                                       "accepted_but_lost_at_link_down": lost, "segments": len(recording.segments)}
    assert len(lost) <= 6, lost  # at most two cycles of the three outputs
    out = rig.tmp / "replay-of-recording"
    replay = subprocess.run(["dbw-bridge", "replay", str(folder), "--out", str(out), "--no-progress"],
                            capture_output=True, text=True, timeout=300, cwd=REPO)
    (rig.out / "replay-of-recording.txt").write_text(replay.stdout + replay.stderr)
    assert replay.returncode == 0, replay.stdout + replay.stderr
    summary = json.loads((out / "summary.json").read_text())
    comparison = summary["comparison"]
    rig.results["flight_recording"].update(replayed_frames=comparison["frames"], identical=comparison["identical"])
    rig.write_results()
    assert comparison["identical"] and summary["cycles"] == cycles
    assert any("SAFE_STOP" in t["detail"] for t in summary["transitions"])  # the link outage is in it
