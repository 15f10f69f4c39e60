"""The throttle/brake calibration table: (speed, acceleration) -> pedal command.

Points are ``(speed [m/s], acceleration [m/s^2], command [%])`` with positive
commands for throttle and negative ones for brake. Interpolation follows
Apollo's ``Interpolation2D``: the points form one row per speed; inside a row
the command is linear in acceleration, and between the two rows that bracket
the speed it is linear in speed. Outside the table everything clamps to the
edge (no extrapolation). Rows may have different accelerations.

Validation at load refuses tables that would drive the car wrongly: empty,
non-finite values, duplicate points, rows of fewer than two points, and
commands that do not strictly increase with acceleration along a row (a map
that asks for less pedal to accelerate harder, or has a flat stretch with no
authority; Autoware refuses such maps too). It also refuses a table that
cannot brake: every row's lowest acceleration must be a deceleration (below 0)
and its command there a brake (below 0). The controller picks the pedal from
the row's zero crossing (the coast acceleration); a row without a brake
command has none, so a deceleration inside the row was looked up as throttle
(the reference table shifted by +100 % gave 80 % of throttle to a car asked to
slow down at 1 m/s^2). A row that cannot command throttle is accepted with a warning: the
car then only coasts or brakes there, slower than asked, which is no hazard.
"""

from __future__ import annotations

import bisect
import csv
import logging
import math
from collections.abc import Iterable
from pathlib import Path

log = logging.getLogger(__name__)

CSV_COLUMNS = ("speed_mps", "accel_mps2", "command_pct")


class CalibrationError(ValueError):
    """A calibration table is invalid; the message says where and why."""


class _Row:
    """One speed of the table: accelerations (ascending) and their commands."""

    __slots__ = ("speed", "accels", "commands", "coast_accel")

    def __init__(self, speed: float, accels: list[float], commands: list[float]) -> None:
        self.speed = speed
        self.accels = accels
        self.commands = commands
        self.coast_accel = _inverse_row(accels, commands, 0.0)

    def command(self, accel: float) -> float:
        accels = self.accels
        if accel <= accels[0]:
            return self.commands[0]
        if accel >= accels[-1]:
            return self.commands[-1]
        j = bisect.bisect_right(accels, accel)
        a0 = accels[j - 1]
        c0 = self.commands[j - 1]
        return c0 + (self.commands[j] - c0) * (accel - a0) / (accels[j] - a0)


def _inverse_row(accels: list[float], commands: list[float], command: float) -> float:
    """Acceleration at which a row gives ``command`` (clamped to the row's ends)."""
    if command <= commands[0]:
        return accels[0]
    if command >= commands[-1]:
        return accels[-1]
    j = bisect.bisect_right(commands, command)
    c0 = commands[j - 1]
    return accels[j - 1] + (accels[j] - accels[j - 1]) * (command - c0) / (commands[j] - c0)


# Between the two rows that bracket a speed (weight ``w`` of the upper one): the table's interpolations.

def _command(low: _Row, high: _Row, w: float, accel: float) -> float:
    c = low.command(accel)
    if w == 0.0:
        return c
    return c + (high.command(accel) - c) * w


def _coast(low: _Row, high: _Row, w: float) -> float:
    return low.coast_accel + (high.coast_accel - low.coast_accel) * w


def _accel_range(low: _Row, high: _Row, w: float) -> tuple[float, float]:
    return (low.accels[0] + (high.accels[0] - low.accels[0]) * w,
            low.accels[-1] + (high.accels[-1] - low.accels[-1]) * w)


