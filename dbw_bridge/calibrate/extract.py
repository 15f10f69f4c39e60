"""Recorded logs -> uniformly sampled time series for the calibration fit.

The config says where everything is: the ``speed``, ``long_accel``, ``pitch``,
``gear`` and ``direction`` input roles, and the pedal commands that were
driven. Commands come from the bridge's own command frames (the
``outputs.throttle`` / ``outputs.brake`` messages, ``command`` signal; only
frames with ``enable`` = 1 count) or, for a drive by a human, from the
vehicle's pedal reports (``driver_throttle_pedal`` / ``driver_brake_pedal``
roles). ``command_pct = throttle - brake``.

Every frame passes its message's E2E check first, as in the bridge; rejected
frames are counted and skipped, and so are speeds with ``speed_valid`` false
and IMU values with ``imu_valid`` false.

With the ``cruise_active`` role mapped, the car's own cruise control (ACC,
openpilot) drove while it is set: those samples are not driven (the pedal
reports read 0 % meanwhile, and the bridge's commands, if any, were not alone
either), nor ``cruise_settle_s`` after it clears, nor where no report of it is
younger than the role's timeout (nothing says it was off). They are counted
by reason (:class:`CruiseLeftOut`).
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from dbw_bridge.calibrate.conf import CalibrationConf
from dbw_bridge.calibrate.errors import CalibrationDataError
from dbw_bridge.canlog import MAX_TIME_GAP_S
from dbw_bridge.config import BridgeConfig
from dbw_bridge.e2e import E2EStatus
from dbw_bridge.errors import ConfigError
from dbw_bridge.decode import receive_batch
from dbw_bridge.inputs import STATUS_NAMES, build_rx_messages, config_rx, signal_readings
from dbw_bridge.replay import open_batch_sources

log = logging.getLogger(__name__)
_ACCEPTED_MAX = int(E2EStatus.NOT_PROTECTED)  # OK and NOT_PROTECTED carry values

CommandSource = Literal["auto", "commands", "pedals"]
COMMAND_SOURCES: tuple[str, ...] = ("auto", "commands", "pedals")

#: Input roles the extraction reads (``speed`` is the only one it cannot do without).
ROLES = ("speed", "long_accel", "imu_valid", "pitch", "gear", "direction",
         "driver_throttle_pedal", "driver_brake_pedal", "cruise_active")


@dataclass(frozen=True)
class CruiseLeftOut:
    """Samples that would have been driven, left out for the car's own cruise control [s of log time]."""

    active_s: float = 0.0  #: while ``inputs.cruise_active`` was set
    settling_s: float = 0.0  #: within ``cruise_settle_s`` after it stopped (cleared, or its reports came back)
    unknown_s: float = 0.0  #: no report of it younger than the role's timeout

    @property
    def total_s(self) -> float:
        """All of them."""
        return self.active_s + self.settling_s + self.unknown_s

    def text(self) -> str:
        """``"4.0 s while it drove, 2.0 s settling after it, 0.0 s without a fresh report"``."""
        return (f"{self.active_s:.1f} s while it drove, {self.settling_s:.1f} s settling after it, "
                f"{self.unknown_s:.1f} s without a fresh report")


@dataclass
class Segment:
    """One stretch of a log without gaps, on a uniform time grid.

    ``driven`` marks samples whose pedal command is known (commanded, enabled,
    fresh, no driver override, in drive, moving forwards).
    """

    source: str
    t: np.ndarray  #: [s], uniform, from the log's clock
    speed: np.ndarray  #: [m/s]
    accel: np.ndarray | None  #: IMU longitudinal acceleration [m/s^2], None when not mapped
    pitch: np.ndarray  #: [rad], zeros when not mapped
    command: np.ndarray  #: throttle - brake [%], NaN where unknown
    driven: np.ndarray  #: bool
    throttle: np.ndarray | None = None  #: throttle command [%], NaN where unknown (None: not split)
    brake: np.ndarray | None = None  #: brake command [%], NaN where unknown
    command_age: np.ndarray | None = None  #: age of the older of the two pedal commands [s]

    def __len__(self) -> int:
        return len(self.t)


