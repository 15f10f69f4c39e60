"""A drive by hand with a stretch under the car's own cruise control, as a real car's log would hold it.

The reference vehicle's DBC gets one more message, ``CRUISE_RPT`` (0x104, 20 ms):
``CRUISE_ACTIVE``, the flag a car's cruise control / ACC reports while it drives.
The simulated driver works the pedals (``DriverEvent``: the pedal reports of
DRIVER_RPT) in the by-hand stretches; in the cruise window a "cruise control"
node drives the actuators through THROTTLE_CMD / BRAKE_CMD (accelerating and
braking) while the driver's pedals read 0 %. The log keeps what a car's own bus
shows: the reports and CRUISE_RPT, not the cruise control's actuator frames.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import can
from paths import REFERENCE_DBC
from reference_car import reference_document

from dbw_bridge.canlog import CandumpWriter, Frame
from dbw_bridge.codec import DbcCodec
from dbw_bridge.physics import KMH_PER_MPS
from dbw_bridge.sim._frames import TxMessage, load_codec
from dbw_bridge.sim.network import SimNetwork, periodic_wakeup
from dbw_bridge.sim.vehicle import DriverEvent, SimVehicle

CRUISE_ID = 0x104
_CRUISE_MESSAGE = """BO_ 260 CRUISE_RPT: 8 VEHICLE
 SG_ CRUISE_ACTIVE : 0|1@1+ (1,0) [0|1] "" DBW_BRIDGE
 SG_ COUNTER : 48|4@1+ (1,0) [0|15] "" DBW_BRIDGE
 SG_ CHECKSUM : 56|8@1+ (1,0) [0|255] "" DBW_BRIDGE

