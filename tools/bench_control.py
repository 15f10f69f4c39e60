"""Micro-benchmark of LonController.compute: per-call median and p99 on a simulated drive.

The controller drives a small point-mass car (launch, cruise at several
speeds, a hill, stops with a profile target, standstill), so every branch
the daemon meets is in the sample. Only the ``compute`` call is timed.
Goal: median under 20 us.
"""

from __future__ import annotations

import argparse
import gc
import math
import statistics
import time
from pathlib import Path

from dbw_bridge.control import (CalibrationTable, LonController, LonControllerConf, LonState,
                                LonTarget, ProfileTarget)

ROOT = Path(__file__).resolve().parent.parent
DT = 0.01


class _Stop:
    """Constant deceleration to a stop point (a profile target)."""

    def __init__(self, t0: float, v0: float, decel: float, stop_x: float) -> None:
        self.t0, self.v0, self.decel, self.stop_x, self.car_x = t0, v0, decel, stop_x, 0.0

    def at(self, t: float) -> LonTarget:
        v = self.v0 - self.decel * (t - self.t0)
        if v <= 0.0:
            return LonTarget(0.0, 0.0, self.stop_x - self.car_x)
        return LonTarget(v, -self.decel, self.stop_x - self.car_x)


def _drive(ctl: LonController, table: CalibrationTable, seconds: float) -> list[int]:
    """Run the drive once; return the duration of each compute call [ns]."""
    timer = time.perf_counter_ns
    v = x = a = 0.0
    stop: _Stop | None = None
    durations = []
    ctl.engage(0.0)
    for k in range(round(seconds / DT)):
        t = k * DT
        phase = t % 60.0
        grade = 0.06 if 20.0 <= phase < 30.0 else 0.0
        if phase < 2.0:
            target: LonTarget | ProfileTarget = LonTarget(0.0)
            stop = None
        elif phase < 15.0:
            target = LonTarget(12.0)
        elif phase < 35.0:
            target = LonTarget(20.0, 0.5 if phase < 20.0 else 0.0)
        elif phase < 50.0:
            target = LonTarget(8.0)
        else:
            if stop is None:
                stop = _Stop(t, max(v, 0.1), 1.5, x + max(v, 0.1) ** 2 / 3.0)
            stop.car_x = x
            target = ProfileTarget(stop, t)
        state = LonState(v, pitch_rad=math.atan(grade), accel_mps2=a)
        start = timer()
        cmd = ctl.compute(state, target, DT)
        durations.append(timer() - start)
        pedal = cmd.throttle_pct if cmd.throttle_pct > 0.0 else -cmd.brake_pct
        a = table.inverse(v, pedal) - 9.80665 * math.sin(math.atan(grade))
        v = max(0.0, v + a * DT)
        x += v * DT
    return durations


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=600.0, help="simulated drive length [s]")
    parser.add_argument("--table", type=Path, default=ROOT / "configs" / "calibration_reference.csv")
    args = parser.parse_args(argv)
    table = CalibrationTable.from_csv(args.table)
    ctl = LonController(LonControllerConf(), table)
    _drive(ctl, table, 10.0)  # warm up
    gc.collect()
    durations = sorted(_drive(ctl, table, args.seconds))
    median = statistics.median(durations) / 1000.0
    p99 = durations[int(0.99 * (len(durations) - 1))] / 1000.0
    print(f"LonController.compute: {len(durations)} calls, median {median:.2f} us, "
          f"p99 {p99:.2f} us, max {durations[-1] / 1000.0:.1f} us (goal: median < 20 us)")
    return 0 if median < 20.0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