@dataclass
class Extracted:
    """The time series of all logs and what the extraction saw."""

    segments: list[Segment]
    command_source: str  #: "commands" or "pedals"
    accel_source: str  #: "long_accel" or "speed"
    frames: Counter[str] = field(default_factory=Counter)  #: message name -> frames read
    rejected: Counter[str] = field(default_factory=Counter)  #: "message:status" -> frames refused
    #: what the car's own cruise control cost (None: ``inputs.cruise_active`` is not mapped)
    cruise: CruiseLeftOut | None = None

    @property
    def samples(self) -> int:
        """Total samples over all segments."""
        return sum(len(s) for s in self.segments)

    @property
    def driven_samples(self) -> int:
        """Samples with a known, driven command."""
        return int(sum(int(s.driven.sum()) for s in self.segments))


def check_config(config: BridgeConfig, command_source: CommandSource = "auto") -> None:
    """Raise :class:`ConfigError` when ``config`` cannot give what calibration needs.

    Needs the ``speed`` role and a command source: both pedal outputs (for
    ``commands``) or both driver pedal roles (for ``pedals``); ``auto`` needs one of them.
    """
    if command_source not in COMMAND_SOURCES:
        raise ValueError(f"command_source must be one of {COMMAND_SOURCES}, got {command_source!r}")
    where = config.source
    if "speed" not in config.inputs:
        raise ConfigError(f"{where}: inputs.speed: not mapped; calibration needs the vehicle speed")
    has_outputs = "throttle" in config.outputs and "brake" in config.outputs
    has_pedals = "driver_throttle_pedal" in config.inputs and "driver_brake_pedal" in config.inputs
    if command_source == "commands" and not has_outputs:
        missing = [r for r in ("throttle", "brake") if r not in config.outputs]
        raise ConfigError(f"{where}: outputs.{missing[0]}: not mapped; --command-source commands needs "
                          "the throttle and brake command messages")
    if command_source == "pedals" and not has_pedals:
        missing = [r for r in ("driver_throttle_pedal", "driver_brake_pedal") if r not in config.inputs]
        raise ConfigError(f"{where}: inputs.{missing[0]}: not mapped; --command-source pedals needs "
                          "the vehicle's throttle and brake pedal reports")
    if command_source == "auto" and not (has_outputs or has_pedals):
        # say what to map, and what is there: half a pair (a throttle without its brake) is not a source
        mapped = [f"outputs.{r}" for r in ("throttle", "brake") if r in config.outputs] + \
                 [f"inputs.{r}" for r in ("driver_throttle_pedal", "driver_brake_pedal") if r in config.inputs]
        state = "the config maps none of them" if not mapped else \
            f"the config maps only {' and '.join(mapped)}"
        raise ConfigError(f"{where}: calibration needs the pedal commands that were driven: map outputs.throttle "
                          "and outputs.brake (the bridge's command frames) or inputs.driver_throttle_pedal and "
                          "inputs.driver_brake_pedal (the car's pedal position reports in percent, for a drive "
                          f"by hand); {state}")


class _Series:
    """Timestamped values of one quantity, collected frame by frame."""

    __slots__ = ("t", "v")

    def __init__(self) -> None:
        self.t: list[np.ndarray] = []
        self.v: list[np.ndarray] = []

    def extend(self, t: np.ndarray, values: np.ndarray) -> None:
        self.t.append(np.asarray(t, dtype=float))
        self.v.append(np.asarray(values, dtype=float))

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        t = np.concatenate(self.t) if self.t else np.empty(0)
        v = np.concatenate(self.v) if self.v else np.empty(0)
        if len(t) > 1 and np.any(np.diff(t) < 0):
            order = np.argsort(t, kind="stable")
            t, v = t[order], v[order]
        return t, v

    def __len__(self) -> int:
        return sum(map(len, self.t))


_GEAR_CODES = {"park": 0.0, "reverse": 1.0, "neutral": 2.0, "drive": 3.0, "invalid": 4.0}
_DIRECTION_CODES = {"standstill": 0.0, "forward": 1.0, "reverse": 2.0, "invalid": 3.0}


