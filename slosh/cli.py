"""The `slosh` command: one run without a server, serve/worker, and the submit/tally/history client."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from slosh.scenario import DEFAULT_ENGINE, ENGINE_NAMES


def _known_preset(name: str) -> bool:
    """Whether `name` is a preset; if not, says so on stderr, naming the known ones."""
    from slosh.presets import preset_names

    if name in preset_names():
        return True
    print(f"unknown preset {name!r}; known: {preset_names()}", file=sys.stderr)
    return False


def _ready_fast_engine(note: str = " (not part of the run's wall_time)") -> None:
    """Compile the fast engine (or load it from numba's cache) before the run, not inside it,
    so that the summary's wall_time is the run's own; say on stderr what it took."""
    from slosh.engine import fast_engine_compilations, fast_engine_state, warm_up

    state = fast_engine_state()
    if state == "warm":
        return
    if state == "cold":
        print("compiling the fast engine (first use; numba caches it for later runs)...", file=sys.stderr)
    elif state == "unknown":
        print("preparing the fast engine (compiled unless numba's cache has it)...", file=sys.stderr)
    compilations = fast_engine_compilations()
    with _ticking("compiling" if state != "cached" else "loading"):
        seconds = warm_up()
    how = "compiled" if fast_engine_compilations() > compilations else "loaded from numba's cache"
    print(f"fast engine {how} in {seconds:.1f} s{note}", file=sys.stderr)


@contextmanager
def _ticking(what: str, every: float = 10.0) -> Iterator[None]:
    """A line on stderr every `every` seconds while the block runs: a long compile shows progress."""
    done = threading.Event()
    started = time.monotonic()

    def tick() -> None:
        while not done.wait(every):
            print(f"  ... still {what}: {time.monotonic() - started:.0f} s", file=sys.stderr, flush=True)

    ticker = threading.Thread(target=tick, name="progress", daemon=True)
    ticker.start()
    try:
        yield
    finally:
        done.set()
        ticker.join()


def _warm_up(args: argparse.Namespace) -> int:
    """`slosh warm-up`: the fast engine compiled once, in the foreground (scripts/serve.sh)."""
    _ready_fast_engine(note="")
    return 0


def _run(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from slosh.engine import simulate
    from slosh.presets import get_preset
    from slosh.scenario import Scenario

    if args.preset:
        if not _known_preset(args.preset):
            return 2
        data = get_preset(args.preset)["scenario"]
    else:
        data = json.loads(Path(args.scenario).read_text())
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as error:
        for e in error.errors():
            print(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}", file=sys.stderr)
        return 2
    if args.engine == "fast":
        _ready_fast_engine()
    result = simulate(scenario, history=args.history is not None, engine=args.engine)
    if args.history is not None:
        Path(args.history).write_text(result.history.to_csv())
    print(json.dumps(result.summary, indent=2))
    return 0


def _preset_list(args: argparse.Namespace) -> int:
    """`slosh preset list`: each preset's name, run count (as GET /v1/presets counts) and title."""
    from slosh.presets import get_preset, preset_names
    from slosh.sweeps import Grid
    from slosh.sweeps.grid import count_runs

    rows = []
    for name in preset_names():
        preset = get_preset(name)
        samples = (preset["dispersions"] or {}).get("samples", 1)
        runs = count_runs(Grid.model_validate(preset["grid"])) * samples
        rows.append({"name": name, "title": preset["title"], "runs": runs})
    if args.json:
        print(json.dumps({"presets": rows}, indent=2))
        return 0
    width = max(len(r["name"]) for r in rows)
    for r in rows:
        print(f"{r['name']:<{width}}  {r['runs']:>6} runs  {r['title']}")
    return 0


def _preset_show(args: argparse.Namespace) -> int:
    """`slosh preset show NAME`: the preset's scenario as GET /v1/presets/{name} serves it (a file
    for `slosh run`), or with --part request the sweep request that POST /v1/sweeps takes."""
    from slosh.presets import get_preset
    from slosh.scenario import Scenario
    from slosh.sweeps import SweepRequest

    if not _known_preset(args.name):
        return 2
    preset = get_preset(args.name)
    if args.part == "scenario":
        document = preset["scenario"]
        Scenario.model_validate(document)  # a preset that does not validate is our bug: a traceback
    else:
        document = {"name": args.name, "scenario": preset["scenario"], "grid": preset["grid"]}
        if preset["dispersions"] is not None:
            document["dispersions"] = preset["dispersions"]
        SweepRequest.model_validate(document)
    text = json.dumps(document, indent=2) + "\n"
    if args.output in (None, "-"):
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text)
        print(f"wrote preset {args.name}'s {args.part} to {args.output}", file=sys.stderr)
    return 0


