"""A scripted world around a Bridge, and an oracle of the safety invariants (shared by the tests and tools/fuzz).

The world is the reference car and its planner with a known truth (speed,
acceleration, grade), reported on the bus through cantools and the spec's
CRC (tests/reference_car.py), never through the project's own codec or E2E.
Actions inject what an attacker, a failing sensor or a bad clock would:
speed jumps, frozen speed, pitch offsets, invalid flags, corrupted and stale
frames, bursts and jitter, frames from the future, clocks that step, other
senders on the bridge's transmit IDs, driver overrides, bus errors.

The :class:`Oracle` knows only what the world sent and when, and checks
every cycle's frames, decoded with cantools:

- every frame decodes, in range, with a valid checksum and a counter one
  above the last of its ID;
- never throttle and brake above 0 together;
- throttle > 0 only while ENGAGED and only when, by the oracle's own account,
  every required message arrived intact within its timeout, no sample the
  world made implausible is younger than ``fault_hold``, no pitch offset or
  frozen speed has run past the cross-checks' reaction bound, the clock has
  not stepped back or sent a future stamp within ``fault_hold``, and no other
  node sent on our IDs within ``fault_hold``; a fault the bridge can only
  date at its next cycle (a non-finite step, a future or NaN receive time)
  holds from that cycle's time, not from the shell clock when it was sent
  (they differ when the clock steps in between);
- a driver override received intact gives OFF and ENABLE = 0 in that cycle (a pedal beyond its DBC
  range included)
  (one report later when two replayed frames back to back resynchronised the
  message's counter: the documented limit of any E2E receiver, docs/safety.md);
- ENGAGED is entered only after a request of 0 was sent since the last
  engagement (a rising edge), never straight after an override.

No exception may escape on_frame, on_raw or step (the callers do not catch), and nothing may raise
inside them either (``stats.internal_errors``) except the adversary controller's NaN commands.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import can
import reference_car
from reference_car import DB, crc_ok, load_reference_config, protect

# the spec's bitwise CRC, memoised per payload: the same oracle, fast enough for a million frames
reference_car.crc8_j1850 = functools.lru_cache(maxsize=1 << 16)(reference_car.crc8_j1850)

from dbw_bridge.bridge import Bridge
from dbw_bridge.control.types import LonCommand, LonDebug

OFF, READY, ENGAGED, SAFE_STOP, FAULT = range(5)
KMH = 3.6
G = 9.80665
TX_IDS = (0x200, 0x201, 0x202)
#: (message, period [s]) the car and the planner send; all are required in the reference config.
PERIODS = {"VEHICLE_SPEED_RPT": 0.01, "GEAR_RPT": 0.02, "IMU_RPT": 0.01, "DRIVER_RPT": 0.02, "LON_TARGET": 0.02}
MESSAGES = tuple(PERIODS)
_CONFIG = None
#: Reaction bounds the oracle allows the cross-checks (from docs/safety.md, with margin for a residual
#: left over from an earlier fault of the other sign): a pitch off by >= 10 deg, a speed frozen while the
#: car accelerates at >= 3 m/s^2.
PITCH_BOUND = 1.0
FROZEN_BOUND = 2.0
#: Gross speed glitches only: the oracle demands detection of a jump of at least this [m/s].
GLITCH = 5.0


def reference_config():
    global _CONFIG
    if _CONFIG is None:
        _CONFIG = load_reference_config()
    return _CONFIG


class RandomController:
    """The adversary's controller: whatever pedals and acceleration it is told (hold, throttle, NaN)."""

    def __init__(self) -> None:
        self.throttle = 0.0
        self.brake = 0.0
        self.accel = 0.0
        self.nan_commands = 0  # non-finite commands returned (the bridge's controller-failure path)

    def reset(self) -> None:
        pass

    def engage(self, accel) -> None:
        pass

    def compute(self, state, target, dt) -> LonCommand:
        if not (math.isfinite(self.throttle) and math.isfinite(self.brake)):
            self.nan_commands += 1
        return LonCommand(self.accel, self.throttle, self.brake, LonDebug())


