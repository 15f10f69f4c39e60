"""Timing benchmark of the real-time daemon on python-can's virtual bus.

1. Wall clock: the daemon at 100 Hz (configs/reference.yaml) in a thread, a
   scripted vehicle thread sending the reference inputs and engaging the
   bridge, and an observer on a second virtual bus object that records when
   each THROTTLE_CMD frame was put on the bus (the virtual bus stamps a frame
   with time.time() in send). Reported: deviation of the command period from
   10 ms (p50/p99/max), and the daemon's own cycle cost and wake-up jitter.
2. Tight loop: one cycle's worth of received frames through Bridge.on_frame
   plus Bridge.step, engaged, without a bus (median/p99 in microseconds), and
   each half alone; then the same with a 10 ms sleep before each cycle, as
   in the daemon (caches gone cold: several times slower on a loaded VM).

Goals: p99 period deviation < 1 ms on an idle machine, step + decode < 100 us
median. The load average is printed: the figures mean little on a busy machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import logging
import os
import statistics
import sys
import threading
import time
import uuid
from pathlib import Path

import can

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from dbw_bridge.bridge import Bridge  # noqa: E402
from dbw_bridge.config import load_config  # noqa: E402
from dbw_bridge.runtime import Daemon, DaemonOptions, make_bus_factory, receive_filters  # noqa: E402
from dbw_bridge.runtime.scripted import ScriptedVehicle  # noqa: E402
from dbw_bridge.runtime.status import percentile  # noqa: E402
from dbw_bridge.safety import DbwState  # noqa: E402

CONFIG = ROOT / "configs" / "reference.yaml"
COLD_CYCLES = 300


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} CPUs"


def _us(seconds: float) -> str:
    return f"{seconds * 1e6:8.1f} us"


def wall_clock(seconds: float) -> None:
    config = load_config(CONFIG)
    channel = f"bench-{uuid.uuid4().hex}"
    bus = dataclasses.replace(config.bus, interface="virtual", channel=channel, bitrate=None)
    daemon = Daemon(make_bus_factory(bus, receive_filters(config)), Bridge(config),
                    options=DaemonOptions(stats_interval=0, window=1_000_000))
    observer = can.Bus(interface="virtual", channel=channel, can_filters=[{"can_id": 0x200, "can_mask": 0x7FF}])
    stamps: list[float] = []
    done = threading.Event()

    def observe() -> None:
        while not done.is_set():
            msg = observer.recv(0.05)
            if msg is not None:
                stamps.append(msg.timestamp)

    watcher = threading.Thread(target=observe, daemon=True)
    stop = threading.Event()
    runner = threading.Thread(target=daemon.run, args=(stop,), daemon=True)
    vehicle = ScriptedVehicle(can.Bus(interface="virtual", channel=channel), config.dbc_path)
    vehicle.inputs.speed_kph = 36.0
    vehicle.inputs.direction = 1
    vehicle.inputs.target_speed = 10.0
    gc.collect()
    gc.freeze()
    watcher.start()
    vehicle.start()
    runner.start()
    time.sleep(0.2)
    vehicle.inputs.engage_request = True
    time.sleep(seconds)
    engaged = daemon.bridge.state
    stop.set()
    runner.join(5.0)
    vehicle.stop()
    done.set()
    watcher.join(2.0)
    observer.shutdown()
    deviations = [abs((b - a) - config.cycle_time) for a, b in zip(stamps, stamps[1:])]
    timing = daemon.timing()
    print(f"wall clock: {seconds:.0f} s at {1 / config.cycle_time:.0f} Hz, state at the end {engaged.name}, "
          f"{len(stamps)} THROTTLE_CMD frames, {daemon.stats.overruns} overruns, "
          f"{daemon.stats.rx_dropped} rx drops, {daemon.stats.tx_errors} tx errors")
    if engaged is not DbwState.ENGAGED:
        print("  warning: the bridge was not engaged at the end")
    print(f"  command period deviation from 10 ms (observer): p50 {_us(percentile(deviations, 0.5))}  "
          f"p99 {_us(percentile(deviations, 0.99))}  max {_us(max(deviations, default=float('nan')))}")
    print(f"  daemon wake-up jitter:                          p50 {_us(timing['jitter_p50'])}  "
          f"p99 {_us(timing['jitter_p99'])}  max {_us(timing['jitter_max'])}")
    print(f"  daemon cycle cost (drain+decode+step+send):     p50 {_us(timing['cost_p50'])}  "
          f"p99 {_us(timing['cost_p99'])}  max {_us(timing['cost_max'])}")
    print(f"    of which drain+decode+step (no send):         p50 {_us(timing['core_p50'])}  "
          f"p99 {_us(timing['core_p99'])}")


def tight_loop(cycles: int) -> None:
    config = load_config(CONFIG)
    vehicle = ScriptedVehicle(can.Bus(interface="virtual", channel=f"bench-{uuid.uuid4().hex}"), config.dbc_path)
    vehicle.inputs.speed_kph = 36.0
    vehicle.inputs.direction = 1
    vehicle.inputs.target_speed = 10.0
    per_cycle: list[list[can.Message]] = []
    for k in range(cycles + 200 + COLD_CYCLES):
        vehicle.inputs.engage_request = k >= 50
        per_cycle.append(vehicle.frames_for_cycle(k))
    vehicle.bus.shutdown()
    bridge = Bridge(config)
    period = config.cycle_time
    both: list[int] = []
    decode: list[int] = []
    step: list[int] = []
    clock = time.perf_counter_ns
    gc.collect()
    hot, rest = per_cycle[: cycles + 200], per_cycle[cycles + 200 :]
    for k, frames in enumerate(hot):
        now = k * period
        t0 = clock()
        for msg in frames:
            bridge.on_frame(msg, now)
        t1 = clock()
        bridge.step(now)
        t2 = clock()
        if k >= 200:
            both.append(t2 - t0)
            decode.append(t1 - t0)
            step.append(t2 - t1)
    # the same, each cycle after a 10 ms sleep as in the daemon (cold caches, a woken CPU)
    cold: list[int] = []
    for k, frames in enumerate(rest, start=len(hot)):
        time.sleep(period)
        now = k * period
        t0 = clock()
        for msg in frames:
            bridge.on_frame(msg, now)
        bridge.step(now)
        cold.append(clock() - t0)
    frames_per_cycle = statistics.mean(len(f) for f in per_cycle)
    print(f"tight loop: {cycles} cycles, {frames_per_cycle:.1f} frames per cycle, state {bridge.state.name}, "
          f"{sum(bridge.stats.rejected.values())} rejected")
    for label, values in (("on_frame x cycle + step", both), ("on_frame x cycle", decode), ("step", step),
                          ("both, 10 ms sleep before", cold)):
        print(f"  {label:<24} median {_us(statistics.median(values) / 1e9)}  p99 {_us(percentile(values, 0.99) / 1e9)}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="wall-clock run length (default: %(default)s)")
    parser.add_argument("--cycles", type=int, default=20000, help="tight-loop cycles (default: %(default)s)")
    parser.add_argument("--fifo", type=int, default=0, metavar="PRIORITY",
                        help="run every thread under SCHED_FIFO at PRIORITY (needs CAP_SYS_NICE), as the "
                        "systemd unit's CPUSchedulingPolicy=fifo would; 0: normal scheduling (default)")
    args = parser.parse_args(argv)
    if args.fifo:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.fifo))  # threads started later inherit it
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    policy = f"SCHED_FIFO {args.fifo}" if args.fifo else "normal scheduling"
    print(f"start: {_load()}; {policy}; python-can {can.__version__}, Python {sys.version.split()[0]}")
    tight_loop(args.cycles)
    wall_clock(args.seconds)
    print(f"end:   {_load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
