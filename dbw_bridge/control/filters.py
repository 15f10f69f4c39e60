"""Digital filters: Apollo's 2nd-order Butterworth low-pass, a first-order lag, a general IIR.

Coefficients are designed once (numpy is not needed); ``DigitalFilter.filter``
runs per call on plain floats.
"""

from __future__ import annotations

import math
from collections.abc import Sequence


def lpf_coefficients(ts: float, cutoff_hz: float) -> tuple[list[float], list[float]]:
    """Apollo's 2nd-order Butterworth low-pass as ``(num, den)``, ``den[0] == 1``.

    Bilinear transform with ``alpha = pi * cutoff_hz * ts`` (the analog cutoff
    scaled without pre-warping, so the digital -3 dB point sits slightly below
    ``cutoff_hz`` when ``cutoff_hz`` approaches Nyquist). DC gain is exactly 1.

    :raises ValueError: ``ts`` or ``cutoff_hz`` not positive and finite.
    """
    if not (ts > 0.0 and math.isfinite(ts)):
        raise ValueError(f"ts must be positive and finite, got {ts!r}")
    if not (cutoff_hz > 0.0 and math.isfinite(cutoff_hz)):
        raise ValueError(f"cutoff_hz must be positive and finite, got {cutoff_hz!r}")
    alpha = math.pi * cutoff_hz * ts
    a2 = alpha * alpha
    norm = 1.0 + math.sqrt(2.0) * alpha + a2
    gain = a2 / norm
    num = [gain, 2.0 * gain, gain]
    den = [1.0, 2.0 * (a2 - 1.0) / norm, (1.0 - math.sqrt(2.0) * alpha + a2) / norm]
    return num, den


def lp_first_order_coefficients(ts: float, time_constant: float,
                                dead_time: float = 0.0) -> tuple[list[float], list[float]]:
    """First-order low-pass with a dead time, as ``(num, den)``.

    ``y[k] = a * y[k-1] + (1 - a) * x[k - n]`` with ``a = exp(-ts / time_constant)``
    (0 when ``time_constant < ts``: no lag) and ``n = floor(dead_time / ts)``
    samples of delay. DC gain 1.

    :raises ValueError: ``ts`` not positive, or a negative time constant or dead time.
    """
    if not (ts > 0.0 and math.isfinite(ts)):
        raise ValueError(f"ts must be positive and finite, got {ts!r}")
    if not (time_constant >= 0.0 and math.isfinite(time_constant)):
        raise ValueError(f"time_constant must be >= 0 and finite, got {time_constant!r}")
    if not (dead_time >= 0.0 and math.isfinite(dead_time)):
        raise ValueError(f"dead_time must be >= 0 and finite, got {dead_time!r}")
    delay = int(dead_time / ts + 1e-9)
    a = 0.0 if time_constant < ts else math.exp(-ts / time_constant)
    num = [0.0] * delay + [1.0 - a]
    den = [1.0, -a]
    return num, den


class DigitalFilter:
    """General IIR filter ``sum(den[j] * y[k-j]) = sum(num[i] * x[k-i])``.

    Histories are kept newest sample first. With ``dead_zone > 0`` the output
    only moves when the new filtered value differs from the last output by more
    than ``dead_zone``; otherwise the last output is held (Apollo's behaviour).

    :raises ValueError: empty coefficients, ``den[0] == 0`` or a non-finite coefficient.
    """

    __slots__ = ("_num", "_den", "_x", "_y", "_dead_zone", "_last")

    def __init__(self, num: Sequence[float], den: Sequence[float], dead_zone: float = 0.0) -> None:
        if not num or not den:
            raise ValueError("num and den must each hold at least one coefficient")
        if not all(math.isfinite(c) for c in (*num, *den)):
            raise ValueError("filter coefficients must be finite")
        if den[0] == 0.0:
            raise ValueError("den[0] must not be 0")
        if not (dead_zone >= 0.0 and math.isfinite(dead_zone)):
            raise ValueError(f"dead_zone must be >= 0 and finite, got {dead_zone!r}")
        d0 = float(den[0])
        self._num = [float(c) / d0 for c in num]
        self._den = [float(c) / d0 for c in den[1:]]
        self._dead_zone = float(dead_zone)
        self.reset()

    def reset(self, value: float = 0.0) -> None:
        """Fill the histories as if ``value`` had been the input forever (steady state).

        Exact for unity-DC-gain filters such as the ones built here; pass the
        first sample to avoid a start-up transient.
        """
        dc = sum(self._num) / (1.0 + sum(self._den)) if (1.0 + sum(self._den)) != 0.0 else 1.0
        self._x = [value] * len(self._num)
        self._y = [value * dc] * len(self._den)
        self._last = value * dc

    @property
    def last(self) -> float:
        """The last output."""
        return self._last

    def filter(self, x: float) -> float:
        """Push one sample and return the filtered (dead-zoned) output."""
        xs = self._x
        xs.pop()
        xs.insert(0, x)
        acc = 0.0
        for c, v in zip(self._num, xs):
            acc += c * v
        ys = self._y
        for c, v in zip(self._den, ys):
            acc -= c * v
        if ys:
            ys.pop()
            ys.insert(0, acc)
        if abs(acc - self._last) > self._dead_zone or self._dead_zone == 0.0:
            self._last = acc
        return self._last