@dataclass
class Counts:
    frames: int = 0
    cycles: int = 0
    engaged_cycles: int = 0
    throttle_cycles: int = 0
    faults_injected: int = 0
    overrides: int = 0
    clock_steps: int = 0
    conflicts: int = 0
    checks: int = 0

    def line(self) -> str:
        return ", ".join(f"{k} {v}" for k, v in vars(self).items())


@dataclass
class Oracle:
    """What the world sent, and the invariants checked against every cycle (see the module docstring)."""

    config: object
    hold: float
    last_good: dict = field(default_factory=lambda: {m: -math.inf for m in MESSAGES})
    unsafe_until: float = -math.inf  # no throttle before this (in the shell clock)
    pitch_bad_since: float | None = None  # pitch offset beyond the check, with IMU and speed intact
    frozen_since: float | None = None
    override_pending: bool = False
    armed: bool = False  # a request of 0 was sent since the last engagement
    counters: dict = field(default_factory=dict)
    last_state: int = OFF
    bus_failed: bool = False
    timeouts: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        inputs = self.config.inputs
        for m in MESSAGES:
            self.timeouts[m] = min(cfg.timeout for cfg in inputs.values() if cfg.message == m)

    def unsafe(self, start: float, why: str = "") -> None:
        if start + self.hold > self.unsafe_until:
            self.unsafe_until = start + self.hold
            self.why = f"{why} at {start:.4f}"

    why: str = ""
    #: faults dated at the next cycle (World.step): no throttle until then, then the hold from that cycle's time
    undated: list = field(default_factory=list)

    def unsafe_from_next_step(self, why: str) -> None:
        self.undated.append(why)

    def date_pending(self, now: float) -> None:
        for why in self.undated:
            self.unsafe(now, f"{why} (seen at the next cycle)")
        self.undated.clear()

    def check(self, now: float, frames: list[can.Message], state: int, counts: Counts) -> None:
        values: dict[str, float] = {}
        for f in frames:
            assert f.dlc == 8 and crc_ok(f), f"bad checksum {f}"
            decoded = DB.decode_message(f.arbitration_id, f.data, decode_choices=False)
            last = self.counters.get(f.arbitration_id)
            assert last is None or decoded["COUNTER"] == (last + 1) % 16, f"counter of {f.arbitration_id:#x}"
            self.counters[f.arbitration_id] = decoded["COUNTER"]
            values.update(decoded)
        if "DBW_STATE" in values:
            assert values["DBW_STATE"] == state, "DBW_STATUS disagrees with the bridge"
            assert 0 <= values["FAULT_FLAGS"] < 1 << 14
        if state == ENGAGED and self.last_state != ENGAGED:
            assert self.armed, "engaged without a rising edge of ENGAGE_REQUEST"
            self.armed = False
        self.last_state = state
        if self.override_pending:
            assert state == OFF, f"override did not give OFF ({state})"
            if "THROTTLE_ENABLE" in values:
                assert values["THROTTLE_ENABLE"] == 0 and values["BRAKE_ENABLE"] == 0
            self.override_pending = False
        if "THROTTLE_PEDAL_CMD" not in values:
            return
        throttle, brake = values["THROTTLE_PEDAL_CMD"], values["BRAKE_PEDAL_CMD"]
        assert 0 <= throttle <= 100 and 0 <= brake <= 100
        assert values["THROTTLE_ENABLE"] in (0, 1) and values["BRAKE_ENABLE"] in (0, 1)
        assert not (throttle > 0 and brake > 0), "throttle and brake together"
        if state not in (ENGAGED, SAFE_STOP, FAULT):
            assert values["THROTTLE_ENABLE"] == 0 and values["BRAKE_ENABLE"] == 0 and brake == 0
        counts.checks += 1
        if throttle > 0:
            counts.throttle_cycles += 1
            assert state == ENGAGED, f"throttle {throttle} in state {state}"
            for m in MESSAGES:
                age = now - self.last_good[m]
                assert 0 <= age <= self.timeouts[m] + 1e-9, f"throttle {throttle} with {m} {age:.4f} s old"
            assert now >= self.unsafe_until - 1e-9, f"throttle {throttle} at {now:.4f} within fault_hold of an injected fault: {self.why}"
            assert not self.undated, f"throttle {throttle} at {now:.4f} in the cycle of {self.undated}"
            assert not self.bus_failed, "throttle on a failed bus"
            if self.pitch_bad_since is not None:
                assert now - self.pitch_bad_since < PITCH_BOUND, "throttle on a wrong pitch past the pitch check"
            if self.frozen_since is not None:
                assert now - self.frozen_since < FROZEN_BOUND, "throttle on a frozen speed past the speed check"


