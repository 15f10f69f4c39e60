"""Micro-benchmark of the E2E hot path: scheme check, receiver check, sender protect."""

from __future__ import annotations

import argparse
import statistics
import timeit

from dbw_bridge.e2e import E2EReceiver, E2ESender, make_scheme


def _per_call_us(stmt, number: int, repeat: int) -> float:
    times = timeit.repeat(stmt, number=number, repeat=repeat)
    return statistics.median(times) / number * 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--number", type=int, default=200_000, help="calls per repeat")
    parser.add_argument("--repeat", type=int, default=5, help="repeats (median is reported)")
    args = parser.parse_args(argv)
    for name in ("crc8_j1850", "toyota", "none"):
        scheme = make_scheme(name, 8)
        sender = E2ESender(scheme, 0x100)
        frames = [sender.protect(bytes([i, 0x0E, 5, 0, 0, 0, 0, 0])) for i in range(16)]
        receiver = E2EReceiver(scheme, 0x100, max_counter_delta=15)
        it = iter(frames * (args.number // 16 + 2))
        check, rcheck, protect = scheme.check, receiver.check, sender.protect
        frame, payload = frames[0], bytes(8)
        results = {
            "scheme.check": _per_call_us(lambda: check(0x100, frame), args.number, args.repeat),
            "receiver.check": _per_call_us(lambda: rcheck(next(it)), args.number, 1),
            "sender.protect": _per_call_us(lambda: protect(payload), args.number, args.repeat),
        }
        line = "  ".join(f"{k} {v:.3f} us" for k, v in results.items())
        print(f"{name:<11} {line}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
