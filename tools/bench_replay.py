"""Benchmark ``dbw-bridge replay`` on a generated reference-vehicle log.

The log (tools/bench_replay_gen.py) is the reference vehicle at about 50 % load
of a 500 kbit/s bus: 2,000 frames/s, 350 of them the configured messages and
82.5 % ids the config does not use; one simulated hour by default. Contenders
run side by side in this one process, each ``--repeat`` times interleaved, and
the best run counts (the machine is shared; the best run is the least disturbed):

decode-only
  ours:  ``replay(decode_only=True)``: E2E check + roles into signals.csv
  naive: python-can ``LogReader`` + cantools ``decode_message`` on every frame the
         DBC knows (no E2E, no output: generous to it)
full replay
  ours:  ``replay()``: decode, E2E, supervisor, controller at 100 Hz of log time,
         commands.log and signals.csv written
  core:  the Bridge alone (``on_raw`` + ``step`` on frames read beforehand, no I/O):
         the bound the core puts on any shell

Rates are log lines (all frames of the log) per second, of wall time and of
this process's CPU time (the fairer figure when other jobs share the machine).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

from bench_replay_gen import generate_reference_log  # noqa: E402

from dbw_bridge.bridge import Bridge  # noqa: E402
from dbw_bridge.canlog import CandumpReader  # noqa: E402
from dbw_bridge.config import load_config  # noqa: E402
from dbw_bridge.replay import ReplayOptions, replay  # noqa: E402

CONFIG = ROOT / "configs" / "reference.yaml"
GOAL_DECODE_RATIO = 4.0
GOAL_WHOLE_PROCESS_RATIO = 6.0
GOAL_FULL_RATE = 250_000.0


def naive_decode(path: Path) -> int:
    """The obvious pipeline: python-can's LogReader, cantools decode of every known frame."""
    import can
    import cantools

    db = cantools.database.load_file(str(ROOT / "dbc" / "dbw_reference.dbc"))
    known = {m.frame_id for m in db.messages}
    decode = db.decode_message
    n = 0
    for msg in can.LogReader(str(path)):
        if msg.arbitration_id in known:
            decode(msg.arbitration_id, msg.data)
            n += 1
    return n


NAIVE_SCRIPT = """
import sys, can, cantools
db = cantools.database.load_file(sys.argv[2])
known = {m.frame_id for m in db.messages}
decode = db.decode_message
for msg in can.LogReader(sys.argv[1]):
    if msg.arbitration_id in known:
        decode(msg.arbitration_id, msg.data)
"""


