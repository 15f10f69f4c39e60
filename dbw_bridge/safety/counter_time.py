"""Whether an E2E counter's advance fits the time since the last accepted frame (AUTOSAR's MaxDeltaCounter).

The E2E receiver accepts a counter 1..``max_counter_delta`` ahead of its reference and adopts one
further ahead (a COUNTER_JUMP: frames were lost, the stream resynchronises). With a 4-bit counter that
window also holds a frame replayed 13 to 15 periods late (its counter wrapped round to just ahead), and
any other replayed or reordered frame is a "jump" the receiver adopts, which costs the next genuine
frame (a driver override among them) its acceptance.

A sender advances its counter once per period, so a counter ``d`` ahead of the last accepted frame
means ``d - 1`` frames were lost and about ``d - 1`` periods have passed. :class:`CounterClock` keeps the
counter and receive time of the last accepted frame and calls an advance ``d`` *explained* when

    d <= 1 + JITTER  or  elapsed >= (d - 1 - JITTER) * period

``JITTER`` is one report period of receive jitter, the allowance the rate checks make too (a frame
delayed by a period and the next one on time). So a frame two ahead is always explained and one three
ahead needs a period: a 13-periods-late replay (three ahead) landing between two of the sender's frames,
where a replay lands, is not. One or two ahead (15 or 14 periods late) looks like the next frame, or one
after a lost frame, arriving early: docs/safety.md, "Limits".

A frame is accepted when its counter is 1..``max_counter_delta`` ahead of the last accepted frame and the
advance is explained, or when it is so ahead of the last *rejected* frame (the candidate): a stream
that really jumped (frames lost, a sender restarted) is taken again from its second frame in sequence,
as the E2E receiver's resynchronisation does, while a single replayed frame is only a candidate that
the next genuine frame, in sequence with the last accepted one, replaces. The caller resets the E2E
receiver after every rejected frame, so that the receiver's reference is always the last accepted
frame (or none) and the next frame is judged here.
"""

from __future__ import annotations

#: Receive jitter the check allows [report periods].
JITTER = 1.0
_INF = float("inf")


class CounterClock:
    """The counter and receive time of one message's last accepted frame and of the last rejected one."""

    __slots__ = ("_at", "_candidate", "_candidate_at", "_counter", "_max_delta", "_modulus", "_period")

    def __init__(self, modulus: int, period: float, max_delta: int) -> None:
        self._modulus = modulus
        self._period = period
        self._max_delta = max_delta
        self._counter: int | None = None
        self._at = -_INF  # the receive time of the last accepted frame (none yet)
        self._candidate: int | None = None
        self._candidate_at = 0.0

    def _in_sequence(self, counter: int, last: int, elapsed: float) -> bool:
        advance = (counter - last) % self._modulus
        # NaN never explains more; a time earlier than the reference (after a frame stamped in the
        # future) is no evidence against one or two ahead
        return 0 < advance <= self._max_delta and (
            advance <= 1.0 + JITTER or elapsed >= (advance - 1.0 - JITTER) * self._period)

    def judge(self, counter: int, now: float) -> bool:
        """Whether a frame with a good checksum carrying ``counter``, received at ``now``, is accepted."""
        last = self._counter
        candidate = self._candidate
        if (last is None or (counter - last) % self._modulus == 1  # the usual frame, inline
                or self._in_sequence(counter, last, now - self._at)
                or (candidate is not None and self._in_sequence(counter, candidate, now - self._candidate_at))):
            self._counter = counter
            if not now <= self._at:  # a frame from the past never moves the reference back (the time since
                self._at = now  # would explain any advance)
            self._candidate = None
            return True
        self._candidate = counter
        self._candidate_at = now
        return False

    def rebase(self, now: float) -> None:
        """The clock went back, or a frame was stamped in the future: a time later than ``now`` is ``now``."""
        if self._at > now:
            self._at = now
        if self._candidate_at > now:
            self._candidate_at = now
