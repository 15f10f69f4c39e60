"""Shared plumbing of the simulated nodes: the codec, and protected periodic frames."""

from __future__ import annotations

import functools
from pathlib import Path

import can

from dbw_bridge.codec import DbcCodec
from dbw_bridge.e2e import E2EReceiver, E2ESender, make_scheme

#: The reference vehicle's DBC in this checkout.
REFERENCE_DBC = Path(__file__).resolve().parents[2] / "dbc" / "dbw_reference.dbc"

#: End-to-end scheme of every reference-vehicle message.
REFERENCE_E2E = "crc8_j1850"


@functools.lru_cache(maxsize=8)
def _load(path: str) -> DbcCodec:
    return DbcCodec.from_file(path)


def load_codec(dbc: str | Path | DbcCodec | None = None) -> DbcCodec:
    """The codec for ``dbc`` (a path, a codec, or None for the reference DBC); compiled once per path.

    :raises DbcError: the DBC cannot be loaded.
    """
    if isinstance(dbc, DbcCodec):
        return dbc
    return _load(str(Path(dbc) if dbc is not None else REFERENCE_DBC))


class TxMessage:
    """One outgoing message: encode physical values, then fill COUNTER and CHECKSUM.

    ``values`` is a dict the node updates in place before each :meth:`frame`
    (every signal must be present; COUNTER and CHECKSUM are placeholders
    overwritten by the E2E sender). With ``memo`` the encoded payloads are
    memoised by the values, for messages whose content mostly repeats.
    """

    __slots__ = ("_encode", "_memo", "_protect", "_sender", "frame_id", "is_extended_id", "name", "values")

    def __init__(self, codec: DbcCodec, name: str, e2e: str = REFERENCE_E2E, memo: bool = True) -> None:
        layout = codec.message(name)
        self.name = layout.name
        self.frame_id = layout.frame_id
        self.is_extended_id = layout.is_extended_frame
        self._encode = codec.encoder(name)
        self._sender = E2ESender(make_scheme(e2e, layout.length), layout.frame_id)
        self.values: dict[str, float | int] = {s.name: 0 for s in layout.signals}
        self._protect = self._sender.protect
        self._memo: dict[tuple, bytes] | None = {} if memo else None

    def frame(self, now: float) -> can.Message:
        """Encode :attr:`values` into a protected frame stamped ``now``."""
        values = self.values
        memo = self._memo
        if memo is None:
            data = self._protect(self._encode(values))
        else:
            key = tuple(values.values())
            payload = memo.get(key)
            if payload is None:
                payload = self._encode(values)
                if len(memo) >= 4096:
                    memo.clear()
                memo[key] = payload
            data = self._protect(payload)
        return can.Message(timestamp=now, arbitration_id=self.frame_id, data=data,
                           is_extended_id=self.is_extended_id, check=False)

    @property
    def next_counter(self) -> int | None:
        """The counter the next frame carries."""
        return self._sender.next_counter


def make_receiver(codec: DbcCodec, name: str, e2e: str = REFERENCE_E2E,
                  max_counter_delta: int = 1) -> E2EReceiver:
    """An E2E receiver for message ``name`` of ``codec``."""
    layout = codec.message(name)
    return E2EReceiver(make_scheme(e2e, layout.length), layout.frame_id, max_counter_delta)