def baseline_tree(ref: str, where: Path) -> Path:
    """The ``dbw_bridge`` package as of git revision ``ref``, extracted under ``where`` (for PYTHONPATH)."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "dbw_bridge"], check=True,
                             capture_output=True).stdout
    where.mkdir(parents=True, exist_ok=True)
    subprocess.run(["tar", "-x", "-C", str(where)], input=archive, check=True)
    return where


def whole_processes(log: Path, out: Path, repeat: int, baseline: str | None = None) -> dict[str, list[float]]:
    """Wall times of whole processes, interleaved: the obvious pipeline (LogReader + decode_message),
    and the commands users run (``dbw-bridge replay --decode-only``, ``dbw-bridge decode``, the full
    ``dbw-bridge replay``: decode, E2E, supervisor, controller, outputs). Run as
    an installed package runs (byte code cached: one untimed warm-up of each first). With ``baseline``
    (a git revision) its ``replay --decode-only`` runs in the same rounds.

    The DBC layouts cache (dbw_bridge.codec_cache): "warm" runs find the DBC's entry (as every run
    after the first does), "cold" runs start from an empty cache folder each time (a first run, or
    ``DBW_BRIDGE_NO_CACHE=1``: cantools parses the DBC; the cold run also writes the entry)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONDONTWRITEBYTECODE", "DBW_BRIDGE_NO_CACHE")}
    env["DBW_BRIDGE_CACHE_DIR"] = str(out / "cache-warm")
    envs: dict[str, dict[str, str]] = {}
    cwds: dict[str, Path] = {}  # python -m puts the working folder first on sys.path
    cold: set[str] = set()
    decode_only = [sys.executable, "-m", "dbw_bridge", "replay", str(log), "--config", str(CONFIG),
                   "--decode-only", "--no-progress", "--out"]
    decode = [sys.executable, "-m", "dbw_bridge", "decode", str(log), "--config", str(CONFIG), "--out"]
    commands = {
        "naive": [sys.executable, "-c", NAIVE_SCRIPT, str(log), str(ROOT / "dbc" / "dbw_reference.dbc")],
        "replay --decode-only (warm)": decode_only + [str(out / "replay")],
        "replay --decode-only (cold)": decode_only + [str(out / "replay-cold")],
        "decode --config (warm)": decode + [str(out / "decode.csv")],
        "decode --config (cold)": decode + [str(out / "decode-cold.csv")],
        "replay (full)": [sys.executable, "-m", "dbw_bridge", "replay", str(log), "--config", str(CONFIG),
                          "--no-progress", "--out", str(out / "full")],
    }
    cold.update({"replay --decode-only (cold)", "decode --config (cold)"})
    if baseline:
        tree = baseline_tree(baseline, out / "baseline")  # out is a fresh temporary folder
        name = f"[{baseline}] replay --decode-only"
        commands[name] = decode_only + [str(out / "replay-baseline")]
        envs[name] = {**env, "PYTHONPATH": str(tree)}
        cwds[name] = tree
    times: dict[str, list[float]] = {name: [] for name in commands}
    for name in commands:
        times[name + " cpu"] = []
    for k in range(repeat + 1):
        for n, (name, argv) in enumerate(commands.items()):
            run_env = envs.get(name, env)
            if name in cold:  # an empty cache folder of its own
                run_env = {**run_env, "DBW_BRIDGE_CACHE_DIR": str(out / f"cache-cold-{k}-{n}")}
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            start = time.perf_counter()
            subprocess.run(argv, check=True, env=run_env, cwd=cwds.get(name), stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
            wall = time.perf_counter() - start
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            if k:  # the first round warms the caches
                times[name].append(wall)
                times[name + " cpu"].append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    return times


def core_only(frames: list, period: float) -> tuple[float, float, int]:
    """Bridge.on_raw and Bridge.step alone; (cpu seconds in on_raw, in step, cycles)."""
    config = load_config(CONFIG)
    bridge = Bridge(config)
    on_raw, step = bridge.on_raw, bridge.step
    clock = time.process_time
    t0 = frames[0][0]
    k, next_t = 0, t0
    in_raw = in_step = 0.0
    batch: list = []
    for frame in frames:
        if next_t <= frame[0]:
            start = clock()
            for ts, _, cid, data in batch:
                on_raw(cid, data, ts)
            middle = clock()
            while next_t <= frame[0]:
                step(next_t)
                k += 1
                next_t = round(t0 + k * period, 6)
            in_raw += middle - start
            in_step += clock() - middle
            batch.clear()
        batch.append(frame)
    return in_raw, in_step, k


def _best(fn: Callable[[], object], repeat: int) -> float:
    """Best wall time of ``repeat`` runs; the best CPU time is left in ``_best.last_cpu``."""
    best = cpu_best = float("inf")
    for _ in range(repeat):
        start, cpu = time.perf_counter(), time.process_time()
        fn()
        best = min(best, time.perf_counter() - start)
        cpu_best = min(cpu_best, time.process_time() - cpu)
    _best.last_cpu = cpu_best  # type: ignore[attr-defined]
    return best


def _rss_of_run(log: Path, out: Path) -> float:
    """Peak RSS [MiB] (VmHWM, which exec resets, unlike ru_maxrss) of a fresh process replaying ``log``."""
    code = (
        "from dbw_bridge.config import load_config; from dbw_bridge.replay import replay; "
        f"replay([{str(log)!r}], load_config({str(CONFIG)!r}), {str(out)!r}); "
        "print([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1])"
    )
    result = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return int(result.stdout.split()[-1]) / 1024


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=60.0, help="simulated minutes of log (default: 60)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per contender; the best counts (default: 3)")
    parser.add_argument("--no-memory", action="store_true", help="skip the memory-vs-length check")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    parser.add_argument("--baseline", metavar="REF",
                        help="with --whole-process: also run replay --decode-only of this git revision (e.g. main)")
    parser.add_argument("--whole-process", action="store_true",
                        help="only the commands users run (decode goal, full replay): whole processes side by side "
                             "(medians of --repeat), on a "
                             "log of --minutes (use --minutes 4.1667: 250 s); decode-only and decode with the "
                             "DBC layouts cache warm and cold")
    args = parser.parse_args(argv)
    if args.whole_process:
        return _whole_process_main(args)

    config = load_config(CONFIG)
    with tempfile.TemporaryDirectory(prefix="bench_replay.") as tmp_text:
        tmp = Path(tmp_text)
        log = tmp / "reference.log"
        start = time.perf_counter()
        info = generate_reference_log(log, args.minutes * 60.0)
        print(f"log: {info.frames:,} frames, {info.seconds:,.0f} s of bus "
              f"({info.frames / info.seconds:,.0f} frames/s, {1 - info.reference_frames / info.frames:.1%} "
              f"unused ids), {log.stat().st_size / 2**20:,.0f} MiB, generated in {time.perf_counter() - start:.1f} s")
        lines = info.frames
        figures: dict[str, float] = {}

        print("\n== decode-only ==")
        ours = _best(lambda: replay([log], config, tmp / "dec", ReplayOptions(decode_only=True)), args.repeat)
        ours_cpu = _best.last_cpu  # type: ignore[attr-defined]
        naive = _best(lambda: naive_decode(log), args.repeat)
        naive_cpu = _best.last_cpu  # type: ignore[attr-defined]
        figures.update({"decode_ours": lines / ours, "decode_naive": lines / naive, "decode_ratio": naive / ours,
                        "decode_ours_cpu": lines / ours_cpu, "decode_naive_cpu": lines / naive_cpu,
                        "decode_ratio_cpu": naive_cpu / ours_cpu})
        print(f"  {'':38}{'wall':>12} {'cpu':>12}   frames/s")
        print(f"  ours  replay --decode-only        {lines / ours:>16,.0f} {lines / ours_cpu:>12,.0f}")
        print(f"  naive LogReader + decode_message  {lines / naive:>16,.0f} {lines / naive_cpu:>12,.0f}")
        print(f"  ratio ours/naive                  {naive / ours:>15.2f}x {naive_cpu / ours_cpu:>11.2f}x"
              f"   (goal >= {GOAL_DECODE_RATIO:g} x)")

        print("\n== full replay ==")
        full = _best(lambda: replay([log], config, tmp / "full"), args.repeat)
        full_cpu = _best.last_cpu  # type: ignore[attr-defined]
        summary = json.loads((tmp / "full" / "summary.json").read_text())
        used = {m.frame_id for m in config.messages.values()}
        read = _best(lambda: sum(1 for _ in CandumpReader(log).iter_raw(ids=used)), args.repeat)
        # the core alone on (at most) the first 10 minutes, frames read beforehand; best of --repeat
        with CandumpReader(log) as reader:
            frames = [f for f in reader.iter_raw(ids=used) if f[0] < info.start + 600.0]
        core_lines = lines * min(info.seconds, 600.0) / info.seconds  # log lines those frames stand for
        runs = [core_only(frames, config.cycle_time) for _ in range(args.repeat)]
        in_raw, in_step, cycles = min(runs, key=lambda r: r[0] + r[1])
        core = (in_raw + in_step) * lines / core_lines  # scaled to the whole log
        figures.update({
            "full_ours": lines / full,
            "full_ours_cpu": lines / full_cpu,
            "full_goal_ratio": lines / full / GOAL_FULL_RATE,
            "core_only_cpu": lines / core,
            "on_raw_us": in_raw / len(frames) * 1e6,
            "step_us": in_step / cycles * 1e6,
            "read_only": lines / read,
            "read_only_cpu": lines / _best.last_cpu,  # type: ignore[attr-defined]
        })
        print(f"  ours  replay                      {lines / full:>12,.0f} frames/s wall, "
              f"{lines / full_cpu:,.0f} cpu  ({full:.2f} s; {summary['cycles']:,} cycles, "
              f"final state {summary['final_state']})")
        print(f"        = {lines / full / (lines / info.seconds):,.0f} s of bus per second of replay; "
              f"{lines / full / GOAL_FULL_RATE:.2f} x the goal of {GOAL_FULL_RATE:,.0f} frames/s "
              f"({lines / full_cpu / GOAL_FULL_RATE:.2f} x in cpu time)")
        print(f"  read  iter_raw(ids=...) only      {lines / read:>12,.0f} frames/s wall")
        print(f"  core  Bridge.on_raw + step only   {lines / core:>12,.0f} frames/s cpu  "
              f"(first {min(info.seconds, 600.0):.0f} s of the log)")
        print(f"        on_raw {in_raw / len(frames) * 1e6:.2f} us/frame x {len(frames):,} frames, "
              f"step {in_step / cycles * 1e6:.2f} us/cycle x {cycles:,} cycles")
        print(f"        the core's share of ours (cpu): {core / full_cpu:.0%}")
        del frames

        if not args.no_memory:
            print("\n== memory (peak RSS of a fresh process, full replay) ==")
            short = tmp / "short.log"
            generate_reference_log(short, args.minutes * 60.0 / 4)
            small = _rss_of_run(short, tmp / "m1")
            big = _rss_of_run(log, tmp / "m2")
            figures.update({"rss_quarter_mib": small, "rss_full_mib": big})
            print(f"  {args.minutes / 4:g} min log: {small:.0f} MiB;  {args.minutes:g} min log: {big:.0f} MiB")
        if args.json:
            args.json.write_text(json.dumps(figures, indent=2) + "\n")
    return 0


