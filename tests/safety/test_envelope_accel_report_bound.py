"""The acceleration request the envelope passes on for DBW_STATUS.ACCEL_CMD: itself while its magnitude
is below 1e6 m/s^2, 0 from 1e6 on (a controller bug, NaN or an infinity; the status reports "no
request" rather than an absurd value). Status only: it actuates nothing."""

from __future__ import annotations

import math

import pytest

from dbw_bridge.safety import Envelope, SafetyConf


@pytest.mark.parametrize("asked, reported", [
    (999_999.0, 999_999.0), (-999_999.0, -999_999.0), (1e6, 0.0), (-1e6, 0.0),
    (1e300, 0.0), (math.inf, 0.0), (-math.inf, 0.0), (math.nan, 0.0), (2.5, 2.5)])
def test_a_request_from_1e6_on_is_reported_as_none(asked, reported):
    assert Envelope(SafetyConf()).apply(0.0, 0.0, asked, 0.01).accel_cmd == reported
