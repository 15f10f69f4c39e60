"""Independent oracles for the tests: written from the spec, never from the code under test."""

from __future__ import annotations

from collections.abc import Iterable


def crc8_j1850_bitwise(data: Iterable[int]) -> int:
    """CRC-8/SAE-J1850 bit by bit: poly 0x1D, init 0xFF, no reflection, xorout 0xFF."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF
