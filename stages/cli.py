"""The `growbw` command line (CONTRACT section 4): thin commands over the stages.

Every user error (`GrowbwError`) becomes one line on stderr and exit status 2; an
unexpected exception is reported in one line too (GROWBW_DEBUG=1 shows its traceback).
"""

from __future__ import annotations

import ctypes
import functools
import os
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from typer.core import TyperGroup

from pipeline.errors import GrowbwError
from pipeline.progress import Progress
from pipeline.settings import (
    DEFAULT_CATALOG,
    Algorithm,
    CorridorModel,
    EStepMode,
    GrowSettings,
    LearnSettings,
)

__all__ = ["app", "main"]

LEARN = LearnSettings()
"""The defaults every option of `learn` shows and starts from."""
GROW = LEARN.grow


class OneLineErrors(TyperGroup):
    """The `growbw` group: a usage mistake (bad option value, missing argument) is one line
    on stderr with exit 2, as a bad input is; the command list shows whole descriptions."""

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        windows_expand_args: bool = True,
        **extra: Any,
    ) -> Any:
        run = functools.partial(super().main, args, prog_name, complete_var, False, windows_expand_args, **extra)
        if not standalone_mode:
            return run()
        try:
            code = run()
        except typer.TyperException as err:  # typer's (vendored click's) usage errors
            if type(err).__name__ == "NoArgsIsHelpError":  # `growbw` alone: the help
                typer.echo(err.format_message(), err=True)
            else:
                ctx = getattr(err, "ctx", None)
                where = ctx.command_path if ctx is not None else "growbw"
                typer.echo(f"{where}: {err.format_message()}", err=True)
            sys.exit(err.exit_code)
        except typer.Abort:
            typer.echo("aborted", err=True)
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)

    def format_commands(self, ctx: Any, formatter: Any) -> None:
        # click's would cut each description to fit one line; these wrap instead
        rows = []
        for name in self.list_commands(ctx):
            command = self.get_command(ctx, name)
            if command is not None and not command.hidden:
                rows.append((name, command.get_short_help_str(limit=1_000)))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


app = typer.Typer(
    name="growbw",
    cls=OneLineErrors,
    help="Learn corridor lengths, sensor and actuator models from robot logs (GROW-BW).",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
    rich_markup_mode=None,
)


def package_version() -> str:
    """The installed growbw's version (from its metadata; `unknown` when run from a tree)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("growbw")
    except PackageNotFoundError:
        return "unknown"


def _show_version(value: bool) -> None:
    if value:
        typer.echo(f"growbw {package_version()}")
        raise typer.Exit()


@app.callback()
def _growbw(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_show_version, is_eager=True, help="print growbw's version and exit"),
    ] = False,
) -> None:
    """Learn corridor lengths, sensor and actuator models from robot logs (GROW-BW)."""

F = TypeVar("F", bound=Callable[..., Any])


def user_errors(func: F) -> F:
    """Turn a GrowbwError into one line on stderr and exit 2; never show a traceback."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except GrowbwError as err:
            typer.echo(str(err), err=True)
            raise typer.Exit(code=2) from None
        except KeyboardInterrupt:
            typer.echo("interrupted", err=True)
            raise typer.Exit(code=130) from None
        except (typer.Exit, typer.Abort):
            raise
        except Exception as err:  # noqa: BLE001 - a bug: say so in one line
            if os.environ.get("GROWBW_DEBUG"):
                traceback.print_exc()
            where = traceback.extract_tb(err.__traceback__)[-1]
            typer.echo(
                f"internal error: {type(err).__name__}: {err} "
                f"(at {Path(where.filename).name}:{where.lineno}; GROWBW_DEBUG=1 shows the traceback)",
                err=True,
            )
            raise typer.Exit(code=1) from None

    return wrapper  # type: ignore[return-value]


