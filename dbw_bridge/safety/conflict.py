"""Transmit-ID conflict: another node sends frames with one of the bridge's own command IDs.

A second controller, a stuck relay or a forgotten ``canplayer`` on our IDs
means the vehicle may be following someone else's commands. Like panda's
relay-malfunction check, the bridge then refuses to engage and stops if
engaged (FAULT_FLAGS bit 11), until ``fault_hold`` seconds after the last
such frame.

Our own frames coming back are not a conflict. The test is byte identity with
one of the last :data:`ECHO_DEPTH` frames the bridge built for that ID (the
counter and checksum make every frame of a 16-frame window distinct), and
order: a bus echoes our frames in the order we sent them, once each, so an
echo takes the oldest frame it matches and every frame before it out of the
history (their echoes were lost, or the frames never went out). A copy of a
frame no newer than one already echoed is then a replay: a conflict. That
covers python-can's ``receive_own_messages`` on every interface and the
virtual bus; on a bus that does not echo, the first copy of one of the last
frames still cannot be told from a late echo (docs/safety.md, "Limits").
``msg.is_rx`` is deliberately not used: SocketCAN (and so
python-can) marks every frame created on the local host as not received
(``MSG_DONTROUTE``), a frame from another process on the same machine, such
as a ``canplayer``, included.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable

#: How many of its last frames per ID the bridge recognises as its own echo.
ECHO_DEPTH = 8
#: Added to an extended frame ID in the keys (the SocketCAN convention).
EXTENDED = 0x80000000


class TxConflictMonitor:
    """Own frames sent, frames received with our IDs, and whether a conflict is active."""

    __slots__ = ("_hold", "_recent", "last_at", "last_id")

    def __init__(self, keys: Iterable[int], hold: float) -> None:
        self._recent: dict[int, deque[bytes | bytearray]] = {key: deque(maxlen=ECHO_DEPTH) for key in keys}
        self._hold = hold
        self.last_at = -math.inf
        self.last_id: int | None = None

    def __contains__(self, key: int) -> bool:
        return key in self._recent

    def sent(self, key: int, data: bytes | bytearray) -> None:
        """The bridge built this frame (the shell is about to send it)."""
        self._recent[key].append(data)

    def history(self, key: int) -> deque[bytes | bytearray]:
        """The deque of the last frames of ``key``: the bridge appends each frame it builds to it
        (one method call less per frame; the payloads are not copied, frames are not changed after)."""
        return self._recent[key]

    def received(self, key: int, data: bytes | bytearray, now: float) -> bool:
        """A frame with one of our IDs arrived; True when it is a conflict, False for our own echo.

        Our echo is the oldest of the last frames built that it matches; that frame and the ones before it
        leave the history, so a second copy of it, or of an earlier frame, is a conflict.
        """
        recent = self._recent[key]
        try:
            position = recent.index(data)
        except ValueError:
            self.last_at = now
            self.last_id = key & ~EXTENDED
            return True
        for _ in range(position + 1):
            recent.popleft()
        return False  # the bridge counts echoes and conflicts (BridgeStats)

    def faulted(self, now: float) -> bool:
        """Whether a conflicting frame arrived less than ``fault_hold`` ago."""
        return not now - self.last_at >= self._hold

    def rebase(self, now: float) -> None:
        """The clock went back: a conflict seen "later" than ``now`` is dated ``now``."""
        if self.last_at > now:
            self.last_at = now