"""

#: The drive: by-hand steps (throttle %, brake %), each held 6 s (throttle) or 3 s (brake or coasting), and
#: the cruise control's windows (None): it takes over at speed and brakes the car down behind a slowing
#: lead car (a queue ahead), the driver's feet off the pedals.
DRIVE = (
    ((40, 0), (0, 0), (0, 20), (20, 0), (0, 40), (60, 0), (10, 0), (0, 60), (30, 0), (0, 10),
     (40, 0), (0, 30), (20, 0), (0, 0), (60, 0), (0, 40), (60, 0), (40, 0)),
    None,
    ((60, 0), (0, 0), (0, 20), (30, 0), (0, 0), (0, 40), (60, 0), (40, 0)),
    None,
    ((40, 0), (0, 0), (0, 20), (30, 0), (0, 0), (0, 40), (20, 0), (0, 10), (40, 0), (0, 0), (0, 30)),
)
#: How long a cruise window lasts [s], how hard the cruise control slows the car there [m/s^2] (its speed
#: target falls from the speed at which it took over), and the speed it slows to [m/s].
CRUISE_S, CRUISE_DECEL_MPS2, CRUISE_FLOOR_MPS = 16.0, 1.0, 4.0
#: The cruise control's speed gain [%/(m/s)] and pedal limits [%].
CRUISE_GAIN, CRUISE_MAX_THROTTLE, CRUISE_MAX_BRAKE = 15.0, 50.0, 40.0


def cruise_dbc(folder: Path) -> Path:
    """The reference DBC with CRUISE_RPT added, written into ``folder``."""
    text = REFERENCE_DBC.read_text(encoding="ascii")
    marker, cycle = "BO_ 512 THROTTLE_CMD", 'BA_ "GenMsgCycleTime" BO_ 512 10;'
    assert marker in text and cycle in text
    text = text.replace(marker, _CRUISE_MESSAGE + marker).replace(
        cycle, f'BA_ "GenMsgCycleTime" BO_ {CRUISE_ID} 20;\n{cycle}')
    path = folder / "cruise.dbc"
    path.write_text(text, encoding="ascii")
    return path


def cruise_document(dbc: Path, mapped: bool = True) -> dict:
    """configs/reference.yaml on ``dbc``; with ``mapped``, ``inputs.cruise_active`` is CRUISE_RPT.CRUISE_ACTIVE."""
    doc = reference_document()
    doc["dbc"] = str(dbc)
    doc["messages"]["CRUISE_RPT"] = {"e2e": "crc8_j1850", "max_counter_delta": 3}
    if mapped:
        doc["inputs"]["cruise_active"] = {"message": "CRUISE_RPT", "signal": "CRUISE_ACTIVE"}
    return doc


class CruiseControl:
    """The car's own cruise control: in ``[start, end)`` it follows a swinging speed on the actuators
    (THROTTLE_CMD / BRAKE_CMD enabled, every 10 ms: it accelerates and brakes) and reports CRUISE_ACTIVE
    set; CRUISE_RPT every 20 ms throughout."""

    def __init__(self, codec: DbcCodec, windows: Sequence[tuple[float, float]]) -> None:
        self._throttle = TxMessage(codec, "THROTTLE_CMD")
        self._brake = TxMessage(codec, "BRAKE_CMD")
        self._cruise = TxMessage(codec, "CRUISE_RPT")
        self._speed_id = codec.message("VEHICLE_SPEED_RPT").frame_id
        self._decode_speed = codec.decoder("VEHICLE_SPEED_RPT")
        self.windows = tuple(windows)
        self.speed = 0.0
        self._engaged: tuple[float, float] | None = None  # (time, speed) the current window took over
        self._tick = 0

    def start(self, now: float) -> None:
        self._tick = 0

    def next_wakeup(self, now: float) -> float:
        return periodic_wakeup(now, 0.01)

    def on_frame(self, msg: can.Message, now: float) -> None:
        if msg.arbitration_id == self._speed_id:
            self.speed = self._decode_speed(msg.data)["VEH_SPEED"] / KMH_PER_MPS

    def active(self, now: float) -> bool:
        return any(start <= now < end - 1e-9 for start, end in self.windows)

    def poll(self, now: float) -> Iterable[can.Message]:
        frames = []
        self._tick += 1
        if not self.active(now):
            self._engaged = None
        else:
            if self._engaged is None:
                self._engaged = (now, self.speed)
            start, speed = self._engaged
            target = max(speed - CRUISE_DECEL_MPS2 * (now - start), CRUISE_FLOOR_MPS)
            command = min(max(CRUISE_GAIN * (target - self.speed), -CRUISE_MAX_BRAKE), CRUISE_MAX_THROTTLE)
            self._throttle.values.update(THROTTLE_PEDAL_CMD=round(max(command, 0.0), 2), THROTTLE_ENABLE=1)
            self._brake.values.update(BRAKE_PEDAL_CMD=round(max(-command, 0.0), 2), BRAKE_ENABLE=1)
            frames += [self._throttle.frame(now), self._brake.frame(now)]
        if self._tick % 2:
            self._cruise.values["CRUISE_ACTIVE"] = int(self.active(now))
            frames.append(self._cruise.frame(now))
        return frames


def cruise_drive(path: Path, dbc: Path, seed: int = 5) -> list[tuple[float, float]]:
    """Drive :data:`DRIVE` and log the car's bus into ``path``; the cruise windows ``(start, end)`` [s]."""
    events, windows, t = [], [], 0.0
    for steps in DRIVE:
        if steps is None:
            windows.append((t, t + CRUISE_S))
            t += CRUISE_S
            continue
        for throttle, brake in steps:
            hold = 6.0 if throttle else 3.0
            events.append(DriverEvent(t, t + hold, throttle_pct=throttle, brake_pct=brake))
            t += hold
    codec = load_codec(dbc)
    vehicle = SimVehicle(driver_events=events, seed=seed, speed_noise_mps=0.05, accel_noise_mps2=0.15,
                         pitch_noise_deg=0.2)
    cruise = CruiseControl(codec, windows)
    hidden = {codec.message(name).frame_id for name in ("THROTTLE_CMD", "BRAKE_CMD")}
    with CandumpWriter(path) as writer:
        def tap(sender: str, msg: can.Message, now: float) -> None:
            if msg.arbitration_id not in hidden:
                writer.write(Frame.from_message(msg))

        SimNetwork({"vehicle": vehicle, "cruise": cruise}, taps=[tap]).run(t)
    return windows
