"""Plausibility of one sample, judged on arrival: range, validity, and how fast the value may change.

Every sample of every role is judged as it arrives, so several samples in
one cycle, a sample after a rejected one and a sample after a timeout are all
judged the same way; none can be skipped.

:class:`RateJudge` is the rate check of speed and pitch, written as a
set-membership filter: it keeps the interval the true value must lie in,
given every accepted sample, and lets it grow at the physical rate limit
(``max_speed_jump_accel``, ``max_pitch_rate``) with the elapsed time. A
sample is plausible when its measurement interval (value +/- ``width``)
meets the grown interval; the new interval is then their intersection. So:

- a jump is judged against the last *accepted* samples, never against a
  rejected one (no re-anchoring on an implausible value);
- a burst of samples in one cycle cannot walk the value away, because the
  intersection does not widen with the number of samples, only with time;
- after a timeout the interval has grown with the gap, as physics allows;
- a sample received before the last accepted one (reordered, a stamp from
  the past) gets no allowance for its age and never moves the reference
  back.

``width`` covers what a receiver cannot know: the delay between the sample
being taken and being stamped (up to one report period, at the rate limit)
and the signal's resolution.
"""

from __future__ import annotations


class RateJudge:
    """Set-membership rate check of one role (see the module docstring)."""

    __slots__ = ("_hi", "_lo", "_rate", "_t", "_width", "high", "low")

    def __init__(self, low: float, high: float, rate: float, width: float) -> None:
        self.low = low  # range of the value itself (NaN is outside)
        self.high = high
        self._rate = rate
        self._width = width
        self._lo = 0.0
        self._hi = 0.0
        self._t: float | None = None  # time of the last accepted sample; None: nothing accepted yet

    def __call__(self, value: float, now: float) -> bool:
        """Whether ``value`` received at ``now`` is plausible; an accepted value narrows the interval."""
        if not self.low <= value <= self.high:  # False for NaN
            return False
        width = self._width
        last = self._t
        low = value - width
        high = value + width
        if last is not None:
            grow = self._rate * (now - last) if now > last else 0.0
            lo = self._lo - grow
            hi = self._hi + grow
            if high < lo or low > hi:
                return False
            if lo > low:
                low = lo
            if hi < high:
                high = hi
        self._lo = low
        self._hi = high
        if last is None or now > last:  # a sample from the past (reordered, an old stamp) never moves the
            self._t = now  # reference back: the next sample would be judged against all the time between
        return True

    def rebase(self, now: float) -> None:
        """The clock went back: an accepted sample "later" than ``now`` is dated ``now``."""
        if self._t is not None and self._t > now:
            self._t = now