CatalogOption = Annotated[
    Path,
    typer.Option(
        "--catalog",
        envvar="GROWBW_CATALOG",
        help="DuckDB catalog to register the run in (views over every run's tables)",
    ),
]


def register(catalog: Path, run_dir: Path) -> str:
    """Register a run in the catalog (waiting for another process's lock, with a message);
    when it stays busy, queue the run for the next command that uses the catalog. A line
    saying where the run went."""
    from pipeline.results.catalog import CatalogBusy, queue_runs, register_runs, resolve_catalog

    catalog = resolve_catalog(catalog)
    try:
        register_runs(catalog, [run_dir], say=lambda line: typer.echo(line, err=True))
    except CatalogBusy as err:
        queue = queue_runs(catalog, [run_dir])
        typer.echo(f"warning: {err}; the run is queued in {queue} and will be registered by the next "
                   "growbw command on this catalog", err=True)
        return f"queued for the catalog {catalog}"
    return f"registered in the catalog {catalog}"


TopicOption = Annotated[
    list[str] | None,
    typer.Option(
        "--topic",
        help="use this topic instead of finding it by type: odometry=/wheel_odom, range=/scan "
        "(repeat range= for several sonars), tf_static=/tf_static",
    ),
]


def parse_topics(values: list[str] | None) -> dict[str, str | list[str]] | None:
    """`--topic odometry=/odom --topic range=/scan` -> a topic override."""
    if not values:
        return None
    out: dict[str, str | list[str]] = {}
    for value in values:
        key, sep, topic = value.partition("=")
        if not sep or not topic or key not in ("odometry", "range", "tf_static"):
            raise GrowbwError(f"--topic: {value!r} is not KIND=TOPIC with KIND one of odometry, range, tf_static")
        if key == "range":
            out.setdefault("range", [])
            out["range"].append(topic)  # type: ignore[union-attr]
        else:
            out[key] = topic
    return out


