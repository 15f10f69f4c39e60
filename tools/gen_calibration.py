"""Generate the reference calibration table from the simulator's vehicle model.

Drives :class:`dbw_bridge.sim.vehicle_model.VehicleModel` open loop (steady
throttle and brake steps at held speeds), checks every point against the
model's steady state, writes ``speed_mps,accel_mps2,command_pct`` and loads
the result with ``CalibrationTable.from_csv`` to prove it is usable.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dbw_bridge.control.calibration import CalibrationTable  # noqa: E402
from dbw_bridge.sim.calibration_gen import DEFAULT_SPEEDS, generate_table, write_table  # noqa: E402

log = logging.getLogger("gen_calibration")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "configs" / "calibration_reference.csv",
                        help="output CSV (default: %(default)s)")
    parser.add_argument("--speeds", type=float, nargs="+", default=list(DEFAULT_SPEEDS),
                        help="row speeds [m/s]")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    points = generate_table(speeds=args.speeds)
    write_table(points, args.out)
    table = CalibrationTable.from_csv(args.out)
    low, high = table.accel_range(0.0)
    log.info("%s: %d points, %d rows (%g..%g m/s); at 0 m/s %.2f..%.2f m/s^2",
             args.out, len(points), len(table.speeds), table.speeds[0], table.speeds[-1], low, high)
    return 0


if __name__ == "__main__":
    sys.exit(main())