def _check_pedal_authority(rows: list[_Row], source: str) -> None:
    """Refuse a row that cannot brake; warn about rows that cannot command throttle.

    Run after every row is known to be well formed (sorted, strictly increasing), so a
    row's first point is its strongest deceleration and lowest command.
    """
    for row in rows:
        accel, command = row.accels[0], row.commands[0]
        if not accel < 0.0:
            raise CalibrationError(
                f"{source}: row at speed {row.speed:g} m/s covers no deceleration: its lowest acceleration "
                f"is {accel:g} m/s^2 (command {command:g} %); every row needs a negative acceleration with "
                "a brake command, so the controller can slow the car at every speed")
        if not command < 0.0:
            raise CalibrationError(
                f"{source}: row at speed {row.speed:g} m/s has no brake command: at its strongest "
                f"deceleration, {accel:g} m/s^2, the command is {command:g} % (a brake is negative); "
                "the controller would give throttle where it should brake")
    no_throttle = [row.speed for row in rows if not row.commands[-1] > 0.0]
    if no_throttle:
        log.warning(
            "calibration table %s has no throttle command in its row(s) at %s m/s: there the car can only "
            "coast or brake", source, ", ".join(f"{v:g}" for v in no_throttle))


class CalibrationTable:
    """Pedal command for a (speed, acceleration) pair, and the inverse for tools.

    Build with :meth:`from_points` or :meth:`from_csv`; the constructor is private.
    """

    __slots__ = ("_rows", "_speeds", "source")

    def __init__(self, rows: list[_Row], source: str) -> None:
        self._rows = rows
        self._speeds = [row.speed for row in rows]
        self.source = source

    @classmethod
    def from_points(cls, points: Iterable[tuple[float, float, float]],
                    source: str = "<points>") -> CalibrationTable:
        """Build from ``(speed_mps, accel_mps2, command_pct)`` points in any order.

        :raises CalibrationError: empty table, NaN or infinite value, duplicate
            point, a row with fewer than two points, a command that does
            not strictly increase with acceleration along a row, or a row
            whose lowest acceleration is no deceleration or has no brake command.
        """
        by_speed: dict[float, dict[float, float]] = {}
        count = 0
        for index, point in enumerate(points):
            try:
                speed, accel, command = (float(v) for v in point)
            except (TypeError, ValueError) as error:
                raise CalibrationError(
                    f"{source}: point {index}: expected (speed, accel, command), got {point!r}"
                ) from error
            if not all(math.isfinite(v) for v in (speed, accel, command)):
                raise CalibrationError(f"{source}: point {index}: non-finite value in {point!r}")
            row = by_speed.setdefault(speed, {})
            if accel in row:
                raise CalibrationError(
                    f"{source}: point {index}: duplicate point at speed {speed} m/s, "
                    f"acceleration {accel} m/s^2")
            row[accel] = command
            count += 1
        if count == 0:
            raise CalibrationError(f"{source}: calibration table is empty")
        rows = []
        for speed in sorted(by_speed):
            pairs = sorted(by_speed[speed].items())
            if len(pairs) < 2:
                raise CalibrationError(
                    f"{source}: row at speed {speed} m/s has {len(pairs)} point; "
                    "a row needs at least two accelerations")
            accels = [a for a, _ in pairs]
            commands = [c for _, c in pairs]
            for (a0, c0), (a1, c1) in zip(pairs, pairs[1:]):
                if c1 <= c0:
                    raise CalibrationError(
                        f"{source}: row at speed {speed} m/s: command must strictly increase "
                        f"with acceleration, but {a0} m/s^2 -> {c0} % and {a1} m/s^2 -> {c1} %")
            rows.append(_Row(speed, accels, commands))
        _check_pedal_authority(rows, source)
        return cls(rows, source)

    @classmethod
    def from_csv(cls, path: str | Path) -> CalibrationTable:
        """Load a CSV with the header ``speed_mps,accel_mps2,command_pct``.

        :raises CalibrationError: missing columns, a value that is not a number
            (message gives ``file:line``), or any :meth:`from_points` problem.
        :raises OSError: the file cannot be read.
        """
        path = Path(path)
        try:
            points = cls._read_points(path)
        except UnicodeDecodeError as error:
            raise CalibrationError(f"{path}: byte {error.start}: not UTF-8 text (a binary file?)") from None
        except csv.Error as error:
            raise CalibrationError(f"{path}: not a CSV table: {error}") from None
        return cls.from_points(points, source=str(path))

    @staticmethod
    def _read_points(path: Path) -> list[tuple[float, ...]]:
        points = []
        with path.open(newline="", encoding="utf-8") as stream:
            reader = csv.DictReader(stream)
            header = tuple(name.strip() for name in (reader.fieldnames or ()))
            missing = [c for c in CSV_COLUMNS if c not in header]
            if missing:
                raise CalibrationError(
                    f"{path}:1: header must name {', '.join(CSV_COLUMNS)}; missing {', '.join(missing)}")
            for record in reader:
                record = {k.strip(): v for k, v in record.items() if k is not None}
                try:
                    points.append(tuple(float(record[c]) for c in CSV_COLUMNS))
                except (TypeError, ValueError) as error:
                    raise CalibrationError(
                        f"{path}:{reader.line_num}: expected three numbers, got {record!r}"
                    ) from error
        return points

    @property
    def speeds(self) -> tuple[float, ...]:
        """The row speeds, ascending [m/s]."""
        return tuple(self._speeds)

    @property
    def max_speed(self) -> float:
        """The highest row speed [m/s]; beyond it the last row is used."""
        return self._speeds[-1]

    def points(self) -> list[tuple[float, float, float]]:
        """All points, row by row, as ``(speed, accel, command)``."""
        return [(r.speed, a, c) for r in self._rows for a, c in zip(r.accels, r.commands)]

    def _bracket(self, speed: float) -> tuple[_Row, _Row, float]:
        speeds = self._speeds
        rows = self._rows
        if speed <= speeds[0]:
            return rows[0], rows[0], 0.0
        if speed >= speeds[-1]:
            return rows[-1], rows[-1], 0.0
        j = bisect.bisect_right(speeds, speed)
        low = rows[j - 1]
        high = rows[j]
        return low, high, (speed - low.speed) / (high.speed - low.speed)

    def lookup(self, speed: float, accel: float) -> float:
        """The command [%] that gives ``accel`` [m/s^2] at ``speed`` [m/s]."""
        return _command(*self._bracket(speed), accel)

    def at_speed(self, speed: float, accel: float) -> tuple[float, float, float, float]:
        """What one control step needs at ``speed``: ``(coast acceleration, command for accel, lowest and
        highest acceleration)``, as :meth:`coast_acceleration`, :meth:`lookup` and :meth:`accel_range` give them,
        from one search for the speed's rows (three searches cost ``LonController.compute`` 3 % more)."""
        low, high, w = self._bracket(speed)
        return (_coast(low, high, w), _command(low, high, w, accel)) + _accel_range(low, high, w)

    def accel_range(self, speed: float) -> tuple[float, float]:
        """The lowest and highest acceleration the table covers at ``speed``.

        Beyond these the lookup clamps: the pedals cannot deliver more.
        """
        return _accel_range(*self._bracket(speed))

    def coast_acceleration(self, speed: float) -> float:
        """What the car does with neither pedal (command 0) at ``speed`` [m/s^2].

        Each row's zero crossing, interpolated linearly in speed: cheap enough
        to call per control step, and within the table's own interpolation
        error of the exact inverse.
        """
        return _coast(*self._bracket(speed))

    def inverse(self, speed: float, command: float) -> float:
        """The acceleration [m/s^2] that :meth:`lookup` maps to ``command`` at ``speed``.

        Exact inverse of the interpolation (for tools such as the simulator and
        calibration checks, not per control step); clamps to the table's range.
        """
        low, high, w = self._bracket(speed)
        if w == 0.0:
            return _inverse_row(low.accels, low.commands, command)
        breaks = sorted(set(low.accels) | set(high.accels))
        values = [low.command(a) * (1.0 - w) + high.command(a) * w for a in breaks]
        if command <= values[0]:
            return breaks[0]
        if command >= values[-1]:
            return breaks[-1]
        return _inverse_row(breaks, values, command)

    def check_coverage(self, max_speed_mps: float) -> bool:
        """Warn (and return ``False``) when the rows stop short of ``max_speed_mps``.

        Above the last row the lookup keeps using it; Apollo's 10 m/s tables made
        cars unable to go faster because the top row could not deliver the
        acceleration needed there.
        """
        if self.max_speed < max_speed_mps:
            log.warning(
                "calibration table %s covers speeds up to %.1f m/s only, below the vehicle's "
                "maximum %.1f m/s; above it the last row is used", self.source,
                self.max_speed, max_speed_mps)
            return False
        return True