@app.command()
@user_errors
def learn(
    inputs: Annotated[list[Path], typer.Argument(help="logs (.mcap, .bag, ROS 2 bag directories) or reports tables (.parquet)")],
    out: Annotated[Path, typer.Option("--out", file_okay=False, help="directory for the learned tables")],
    map_path: Annotated[Path | None, typer.Option("--map", exists=True, dir_okay=False, help="topological map (YAML); default: a map.yaml beside the first log, else data/raw/map.yaml")] = None,
    algorithm: Annotated[Algorithm, typer.Option(help="grow-bw (growing length ranges) or bw (plain Baum-Welch)")] = LEARN.algorithm,
    min_m: Annotated[int, typer.Option("--min-m", help="shortest length of corridors the map leaves open")] = LEARN.min_m,
    max_m: Annotated[int | None, typer.Option("--max-m", help="cap on growth (grow-bw, default 50) or fixed lmax (bw, default 14)")] = LEARN.max_m,
    iterations: Annotated[int, typer.Option(help="most EM iterations per Baum-Welch call")] = LEARN.iterations,
    tol: Annotated[float, typer.Option(help="EM stops when the log-likelihood gains less")] = LEARN.tol,
    memory_mb: Annotated[int | None, typer.Option("--memory-mb", help="bound on the learner's memory, MiB (default 2048): picks checkpoints or time windows for long logs")] = LEARN.memory_mb,
    e_step: Annotated[EStepMode | None, typer.Option("--e-step", help="force memory, checkpoint (exact) or window (approximate)")] = LEARN.e_step,
    workers: Annotated[int | None, typer.Option(help="threads for the E-step (default: every core)")] = LEARN.workers,
    seed: Annotated[int, typer.Option(help="seed of the run")] = LEARN.seed,
    first_range_m: Annotated[int, typer.Option("--first-range-m", "--x", help="GROW-BW's X: the first range runs from lmin to lmin + X + 1 m")] = GROW.x,
    top_m: Annotated[int, typer.Option("--top-m", "--y", help="GROW-BW's Y: a range's top, whose mass decides growth, is its lengths from lmax - Y up")] = GROW.y,
    grow_by_m: Annotated[int, typer.Option("--grow-by-m", "--z", help="GROW-BW's Z: a range grows by Z + 1 m")] = GROW.z,
    grow_mass: Annotated[float, typer.Option("--grow-mass", "--p", help="GROW-BW's P: a range grows when its top holds more than this probability")] = GROW.p,
    loop_probability: Annotated[float, typer.Option("--loop-probability", "--q", help="GROW-BW's Q: self-transition probability of a range's open-ended chain (the paper's 0.05)")] = GROW.q,
    force: Annotated[bool, typer.Option(help="learn again even if the output is up to date")] = False,
    no_xy: Annotated[bool, typer.Option("--no-xy", help="ignore the map's sketch coordinates as a length guess")] = not LEARN.use_xy,
    corridor_model: Annotated[CorridorModel, typer.Option("--corridor-model", help="parallel (a chain per length, the paper's) or linear (states linear in the length, less exact)")] = LEARN.corridor_model,
    starts: Annotated[int, typer.Option("--starts", help="GROW-BW runs: the default start and hypotheses from the log's straight runs; the most likely is kept")] = LEARN.starts,
    bridge_steps: Annotated[int, typer.Option("--bridge-steps", help="off-map stretches up to this many steps are bridged, not cut (0: always cut)")] = LEARN.bridge_steps,
    fix_lengths: Annotated[Path | None, typer.Option("--fix-lengths", exists=True, dir_okay=False, help="CSV corridor,length_m: fix the lengths, learn only the sensor and actuator models (compare log-likelihoods)")] = None,
    topic: TopicOption = None,
    catalog: CatalogOption = DEFAULT_CATALOG,
) -> None:
    """Learn the map's lengths and the robot's models from logs or reports; write the tables into OUT."""
    from pipeline.model.topomap import load_map
    from pipeline.model.truth import load_truth
    from stages.learn import find_map, learn_inputs, outputs_line

    if map_path is None:
        map_path, where = find_map(inputs)
        typer.echo(f"map: {map_path} ({where})", err=True)
    settings = LearnSettings(  # checks every value: a bad one is a one-line SettingsError
        algorithm=algorithm,
        min_m=min_m,
        max_m=max_m,
        iterations=iterations,
        tol=tol,
        grow=GrowSettings(x=first_range_m, y=top_m, z=grow_by_m, p=grow_mass, q=loop_probability),
        seed=seed,
        memory_mb=memory_mb,
        e_step=e_step,
        workers=workers,
        use_xy=not no_xy,
        corridor_model=corridor_model,
        starts=starts,
        bridge_steps=bridge_steps,
    )
    fixed = None if fix_lengths is None else load_truth(fix_lengths, load_map(map_path))
    outcome = learn_inputs(
        inputs, map_path, out, settings, progress=Progress(), force=force, topics=parse_topics(topic),
        fixed_lengths=fixed,
    )
    for warning in outcome.warnings:
        typer.echo(warning, err=True)
    registered = register(catalog, out)
    if outcome.result is None:
        typer.echo(f"{out}: up to date (run {outcome.run_id})")
    else:
        typer.echo(outcome.summary())
    if outcome.check is not None:
        from pipeline.check import one_line

        typer.echo(one_line(outcome.check, out))
    typer.echo(outputs_line(out))
    typer.echo(f"run {outcome.run_id} {registered}")


