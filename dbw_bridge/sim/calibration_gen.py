"""Reference calibration table from the vehicle model, measured open loop as on a dynamometer.

For each row speed and each pedal command, the model is held at that speed
(the dyno's rollers), the command is stepped in and held until the
actuator's dead time and lag have settled, and the model's acceleration is
read. The points ``(speed_mps, accel_mps2, command_pct)`` (positive throttle,
negative brake) form the table that :class:`dbw_bridge.control.calibration.CalibrationTable`
loads.

Each row keeps only commands whose acceleration strictly increases: inside
the throttle deadzone, or where idle creep outpulls a light throttle, extra
pedal buys nothing, so those commands are dropped and coasting (0 %) stays.
The 0 m/s row is measured at ``standstill_probe_mps`` (0.1 m/s): a braked car
at standstill is held, not decelerated, and a table wants the deceleration.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path

from dbw_bridge.sim.vehicle_model import VehicleModel, VehicleParams, steady_state_accel

__all__ = ["DEFAULT_COMMANDS", "DEFAULT_SPEEDS", "generate_table", "measure_point", "table_csv"]

#: Row speeds [m/s].
DEFAULT_SPEEDS: tuple[float, ...] = (0, 1, 2, 3, 4, 6, 8, 10, 12, 15, 20, 25, 30, 35, 40)
#: Commands tried per row [%]: brake in 5 % steps, fine throttle steps around the deadzone and creep.
DEFAULT_COMMANDS: tuple[float, ...] = (
    tuple(float(c) for c in range(-100, 0, 5)) + (-2.0, 0.0)
    + tuple(float(c) for c in range(1, 21)) + tuple(float(c) for c in range(25, 101, 5))
)


def measure_point(params: VehicleParams, speed: float, command_pct: float, settle_s: float | None = None,
                  dt: float = 0.01) -> float:
    """Acceleration [m/s^2] after stepping ``command_pct`` in at a speed held fixed (open loop).

    :param settle_s: how long to hold the command; default: the slower actuator's
        dead time plus ten time constants.
    """
    if settle_s is None:
        settle_s = max(params.throttle_dead_time_s + 10 * params.throttle_tau_s,
                       params.brake_dead_time_s + 10 * params.brake_tau_s)
    model = VehicleModel(params, speed=speed)
    throttle, brake = max(command_pct, 0.0), max(-command_pct, 0.0)
    for _ in range(max(1, round(settle_s / dt))):
        model.speed = speed  # the dyno holds the speed
        model.step(dt, throttle, brake)
    return model.accel


def generate_table(params: VehicleParams | None = None, speeds: Sequence[float] = DEFAULT_SPEEDS,
                   commands: Sequence[float] = DEFAULT_COMMANDS, standstill_probe_mps: float = 0.1,
                   check_tolerance: float = 2e-3, resolution: float = 1e-4,
                   settle_s: float | None = None) -> list[tuple[float, float, float]]:
    """The table's points, row by row, commands strictly increasing with acceleration.

    Every measured point is checked against :func:`steady_state_accel`.

    :param resolution: accelerations are rounded to this [m/s^2]; a command
        must beat the previous kept one by at least this much.
    :param settle_s: see :func:`measure_point`.
    :raises AssertionError: a measurement disagrees with the model's steady state
        by more than ``check_tolerance`` (the tool's self-check).
    """
    params = params or VehicleParams()
    points: list[tuple[float, float, float]] = []
    decimals = max(0, round(-math.log10(resolution)))
    for speed in speeds:
        probe = speed if speed > 0 else standstill_probe_mps
        row: list[tuple[float, float]] = []
        for command in sorted(commands):
            accel = measure_point(params, probe, command, settle_s)
            truth = steady_state_accel(params, probe, command)
            if abs(accel - truth) > check_tolerance:
                raise AssertionError(f"open-loop measurement {accel:.4f} m/s^2 at {probe} m/s, {command} % "
                                     f"disagrees with the steady state {truth:.4f} m/s^2")
            accel = round(accel, decimals)
            if not row or accel >= row[-1][0] + resolution:
                row.append((accel, command))
            elif command == 0.0:
                row[-1] = (accel, command)  # coasting stays in the row, replacing an equal command
        points.extend((float(speed), a, c) for a, c in row)
    return points


def table_csv(points: Sequence[tuple[float, float, float]]) -> str:
    """The points as ``speed_mps,accel_mps2,command_pct`` CSV text."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(("speed_mps", "accel_mps2", "command_pct"))
    for speed, accel, command in points:
        writer.writerow((f"{speed:g}", f"{accel:.4f}", f"{command:g}"))
    return out.getvalue()


def write_table(points: Sequence[tuple[float, float, float]], path: str | Path) -> None:
    """Write the CSV atomically (a temporary file renamed over ``path``)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(table_csv(points))
    tmp.replace(path)