def _tank_size(args: argparse.Namespace) -> int:
    """`slosh tank-size`: a capsule's or sphere's semi-axes [a1, a2] from its fill, computed here
    as GET /v1/tank-sizing computes them (--json: its answer, the same numbers)."""
    from slosh.scenario.tank_sizing import SizingInputError, sizing_report

    try:
        report = sizing_report(
            args.kind, args.radius, args.cylinder_length, args.fill_ratio, args.units, args.density
        )
    except SizingInputError as error:
        print(f"slosh tank-size: --{error.field.replace('_', '-')}: {error}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    units = report["units"]
    for name, value in report.items():
        if name in ("units", "unit_system") or value is None:
            continue
        shown = f"{value[0]!r} {value[1]!r}" if isinstance(value, list) else f"{value!s}"
        print(f"{name:<24}{shown}{' ' + units[name] if name in units else ''}")
    return 0


def _settings(args: argparse.Namespace):
    """Settings from the environment, with any command-line overrides on top.

    A setting that is refused (e.g. SLOSH_API_KEY set but empty) ends the command with
    status 2 and one line per refused setting naming its variable, not a traceback.
    """
    from pydantic import ValidationError

    from slosh.executors import missing_dependency
    from slosh.settings import Settings

    names = {"db": "db", "workers": "workers", "host": "host", "port": "port", "executor": "executor",
             "scheduler": "dask_scheduler"}  # fmt: skip
    overrides = {name: v for k, name in names.items() if (v := getattr(args, k, None)) is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as error:
        for e in error.errors():
            name = "SLOSH_" + "_".join(str(p) for p in e["loc"]).upper()
            message = e["msg"].removeprefix("Value error, ")
            line = message if "SLOSH_" in message else f"{name}: {message}"
            print(f"slosh {args.command}: {line}", file=sys.stderr)
        raise SystemExit(2) from None
    if (missing := missing_dependency(settings)) is not None:
        print(f"slosh {args.command}: {missing}", file=sys.stderr)
        raise SystemExit(2)
    return settings


def _worker(args: argparse.Namespace) -> int:
    """`slosh worker`: SLOSH_WORKERS worker processes (or the Dask executor), kept alive, until SIGTERM."""
    import logging
    import signal

    from slosh.executors.supervisor import Supervisor
    from slosh.store import Store

    settings = _settings(args)
    logging.basicConfig(
        level=settings.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    Store(settings.db).close()  # create or migrate the schema once, before the workers race for it
    supervisor = Supervisor(settings)

    def stop(signum: int, frame: object) -> None:
        supervisor.request_stop()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    supervisor.run()
    supervisor.stop()
    return 0


def _serve(args: argparse.Namespace) -> int:
    """`slosh serve`: the API (uvicorn) plus SLOSH_WORKERS embedded, supervised worker processes
    (or, with SLOSH_EXECUTOR=dask, the one process that sends the runs to a Dask cluster)."""
    import logging

    settings = _settings(args)  # a refused setting exits at once, before the app's 2 s of imports
    from slosh.app.server import serve

    logging.basicConfig(
        level=settings.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    return serve(settings)


def _executor_arguments(parser: argparse.ArgumentParser) -> None:
    """--executor and --scheduler of `serve` and `worker` (docs/scale-out.md)."""
    parser.add_argument(
        "--executor",
        choices=["local", "dask"],
        help="what computes the runs (SLOSH_EXECUTOR, default local): worker processes, or a Dask cluster",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="Dask scheduler for --executor dask (SLOSH_DASK_SCHEDULER), e.g. tcp://host:8786",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="slosh", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    for add in (_add_run, _add_warm_up, _add_preset, _add_tank_size, _add_serve, _add_worker):
        add(commands)
    for add in (_add_submit, _add_tally, _add_history, _add_list, _add_cancel, _add_export):
        add(commands)  # the client's: they talk to a running server (slosh.client)
    return parser


# ----- the subcommands, one function each (`commands`: build_parser's subparsers) -------------


def _add_run(commands) -> None:
    run = commands.add_parser("run", help="run one scenario and print its summary as JSON")
    source = run.add_mutually_exclusive_group(required=True)
    source.add_argument("scenario", nargs="?", help="scenario JSON file")
    source.add_argument("--preset", help="run a preset's base scenario")
    run.add_argument("--history", metavar="FILE.csv", help="write the time histories as CSV")
    run.add_argument(
        "--engine", default=DEFAULT_ENGINE, choices=ENGINE_NAMES, help=f"integrator ({DEFAULT_ENGINE})"
    )
    run.set_defaults(handler=_run)


def _add_warm_up(commands) -> None:
    warm = commands.add_parser(
        "warm-up",
        help="compile the fast engine into numba's cache (or load it from there), saying so on stderr;"
        " worker processes started after it load it instead of compiling it each",
    )
    warm.set_defaults(handler=_warm_up)


def _add_preset(commands) -> None:
    preset = commands.add_parser("preset", help="the presets (named studies): list them, write one out")
    preset_commands = preset.add_subparsers(dest="preset_command", required=True)
    preset_list = preset_commands.add_parser("list", help="name, runs and title of each preset")
    preset_list.add_argument("--json", action="store_true", help="as GET /v1/presets gives them")
    preset_list.set_defaults(handler=_preset_list)
    preset_show = preset_commands.add_parser(
        "show", help="a preset's scenario as JSON (a file for `slosh run`), or its whole sweep request"
    )
    preset_show.add_argument("name", help="preset name, e.g. apollo-sm-jettison")
    preset_show.add_argument(
        "--part",
        choices=["scenario", "request"],
        default="scenario",
        help="scenario: the base scenario (default); request: the sweep request for slosh submit",
    )
    preset_show.add_argument("-o", "--output", metavar="FILE", help="file to write (default, or -: stdout)")
    preset_show.set_defaults(handler=_preset_show)


def _add_tank_size(commands) -> None:
    from slosh.scenario.tank_sizing import TANK_KINDS

    tank = commands.add_parser(
        "tank-size",
        help="a capsule's or sphere's ellipsoid semi-axes [a1, a2] from its fill ratio (no server)",
        description="The semi-axes a scenario's tank given by geometry and fill would have: the "
        "liquid's centroid from the tank centre standing on end (a1) and from the axis lying flat "
        "(a2), in 1 g with a flat surface (docs/model.md, 'Tank sizing'). As GET /v1/tank-sizing.",
    )
    tank.add_argument("--kind", choices=TANK_KINDS, required=True, help="capsule or sphere")
    tank.add_argument("--radius", type=float, required=True, help="R, > 0")
    tank.add_argument(
        "--cylinder-length", type=float, help="L, >= 0: a capsule's cylinder (a sphere takes none)"
    )
    tank.add_argument(
        "--fill-ratio", type=float, required=True, help="liquid volume / tank volume, in (0, 1)"
    )
    tank.add_argument("--density", type=float, help="the liquid's density: the particle mass is printed too")
    tank.add_argument(
        "--units",
        choices=["english", "si"],
        required=True,
        help="unit system of the numbers given and printed: english (ft, lbm/ft^3) or si (m, kg/m^3); "
        "required, as a scenario's units is",
    )
    tank.add_argument("--json", action="store_true", help="as GET /v1/tank-sizing answers")
    tank.set_defaults(handler=_tank_size)


def _add_serve(commands) -> None:
    serve = commands.add_parser("serve", help="the sweep service: HTTP API plus embedded worker processes")
    serve.add_argument("--host", help="listen address (SLOSH_HOST, default 127.0.0.1)")
    serve.add_argument("--port", type=int, help="listen port (SLOSH_PORT, default 8000)")
    serve.add_argument("--db", help="SQLite database file (SLOSH_DB, default slosh.db)")
    serve.add_argument("--workers", type=int, help="worker processes (SLOSH_WORKERS, default: cores)")
    _executor_arguments(serve)
    serve.set_defaults(handler=_serve)


def _add_worker(commands) -> None:
    worker = commands.add_parser("worker", help="worker processes alone, against the same database")
    worker.add_argument("--db", help="SQLite database file (SLOSH_DB, default slosh.db)")
    worker.add_argument("--workers", type=int, help="worker processes (SLOSH_WORKERS, default: cores)")
    _executor_arguments(worker)
    worker.set_defaults(handler=_worker)


def _add_submit(commands) -> None:
    from slosh import client

    submit = commands.add_parser("submit", help="submit a sweep to a running server (client)")
    what = submit.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "file", nargs="?", help="sweep request JSON ({scenario|preset, grid, ...}) or a scenario"
    )
    what.add_argument("--preset", help="submit a preset study, e.g. apollo-sm-jettison")
    submit.add_argument("--name", help="label of the sweep")
    submit.add_argument("--history", choices=["full", "none"], help="store time histories (full)")
    submit.add_argument("--wait", action="store_true", help="show progress and return when the sweep ends")
    submit.add_argument("--quiet", action="store_true", help="no progress bar")
    client.add_connection(submit)
    submit.set_defaults(handler=client.guarded(client.cmd_submit))


def _add_tally(commands) -> None:
    from slosh import client

    tally = commands.add_parser(
        "tally", help="a sweep's retrograde tally, incomplete runs and warnings included (client)"
    )
    tally.add_argument("sweep", help="sweep id")
    tally.add_argument("--by", nargs="+", metavar="FACTOR", help="factors (default: all)")
    tally.add_argument("--method", choices=client.METHODS, help=f"interval method ({client.DEFAULT_METHOD})")
    tally.add_argument(
        "--confidence",
        type=float,
        choices=client.CONFIDENCES,
        help=f"interval confidence level ({client.DEFAULT_CONFIDENCE})",
    )
    tally.add_argument("--json", action="store_true", help="the raw JSON instead of tables")
    client.add_connection(tally)
    tally.set_defaults(handler=client.guarded(client.cmd_tally))


def _add_history(commands) -> None:
    from slosh import client

    history = commands.add_parser("history", help="a run's time histories as CSV on stdout (client)")
    history.add_argument("run", help="run id")
    history.add_argument("--channels", help="comma-separated channel names (default: all)")
    history.add_argument("--start", type=float, help="window start time")
    history.add_argument("--end", type=float, help="window end time")
    client.add_connection(history)
    history.set_defaults(handler=client.guarded(client.cmd_history))


def _add_list(commands) -> None:
    from slosh import client

    listing = commands.add_parser("list", help="the sweeps on a running server, newest first (client)")
    listing.add_argument("--json", action="store_true", help="the raw JSON instead of a table")
    client.add_connection(listing)
    listing.set_defaults(handler=client.guarded(client.cmd_list))


def _add_cancel(commands) -> None:
    from slosh import client

    cancel = commands.add_parser("cancel", help="cancel a sweep's queued and running runs (client)")
    cancel.add_argument("sweep", help="sweep id")
    client.add_connection(cancel)
    cancel.set_defaults(handler=client.guarded(client.cmd_cancel))


def _add_export(commands) -> None:
    from slosh import client

    export = commands.add_parser(
        "export", help="a sweep's runs as one CSV or Parquet table, or its histories as NetCDF (client)"
    )
    export.add_argument("sweep", help="sweep id")
    export.add_argument("--format", choices=client.EXPORT_FORMATS, default="csv", help="table format (csv)")
    export.add_argument("-o", "--output", required=True, help="file to write, or - for stdout")
    client.add_connection(export)
    export.set_defaults(handler=client.guarded(client.cmd_export))


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