def _read_log(path: Path, config: BridgeConfig, skip_bad_lines: bool, channel: str | None,
              frames: Counter[str], rejected: Counter[str],
              max_time_gap: float | None = MAX_TIME_GAP_S) -> dict[str, _Series]:
    """Decode one log into per-quantity series (roles, and the pedal outputs' command/enable), through
    the receive path's batch form (:mod:`dbw_bridge.decode`): whole arrays of frames at a time."""
    rx = build_rx_messages(config)
    series: dict[str, _Series] = {name: _Series() for name in (*ROLES, "throttle", "brake")}
    commands: dict[str, tuple[str, str, str]] = {}  # message -> (role, command signal, enable signal)
    for role in ("throttle", "brake"):
        out = config.outputs.get(role)
        if out is None:
            continue
        command, enable = out.signals["command"], out.signals["enable"]
        readings = signal_readings(config.codec.message(out.message), [command, enable])
        rx[out.frame_id] = config_rx(config, out.message, readings)
        commands[out.message] = (role, command, enable)
    receive = receive_batch(rx)
    wanted = set(ROLES)
    with open_batch_sources([path], {m.can_id for m in rx.values()}, skip_bad_lines=skip_bad_lines,
                            max_time_gap=max_time_gap, channels=frozenset({channel}) if channel else None,
                            ) as (batches, sources):
        for batch in batches:
            for part in receive(batch):
                name = part.rx.name
                status = part.columns.status
                frames[name] += len(status)
                for code, count in enumerate(np.bincount(status, minlength=len(STATUS_NAMES)).tolist()):
                    if count and code > _ACCEPTED_MAX:
                        rejected[f"{name}:{STATUS_NAMES[code]}"] += count
                t = batch.timestamps[part.rows]
                values = part.columns.values
                if name in commands:
                    role, command, enable = commands[name]
                    taken = part.columns.accepted
                    enabled = np.ma.getdata(values[enable]) == 1
                    level = np.where(enabled, np.ma.getdata(values[command]).astype(float), math.nan)
                    series[role].extend(t[taken], level[taken])
                    continue
                void = {}
                for flag, voided in (("speed_valid", ("speed",)), ("imu_valid", ("long_accel", "pitch"))):
                    if flag in values:  # a frame whose validity flag is unset carries none of those
                        unset = ~np.ma.getmaskarray(values[flag]) & ~np.ma.getdata(values[flag]).astype(bool)
                        for role in voided:
                            void[role] = unset
                for role, column in values.items():
                    if role not in wanted:
                        continue
                    here = ~np.ma.getmaskarray(column)
                    if role in void:
                        here &= ~void[role]
                    data = np.ma.getdata(column)[here]
                    if role == "gear":
                        data = np.array([_GEAR_CODES.get(str(v), 4.0) for v in data.tolist()], dtype=float)
                    elif role == "direction":
                        data = np.array([_DIRECTION_CODES.get(str(v), 3.0) for v in data.tolist()], dtype=float)
                    series[role].extend(t[here], np.asarray(data, dtype=float))
        bad = sum(s.bad_lines for s in sources)
        if bad:
            log.warning("%s: %d malformed lines skipped", path, bad)
    return series


def _hold(t_src: np.ndarray, v_src: np.ndarray, t: np.ndarray, max_age: float) -> np.ndarray:
    """Zero-order hold of ``v_src`` onto ``t``; NaN where the last value is older than ``max_age``."""
    return _hold_with_age(t_src, v_src, t, max_age)[0]


