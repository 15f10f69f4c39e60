"""Speed profiles: a target speed over time, smoothly interpolated, with stop points.

A profile is a list of knots (time, signed speed, grade). Between knots the
speed magnitude follows a monotone piecewise-cubic Hermite curve (PCHIP,
Fritsch-Carlson): it passes through every knot, never overshoots (a stop
stays at exactly 0, a cruise stays flat), and its derivative, the target
acceleration, is continuous. Drive cycles are 1 Hz step data, so this is a
gentle smoothing that keeps the schedule's timing.

Signed speed: negative is reverse. A change of direction must pass through a
knot at 0 m/s. :meth:`SpeedProfile.at` reports the speed *magnitude* and the
acceleration along the direction of travel (positive = speeding up, either
way); :meth:`SpeedProfile.direction` says which way.

Stop points: every instant where the speed reaches 0 (a knot at 0), unless
the stop is shorter than ``min_stop_s``. ``STOP_DISTANCE`` is the distance
along the profile from ``t`` to the next stop point, capped at
:data:`NO_STOP_DISTANCE` (655.35 m, the bus value for "no stop ahead").
"""

from __future__ import annotations

import bisect
import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = ["BUILTIN_PROFILES", "NO_STOP_DISTANCE", "SpeedProfile", "builtin_profile"]

#: STOP_DISTANCE meaning "no stop ahead" (the signal's maximum) [m].
NO_STOP_DISTANCE = 655.35

_TIME_COLUMNS = ("cycSecs", "t", "time", "time_s")
_SPEED_COLUMNS = ("cycMps", "speed", "speed_mps", "v")
_GRADE_COLUMNS = ("cycGrade", "grade")


@dataclass(frozen=True)
class _Stop:
    start: float  # time the speed reaches 0 [s]
    end: float  # time it leaves 0 [s]
    position: float  # signed position of the stop [m]


def _pchip_slopes(t: Sequence[float], y: Sequence[float]) -> list[float]:
    """Fritsch-Carlson slopes: monotone, and 0 wherever the data has a local extremum or a flat."""
    n = len(t)
    if n == 1:
        return [0.0]
    h = [t[i + 1] - t[i] for i in range(n - 1)]
    d = [(y[i + 1] - y[i]) / h[i] for i in range(n - 1)]
    m = [0.0] * n
    for i in range(1, n - 1):
        if d[i - 1] * d[i] <= 0:
            m[i] = 0.0
        else:
            w1 = 2 * h[i] + h[i - 1]
            w2 = h[i] + 2 * h[i - 1]
            m[i] = (w1 + w2) / (w1 / d[i - 1] + w2 / d[i])
    # One-sided end slopes (shape-preserving three-point formula).
    for i, j, k in ((0, 0, 1), (n - 1, n - 2, n - 3)):
        if n == 2:
            m[i] = d[0]
            continue
        h0, h1 = h[j], h[k]
        d0, d1 = d[j], d[k]
        s = ((2 * h0 + h1) * d0 - h0 * d1) / (h0 + h1)
        if s * d0 <= 0:
            s = 0.0
        elif d0 * d1 <= 0 and abs(s) > abs(3 * d0):
            s = 3 * d0
        m[i] = s
    return m


