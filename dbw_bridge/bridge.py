"""The bridge core: received frames in, one control cycle, command frames out.

:class:`Bridge` is pure: no I/O, no clock of its own, no global state. The
daemon, the replay tool and the simulator all drive the same object:

- :meth:`Bridge.on_frame` (or the allocation-free :meth:`Bridge.on_raw`) for
  every received frame, with the time it was received;
- :meth:`Bridge.step` once per control period, returning the frames to send;
- :meth:`Bridge.on_bus_error` when the shell's bus fails (send raised,
  bus-off, interface down), :meth:`Bridge.on_bus_ok` when it works again;
- :meth:`Bridge.shutdown_frames` for the last frames before the bus closes.

The bridge routes and the supervisor decides. A received frame is E2E-checked
and decoded whole or rejected whole (counted by reason), and each role value
it carries is judged by the supervisor's on-arrival plausibility check; a
frame with one of the bridge's own transmit IDs goes to the transmit-ID
conflict monitor. Each :meth:`step` asks the
:class:`~dbw_bridge.safety.supervisor.Supervisor` for the cycle's faults and
state, runs the controller only while ENGAGED, and lets the supervisor decide
the pedals. Frames are built by one function (:meth:`_frames`) for every
cycle, the error path and shutdown.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import can

from dbw_bridge.config import BridgeConfig, OutputConfig
from dbw_bridge.control.longitudinal import LonController
from dbw_bridge.control.types import Direction, Gear, LonCommand, LonState, LonTarget
from dbw_bridge.e2e import E2EStatus
from dbw_bridge.inputs import build_rx_messages
from dbw_bridge.safety import DbwState, Fault, PedalCommand
from dbw_bridge.safety.conflict import EXTENDED
from dbw_bridge.physics import GRAVITY
from dbw_bridge.safety.faults import ROLE_TIMEOUT_FLAG, fault_names
from dbw_bridge.safety.supervisor import Assessment, Supervisor
from dbw_bridge.txframe import ProtectedTx

_GEARS = {g.name.lower(): g for g in Gear}
_BAD_DLC = E2EStatus.BAD_DLC
_NOT_PROTECTED = E2EStatus.NOT_PROTECTED
_COUNTER_JUMP = E2EStatus.COUNTER_JUMP
_ENGAGED = DbwState.ENGAGED
_INF = math.inf
_FAULTS: dict[int, Fault] = {}


def _fault(bits: int) -> Fault:
    """``Fault(bits)``, memoised: building an IntFlag costs microseconds, once per cycle (2**14 at most)."""
    flag = _FAULTS.get(bits)
    if flag is None:
        flag = _FAULTS[bits] = Fault(bits)
    return flag


@dataclass(frozen=True, slots=True)
class Event:
    """Something the shells should log: a state transition or a fault edge."""

    time: float
    kind: str  # "transition", "fault", "internal_error"
    detail: str


@dataclass(slots=True)
class BridgeStats:
    """Counters since start: what the bridge received and rejected."""

    frames: int = 0
    unknown_id: int = 0
    remote_frames: int = 0
    error_frames: int = 0
    bus_errors: int = 0
    cycles: int = 0
    rejected: Counter = field(default_factory=Counter)  # (message, reason) -> count
    accepted: Counter = field(default_factory=Counter)  # message -> count
    timeouts: Counter = field(default_factory=Counter)  # role -> count of timeout onsets
    internal_errors: int = 0
    tx_conflicts: int = 0  # frames with one of our transmit IDs from another node
    own_echoes: int = 0  # our own frames received back (receive_own_messages)
    bad_stamps: int = 0  # frames received with a non-finite time (dropped)

    def as_dict(self) -> dict[str, Any]:
        """A JSON-friendly copy."""
        return {
            "frames": self.frames,
            "unknown_id": self.unknown_id,
            "remote_frames": self.remote_frames,
            "error_frames": self.error_frames,
            "bus_errors": self.bus_errors,
            "cycles": self.cycles,
            "accepted": dict(self.accepted),
            "rejected": {f"{m}:{r}": n for (m, r), n in sorted(self.rejected.items())},
            "timeouts": dict(self.timeouts),
            "internal_errors": self.internal_errors,
            "tx_conflicts": self.tx_conflicts,
            "own_echoes": self.own_echoes,
            "bad_stamps": self.bad_stamps,
        }


@dataclass(slots=True)
class CycleRecord:
    """What one :meth:`Bridge.step` saw and decided (for status lines, logs and replay)."""

    time: float
    state: DbwState
    faults: Fault
    speed: float
    gear: str
    pitch: float
    target_speed: float
    target_accel: float
    command: PedalCommand
    debug: Any  # the controller's LonDebug, or None when it did not run


class _Tx:
    """One output role: which signal carries each field, clamped into range, and its schedule.

    The schedule counts calls, as the shells step the bridge once per control cycle: an output goes
    out every ``every`` cycles (its period in cycles), whatever the wake-up jitter. A shell stepping
    far faster than the cycle cannot flood the bus: an output also waits a quarter of its period
    since it last went out (never after the clock went back, or at a non-finite time). A pedal output
    (``pedal``) also goes out in the cycle the state changes, off its schedule: an override's ENABLE = 0
    or SAFE_STOP's brake must not wait for a period of several cycles.
    """

    __slots__ = ("_clamps", "calls", "every", "fields", "key", "last_sent", "min_gap", "pedal", "recent", "tx")

    def __init__(self, config: BridgeConfig, cfg: OutputConfig) -> None:
        message_cfg = config.messages[cfg.message]
        self.tx = ProtectedTx(config.codec, cfg.message, message_cfg.e2e, message_cfg.e2e_options)
        self.key = self.tx.frame_id | (EXTENDED if self.tx.is_extended_id else 0)
        self.recent: deque = deque()  # the conflict monitor's history of this id (set by the Bridge)
        self.every = max(1, round(cfg.period / config.cycle_time))
        self.calls = self.every  # calls since it last went out: the first call sends
        self.min_gap = 0.25 * cfg.period
        self.last_sent = -math.inf
        self.fields = dict(cfg.signals)
        self.pedal = cfg.role in ("throttle", "brake")
        self._clamps = {name: (signal, *self.tx.limits[signal]) for name, signal in self.fields.items()}

    def frame(self, values: dict[str, float], now: float) -> can.Message:
        """The protected frame carrying ``values`` (field -> value), each clamped to its signal's range."""
        target = self.tx.values
        clamps = self._clamps
        for name, value in values.items():
            signal, lo, hi = clamps[name]
            # min(max(value, lo), hi) without the two builtin calls (the same object, NaN kept)
            target[signal] = lo if value < lo else (hi if value > hi else value)  # noqa: FURB136
        return self.tx.frame(now)