@app.command()
@user_errors
def simulate(
    map_path: Annotated[Path, typer.Option("--map", exists=True, dir_okay=False, help="topological map")],
    truth: Annotated[Path, typer.Option(exists=True, dir_okay=False, help="true lengths (CSV)")],
    out: Annotated[Path, typer.Option(help="the log to write (.mcap, .bag, or a ROS 2 bag directory)")],
    seed: Annotated[int, typer.Option(min=0, help="seed of the simulation")] = 0,
    coverage: Annotated[int, typer.Option(min=1, help="traversals of every corridor")] = 1,
    sensor: Annotated[str, typer.Option(help="laser or sonar")] = "laser",
    fmt: Annotated[str | None, typer.Option("--format", help="mcap, ros1, ros2db3 or ros2 (MCAP storage); default from LOG's name: .mcap, .bag, or a directory (ros2)")] = None,
    profile: Annotated[str, typer.Option(help="the robot: default, worn-pioneer, room-visitor, keyframes or real")] = "default",
    building: Annotated[str, typer.Option(help="how the building is drawn: plain, narrow, bends, rooms or real")] = "plain",
) -> None:
    """Drive the simulated robot through the building and write a real log (true route beside it)."""
    from stages.simulate import format_for, simulate_log

    summary = simulate_log(map_path, truth, out, seed, coverage, sensor, format_for(out, fmt), profile=profile, building=building)
    typer.echo(summary.line())


@app.command()
@user_errors
def ingest(
    logs: Annotated[list[Path], typer.Argument(help="logs: .mcap files, ROS 1 .bag files, ROS 2 bag directories")],
    out: Annotated[Path, typer.Option(help="directory for the Parquet tables")],
    topic: TopicOption = None,
) -> None:
    """Decode logs into Parquet: odometry, range data and sensor mountings, one directory per log."""
    from stages.ingest import ingest_logs

    results = ingest_logs(logs, out, parse_topics(topic), progress=Progress(), keep_going=True)
    for r in results:
        if r.error:
            typer.echo(r.error, err=True)
            continue
        state = "unchanged" if r.skipped else ", ".join(f"{n}: {k} rows" for n, k in r.rows.items())
        typer.echo(f"{r.path}: {r.log_id} ({state})")
        for w in r.warnings:
            typer.echo(f"{r.path}: warning: {w}", err=True)
    if any(r.error for r in results):
        raise typer.Exit(code=2)


@app.command()
@user_errors
def discretise(
    directory: Annotated[Path, typer.Argument(exists=True, file_okay=False, help="an ingest directory")],
) -> None:
    """Turn each ingested log into action and feature reports (reports.parquet), and count them."""
    from stages.discretise import discretise_directory

    for log in discretise_directory(directory):
        counts = log.counts()
        typer.echo(f"{log.reports_path}: {len(log.trace)} steps")
        for kind, values in counts.items():
            typer.echo(f"  {kind:<7} " + "  ".join(f"{k} {v}" for k, v in values.items()))


@app.command()
@user_errors
def evaluate(
    run_dir: Annotated[Path, typer.Argument(exists=True, file_okay=False, help="a learned run's directory, or a fleet version's")],
    truth: Annotated[Path, typer.Option(exists=True, dir_okay=False, help="truth CSV corridor,length_m")],
    tolerance_m: Annotated[int, typer.Option("--tolerance-m", min=0, help="error allowed before a corridor counts as a mistake")] = 0,
    catalog: CatalogOption = DEFAULT_CATALOG,
) -> None:
    """Count mistakes against the truth (paper, Table 1); write metrics.parquet."""
    from stages.evaluate import evaluate_run

    ev = evaluate_run(run_dir, truth, tolerance_m)
    registered = register(catalog, run_dir)
    typer.echo(f"{'corridor':<12} {'group':<20} {'learned':>7} {'true':>5} {'p':>5}")
    for s in ev.scores:
        mark = "  <- mistake" if ev.is_mistake(s) else ""
        typer.echo(f"{s.corridor:<12} {s.grp:<20} {s.learned_m:>7} {s.true_m:>5} {s.probability:>5.2f}{mark}")
    within = f" (tolerance {ev.tolerance_m} m)" if ev.tolerance_m else ""
    typer.echo(
        f"mistakes{within}: {ev.corridor_mistakes} of {len(ev.scores)} corridors, "
        f"{ev.group_mistakes} of {ev.groups} groups; largest error {ev.max_error_m} m"
    )
    typer.echo(f"report with the score: {run_dir / 'report.html'}; metrics {registered}")


