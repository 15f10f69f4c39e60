"""The last sample of every input role, as judged on arrival, and how long an implausible one is remembered.

:class:`InputSamples` is what the bridge hands each accepted frame's decoded
values to (:meth:`InputSamples.record`, which judges and stores them) and what
the supervisor reads each cycle: the snapshot of the cycle's inputs. Per role it keeps the last
value, its receive time, whether that sample was plausible, and when a sample
was last implausible (the latch: the role counts as implausible until
``fault_hold`` after that).

Which judge a role gets (:func:`make_judge`):

- speed: range, then the rate check at ``max_speed_jump_accel``;
- pitch: within +/- ``max_pitch``, then the rate check at ``max_pitch_rate``;
- long_accel: within the physical bound (``max_speed_jump_accel``, plus g for
  a specific-force accelerometer);
- target_accel: not above ``max_speed_jump_accel`` (braking requests of any size are
  followed, limited by the controller's ``min_acc``);
- other numeric roles: their DBC range (NaN is never plausible);
- validity flags (``speed_valid``, ``imu_valid``): must be set, and an unset
  flag makes every other role of its frame implausible too;
- enums (gear, direction, target_direction): a raw value the config maps.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from dbw_bridge.physics import GRAVITY
from dbw_bridge.safety.plausibility import RateJudge

#: How ``InputSamples.record`` judges a role (plain ints: the per-frame loop compares them inline,
#: saving a function call per role value, ~8 per cycle): no check, a validity flag, a known enum
#: value, a range, a rate judge.
NONE, FLAG, ENUM, RANGE, RATE = range(5)

if TYPE_CHECKING:
    from dbw_bridge.config import BridgeConfig


_NEVER = -math.inf
#: Roles that vouch for the other roles of their own frame.
VALIDITY_FLAGS = frozenset({"speed_valid", "imu_valid"})
#: Slack on a DBC range, for the float rounding of the unit conversion.
_RANGE_SLACK = 1e-9
_LARGEST = sys.float_info.max


def _resolution(config: BridgeConfig, role: str) -> float:
    """The role's SI resolution (the DBC scale times the unit factor)."""
    cfg = config.inputs[role]
    scale = config.codec.message(cfg.message).signal(cfg.signals[0]).scale
    return abs(float(scale)) * cfg.factor


def _period(config: BridgeConfig, role: str) -> float:
    """The role's report period [s] (its page's, the message's, else one control cycle)."""
    cfg = config.inputs[role]
    period = cfg.period if cfg.period is not None else config.messages[cfg.message].period
    return period if period is not None and period > 0 else config.cycle_time


def _range_of(config: BridgeConfig, role: str) -> tuple[float, float]:
    """The role's plausible range: the DBC's, or the largest finite floats (an infinite sample never passes)."""
    cfg = config.inputs[role]
    low = -_LARGEST if cfg.minimum is None else cfg.minimum - _RANGE_SLACK
    high = _LARGEST if cfg.maximum is None else cfg.maximum + _RANGE_SLACK
    if role == "long_accel":
        bound = config.safety.max_speed_jump_accel + (GRAVITY if cfg.kind == "specific_force" else 0.0)
        low, high = max(low, -bound), min(high, bound)
    elif role == "target_accel":  # a planner asking for more than a road vehicle can do is broken; asking
        high = min(high, config.safety.max_speed_jump_accel)  # to brake that hard is followed (min_acc)
    return low, high