class SpeedProfile:
    """Target speed, acceleration and stop distance over time.

    :param times: knot times [s], strictly increasing.
    :param speeds: signed knot speeds [m/s] (negative: reverse).
    :param grades: road grade (rise/run) at each knot, or None for flat.
    :param min_stop_s: stops shorter than this [s] are not stop points
        (0: every touch of 0 m/s is one).
    :param name: for messages and reports.
    :raises ValueError: fewer than one knot, unsorted times, non-finite values,
        or a change of direction without a knot at 0 m/s.
    """

    def __init__(self, times: Sequence[float], speeds: Sequence[float],
                 grades: Sequence[float] | None = None, min_stop_s: float = 0.0,
                 name: str = "profile") -> None:
        t = [float(x) for x in times]
        v = [float(x) for x in speeds]
        if not t or len(t) != len(v):
            raise ValueError(f"{name}: need as many speeds as times, and at least one ({len(t)} vs {len(v)})")
        if grades is not None and len(grades) != len(t):
            raise ValueError(f"{name}: need one grade per knot ({len(grades)} vs {len(t)})")
        for i, (ti, vi) in enumerate(zip(t, v)):
            if not (math.isfinite(ti) and math.isfinite(vi)):
                raise ValueError(f"{name}: knot {i} is not finite (t={ti}, v={vi})")
            if i and ti <= t[i - 1]:
                raise ValueError(f"{name}: times must increase strictly, knot {i} has t={ti} after {t[i - 1]}")
            if i and vi * v[i - 1] < 0:
                raise ValueError(f"{name}: direction changes between t={t[i - 1]} and t={ti} "
                                 f"without a knot at 0 m/s")
        self.name = name
        self.times = tuple(t)
        self._segment_hint = 0  # see _segment
        self.signed_speeds = tuple(v)
        self.grades = tuple(float(g) for g in grades) if grades is not None else None
        self._vabs = [abs(x) for x in v]
        self._m = _pchip_slopes(t, self._vabs)
        n = len(t)
        # Direction of each segment and the signed position at each knot.
        self._seg_dir = [1.0 if v[i] + v[i + 1] >= 0 else -1.0 for i in range(n - 1)]
        pos = [0.0]
        for i in range(n - 1):
            h = t[i + 1] - t[i]
            dist = h * (self._vabs[i] + self._vabs[i + 1]) / 2 + h * h * (self._m[i] - self._m[i + 1]) / 12
            pos.append(pos[-1] + self._seg_dir[i] * dist)
        self.knot_positions = tuple(pos)
        # Per segment: the direction of the nearest moving segment before and after it.
        moving = [v[i] != 0.0 or v[i + 1] != 0.0 for i in range(n - 1)]
        self._dir_before: list[float | None] = [None] * (n - 1)
        self._dir_after: list[float | None] = [None] * (n - 1)
        last: float | None = None
        for i in range(n - 1):
            self._dir_before[i] = last
            if moving[i]:
                last = self._seg_dir[i]
        last = None
        for i in range(n - 2, -1, -1):
            self._dir_after[i] = last
            if moving[i]:
                last = self._seg_dir[i]
        self.stops = self._find_stops(min_stop_s)
        self._stop_starts = [s.start for s in self.stops]

    # -- construction -------------------------------------------------------

    @classmethod
    def from_csv(cls, path: str | Path, min_stop_s: float = 0.0) -> SpeedProfile:
        """Load a FASTSim cycle (``cycSecs,cycMps[,cycGrade,...]``) or a plain ``t,speed[,grade]`` CSV.

        :raises ValueError: missing columns or a bad number (``file:line: problem``).
        :raises OSError: the file cannot be read.
        """
        path = Path(path)
        with path.open(newline="") as handle:
            reader = csv.DictReader(handle)
            fields = reader.fieldnames or []

            def pick(options: Sequence[str], required: bool) -> str | None:
                for name in options:
                    if name in fields:
                        return name
                if required:
                    raise ValueError(f"{path}:1: no column among {', '.join(options)} (found {', '.join(fields)})")
                return None

            t_col = pick(_TIME_COLUMNS, True)
            v_col = pick(_SPEED_COLUMNS, True)
            g_col = pick(_GRADE_COLUMNS, False)
            times, speeds, grades = [], [], []
            for row in reader:
                line = reader.line_num
                try:
                    times.append(float(row[t_col]))
                    speeds.append(float(row[v_col]))
                    if g_col is not None:
                        grades.append(float(row[g_col] or 0.0))
                except (TypeError, ValueError):
                    raise ValueError(f"{path}:{line}: expected numbers in {t_col}, {v_col}"
                                     f"{', ' + g_col if g_col else ''}, got {row}") from None
        try:
            return cls(times, speeds, grades if g_col else None, min_stop_s, name=path.stem)
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from None

    def _find_stops(self, min_stop_s: float) -> tuple[_Stop, ...]:
        stops = []
        t, v = self.times, self._vabs
        i, n = 0, len(t)
        while i < n:
            if v[i] == 0.0:
                j = i
                while j + 1 < n and v[j + 1] == 0.0:
                    j += 1
                end = t[j] if j + 1 < n else math.inf  # the last knot at 0: stopped for good
                if end - t[i] >= min_stop_s:
                    stops.append(_Stop(t[i], end, self.knot_positions[i]))
                i = j + 1
            else:
                i += 1
        return tuple(stops)

    # -- queries ------------------------------------------------------------

    @property
    def duration(self) -> float:
        """Time of the last knot [s]."""
        return self.times[-1]

    def _segment(self, t: float) -> int:
        # The planner asks about nearly the same t several times per poll: try the last
        # answer first (inside it, the bisection would return the same index).
        times = self.times
        i = self._segment_hint
        if i + 1 < len(times) and times[i] <= t < times[i + 1]:
            return i
        i = min(max(bisect.bisect_right(times, t) - 1, 0), len(times) - 2)
        self._segment_hint = i
        return i

    def _eval(self, t: float) -> tuple[float, float, float]:
        """(speed magnitude, its derivative, signed position) at ``t``."""
        times = self.times
        if len(times) == 1 or t <= times[0]:
            return self._vabs[0], 0.0, 0.0
        if t >= times[-1]:
            v_end = self._vabs[-1]
            dir_end = self._seg_dir[-1]
            return v_end, 0.0, self.knot_positions[-1] + dir_end * v_end * (t - times[-1])
        i = self._segment(t)
        t0 = times[i]
        h = times[i + 1] - t0
        s = (t - t0) / h
        y0, y1 = self._vabs[i], self._vabs[i + 1]
        m0, m1 = self._m[i] * h, self._m[i + 1] * h
        s2, s3 = s * s, s * s * s
        speed = (2 * s3 - 3 * s2 + 1) * y0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * y1 + (s3 - s2) * m1
        accel = ((6 * s2 - 6 * s) * y0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * y1
                 + (3 * s2 - 2 * s) * m1) / h
        s4 = s2 * s2
        dist = h * (y0 * (s - s3 + s4 / 2) + m0 * (s2 / 2 - 2 * s3 / 3 + s4 / 4)
                    + y1 * (s3 - s4 / 2) + m1 * (-s3 / 3 + s4 / 4))
        return max(speed, 0.0), accel, self.knot_positions[i] + self._seg_dir[i] * dist

    def speed(self, t: float) -> float:
        """Target speed magnitude [m/s] at ``t``."""
        return self._eval(t)[0]

    def signed_speed(self, t: float) -> float:
        """Target speed [m/s] at ``t``, negative in reverse."""
        return self._eval(t)[0] * self.direction(t)

    def position(self, t: float) -> float:
        """Signed distance [m] the profile has covered since its start at ``t``."""
        return self._eval(t)[2]

    def direction(self, t: float) -> int:
        """+1 forwards, -1 reverse: the way the profile moves (or, stopped, will move) at ``t``.

        While stopped between two movements the direction switches at the
        middle of the stop, so a gear change has time on either side.
        """
        times = self.times
        if len(times) == 1:
            return -1 if self.signed_speeds[0] < 0 else 1
        i = self._segment(t)
        v = self.signed_speeds
        if t >= times[-1]:
            if v[-1] != 0.0:
                return -1 if v[-1] < 0 else 1
        elif v[i] != 0.0 or v[i + 1] != 0.0:
            return int(self._seg_dir[i])
        # Inside a stop: previous movement before the middle, next one after.
        stop = self._stop_at(t)
        start, end = (stop.start, stop.end) if stop else (times[i], times[i + 1])
        before, after = self._dir_before[i], self._dir_after[i]
        if before is None and after is None:
            return 1
        if after is None or (before is not None and t < (start + end) / 2):
            return int(before)
        return int(after)

    def _stop_at(self, t: float) -> _Stop | None:
        k = bisect.bisect_right(self._stop_starts, t) - 1
        if k >= 0 and self.stops[k].start <= t <= self.stops[k].end:
            return self.stops[k]
        return None

    def stop_distance(self, t: float) -> float:
        """Distance [m] from ``t`` to the next stop point (0 while stopped), capped at 655.35."""
        return self.at(t)[2]

    def at(self, t: float) -> tuple[float, float, float]:
        """(speed [m/s], acceleration [m/s^2], stop distance [m]) at ``t``.

        Speed is the magnitude and acceleration is along the direction of
        travel; stop distance is :data:`NO_STOP_DISTANCE` when none is ahead
        or it is farther than that.
        """
        speed, accel, pos = self._eval(t)
        k = bisect.bisect_right(self._stop_starts, t) - 1
        if k >= 0 and t <= self.stops[k].end:
            return speed, accel, 0.0
        k += 1
        if k >= len(self.stops):
            return speed, accel, NO_STOP_DISTANCE
        dist = abs(self.stops[k].position - pos)
        return speed, accel, dist if dist < NO_STOP_DISTANCE else NO_STOP_DISTANCE

    def grade_at_time(self, t: float) -> float:
        """Road grade (rise/run) of the profile at time ``t`` (linear between knots; 0 without a grade column)."""
        if self.grades is None:
            return 0.0
        return _interp(self.times, self.grades, t)

    def grade_at_position(self, position: float) -> float:
        """Road grade at a signed position along the profile (for a vehicle that drifts from the schedule).

        Uses the knots where the profile moves forwards; 0 without a grade column.
        """
        if self.grades is None:
            return 0.0
        xs, gs = self._grade_by_position()
        return _interp(xs, gs, position)

    def _grade_by_position(self) -> tuple[list[float], list[float]]:
        cached = getattr(self, "_grade_pos", None)
        if cached is None:
            xs: list[float] = []
            gs: list[float] = []
            assert self.grades is not None
            for x, g in zip(self.knot_positions, self.grades):
                if not xs or x > xs[-1]:
                    xs.append(x)
                    gs.append(g)
            cached = self._grade_pos = (xs, gs)
        return cached

    def __repr__(self) -> str:
        return f"SpeedProfile({self.name!r}, {len(self.times)} knots, {self.duration:g} s, {len(self.stops)} stops)"