@app.command()
@user_errors
def sample(
    map_path: Annotated[Path, typer.Option("--map", exists=True, dir_okay=False)],
    truth: Annotated[Path, typer.Option(exists=True, dir_okay=False)],
    out: Annotated[Path, typer.Option(help="reports table to write (.parquet)")],
    seed: Annotated[int, typer.Option(min=0, help="seed of the sampling")] = 0,
    coverage: Annotated[int, typer.Option(min=1, help="traversals of every corridor")] = 1,
    traces: Annotated[int, typer.Option(min=1, help="number of traces")] = 2,
) -> None:
    """Sample traces from the POMDP itself (the known-model case), as a reports table."""
    from stages.sample import sample_reports

    sampled = sample_reports(map_path, truth, out, seed, coverage, traces)
    steps = sum(len(t) for t in sampled)
    typer.echo(f"{out}: {len(sampled)} traces, {steps} steps")


@app.command()
@user_errors
def localize(
    log: Annotated[Path, typer.Argument(help="a log (or a reports table) to localise")],
    model: Annotated[Path, typer.Option("--model", exists=True, file_okay=False, help="a learned run's directory")],
    out: Annotated[Path | None, typer.Option(help="where to write (default MODEL/localize/<log name>/)")] = None,
    topic: TopicOption = None,
    catalog: CatalogOption = DEFAULT_CATALOG,
) -> None:
    """Where was the robot, and how sure was it: online belief tracking and the decoded
    (Viterbi) route of a log under a learned model, as Parquet and a picture."""
    from stages.localize import localize_log

    outcome = localize_log(log, model, out, parse_topics(topic), Progress())
    registered = register(catalog, outcome.out_dir)
    typer.echo(outcome.summary())
    typer.echo(f"localization {registered}")


@app.command()
@user_errors
def nightly(
    fleet: Annotated[Path, typer.Argument(help="FLEET/<robot>/<night>/<logs>")],
    site: Annotated[str, typer.Option(help="the site (one building) these robots work in")],
    map_path: Annotated[Path | None, typer.Option("--map", help="the site's map (default FLEET/map.yaml)")] = None,
    out: Annotated[Path | None, typer.Option(help="workspace for derived data (default: nightly/ beside the catalog)")] = None,
    scheduler: Annotated[str | None, typer.Option(help="an existing Dask scheduler, tcp://HOST:8786 (default: a local cluster)")] = None,
    workers: Annotated[int | None, typer.Option(min=1, help="local cluster workers (default: every core)")] = None,
    wait: Annotated[bool, typer.Option(help="wait for another nightly run on the catalog to finish instead of refusing")] = False,
    max_m: Annotated[int | None, typer.Option("--max-m", min=2, help="cap on growth")] = None,
    local: Annotated[bool, typer.Option(help="no Dask: every task in this process (small sites)")] = False,
    catalog: CatalogOption = DEFAULT_CATALOG,
) -> None:
    """The fleet batch: new logs ingested and discretised, each new night learned from the
    last night's model (a new model version), robots' sensor health checked."""
    from stages.nightly import nightly as run_nightly

    settings = LearnSettings(max_m=max_m)
    outcome = run_nightly(
        fleet, site, map_path, out, catalog, scheduler, workers, settings, Progress(), wait, not local
    )
    typer.echo(outcome.summary())
    if outcome.failed:
        raise typer.Exit(code=2)  # as `ingest`: the rest is done, but someone should look


