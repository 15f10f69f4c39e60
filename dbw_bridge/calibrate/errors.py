"""The calibration tool's error: the logs cannot give a table, and the message says what is missing."""

from __future__ import annotations

from dbw_bridge.errors import DbwError


class CalibrationDataError(DbwError):
    """The logs lack a signal, a speed range or enough steady data for a table."""