def _interp(xs: Sequence[float], ys: Sequence[float], x: float) -> float:
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    i = bisect.bisect_right(xs, x) - 1
    f = (x - xs[i]) / (xs[i + 1] - xs[i])
    return ys[i] + f * (ys[i + 1] - ys[i])


# -- built-in profiles ---------------------------------------------------------


def _from_segments(segments: Iterable[tuple[float, float]], grade: float = 0.0, name: str = "") -> SpeedProfile:
    """Knots from (duration [s], speed reached at its end [m/s]) pairs, starting at rest at t=0."""
    times, speeds = [0.0], [0.0]
    for duration, speed in segments:
        times.append(times[-1] + duration)
        speeds.append(speed)
    return SpeedProfile(times, speeds, [grade] * len(times), name=name)


def _urban() -> SpeedProfile:
    """Stop and go in town: 50, 30 and 40 km/h legs with stops of 3-8 s; 2.5 min.

    Accelerations peak at about 1.9 m/s^2 and decelerations at 2.1 m/s^2 (the
    UDDS peaks at 1.5 m/s^2), so a 30 % heavier car or a 6 % climb is still
    within the reference vehicle's throttle ceiling.
    """
    return _from_segments([
        (3, 0), (12, 13.9), (15, 13.9), (10, 0), (6, 0), (8, 8.3), (8, 8.3), (7, 0), (3, 0),
        (10, 11.1), (12, 11.1), (5, 6.0), (6, 6.0), (5, 0), (8, 0), (11, 13.9), (6, 13.9), (11, 0), (5, 0),
    ], name="urban")