@app.command()
@user_errors
def plot(
    run_dir: Annotated[Path, typer.Argument(exists=True, file_okay=False, help="a learned run's directory, or a fleet version's")],
    truth: Annotated[Path | None, typer.Option(exists=True, dir_okay=False, help="mark mistakes against these lengths (default: the truth of the run's evaluation, if any)")] = None,
    tolerance_m: Annotated[int | None, typer.Option("--tolerance-m", min=0, help="error allowed before a corridor is marked (default: the evaluation's, else 0)")] = None,
) -> None:
    """Draw a run: its map to the learned scale, length distributions, GROW-BW's bounds and
    belief entropy (PNG and SVG in DIR/plots/), and write DIR/report.html."""
    from stages.report import plot_run

    for path in plot_run(run_dir, truth, tolerance_m):
        typer.echo(path)


@app.command()
@user_errors
def check(
    run_dir: Annotated[Path, typer.Argument(help="a learned run's directory")],
    map_path: Annotated[Path | None, typer.Option("--map", dir_okay=False, help="the map the run learned with, as written (default: RUN/map.yaml)")] = None,
    fix: Annotated[Path | None, typer.Option("--fix", dir_okay=False, help="write the map with the findings' edits applied here (comments kept)")] = None,
    threshold: Annotated[float | None, typer.Option(help="evidence every finding needs, bits (default: each kind's, calibrated on correct maps: 5, 8 for extra_opening)")] = None,
    catalog: CatalogOption = DEFAULT_CATALOG,
) -> None:
    """Where the map disagrees with the logs RUN learned from: ranked findings with the edit
    that would fix each, written to RUN/map_issues.parquet; exit 1 with findings, 0 when
    the map fits, 2 on bad input."""
    from pipeline.check import CheckSettings, format_findings
    from stages.check import check_run

    settings = CheckSettings(threshold_bits=threshold)
    outcome = check_run(run_dir, map_path, fix, settings)
    register(catalog, run_dir)
    typer.echo(format_findings(outcome.result))
    for edit, why in outcome.left_out:
        typer.echo(f"left out of the fixed map: {edit.describe()} ({why})")
    if outcome.fixed is not None:
        typer.echo(f"fixed map -> {outcome.fixed}")
    raise typer.Exit(code=0 if outcome.result.fits else 1)


@app.command()
@user_errors
def query(
    run_dir: Annotated[Path, typer.Argument(exists=True, help="a run's directory, a tree of runs, or a catalog file")],
    sql: Annotated[str | None, typer.Argument(help="SQL over views named after the tables; none: read statements from standard input (interactive on a terminal)")] = None,
) -> None:
    """Run DuckDB SQL over the Parquet tables below a directory (or a catalog's views);
    without SQL, an interactive session: statements ending in ';', .tables, .quit."""
    from pipeline.results.catalog import incomplete_runs, query_directory

    say = lambda line: typer.echo(line, err=True)  # noqa: E731
    if run_dir.is_dir():
        for where in incomplete_runs(run_dir):
            say(f"warning: {where}: not a complete run (no run_id stamp: an interrupted learn?); its tables are left out")
    if sql is not None:
        typer.echo(query_directory(run_dir, sql, say=say))
        return
    from stages.shell import query_shell

    query_shell(run_dir, sys.stdin, typer.echo, say)


def _return_large_frees() -> None:
    """Large temporary arrays (beliefs, batches of scans) from and back to the system on
    every use: glibc otherwise raises its mmap threshold up to 32 MB once one is freed,
    and arrays below it then stay in the heap after they are freed, often in one arena
    per E-step thread. Fixed at 1 MiB, `learn`'s peak on a two-hour log is about 65 MB
    lower, at no measurable cost. Nothing happens off glibc."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(_M_MMAP_THRESHOLD, 1 << 20)
    except (OSError, AttributeError):
        pass


_M_MMAP_THRESHOLD = -3
"""glibc's mallopt parameter (malloc.h)."""


def main() -> None:
    """Console entry point."""
    _return_large_frees()
    app(prog_name="growbw")


if __name__ == "__main__":
    main()