def _hold_with_age(t_src: np.ndarray, v_src: np.ndarray, t: np.ndarray,
                   max_age: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_hold` and the age of the held value at each point of ``t`` [s] (inf before the first)."""
    out = np.full(len(t), np.nan)
    if len(t_src) == 0:
        return out, np.full(len(t), np.inf)
    idx = np.searchsorted(t_src, t + 1e-9, side="right") - 1
    ok = idx >= 0
    age = np.where(ok, t - t_src[np.clip(idx, 0, None)], np.inf)
    ok &= age <= max_age
    out[ok] = v_src[idx[ok]]
    return out, age


def _interp(t_src: np.ndarray, v_src: np.ndarray, t: np.ndarray, max_gap: float) -> np.ndarray:
    """Linear interpolation onto ``t``; NaN where the neighbouring samples are more than ``max_gap`` apart."""
    out = np.full(len(t), np.nan)
    if len(t_src) < 2:
        return out
    out[:] = np.interp(t, t_src, v_src)
    j = np.searchsorted(t_src, t, side="left")
    lo = np.clip(j - 1, 0, len(t_src) - 1)
    hi = np.clip(j, 0, len(t_src) - 1)
    nearest = np.minimum(np.abs(t - t_src[lo]), np.abs(t_src[hi] - t))
    span = t_src[hi] - t_src[lo]
    bad = (nearest > max_gap) | (span > max_gap) | (t < t_src[0] - max_gap) | (t > t_src[-1] + max_gap)
    out[bad] = np.nan
    return out


def _grid(t_speed: np.ndarray, dt: float, gap: float) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """The sample instants ``t0 + k * dt`` over the stretches where the speed reports are at most
    ``gap`` apart, and each stretch's ``[start, end)`` index range.

    The instants are those of ``np.arange(t0, t_last + dt / 2, dt)`` (same arithmetic), but only
    inside the stretches: the memory is bounded by the data, not by the span of the log's time
    (a silence of a day between two drives costs nothing).
    """
    t0 = float(t_speed[0])
    delta = (t0 + dt) - t0  # what np.arange steps by
    breaks = np.flatnonzero(np.diff(t_speed) > gap)
    starts = np.concatenate(([0], breaks + 1))
    ends = np.concatenate((breaks, [len(t_speed) - 1]))
    pieces, ranges, n = [], [], 0
    for i, (a, b) in enumerate(zip(t_speed[starts], t_speed[ends])):
        k0 = 0 if i == 0 else int(math.ceil((a - t0) / dt))
        k1 = int(math.ceil((b + 0.5 * dt - t0) / dt))
        piece = t0 + np.arange(k0, max(k0, k1), dtype=float) * delta
        pieces.append(piece)
        ranges.append((n, n + len(piece)))
        n += len(piece)
    return np.concatenate(pieces), ranges


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, end)`` index ranges where ``mask`` is true."""
    if not mask.any():
        return []
    padded = np.concatenate(([False], mask, [False]))
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def _pedal_pair(series: dict[str, _Series], throttle_key: str, brake_key: str, config: BridgeConfig | None,
                grid: np.ndarray, gap: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Throttle and brake held onto ``grid`` (NaN where stale), and the age of the older of the two [s].

    With ``config`` (command frames), a pedal output the config does not map is 0 and ageless.
    """
    held = []
    for key in (throttle_key, brake_key):
        if config is not None and key not in config.outputs:
            held.append((np.zeros(len(grid)), np.zeros(len(grid))))
        else:
            held.append(_hold_with_age(*series[key].arrays(), grid, gap))
    (throttle, age_t), (brake, age_b) = held
    return throttle, brake, np.maximum(age_t, age_b)


def _cruise_masks(series: _Series, grid: np.ndarray, timeout: float,
                  settle_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where on ``grid`` the car's own cruise control drives (the flag set), where nothing says whether it
    does (no report younger than ``timeout``), and where it has just stopped: within ``settle_s`` after
    the end of either. The ends are taken from the reports' own times, not the grid's, so a cruise control
    that drove only between grid instants (in a gap of the speed reports) still has its settling after."""
    t, v = series.arrays()
    held = _hold(t, v, grid, timeout)
    unknown = ~np.isfinite(held)
    active = ~unknown & (held != 0)
    if len(t) == 0:
        return active, unknown, np.zeros(len(grid), dtype=bool)
    # Each report i covers [t_i, t_next): a set flag all of it, a clear one from t_i + timeout on (stale),
    # if the next report is that late. A piece's end is where the cruise control stopped driving (or its
    # reports came back), unless the next piece starts right there. The log's first report is no such
    # end: what comes before it is unknown (left out), and the first report says whether it drives.
    following = np.append(t[1:], np.inf)
    on = v != 0
    piece = on | (following > t + timeout)
    starts, ends = np.where(on, t, t + timeout)[piece], following[piece]
    stops = ends[np.append(starts[1:] > ends[:-1], True)]
    last = np.searchsorted(stops, grid, side="right") - 1
    since = np.where(last >= 0, grid - stops[np.clip(last, 0, None)], np.inf)
    settling = ~(active | unknown) & (since < settle_s - 1e-9)
    return active, unknown, settling


def extract(paths: Sequence[str | Path], config: BridgeConfig, conf: CalibrationConf | None = None,
            command_source: CommandSource = "auto", skip_bad_lines: bool = False,
            channel: str | None = None, max_time_gap: float | None = MAX_TIME_GAP_S) -> Extracted:
    """Read ``paths`` (any format :func:`~dbw_bridge.canlog.open_log` reads) into segments.

    Each log is its own set of segments (logs of different drives may
    overlap in time). A segment ends where the speed, or the mapped
    acceleration, is silent for more than ``conf.max_gap_s``.

    :raises ConfigError: the config lacks the speed role or a command source.
    :raises CalibrationDataError: a log has no speed frames, or no log holds
        driven commands (also: the car's own cruise control covers all of them);
        the message names the message and signal missing.
    :raises LogFormatError, OSError: a log cannot be read.
    """
    conf = conf or CalibrationConf()
    check_config(config, command_source)
    if not paths:
        raise ValueError("no logs given")
    frames: Counter[str] = Counter()
    rejected: Counter[str] = Counter()
    per_log = [(Path(p), _read_log(Path(p), config, skip_bad_lines, channel, frames, rejected, max_time_gap))
               for p in paths]

    speed_cfg = config.inputs["speed"]
    for path, series in per_log:
        if len(series["speed"]) < 2:
            raise CalibrationDataError(
                f"{path}: no {speed_cfg.message}.{speed_cfg.signals[0]} frames (inputs.speed) that pass their "
                f"E2E check; calibration needs the vehicle speed")

    has_commands = any(np.isfinite(s["throttle"].arrays()[1]).any() or np.isfinite(s["brake"].arrays()[1]).any()
                       for _, s in per_log if len(s["throttle"]) or len(s["brake"]))
    has_pedals = any(len(s["driver_throttle_pedal"]) and (s["driver_throttle_pedal"].arrays()[1] > 0).any()
                     for _, s in per_log)
    source = command_source
    if source == "auto":
        source = "commands" if has_commands else ("pedals" if has_pedals else "commands")
    if source == "commands" and not has_commands:
        names = " / ".join(f"{config.outputs[r].message}.{config.outputs[r].signals['command']}"
                           for r in ("throttle", "brake") if r in config.outputs)
        enables = " / ".join(f"{config.outputs[r].message}.{config.outputs[r].signals['enable']}"
                             for r in ("throttle", "brake") if r in config.outputs)
        hint = "" if command_source == "commands" else (
            "; nor do the driver pedal reports (inputs.driver_throttle_pedal) show any throttle")
        raise CalibrationDataError(
            f"{', '.join(str(p) for p, _ in per_log)}: no driven pedal commands: no {names} frames with "
            f"{enables} = 1 (outputs.throttle, outputs.brake){hint}")
    if source == "pedals" and not has_pedals:
        cfg = config.inputs["driver_throttle_pedal"]
        raise CalibrationDataError(
            f"{', '.join(str(p) for p, _ in per_log)}: no throttle in {cfg.message}.{cfg.signals[0]} "
            "(inputs.driver_throttle_pedal): the pedal reports show no calibration drive")

    use_imu = "long_accel" in config.inputs and any(len(s["long_accel"]) >= 2 for _, s in per_log)
    if "long_accel" in config.inputs and not use_imu:
        log.warning("no %s frames (inputs.long_accel): acceleration from differentiated speed",
                    config.inputs["long_accel"].message)
    if "pitch" not in config.inputs:
        log.warning("inputs.pitch not mapped: assuming a flat road (no slope correction)")

    segments: list[Segment] = []
    dt = conf.sample_period_s
    gap = conf.max_gap_s
    cruise_cfg = config.inputs.get("cruise_active")
    cruise_counts = np.zeros(3, dtype=np.int64)  # driven samples left out: active, settling, unknown
    for path, series in per_log:
        t_speed, v_speed = series["speed"].arrays()
        grid, stretches = _grid(t_speed, dt, gap)
        speed = _interp(t_speed, v_speed, grid, gap)
        accel = None
        if use_imu:
            accel = _interp(*series["long_accel"].arrays(), grid, gap)
        present = np.isfinite(speed) if accel is None else np.isfinite(speed) & np.isfinite(accel)
        pitch = np.zeros(len(grid))
        if len(series["pitch"]) >= 2:
            pitch = _interp(*series["pitch"].arrays(), grid, gap)
            present &= np.isfinite(pitch)
        if source == "commands":
            throttle, brake, age = _pedal_pair(series, "throttle", "brake", config, grid, gap)
            command = throttle - brake
            for role in ("driver_throttle_pedal", "driver_brake_pedal"):
                if len(series[role]):
                    pedal = _hold(*series[role].arrays(), grid, max(gap, 0.5))
                    command = np.where(pedal > 0, np.nan, command)  # the driver's pedal overrides
        else:
            throttle, brake, age = _pedal_pair(series, "driver_throttle_pedal", "driver_brake_pedal", None, grid, gap)
            command = throttle - brake
        unknown = ~np.isfinite(command)
        throttle = np.where(unknown, np.nan, throttle)
        brake = np.where(unknown, np.nan, brake)
        driven = np.isfinite(command)
        if len(series["gear"]):
            gear = _hold(*series["gear"].arrays(), grid, max(gap, 1.0))
            driven &= gear == _GEAR_CODES["drive"]
        if len(series["direction"]):
            direction = _hold(*series["direction"].arrays(), grid, max(gap, 1.0))
            driven &= direction != _DIRECTION_CODES["reverse"]
        cruise = None
        if cruise_cfg is not None:
            active, unknown, settling = _cruise_masks(series["cruise_active"], grid, cruise_cfg.timeout,
                                                      conf.cruise_settle_s)
            cruise = (active, settling, unknown)
        runs = [(lo + a, lo + b) for lo, hi in stretches for a, b in _runs(present[lo:hi])]
        for start, end in runs:
            if end - start < 2:
                continue
            sl = slice(start, end)
            here = driven[sl] & present[sl]
            if cruise is not None:
                cruise_counts += [int((here & mask[sl]).sum()) for mask in cruise]
                here &= ~(cruise[0][sl] | cruise[1][sl] | cruise[2][sl])
            segments.append(Segment(
                source=str(path), t=grid[sl], speed=speed[sl],
                accel=None if accel is None else accel[sl], pitch=pitch[sl],
                command=command[sl], driven=here,
                throttle=throttle[sl], brake=brake[sl], command_age=age[sl]))
        log.info("%s: %.1f s of data in %d segment(s)", path, (len(grid) - 1) * dt,
                 sum(1 for s in segments if s.source == str(path)))
    left_out = None
    if cruise_cfg is not None:
        left_out = CruiseLeftOut(*(float(n) * dt for n in cruise_counts))
        log.info("%.1f s of driven samples left out for the car's own cruise control (inputs.cruise_active): %s",
                 left_out.total_s, left_out.text())
        if left_out.total_s > 0 and not any(s.driven.any() for s in segments):
            raise CalibrationDataError(
                f"{', '.join(str(p) for p, _ in per_log)}: every driven sample is left out for the car's own "
                f"cruise control (inputs.cruise_active, {cruise_cfg.message}.{cruise_cfg.signals[0]}): "
                f"{left_out.total_s:.1f} s ({left_out.text()}); calibration needs a drive by hand or by the "
                "bridge with the cruise control off")
    result = Extracted(segments, source, "long_accel" if use_imu else "speed", frames, rejected, left_out)
    if result.driven_samples == 0:
        raise CalibrationDataError(
            f"{', '.join(str(p) for p, _ in per_log)}: the {source} never overlap the speed"
            f"{' and acceleration' if use_imu else ''} reports in drive: no driven samples")
    for key, count in sorted(rejected.items()):
        log.warning("%d frames of %s rejected by their E2E check", count, key.replace(":", " (") + ")")
    return result


def iter_driven(segments: Iterable[Segment]) -> Iterable[Segment]:
    """The segments that hold at least one driven sample."""
    return (s for s in segments if s.driven.any())