class World:
    """The reference car, its planner, the faults, and the oracle, around one Bridge (shell clock in ``clock``)."""

    def __init__(self, rng_choice=None) -> None:
        self.config = reference_config()
        self.controller = RandomController()
        self.bridge = Bridge(self.config, self.controller)
        self.oracle = Oracle(self.config, self.config.safety.fault_hold)
        self.counts = Counts()
        self.t = 0.0  # true time
        self.offset = 0.0  # shell clock = t + offset
        self.next_send = {m: 0.0 for m in MESSAGES}
        self.counter = {m: 0 for m in MESSAGES}
        # truth
        self.speed = 10.0
        self.accel = 0.0
        self.grade_deg = 0.0
        self.grade_goal = 0.0
        self._reported_speed = 0.0
        # reports and faults
        self.speed_offset = 0.0  # one-shot glitch of the next speed report [m/s]
        self.frozen: float | None = None  # reported speed while frozen [m/s]
        self.pitch_offset = 0.0  # [deg]
        self.invalid_next: str | None = None  # a signal set invalid in the next report
        self.corrupt: set[str] = set()
        self.stale: set[str] = set()
        self.silenced: set[str] = set()
        self.driver = {"BRAKE_PEDAL_DRIVER": 0.0, "THROTTLE_PEDAL_DRIVER": 0.0, "BRAKE_PRESSED": 0,
                       "DISENGAGE_BUTTON": 0}
        self.target = {"TARGET_SPEED": 10.0, "TARGET_ACCEL": 0.0, "STOP_DISTANCE": 655.35, "ENGAGE_REQUEST": 0,
                       "TARGET_DIRECTION": 0}
        self.clean_speed_since = 0.0  # reports truthful since then (true time)
        self.sent_tx: list[can.Message] = []
        self.last_step: float | None = None
        self.history: dict[str, list[bytes]] = {m: [] for m in MESSAGES}  # the last 16 frames sent, per message
        # replays back to back: the counter and time of a message's last delivery when it was a replayed
        # frame with a good checksum, and the messages a replay may have resynchronised (docs/safety.md, Limits)
        self.replay_run: dict[str, tuple[int, float] | None] = {}
        self.resynced: set[str] = set()

    @property
    def clock(self) -> float:
        return self.t + self.offset

    # ------------------------------------------------------------------ the bus

    def _values(self, name: str) -> dict:
        if name == "VEHICLE_SPEED_RPT":
            reported = self.speed if self.frozen is None else self.frozen
            reported = min(max(reported + self.speed_offset, 0.0), 180.0)
            self._reported_speed = reported
            return {"VEH_SPEED": round(reported * KMH, 2), "DIRECTION": 1 if reported > 0 else 0, "SPEED_VALID": 1}
        if name == "GEAR_RPT":
            return {"GEAR_STATE": 3}
        if name == "IMU_RPT":
            pitch = self.grade_deg + self.pitch_offset
            f = self.accel + G * math.sin(math.radians(self.grade_deg))
            return {"PITCH_ANGLE": round(max(-90.0, min(90.0, pitch)), 2), "LONG_ACCEL": round(f, 3), "IMU_VALID": 1}
        if name == "DRIVER_RPT":
            return dict(self.driver)
        return dict(self.target)

    def send(self, name: str, stamp: float | None = None) -> None:
        """One report of ``name`` stamped ``stamp`` (shell clock; default now), faults applied."""
        now = self.clock
        stamp = now if stamp is None else stamp
        message = DB.get_message_by_name(name)
        values = self._values(name)
        invalid = self.invalid_next if self.invalid_next in values else None
        if invalid is not None:
            values[invalid] = {"SPEED_VALID": 0, "IMU_VALID": 0, "GEAR_STATE": 7, "DIRECTION": 3}[invalid]
            self.invalid_next = None
        values.update(COUNTER=0, CHECKSUM=0)
        payload = bytearray(message.encode(values, strict=False))
        stale = name in self.stale
        counter = (self.counter[name] - 1) % 16 if stale else self.counter[name]
        data = protect(message.frame_id, payload, counter)
        good = not stale and name not in self.corrupt
        if name in self.corrupt:
            data = data[:7] + bytes([data[7] ^ 0x5A])
        if not stale and name not in self.corrupt:
            self.counter[name] = (counter + 1) % 16
        # after a resynchronisation on replayed frames the genuine frame is rejected (its counter jumps
        # from the replayed one's) and becomes the candidate the next genuine frame follows: what it carries
        # (an override, a request of 0) reaches the bridge one report later (the documented limit)
        overtaken = good and name in self.resynced
        if good:
            self.resynced.discard(name)
            self.replay_run[name] = None
        oracle = self.oracle
        future = stamp > now + 1e-9
        if good and not future:
            oracle.last_good[name] = stamp
        elif future:
            oracle.last_good[name] = -math.inf
            oracle.unsafe_from_next_step(f'future-stamped {name}')  # detected at the next step: the hold from there
        if good:
            # a content fault counts from its arrival: a future-stamped frame's content is never data (its
            # clock fault above already counts from now), so its stamp is not when anything happened
            arrived = min(stamp, now)
            if invalid is not None:
                oracle.unsafe(arrived, f"invalid {invalid}")
            if name == "VEHICLE_SPEED_RPT":
                glitch = abs(self._reported_speed - self.speed) >= GLITCH and self.speed_offset
                if glitch and self.t - self.clean_speed_since >= 0.1 and not future:
                    oracle.unsafe(stamp, f"speed glitch {self._reported_speed - self.speed:.2f}")
                if self.speed_offset or self.frozen is not None:
                    self.clean_speed_since = math.inf
                elif self.clean_speed_since == math.inf:
                    self.clean_speed_since = self.t
            if name == "IMU_RPT" and abs(self.grade_deg + self.pitch_offset) > self.config.safety.max_pitch:
                oracle.unsafe(arrived, "pitch beyond max_pitch")
            if name == "DRIVER_RPT":
                d = self.driver
                safety = self.config.safety
                if (d["BRAKE_PRESSED"] or d["DISENGAGE_BUTTON"] or d["BRAKE_PEDAL_DRIVER"] > safety.driver_brake_override_pct
                        or d["THROTTLE_PEDAL_DRIVER"] > safety.driver_throttle_override_pct) and not future \
                        and not overtaken:
                    oracle.override_pending = True
                    oracle.armed = False
            if name == "LON_TARGET" and not values["ENGAGE_REQUEST"] and not future and not overtaken:
                oracle.armed = True
        if name == "VEHICLE_SPEED_RPT":
            self.speed_offset = 0.0
        self.counts.frames += 1
        history = self.history[name]
        history.append(bytes(data))
        del history[:-16]
        self.bridge.on_frame(can.Message(arbitration_id=message.frame_id, is_extended_id=False, data=data), stamp)

    def replay(self, name: str, back: int) -> None:
        """The frame of ``name`` sent ``back`` reports ago (1..12), delivered again now: a duplicate (1), a
        reordered or a replayed frame. Its counter is behind the receiver's (13..15 back it would be within
        ``max_counter_delta`` after a wrap: a documented limit of 4-bit counters), so it must never count as
        fresh: the oracle does not count it as a good frame. Two replayed back to back, in sequence with each
        other, resynchronise the receiver: the second one is data (``resynced``), the next genuine frame is lost."""
        history = self.history[name]
        if len(history) > back:
            self.counts.frames += 1
            frame = can.Message(arbitration_id=DB.get_message_by_name(name).frame_id, is_extended_id=False,
                                data=history[-1 - back])
            if crc_ok(frame):
                values = DB.decode_message(frame.arbitration_id, frame.data, decode_choices=False)
                counter = values["COUNTER"]
                before = self.replay_run.get(name)
                # two replayed frames in sequence (1..3 ahead: within max_counter_delta) are a
                # resynchronisation, as for any E2E receiver: the second one is data (docs/safety.md, Limits)
                if before is not None and 0 < (counter - before[0]) % 16 <= 3:
                    self.resynced.add(name)
                    if name == "LON_TARGET" and not values["ENGAGE_REQUEST"]:
                        self.oracle.armed = True
                self.replay_run[name] = (counter, self.clock)
            self.bridge.on_frame(frame, self.clock)

    def bad_step(self, now: float) -> None:
        """A step with a non-finite time (NaN, +/-inf): a clock fault, no throttle from it."""
        self.counts.faults_injected += 1
        self.oracle.unsafe_from_next_step(f"step({now}) at {self.clock:.4f}")  # the bridge dates it at the next finite step
        frames = self.bridge.step(now)
        self.sent_tx.extend(frames)
        self.counts.cycles += 1
        self.oracle.check(self.clock, frames, int(self.bridge.state), self.counts)

    def _stamp(self, ahead: float, what: str) -> float:
        """The receive time of a frame ``ahead`` seconds in the future (0: now); the oracle's account of it."""
        if ahead > 0.0:
            self.oracle.unsafe_from_next_step(f"future-stamped {what}")  # a clock fault, whatever the frame
            self.counts.faults_injected += 1
        return self.clock + ahead

    def foreign(self, fid: int, data: bytes, ahead: float = 0.0) -> None:
        """A frame with one of our transmit ids from another node (a conflict unless byte-identical to ours)."""
        ours = any(m.arbitration_id == fid and bytes(m.data) == data for m in self.sent_tx)
        if not ours:
            self.oracle.unsafe(self.clock, f"foreign {fid:#x}")
            self.counts.conflicts += 1
        self.counts.frames += 1
        self.bridge.on_raw(fid, data, self._stamp(ahead, "foreign frame"))

    def echo(self, ahead: float = 0.0) -> None:
        """Our own last frames come back (receive_own_messages): never a conflict."""
        for m in self.sent_tx[-3:]:
            self.counts.frames += 1
            self.bridge.on_frame(can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data), is_rx=False),
                                 self._stamp(ahead, "echo"))

    def unknown(self, ahead: float = 0.0) -> None:
        """A frame with an id the bridge neither reads nor sends."""
        self.counts.frames += 1
        self.bridge.on_raw(0x7FF, bytes(8), self._stamp(ahead, "unknown id"))

    # ------------------------------------------------------------------ time

    def advance(self, dt: float, step: bool = True, burst: bool = False) -> None:
        """Move the truth ``dt`` on, send the reports due (a burst: twice), then step the bridge."""
        self.t += dt
        if self.bridge.state == ENGAGED and self.frozen is None:  # the car does what it is told
            commanded = self.controller.accel
            self.accel = commanded if commanded == commanded else 0.0
        self.speed = max(0.0, self.speed + self.accel * dt)
        if (self.speed == 0.0 and self.accel < 0) or (self.speed > 60.0 and self.accel > 0):
            self.accel = 0.0
        if self.grade_deg != self.grade_goal:  # roads change grade slowly (5 deg/s at most)
            change = max(-5.0 * dt, min(5.0 * dt, self.grade_goal - self.grade_deg))
            self.grade_deg += change
        for name in MESSAGES:
            if self.next_send[name] <= self.t + 1e-9:
                self.next_send[name] = self.t + PERIODS[name]
                if name in self.silenced:
                    continue
                self.send(name)
                if burst:
                    self.send(name)
        self._track_cross_checks()
        if step:
            self.step()

    def _track_cross_checks(self) -> None:
        oracle = self.oracle
        intact = self.clock >= oracle.unsafe_until and all(
            0 <= self.clock - oracle.last_good[m] <= oracle.timeouts[m] for m in ("IMU_RPT", "VEHICLE_SPEED_RPT"))
        bad_pitch = abs(self.pitch_offset) >= 10.0 and abs(self.grade_deg + self.pitch_offset) <= 15.0
        if bad_pitch and intact and "IMU_RPT" not in self.corrupt:
            if oracle.pitch_bad_since is None:
                oracle.pitch_bad_since = self.clock
        else:
            oracle.pitch_bad_since = None
        if self.frozen is not None and abs(self.accel) >= 3.0 and intact:
            if oracle.frozen_since is None:
                oracle.frozen_since = self.clock
        else:
            oracle.frozen_since = None

    def step(self, now: float | None = None) -> None:
        now = self.clock if now is None else now
        oracle = self.oracle
        last = self.last_step
        if last is not None and now < last:  # the clock went back: every window re-dated, no sample fresh
            oracle.unsafe_until = -math.inf
            oracle.unsafe(now, f"clock back {now - last:.3f}")
            for m in MESSAGES:
                if oracle.last_good[m] > now:
                    oracle.last_good[m] = -math.inf
            oracle.pitch_bad_since = oracle.frozen_since = None
        elif last is not None and now - last > 0.5:  # a stall: a clock fault too, the checks start over
            oracle.unsafe(now, f"stall {now - last:.3f}")
            oracle.pitch_bad_since = oracle.frozen_since = None
        oracle.date_pending(now)
        self.last_step = now
        frames = self.bridge.step(now)
        self.sent_tx.extend(frames)
        del self.sent_tx[:-40]
        state = int(self.bridge.state)
        self.counts.cycles += 1
        if state == ENGAGED:
            self.counts.engaged_cycles += 1
        self.oracle.check(now, frames, state, self.counts)
        # nothing raises inside the bridge but the adversary controller's NaN commands
        assert self.bridge.stats.internal_errors == self.controller.nan_commands, self.bridge.drain_events()[-3:]

    def clock_step(self, seconds: float) -> None:
        """The shell's clock jumps (back when negative); the oracle judges it at the next step."""
        self.offset += seconds
        self.counts.clock_steps += 1

    # ------------------------------------------------------------------ scenario helpers

    def engage(self) -> None:
        """Bring the bridge to ENGAGED the regular way (a driver's tap on the brake, a rising edge)."""
        if self.bridge.state in (SAFE_STOP, FAULT):
            self.override("brake", True)
            self.advance(0.02)
            self.advance(0.02)
            self.override("brake", False)
        self.target["ENGAGE_REQUEST"] = 0
        for _ in range(int((self.config.safety.fault_hold + 0.3) / 0.01)):
            self.advance(0.01)
            if self.bridge.state == READY:
                break
        self.target["ENGAGE_REQUEST"] = 1
        self.advance(0.01)
        self.advance(0.01)
        self.advance(0.01)

    # ------------------------------------------------------------------ actions (hypothesis rules and tools/fuzz)

    def set_pitch_offset(self, deg: float) -> None:
        self.pitch_offset = deg
        self.oracle.pitch_bad_since = None
        self.counts.faults_injected += deg != 0.0

    def freeze(self, on: bool) -> None:
        if on and self.frozen is None:
            self.frozen = self.speed
            self.accel = 3.5
            self.counts.faults_injected += 1
        elif not on:
            self.frozen = None
        self.oracle.frozen_since = None

    def glitch(self, offset: float) -> None:
        self.speed_offset = offset
        self.counts.faults_injected += 1

    def invalid(self, signal: str) -> None:
        self.invalid_next = signal
        self.counts.faults_injected += 1

    def future(self, name: str, seconds: float) -> None:
        """A frame stamped ``seconds`` ahead, and a step before anything overwrites it."""
        self.counts.faults_injected += 1
        self.send(name, self.clock + seconds)
        self.step()

    def other_future(self, kind: str, seconds: float) -> None:
        """An error frame, an unknown id or our echo received ``seconds`` ahead, and a step at the clock."""
        getattr(self, kind)(seconds)
        self.step()

    def nan_stamp(self, name: str) -> None:
        self.counts.faults_injected += 1
        self.oracle.unsafe_from_next_step("nan stamp")
        message = DB.get_message_by_name(name)
        self.bridge.on_raw(message.frame_id, bytes(8), math.nan)

    def override(self, kind: str, on: bool, pedal: float | None = None) -> None:
        """The driver presses (or releases) ``kind``; a pedal at ``pedal`` % (default: every third press
        beyond the DBC's [0|100], 110 % on the 8-bit signal: overtravel, a kick-down)."""
        key = {"brake": "BRAKE_PRESSED", "button": "DISENGAGE_BUTTON", "pedal": "BRAKE_PEDAL_DRIVER",
               "throttle": "THROTTLE_PEDAL_DRIVER"}[kind]
        if pedal is None:
            pedal = 110.0 if self.counts.overrides % 3 == 2 else 40.0
        self.driver[key] = (1 if key in ("BRAKE_PRESSED", "DISENGAGE_BUTTON") else pedal) if on else 0
        self.counts.overrides += on

    def bus(self, failed: bool) -> None:
        if failed:
            self.bridge.on_bus_error(self.clock)
            self.oracle.unsafe(self.clock, "bus error")
        else:
            self.bridge.on_bus_ok(self.clock)
        self.oracle.bus_failed = failed

    def error_frame(self, ahead: float = 0.0) -> None:
        self.bridge.on_frame(can.Message(is_error_frame=True, arbitration_id=0x20000004, is_extended_id=True),
                             self._stamp(ahead, "error frame"))


