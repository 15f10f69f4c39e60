"""Butterworth and first-order coefficients, and the IIR filter, against hand-computed values."""

from __future__ import annotations

import cmath
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dbw_bridge.control.filters import DigitalFilter, lp_first_order_coefficients, lpf_coefficients


def _response(num: list[float], den: list[float], f_hz: float, ts: float) -> complex:
    z = cmath.exp(-1j * 2.0 * math.pi * f_hz * ts)  # z^-1
    return sum(c * z**k for k, c in enumerate(num)) / sum(c * z**k for k, c in enumerate(den))


def test_butterworth_coefficients_at_100_hz_and_5_hz() -> None:
    # alpha = pi * 5 * 0.01 = 0.1570796; alpha^2 = 0.0246740; norm = 1 + sqrt2*alpha + alpha^2
    num, den = lpf_coefficients(0.01, 5.0)
    assert num == pytest.approx([0.0197896, 0.0395792, 0.0197896], abs=1e-7)
    assert den == pytest.approx([1.0, -1.564504, 0.643662], abs=1e-6)


@given(st.floats(1e-3, 0.1), st.floats(0.1, 20.0))
def test_butterworth_dc_gain_is_one_and_it_is_stable(ts: float, cutoff: float) -> None:
    cutoff = min(cutoff, 0.4 / ts)
    num, den = lpf_coefficients(ts, cutoff)
    assert sum(num) / sum(den) == pytest.approx(1.0, rel=1e-9)
    # poles of z^2 + den1 z + den2 inside the unit circle
    disc = cmath.sqrt(den[1] ** 2 - 4 * den[2])
    assert all(abs(p) < 1.0 for p in ((-den[1] + disc) / 2, (-den[1] - disc) / 2))


def test_butterworth_without_prewarping_puts_minus_3db_below_the_cutoff() -> None:
    # without pre-warping the analog cutoff wa maps to digital wd = 2/ts * atan(wa*ts/2)
    ts, cutoff = 0.01, 20.0
    num, den = lpf_coefficients(ts, cutoff)
    f_digital = math.atan(math.pi * cutoff * ts) / (math.pi * ts)
    assert f_digital < cutoff
    assert abs(_response(num, den, f_digital, ts)) == pytest.approx(1 / math.sqrt(2), rel=1e-9)


def test_lpf_coefficients_reject_bad_arguments() -> None:
    with pytest.raises(ValueError, match="ts"):
        lpf_coefficients(0.0, 5.0)
    with pytest.raises(ValueError, match="cutoff"):
        lpf_coefficients(0.01, math.nan)


def test_first_order_with_dead_time_by_hand() -> None:
    num, den = lp_first_order_coefficients(0.01, 0.1, 0.03)
    a = math.exp(-0.1)
    assert num == pytest.approx([0.0, 0.0, 0.0, 1 - a])
    assert den == pytest.approx([1.0, -a])
    f = DigitalFilter(num, den)
    out = [f.filter(1.0) for _ in range(5)]
    assert out == pytest.approx([0.0, 0.0, 0.0, 1 - a, (1 - a) * (1 + a)])


def test_first_order_shorter_than_a_sample_is_a_pure_delay() -> None:
    num, den = lp_first_order_coefficients(0.1, 0.05, 0.1)
    assert num == [0.0, 1.0]
    assert den == [1.0, -0.0]


def test_digital_filter_iir_newest_first() -> None:
    f = DigitalFilter([0.5], [1.0, -0.5])  # y = 0.5 y[-1] + 0.5 x
    assert [f.filter(1.0) for _ in range(3)] == pytest.approx([0.5, 0.75, 0.875])
    g = DigitalFilter([0.0, 1.0], [1.0])  # y = x[-1]
    assert [g.filter(x) for x in (1.0, 2.0, 3.0)] == [0.0, 1.0, 2.0]


def test_digital_filter_normalises_by_den0() -> None:
    f = DigitalFilter([1.0], [2.0])
    assert f.filter(3.0) == 1.5


def test_digital_filter_dead_zone_holds_the_last_output() -> None:
    f = DigitalFilter([1.0], [1.0], dead_zone=0.5)
    assert [f.filter(x) for x in (0.0, 0.3, 0.6, 0.9, 1.2)] == pytest.approx([0.0, 0.0, 0.6, 0.6, 1.2])


def test_digital_filter_reset_to_steady_state_has_no_transient() -> None:
    f = DigitalFilter(*lpf_coefficients(0.01, 5.0))
    f.reset(0.1)
    assert [f.filter(0.1) for _ in range(3)] == pytest.approx([0.1, 0.1, 0.1])
    assert f.last == pytest.approx(0.1)


def test_digital_filter_rejects_bad_coefficients() -> None:
    with pytest.raises(ValueError):
        DigitalFilter([], [1.0])
    with pytest.raises(ValueError):
        DigitalFilter([1.0], [0.0])
    with pytest.raises(ValueError):
        DigitalFilter([math.inf], [1.0])
    with pytest.raises(ValueError):
        DigitalFilter([1.0], [1.0], dead_zone=-1.0)