def make_judge(config: BridgeConfig, role: str) -> tuple[int, RateJudge | None]:
    """How ``role`` is judged on arrival: its kind, and the rate judge for speed and pitch."""
    cfg = config.inputs[role]
    conf = config.safety
    if role in VALIDITY_FLAGS:
        return FLAG, None
    if cfg.values is not None:
        return ENUM, None
    if cfg.si_unit == "":
        return NONE, None
    low, high = _range_of(config, role)
    if role == "speed":
        rate = conf.max_speed_jump_accel
        width = rate * _period(config, role) + 1.5 * _resolution(config, role)
        return RATE, RateJudge(low, high, rate, width)
    if role == "pitch":
        bound = math.radians(conf.max_pitch)
        rate = math.radians(conf.max_pitch_rate)
        width = rate * _period(config, role) + 1.5 * _resolution(config, role)
        return RATE, RateJudge(max(low, -bound), min(high, bound), rate, width)
    return RANGE, None


class InputSamples:
    """Per role: last value, receive time, on-arrival verdict, and the time of the last implausible sample."""

    __slots__ = ("_ranges", "bad_at", "judges", "last_bad", "ok", "stamp", "value")

    def __init__(self, config: BridgeConfig) -> None:
        roles = tuple(config.inputs)
        self.value: dict[str, Any] = {}
        self.stamp: dict[str, float] = {role: _NEVER for role in roles}
        self.ok: dict[str, bool] = {role: True for role in roles}
        self.bad_at: dict[str, float] = {role: _NEVER for role in roles}
        #: the latest of ``bad_at`` (the supervisor skips the per-role latch test while it is past the hold)
        self.last_bad = _NEVER
        self.judges: dict[str, tuple[int, RateJudge | None]] = {role: make_judge(config, role) for role in roles}
        self._ranges = {role: _range_of(config, role) for role in roles}

    def plan(self, readings: Any) -> tuple[tuple[str, Callable[[Any], Any], int, RateJudge | None, float, float], ...]:
        """How :meth:`record` reads one message: ``(role, convert, kind, judge, low, high)`` per role of
        ``readings`` (``RoleReading``s), validity flags first so that an unset one voids the rest."""
        ordered = sorted(readings, key=lambda r: r.role not in VALIDITY_FLAGS)
        plan = []
        for r in ordered:
            kind, judge = self.judges[r.role]
            low, high = self._ranges[r.role]
            plan.append((r.role, r.convert, kind, judge, low, high))
        return tuple(plan)

    def record(self, plan: Any, decoded: Any, now: float) -> None:
        """Judge and store every role value of one accepted frame (``plan`` from :meth:`plan`)."""
        value = self.value
        stamp = self.stamp
        ok_of = self.ok
        void = False  # an unset validity flag voids the frame's other values
        for role, convert, kind, judge, low, high in plan:
            v = convert(decoded)
            if void:
                ok = False
            elif kind == RANGE:
                ok = low <= v <= high  # False for NaN
            elif kind == NONE:
                ok = True
            elif kind == RATE:
                ok = judge(v, now)  # type: ignore[misc]
            elif kind == FLAG:
                ok = v is True
                void = not ok
            else:  # ENUM
                ok = v != "invalid"
            value[role] = v
            stamp[role] = now
            ok_of[role] = ok
            if not ok:
                self.bad_at[role] = now
                if not now <= self.last_bad:  # (record never sees a non-finite now)
                    self.last_bad = now

    def forget_after(self, now: float) -> None:
        """Every sample received later than ``now`` is forgotten (never fresh); the latches keep their
        times (a later time only holds them longer); a rate check's reference later than ``now`` is dated
        ``now`` (a sample from the past never moves it back: it would judge every later sample against
        an interval that does not grow until the clock reached it)."""
        stamps = self.stamp
        for role, stamp in stamps.items():
            if stamp > now:
                stamps[role] = _NEVER
        for _kind, judge in self.judges.values():
            if judge is not None:
                judge.rebase(now)

    def rebase(self, now: float) -> None:
        """The clock went back: every sample is dated in the old clock, so none is fresh any more;
        an implausible one is remembered from ``now``."""
        self.forget_after(now)  # (the rate checks re-dated there)
        for role, bad in self.bad_at.items():
            if bad > now:
                self.bad_at[role] = now
        if self.last_bad > now:
            self.last_bad = now
