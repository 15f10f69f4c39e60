"""``dbw-bridge tune --vehicle twin.yaml --out DIR [--jobs N | --scheduler ADDRESS]``: gains from the twin.

Searches the controller's keys on bench runs of the twin over a set of drive
cycles (cost: the bench's goals, band first) and writes the tuned ``control:``
section, a tuned config, a before/after table and plot into ``DIR``
(docs/calibration.md, "Tuning"). The bench runs go to the fleet runner: an
embedded Dask cluster on 127.0.0.1 (``--jobs N``, the ``fleet`` extra), a
scheduler (``--scheduler``), or this process (``--jobs 1``, or without the
extra); the result is the same. Exit codes: 0 the tuned values meet every goal
on the twin and on every perturbed twin, 1 they miss one (the outputs are
written all the same), 2 bad input, 130 interrupted (nothing written).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from dbw_bridge.cli import EXIT_FAILED, EXIT_OK
from dbw_bridge.cli import _fleet
from dbw_bridge.cli._args import add_vehicle_argument, number, output_dir, vehicle_flag
from dbw_bridge.errors import ConfigError, MissingExtra

log = logging.getLogger(__name__)


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "tune",
        help="tune the controller's gains on a vehicle's twin (bench runs over drive cycles)",
        description="Search the controller's gains, jerk limit, launch and pedal settings on bench runs of a twin "
                    "(`calibrate --identify`'s twin.yaml) over drive cycles, with the bench's goals as the cost "
                    "(band violations first, then RMSE, pedal switches, jerk); check the result on twins perturbed "
                    "by the identification's uncertainty; write control.yaml (the tuned control: section), "
                    "config.yaml (the tuned config), tune.txt, tune.json and tune.png into --out. Exit codes: 0 "
                    "the tuned values meet every goal on every twin, 1 they miss one, 2 bad input.",
    )
    add_vehicle_argument(parser, "the twin", "its calibration table, if it names one, is the bridge's",
                         required=True)
    parser.add_argument("--out", type=output_dir, required=True, metavar="DIR", help="output directory")
    parser.add_argument("--config", default="reference", metavar="FILE",
                        help="the base config whose control: section is the starting point (default: %(default)s)")
    parser.add_argument("--params", metavar="FILE",
                        help="YAML with a tune: section (cycles, keys, rounds, goals; docs/calibration.md)")
    parser.add_argument("--cycles", metavar="LIST",
                        help="comma-separated drive cycles (urban: the urban scenario's profile; bundled names or "
                             "CSV paths); default: the params', else urban,udds")
    parser.add_argument("--keys", metavar="LIST",
                        help="comma-separated controller keys to search, dotted as in the config "
                             "(default: the params', else the default set of docs/calibration.md)")
    parser.add_argument("--rounds", type=number(minimum=0, integer=True), metavar="N",
                        help="search rounds (default: the params', else 4)")
    parser.add_argument("--search-duration", type=number(minimum=10.0), metavar="S",
                        help="the search runs each cycle's first S seconds (default: the params', else 200)")
    parser.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    _fleet.add_engine_arguments(parser, "", jobs_default="the cores available; 1: in this process, without Dask")
    parser.set_defaults(func=_run)


def _list(text: str | None) -> tuple[str, ...] | None:
    if text is None:
        return None
    return tuple(part.strip() for part in text.split(",") if part.strip())


def tune_conf(args: argparse.Namespace) -> Any:
    """The :class:`TuneConf` of ``--params`` with the flags on top. :raises ConfigError: a bad key or value."""
    from dbw_bridge.params import read_yaml
    from dbw_bridge.tune.conf import TuneConf

    mapping: dict[str, Any] = {}
    where = "tune"
    if args.params:
        document = read_yaml(Path(args.params))
        if not isinstance(document, dict) or set(document) - {"tune"}:
            extra = sorted(set(document) - {"tune"}) if isinstance(document, dict) else document
            raise ConfigError(f"{args.params}: expected a mapping with a tune: section, got {extra!r}")
        mapping = dict(document.get("tune") or {})
        where = f"{args.params}: tune"
    conf = TuneConf.from_mapping(mapping, where)
    flags = {"cycles": _list(args.cycles), "keys": _list(args.keys),
             "rounds": None if args.rounds is None else int(args.rounds), "search_duration_s": args.search_duration}
    names = {"cycles": "--cycles", "keys": "--keys", "rounds": "--rounds", "search_duration_s": "--search-duration"}
    for key, value in flags.items():
        if value is not None:
            conf = _with(conf, key, value, names[key])
    return conf


def _with(conf: Any, key: str, value: Any, flag: str) -> Any:
    import dataclasses

    try:
        return dataclasses.replace(conf, **{key: value})
    except ValueError as error:
        raise ConfigError(f"{flag}: {str(error).split(': ', 1)[-1]}") from None


@contextlib.contextmanager
def _runner(args: argparse.Namespace) -> Iterator[Any]:
    """The fleet runner: Dask (``--scheduler``, ``--jobs`` above 1 with the extra) or this process."""
    from dbw_bridge.fleet.engine import available_cores, dask_runner, open_client, sequential_runner

    jobs = None if args.jobs is None else int(args.jobs)
    if args.scheduler is None and (jobs == 1 or (jobs is None and available_cores() == 1)):
        yield sequential_runner(), "in this process", 1
        return
    try:
        from dbw_bridge.fleet.engine import require_distributed

        require_distributed()
    except MissingExtra:
        if args.scheduler is not None:
            raise
        log.warning("the 'fleet' extra is not installed: the bench runs go one after the other in this process "
                    "(pip install 'dbw-bridge[fleet]' for --jobs)")
        yield sequential_runner(), "in this process (no 'fleet' extra)", 1
        return
    with open_client(jobs, args.scheduler) as client:
        where = f"on the Dask scheduler {args.scheduler}" if args.scheduler else \
            f"on {jobs or available_cores()} local Dask workers (127.0.0.1)"
        from dbw_bridge.fleet.engine import total_threads

        yield dask_runner(client), where, total_threads(client)


def _run(args: argparse.Namespace) -> int:
    from dbw_bridge.config import load_config
    from dbw_bridge.data import find_config
    from dbw_bridge.sim.twin import bridge_config
    from dbw_bridge.tune.report import format_result, write_outputs
    from dbw_bridge.tune.search import cycle_list, tune

    conf = tune_conf(args)
    vehicle_path, twin = vehicle_flag(args.vehicle)  # bad input stops here, before any worker starts
    config_path = find_config(args.config, "--config")
    config = bridge_config(load_config(config_path), twin)
    if config.calibration is not None:
        config.calibration.check_coverage(config.control.vehicle_max_speed)  # said once here, not in every run
    cycle_list(conf)
    progress = None if args.no_progress else _fleet._show_progress("auto", "bench runs")

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    bench_log = logging.getLogger("dbw_bridge.sim.bench")
    level = bench_log.level
    if logging.getLogger().getEffectiveLevel() > logging.DEBUG:
        bench_log.setLevel(logging.WARNING)  # a line per bench run is noise here (the rounds are reported)
    try:
        with _runner(args) as (run, where, workers):
            say(f"tune: bench runs {where}")
            result = tune(vehicle_path, config_path, conf, run, say=say, progress=progress, workers=workers)
    finally:
        bench_log.setLevel(level)
        if progress is not None:
            progress.close()
    header = [f"dbw-bridge tune --vehicle {vehicle_path} --config {config_path}",
              f"cycles {', '.join(c.name for c in result.cycles)}; keys {', '.join(conf.keys)}; "
              f"{conf.rounds} round(s); result {'PASS' if result.passed else 'FAIL'}"]
    inputs = {"vehicle": str(Path(vehicle_path).resolve()), "config": str(Path(config_path).resolve()),
              "calibration": None if twin.calibration is None else str(Path(twin.calibration).resolve())}
    written = write_outputs(result, args.out, config_path, twin.calibration, inputs, header)
    print(format_result(result), end="")
    print(f"outputs: {args.out}/ ({', '.join(p.name for p in written)})")
    return EXIT_OK if result.passed else EXIT_FAILED