def _highway() -> SpeedProfile:
    """On-ramp to 100 km/h, a 120 km/h stretch, slower traffic at 80 km/h, exit to a stop; ~3.5 min."""
    return _from_segments([
        (3, 0), (18, 27.8), (40, 27.8), (10, 33.3), (40, 33.3), (12, 22.2), (30, 22.2),
        (10, 27.8), (20, 27.8), (25, 0), (5, 0),
    ], name="highway")


def _hill_start() -> SpeedProfile:
    """On an 8 % uphill: start, drive at 30 km/h, stop and hold 6 s, start again, stop; 1 min."""
    return _from_segments([
        (4, 0), (8, 8.3), (10, 8.3), (7, 0), (6, 0), (8, 8.3), (6, 8.3), (7, 0), (4, 0),
    ], grade=0.08, name="hill_start")


def _reverse_parking() -> SpeedProfile:
    """Parking manoeuvre: forwards ~14 m at 2.5 m/s, stop, reverse ~8 m at 1.5 m/s, stop; 35 s."""
    return _from_segments([
        (3, 0), (3, 2.5), (3, 2.5), (3, 0), (6, 0), (2.5, -1.5), (3, -1.5), (2.5, 0), (5, 0),
    ], name="reverse_parking")


#: Built-in profile name -> factory.
BUILTIN_PROFILES = {
    "urban": _urban,
    "highway": _highway,
    "hill_start": _hill_start,
    "reverse_parking": _reverse_parking,
}


def builtin_profile(name: str) -> SpeedProfile:
    """A built-in profile by name (see :data:`BUILTIN_PROFILES`).

    :raises ValueError: unknown name (the message lists the known ones).
    """
    try:
        return BUILTIN_PROFILES[name]()
    except KeyError:
        raise ValueError(f"unknown built-in profile {name!r}; known: {', '.join(BUILTIN_PROFILES)}") from None