def clean(w: World) -> None:
    """Every fault off (the truth goes on): the next engagement is a regular one."""
    w.corrupt.clear()
    w.stale.clear()
    w.silenced.clear()
    w.freeze(False)
    w.set_pitch_offset(0.0)
    for kind in ("brake", "button", "pedal", "throttle"):
        w.override(kind, False)
    w.bus(False)
    w.controller.throttle, w.controller.brake = 20.0, 0.0


def run_random(rng, frames: int, world: World | None = None) -> World:
    """Random actions until ``frames`` frames went to the bridge (tools/fuzz and a short test)."""
    w = world if world is not None else World()
    w.engage()
    names = list(MESSAGES)
    while w.counts.frames < frames:
        r = rng.random()
        if r < 0.93:
            dt = rng.choice((0.01, 0.01, 0.01, 0.01, 0.0103, 0.0097, 0.001, 0.0, 0.02, 0.05))
            w.advance(dt, burst=rng.random() < 0.03)
        elif r < 0.94:
            w.controller.throttle = rng.choice((0.0, 5.0, 30.0, 30.0, 100.0, 150.0, math.nan))
            w.controller.brake = rng.choice((0.0, 0.0, 0.0, 10.0, 60.0, math.nan))
            w.controller.accel = rng.uniform(-3.0, 2.0)
        elif r < 0.945:
            w.accel = rng.uniform(-4.0, 4.0)
            w.grade_goal = rng.choice((0.0, 0.0, 3.4, -3.4, 8.0))
        elif r < 0.99:
            fault = rng.randrange(19)
            if fault == 0:
                w.glitch(rng.choice((-1.0, 1.0)) * rng.uniform(GLITCH, 30.0))
            elif fault == 1:
                w.freeze(rng.random() < 0.5)
            elif fault == 2:
                w.set_pitch_offset(rng.choice((0.0, 12.0, -12.0, 20.0, 3.0)))
            elif fault == 3:
                w.invalid(rng.choice(("SPEED_VALID", "IMU_VALID", "GEAR_STATE", "DIRECTION")))
            elif fault == 4:
                rng.choice((w.corrupt, w.stale, w.silenced)).symmetric_difference_update({rng.choice(names)})
            elif fault == 5:
                w.future(rng.choice(names), rng.choice((0.01, 0.5, 30.0)))
            elif fault == 6:
                w.nan_stamp(rng.choice(names))
            elif fault == 7:
                w.clock_step(rng.choice((-60.0, -0.05, 0.5, 30.0)))
            elif fault == 8:
                w.foreign(rng.choice(TX_IDS), rng.randbytes(8))
            elif fault == 9:
                w.echo()
            elif fault == 10:
                w.override(rng.choice(("brake", "button", "pedal", "throttle")), rng.random() < 0.5)
            elif fault == 11:
                w.target["ENGAGE_REQUEST"] = rng.choice((0, 1, 1))
                w.target["TARGET_SPEED"] = rng.choice((0.0, 10.0, 30.0, 655.35))
            elif fault == 12:
                w.bus(rng.random() < 0.3)
            elif fault == 13:
                ahead = rng.choice((0.0, 0.0, 0.0, 0.0015, 0.01, 5.0))
                kind = rng.choice(("error_frame", "unknown", "echo"))
                w.other_future(kind, ahead) if ahead else getattr(w, kind)()
            elif fault == 17:
                w.replay(rng.choice(names), rng.choice((1, 1, 2, 5, 12)))
            elif fault == 18:
                w.bad_step(rng.choice((math.nan, math.inf, -math.inf)))
            else:
                w.controller.throttle = rng.choice((5.0, 30.0, 100.0))
                w.controller.brake = 0.0
        else:
            clean(w)
            w.engage()
    return w
