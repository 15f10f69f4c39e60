"""The calibration tool: a recorded calibration drive -> a validated throttle/brake table.

- :mod:`~dbw_bridge.calibrate.conf`: :class:`CalibrationConf`, the fit's tunables;
- :mod:`~dbw_bridge.calibrate.extract`: logs -> time series (speed, acceleration, pitch, command);
- :mod:`~dbw_bridge.calibrate.fit`: filtering, delay, transients, binning, monotonic fit, the table;
- :mod:`~dbw_bridge.calibrate.report`: coverage, residuals, warnings, figures;
- :mod:`~dbw_bridge.calibrate.pipeline`: :func:`calibrate` and :func:`write_table`.
"""

from __future__ import annotations

from dbw_bridge.calibrate.conf import CalibrationConf
from dbw_bridge.calibrate.errors import CalibrationDataError
from dbw_bridge.calibrate.fit import FitResult
from dbw_bridge.calibrate.pipeline import calibrate, write_table

__all__ = ["CalibrationConf", "CalibrationDataError", "FitResult", "calibrate", "write_table"]
