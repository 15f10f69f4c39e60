"""Generate a reference-vehicle candump -L log for the replay benchmark and tests.

The reference vehicle's messages (dbc/dbw_reference.dbc) at their DBC periods,
with valid CRC-8/SAE-J1850 and counters (built with the project's codec and
E2E sender), plus filler frames of ids the config does not use up to ``frames_per_second``
(2,000 frames/s: 350 reference, 82.5 % filler, about 50 % load of 500 kbit/s). A scripted drive: the planner asks
for a speed that swings between 5 and 15 m/s, ENGAGE_REQUEST rises at 0.5 s,
and the car follows the target with a first-order lag. Deterministic for a
given ``seed``.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from pathlib import Path

from dbw_bridge.codec import DbcCodec
from dbw_bridge.e2e import E2ESender, make_scheme

REFERENCE_DBC = Path(__file__).resolve().parent.parent / "dbc" / "dbw_reference.dbc"

#: (message, period [s]) the car and the planner send.
REFERENCE_PERIODIC = (
    ("VEHICLE_SPEED_RPT", 0.01),
    ("IMU_RPT", 0.01),
    ("GEAR_RPT", 0.02),
    ("DRIVER_RPT", 0.02),
    ("LON_TARGET", 0.02),
)
#: Periods [s] filler ids are given (cycled), like a real powertrain bus.
_FILLER_PERIODS = (0.01, 0.01, 0.02, 0.02, 0.02, 0.05, 0.1, 0.01, 0.02, 0.01)


@dataclass
class GeneratedLog:
    """What :func:`generate_reference_log` wrote."""

    path: Path
    frames: int
    reference_frames: int
    seconds: float
    start: float


def generate_reference_log(path: Path, seconds: float, *, start: float = 1000.0, seed: int = 1,
                           frames_per_second: float = 2000.0, channel: str = "can0") -> GeneratedLog:
    """Write ``seconds`` of the reference bus plus filler (``frames_per_second`` in all) to ``path``."""
    rng = random.Random(seed)
    codec = DbcCodec.from_file(REFERENCE_DBC)
    reference_rate = sum(1 / p for _, p in REFERENCE_PERIODIC)
    filler_rate = max(0.0, frames_per_second - reference_rate)
    used = {m.frame_id for m in codec.messages}
    # filler ids and periods until their rate reaches filler_rate
    fillers: list[tuple[int, int, list[str]]] = []  # (id, every n ticks, payload texts)
    rate = 0.0
    candidates = [i for i in range(0x010, 0x7F0) if i not in used]
    rng.shuffle(candidates)
    k = 0
    while rate < filler_rate - 1e-9:
        period = _FILLER_PERIODS[k % len(_FILLER_PERIODS)]
        fid = candidates[k]
        length = rng.choice((8, 8, 8, 6, 5, 4))
        payloads = [rng.randbytes(length).hex().upper() for _ in range(16)]
        fillers.append((fid, round(period / 0.01), [f"{fid:03X}#{p}" for p in payloads]))
        rate += 1 / period
        k += 1
    senders = {}
    encoders = {}
    values: dict[str, dict[str, float]] = {}
    for name, _ in REFERENCE_PERIODIC:
        layout = codec.message(name)
        senders[name] = E2ESender(make_scheme("crc8_j1850", layout.length), layout.frame_id)
        encoders[name] = codec.encoder(name)
        values[name] = {s.name: 0 for s in layout.signals}
    values["LON_TARGET"]["STOP_DISTANCE"] = 655.35
    values["GEAR_RPT"]["GEAR_STATE"] = 3  # DRIVE
    values["VEHICLE_SPEED_RPT"]["SPEED_VALID"] = 1
    values["IMU_RPT"]["IMU_VALID"] = 1
    heads = {name: f"{codec.message(name).frame_id:03X}#" for name, _ in REFERENCE_PERIODIC}
    ticks = round(seconds / 0.01)
    speed = 10.0
    frames = reference = 0
    buffer: list[str] = []
    with open(path, "w", encoding="ascii", newline="\n") as file:
        for tick in range(ticks):
            t = start + tick * 0.01
            target = 10.0 + 5.0 * math.sin(2 * math.pi * t / 60.0)
            accel = (target - speed) / 2.0
            speed += accel * 0.01
            v = values["VEHICLE_SPEED_RPT"]
            v["VEH_SPEED"] = round(speed * 3.6, 2)
            v["DIRECTION"] = 1
            values["IMU_RPT"]["LONG_ACCEL"] = round(accel, 3)
            lt = values["LON_TARGET"]
            lt["TARGET_SPEED"] = round(target, 2)
            lt["ENGAGE_REQUEST"] = 1 if t - start >= 0.5 else 0
            # the frames of one tick spread over its 10 ms, in a fixed order
            slot = 0
            for name, period in REFERENCE_PERIODIC:
                if tick % round(period / 0.01) == 0:
                    data = senders[name].protect(encoders[name](values[name]))
                    stamp = t + 0.0001 * slot
                    buffer.append(f"({stamp:017.6f}) {channel} {heads[name]}{data.hex().upper()}\n")
                    slot += 1
                    reference += 1
            for fid, every, texts in fillers:
                if tick % every == 0:
                    stamp = t + 0.0001 * slot
                    buffer.append(f"({stamp:017.6f}) {channel} {texts[(tick // every) & 15]}\n")
                    slot += 1
            frames += slot
            if len(buffer) > 20000:
                file.writelines(buffer)
                buffer.clear()
        file.writelines(buffer)
    return GeneratedLog(Path(path), frames, reference, ticks * 0.01, start)
