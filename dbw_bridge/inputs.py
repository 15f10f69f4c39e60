"""Frames of the configured messages -> role values in SI units, after the E2E check.

This is the decode half of the hot path: each received message id maps to a
precompiled :class:`RxMessage` that checks E2E, decodes the payload once and
converts every role it carries. Pure: no clock, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from dbw_bridge.config import BridgeConfig, InputConfig
from dbw_bridge.e2e import E2EReceiver, E2EStatus, make_scheme

#: Value a flag or enum role takes for a raw value the config does not map.
UNMAPPED = "invalid"


@dataclass(slots=True)
class RoleReading:
    """How one role is computed from a decoded message."""

    role: str
    convert: Callable[[dict[str, float | int]], float | str | bool]


def _converter(cfg: InputConfig) -> Callable[[dict[str, float | int]], float | str | bool]:
    """A small closure computing the role's SI value from the decoded signal dict."""
    signals = cfg.signals
    factor = cfg.factor
    if cfg.values is not None:
        table = dict(cfg.values)
        name = signals[0]
        return lambda decoded: table.get(int(decoded[name]), UNMAPPED)
    if cfg.si_unit == "" and cfg.values is None:  # flag
        name = signals[0]
        return lambda decoded: decoded[name] != 0
    if len(signals) == 1:
        name = signals[0]
        if factor == 1.0:
            return lambda decoded: float(decoded[name])
        return lambda decoded: decoded[name] * factor
    if cfg.combine == "mean":
        count = len(signals)
        return lambda decoded: math.fsum(decoded[s] for s in signals) / count * factor
    if cfg.combine == "min":
        return lambda decoded: min(decoded[s] for s in signals) * factor
    return lambda decoded: max(decoded[s] for s in signals) * factor


@dataclass(slots=True)
class RxMessage:
    """One received message: its E2E receiver and the roles it carries."""

    name: str
    frame_id: int
    receiver: E2EReceiver
    readings: tuple[RoleReading, ...]


def build_rx_messages(config: BridgeConfig) -> dict[int, RxMessage]:
    """The received messages of ``config`` by frame id (inputs and monitored messages)."""
    tx_ids = {o.frame_id for o in config.outputs.values()}
    result: dict[int, RxMessage] = {}
    for message in config.messages.values():
        if message.frame_id in tx_ids:
            continue
        scheme = make_scheme(message.e2e, message.length, **message.e2e_options)
        readings = tuple(
            RoleReading(cfg.role, _converter(cfg)) for cfg in config.inputs.values() if cfg.message == message.name
        )
        result[message.frame_id] = RxMessage(
            name=message.name,
            frame_id=message.frame_id,
            receiver=E2EReceiver(scheme, message.frame_id, max_counter_delta=message.max_counter_delta),
            readings=readings,
        )
    return result


def decode_roles(
    config: BridgeConfig, rx: RxMessage, data: bytes
) -> tuple[E2EStatus, dict[str, float | str | bool] | None]:
    """E2E-check and decode one frame of ``rx``; role values are None when the frame is rejected."""
    status = rx.receiver.check(data)
    if not status.accepted:
        return status, None
    decoded = config.codec.decode(rx.frame_id, data)
    return status, {r.role: r.convert(decoded) for r in rx.readings}