def _whole_process_main(args: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory(prefix="bench_replay.") as tmp_text:
        tmp = Path(tmp_text)
        log = tmp / "reference.log"
        info = generate_reference_log(log, args.minutes * 60.0)
        print(f"log: {info.frames:,} frames, {info.seconds:,.0f} s of bus ({info.frames / info.seconds:,.0f} "
              f"frames/s), {log.stat().st_size / 2**20:,.1f} MiB")
        times = whole_processes(log, tmp, args.repeat, args.baseline)
        if args.baseline:  # the same table, byte for byte
            ours = (tmp / "replay" / "signals.csv").read_bytes()
            same = ours == (tmp / "replay-baseline" / "signals.csv").read_bytes()
            print(f"signals.csv of ours and [{args.baseline}]: {'identical' if same else 'DIFFERENT'}")
        same_cold = (tmp / "replay" / "signals.csv").read_bytes() == (tmp / "replay-cold" / "signals.csv").read_bytes()
        print(f"signals.csv warm and cold: {'identical' if same_cold else 'DIFFERENT'}")
    medians = {name: statistics.median(t) for name, t in times.items()}
    print(f"\n== whole processes, median of {args.repeat} (interleaved; cpu = user + system) ==")
    print(f"  {'':30} {'wall':>8} {'cpu':>8}   {'frames/s wall':>13}   vs the obvious pipeline (wall, cpu)")
    for name in (n for n in medians if not n.endswith(" cpu")):
        wall, cpu = medians[name], medians[name + " cpu"]
        print(f"  {name:30} {wall:7.2f}s {cpu:7.2f}s   {info.frames / wall:>13,.0f}   "
              f"{medians['naive'] / wall:5.2f}x {medians['naive cpu'] / cpu:5.2f}x")
    print(f"  goal (issue 15): replay --decode-only >= {GOAL_WHOLE_PROCESS_RATIO:g}x the obvious pipeline; warm: the DBC's "
          "layouts from the cache (every run after the first), cold: an empty cache folder (a first run)")
    if args.json:
        args.json.write_text(json.dumps({"medians_s": medians, "times_s": times, "frames": info.frames}, indent=2)
                             + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