class Bridge:
    """The drive-by-wire core. See the module docstring for how shells drive it."""

    def __init__(self, config: BridgeConfig, controller: LonController | None = None) -> None:
        if config.calibration is None and ("throttle" in config.outputs or "brake" in config.outputs):
            raise ValueError(f"{config.source}: pedal outputs need a calibration table")
        self.config = config
        self.stats = BridgeStats()
        self._events: deque[Event] = deque(maxlen=1000)
        self.supervisor = Supervisor(config, self._event, self.stats.timeouts)
        samples = self.supervisor.samples
        self._rx = build_rx_messages(config)
        self.supervisor.guard_messages({rx.name: fid for fid, rx in self._rx.items()})
        # per frame id: (extended, length, E2E check, decoder, the supervisor's plan for its roles, name,
        # on a multiplexed message the page's plan and values (see RxMessage.paged), the supervisor's
        # counter-against-time judge (None without a counter or a period) and the E2E receiver); the
        # length rule and E2E check of RxMessage.check, inline
        self._rx_fast: dict[int, tuple] = {}
        for fid, rx in self._rx.items():
            counter_clock = self.supervisor.counter_clock(rx.scheme.counter_modulus, config.messages[rx.name].period,
                                                          rx.max_counter_delta)
            self._rx_fast[fid] = (
                rx.layout.is_extended_frame, rx.length, rx.receiver.check, config.codec.decoder(fid),
                samples.plan(rx.readings), rx.name, rx.paged(samples.plan) if rx.is_multiplexed else None,
                counter_clock.judge if counter_clock is not None else None, rx.receiver,
            )
        self._rejects = self.supervisor.rejects  # the same dict (guard_messages made it above)
        self._last_values = MappingProxyType(samples.value)
        self._clock = self.supervisor.clock
        self._record = samples.record
        accel = config.inputs.get("long_accel")
        self._specific_force = accel is not None and accel.kind == "specific_force"
        stop_max = config.inputs.get("stop_distance")
        self._no_stop_at = stop_max.maximum if stop_max is not None and stop_max.maximum is not None else math.inf
        # control and outputs
        self.controller = controller
        if controller is None and config.calibration is not None:
            self.controller = LonController(config.control, config.calibration)
        self._tx = {role: _Tx(config, cfg) for role, cfg in config.outputs.items()}
        for tx in self._tx.values():
            tx.recent = self.supervisor.conflict.history(tx.key)
        self._states = config.outputs["status"].state_values if "status" in config.outputs else None
        self._frames_state: DbwState | None = None  # the state of the last frames built (see _Tx)
        self.last_cycle: CycleRecord | None = None
        # required inputs start out missing: that is the start-up state, not a fault edge to report
        self._faults_prev = 0
        for role, cfg in config.inputs.items():
            if cfg.required:
                self._faults_prev |= int(ROLE_TIMEOUT_FLAG.get(role, Fault.IMPLAUSIBLE))

    @property
    def state(self) -> DbwState:
        """The supervisor's state after the last cycle."""
        return self.supervisor.state

    # ------------------------------------------------------------------ inputs

    def on_frame(self, msg: can.Message, now: float) -> None:
        """Take one received frame (any id, error and remote frames included)."""
        if msg.is_error_frame or msg.is_remote_frame:
            stats = self.stats
            stats.frames += 1
            if not self._stamp_ok(now):
                return
            if msg.is_error_frame:
                stats.error_frames += 1
                self.supervisor.bus_error(now)
            else:
                stats.remote_frames += 1
            return
        self.on_raw(msg.arbitration_id, msg.data, now, msg.is_extended_id)

    def _stamp_ok(self, now: float) -> bool:
        """Note a frame's receive time for the clock guard; False (dropped, counted) when it is not finite."""
        clock = self._clock
        if not -_INF < now < _INF:
            self.stats.bad_stamps += 1
            clock.stamp_anomaly(now)
            return False
        if now > clock.latest:
            clock.latest = now
        return True

    def on_raw(self, frame_id: int, data: bytes | bytearray, now: float, is_extended_id: bool = False) -> None:
        """Take one received data frame without a ``can.Message`` (the replay fast path)."""
        stats = self.stats
        stats.frames += 1
        clock = self._clock
        if not -_INF < now < _INF:  # a non-finite receive time: nothing can be judged against it
            stats.bad_stamps += 1
            clock.stamp_anomaly(now)
            return
        if now > clock.latest:  # every frame's receive time is judged in the next cycle (ClockGuard),
            clock.latest = now  # whatever the frame turns out to be (the same test as _stamp_ok, inline)
        entry = self._rx_fast.get(frame_id)
        if entry is None or entry[0] != is_extended_id:
            self._foreign(frame_id, data, now, is_extended_id)
            return
        extended, length, check, decode, plan, name, paged, counter_time, receiver = entry
        status = check(data) if len(data) == length else _BAD_DLC
        rejects = self._rejects
        if status > _NOT_PROTECTED:
            # the counter's advance is judged against the last accepted frame and the elapsed time
            # (CounterClock): a replayed or reordered frame is no resynchronisation, and the receiver
            # forgets the counter it adopted, so that the next genuine frame is not lost
            if status is not _COUNTER_JUMP or counter_time is None or not counter_time(receiver.last_counter, now):
                if status is _COUNTER_JUMP and counter_time is not None:
                    receiver.reset()
                stats.rejected[(name, status.name)] += 1
                rejects[frame_id] += 1
                return
        elif counter_time is not None and not counter_time(receiver.last_counter, now):
            # within the E2E window, but further ahead than the elapsed time explains (a 4-bit counter
            # wrapped round by a late replay) or a repeat of the last accepted one after a reset
            receiver.reset()
            stats.rejected[(name, "LATE_COUNTER")] += 1
            rejects[frame_id] += 1
            return
        if paged is None:
            decoded = decode(data)
        else:  # a multiplexed message: only the roles on the frame's page are received
            plan, decoded = paged(data)
            if plan is None:  # its multiplexer value selects no page: it carries nothing (not an E2E reject)
                stats.rejected[(name, "NO_PAGE")] += 1
                return
        rejects[frame_id] = 0
        stats.accepted[name] += 1
        self._record(plan, decoded, now)

    def _foreign(self, frame_id: int, data: bytes | bytearray, now: float, is_extended_id: bool) -> None:
        """A frame the bridge does not read: one with our transmit ID is our echo or a conflict."""
        key = frame_id | (EXTENDED if is_extended_id else 0)
        conflict = self.supervisor.conflict
        if key not in conflict:
            self.stats.unknown_id += 1
            return
        already = conflict.faulted(now)
        if conflict.received(key, data, now):
            self.stats.tx_conflicts += 1
            if not already:
                self._event(now, "fault", f"transmit-ID conflict: {frame_id:#x} sent by another node")
        else:
            self.stats.own_echoes += 1

    def on_bus_error(self, now: float) -> None:
        """The shell's bus failed (send raised, bus-off, interface down): CAN-bus fault, SAFE_STOP if engaged."""
        self.stats.bus_errors += 1
        self.supervisor.bus_failure(now)

    def on_bus_ok(self, now: float) -> None:
        """The shell's bus works again (reopened, a send succeeded)."""
        self.supervisor.bus_failed = False

    # ------------------------------------------------------------------ step

    def step(self, now: float) -> list[can.Message]:
        """Run one control cycle at time ``now``; return the frames to send now."""
        try:
            return self._step(now)
        except Exception as error:  # never die: the safe reaction, and a report
            self.stats.internal_errors += 1
            self._event(now, "internal_error", f"bridge step raised {type(error).__name__}: {error}")
            return self._failed(now)

    def _step(self, now: float) -> list[can.Message]:
        self.stats.cycles += 1
        supervisor = self.supervisor
        a = supervisor.assess(now)
        previous = supervisor.state
        state = supervisor.decide(a)
        command: LonCommand | None = None
        if state == _ENGAGED:
            try:
                command = self._control(a, previous != _ENGAGED)
            except Exception as error:
                self.stats.internal_errors += 1
                self._event(now, "internal_error", f"controller raised {type(error).__name__}: {error}")
                state = supervisor.controller_failed(a, state)
        faults, pedals = supervisor.outputs(a, state, command)
        self._faults_event(now, faults)
        usable = a.usable
        self.last_cycle = CycleRecord(
            time=now,
            state=state,
            faults=_fault(faults),
            speed=usable.get("speed", math.nan),
            gear=a.gear,
            pitch=usable.get("pitch", 0.0),
            target_speed=usable.get("target_speed", 0.0),
            target_accel=usable.get("target_accel", 0.0),
            command=pedals,
            debug=command.debug if command is not None else None,
        )
        return self._frames(now, state, faults, pedals)

    def _failed(self, now: float) -> list[can.Message]:
        """The frames of a cycle whose own processing raised (see ``Supervisor.failed_cycle``).

        If even this path fails, nothing is sent: the vehicle falls back to the driver after its
        command timeout.
        """
        try:
            state, faults, pedals = self.supervisor.failed_cycle(now)
            self.last_cycle = CycleRecord(now, state, Fault(faults), math.nan, "invalid", 0.0, 0.0, 0.0, pedals, None)
            return self._frames(now, state, faults, pedals)
        except Exception as error:  # noqa: BLE001  (the last resort: report, send nothing)
            self.stats.internal_errors += 1
            self._event(now, "internal_error", f"error path raised {type(error).__name__}: {error}")
            return []

    def _control(self, a: Assessment, engaging: bool) -> LonCommand:
        controller = self.controller
        if controller is None:
            raise RuntimeError("no controller configured")
        usable = a.usable
        accel = usable.get("long_accel")
        pitch = usable.get("pitch", 0.0)
        if accel is not None and self._specific_force:
            accel = accel - GRAVITY * math.sin(pitch) if "pitch" in usable else None
        if engaging:
            controller.reset()
            controller.engage(accel)
        stop = usable.get("stop_distance", math.inf)
        if stop >= self._no_stop_at - 1e-9:
            stop = math.inf
        direction = Direction.REVERSE if a.direction == "reverse" else Direction.FORWARD
        state = LonState(speed_mps=usable["speed"], gear=_GEARS.get(a.gear, Gear.INVALID), pitch_rad=pitch,
                         accel_mps2=accel)
        target = LonTarget(speed_mps=usable["target_speed"], accel_mps2=usable.get("target_accel", 0.0),
                           stop_distance_m=stop, direction=direction)
        command = controller.compute(state, target, a.dt)
        if not (math.isfinite(command.throttle_pct) and math.isfinite(command.brake_pct)):
            raise ArithmeticError(f"controller returned a non-finite command {command!r}")
        return command

    def shutdown_frames(self, now: float) -> list[can.Message]:
        """The last frames before the shell closes the bus: ENABLE = 0, 0 % and DBW_STATE OFF.

        The bridge is OFF afterwards; the E2E counters continue from the last cycle.
        """
        self.supervisor.shutdown(now)
        faults = int(self.last_cycle.faults) if self.last_cycle is not None else 0
        return self._frames(now, DbwState.OFF, faults, PedalCommand(), every_output=True)

    def not_sent(self, frames: Sequence[can.Message]) -> None:
        """Frames of the last :meth:`step` that the shell did not put on the bus (bus down, send failed).

        Their E2E counters are given back, so the next frames carry them: each
        output's counter advances exactly once per frame on the wire, and an
        outage never brings a frame back with the counter the vehicle saw last.
        """
        for frame in reversed(frames):
            for tx in self._tx.values():
                if tx.tx.frame_id == frame.arbitration_id:
                    tx.tx.give_back(frame)
                    break

    def _frames(self, now: float, state: DbwState, faults: int, pedals: PedalCommand,
                every_output: bool = False) -> list[can.Message]:
        """The frames of one cycle (every cycle, the error path and shutdown): the outputs due at ``now``.

        An output that cannot be encoded is left out and reported; the others still go.
        """
        frames = []
        enable = 1.0 if pedals.enable else 0.0
        changed = state is not self._frames_state  # the pedal outputs go out at once (see _Tx)
        self._frames_state = state
        for role, tx in self._tx.items():
            tx.calls += 1
            if not every_output and not (changed and tx.pedal):  # due: see _Tx (NaN gaps and negative ones send)
                gap = now - tx.last_sent
                if tx.calls < tx.every or 0.0 <= gap < tx.min_gap:
                    continue
            if role == "throttle":
                values = {"command": pedals.throttle_pct, "enable": enable}
            elif role == "brake":
                values = {"command": pedals.brake_pct, "enable": enable}
            else:  # status (config.OUTPUT_ROLES)
                values = {"state": self._states[state.name]}  # type: ignore[index]
                if "fault_flags" in tx.fields:
                    values["fault_flags"] = faults
                if "accel_cmd" in tx.fields:
                    values["accel_cmd"] = pedals.accel_cmd
            try:
                msg = tx.frame(values, now)
            except Exception as error:  # noqa: BLE001  (send what can be sent)
                self.stats.internal_errors += 1
                self._event(now, "internal_error", f"{role} frame not sent: {type(error).__name__}: {error}")
                continue
            tx.calls = 0
            tx.last_sent = now
            tx.recent.append(msg.data)  # our own echo, should it come back
            frames.append(msg)
        return frames

    # ------------------------------------------------------------------ reports

    def _faults_event(self, now: float, faults: int) -> None:
        new = faults & ~self._faults_prev
        if new:
            self._event(now, "fault", f"raised {fault_names(new)}")
        self._faults_prev = faults

    def _event(self, now: float, kind: str, detail: str) -> None:
        self._events.append(Event(now, kind, detail))

    def drain_events(self) -> list[Event]:
        """Events since the last call, oldest first (the shells log them)."""
        if not self._events:  # the usual cycle: nothing to copy
            return []
        events = list(self._events)
        self._events.clear()
        return events

    @property
    def last_values(self) -> Mapping[str, Any]:
        """The last decoded value of every role seen so far, fresh or not (a read-only view)."""
        return self._last_values

    def role_value(self, role: str, now: float) -> Any:
        """The role's last value if it is fresh and plausible, else None (for status and logs)."""
        return self.supervisor.usable_value(now, role)
