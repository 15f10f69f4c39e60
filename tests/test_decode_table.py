"""The decode table's whole-array text (dbw_bridge.decode): the same characters Python's formatting gives."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dbw_bridge.decode import _gather, _stamps

_STAMPS = st.one_of(
    st.floats(min_value=0.0, max_value=2e15, allow_nan=False),  # across the 1e15 edge of the fast path
    st.floats(min_value=0.0, max_value=1e5),  # a day's log: the usual
    st.integers(0, 10**12).map(lambda k: k / 1e6),  # candump's microseconds
    st.integers(0, 10**12).map(lambda k: (k + 0.5) / 1e6),  # rounding ties
    st.sampled_from([0.0, -0.0, -1.0, float("nan"), float("inf"), 9999.9999995, 0.9999995, 999999999999999.9]),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(_STAMPS, max_size=40))
def test_stamps_are_python_six_decimals(values: list[float]) -> None:
    t = np.array(values, dtype=np.float64)
    buffer, starts, lengths = _stamps(t)
    assert _gather(buffer, starts, lengths).decode("ascii") == "".join(f"{v:.6f}" for v in values)


def test_stamps_of_very_different_widths_in_one_batch() -> None:
    values = [0.0, 5.25, 1000.000001, 123456789.5, 99999999999999.99, 7.0]
    buffer, starts, lengths = _stamps(np.array(values))
    text = _gather(buffer, starts, lengths).decode("ascii")
    assert text == "0.0000005.2500001000.000001123456789.50000099999999999999.9843757.000000"  # the double nearest 99999999999999.99
