"""The `growbw` command line (CONTRACT section 4): thin commands over the stages.

Every user error (`GrowbwError`) becomes one line on stderr and exit status 2; an
unexpected exception is reported in one line too (GROWBW_DEBUG=1 shows its traceback).
"""

from __future__ import annotations

import functools
import os
import sys
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from pipeline.errors import GrowbwError
from pipeline.progress import Progress
from pipeline.settings import DEFAULT_CATALOG, GrowSettings, LearnSettings

__all__ = ["app", "main"]

app = typer.Typer(
    name="growbw",
    help="Learn corridor lengths, sensor and actuator models from robot logs (GROW-BW).",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
    rich_markup_mode=None,
)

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
        except Exception as err:  # a bug: say so in one line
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


def register(catalog: Path, run_dir: Path) -> None:
    """Register a run in the catalog; a busy or broken catalog is a warning, not a failure."""
    from pipeline.results.catalog import register_runs

    try:
        register_runs(catalog, [run_dir])
    except GrowbwError as err:
        typer.echo(f"warning: the run was not registered: {err}", err=True)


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
    map_path: Annotated[Path, typer.Option("--map", exists=True, dir_okay=False, help="topological map (YAML)")],
    out: Annotated[Path, typer.Option("--out", file_okay=False, help="directory for the learned tables")],
    algorithm: Annotated[str, typer.Option(help="grow-bw or bw")] = "grow-bw",
    min_m: Annotated[int, typer.Option("--min-m", min=1, help="shortest length of corridors the map leaves open")] = 2,
    max_m: Annotated[int | None, typer.Option("--max-m", min=2, help="cap on growth (grow-bw, default 50) or fixed lmax (bw, default 14)")] = None,
    iterations: Annotated[int, typer.Option(min=1, help="most EM iterations per Baum-Welch call")] = 100,
    tol: Annotated[float, typer.Option(min=0.0, help="EM stops when the log-likelihood gains less")] = 1e-2,
    memory_mb: Annotated[int | None, typer.Option("--memory-mb", min=1, help="bound on the learner's memory, MiB (default 2048): picks checkpoints or time windows for long logs")] = None,
    e_step: Annotated[str | None, typer.Option("--e-step", help="force memory, checkpoint (exact) or window (approximate)")] = None,
    workers: Annotated[int | None, typer.Option(min=1, help="threads for the E-step (default: every core)")] = None,
    seed: Annotated[int, typer.Option(help="seed of the run")] = 0,
    x: Annotated[int, typer.Option("--x", min=0, help="GROW-BW X: initial range above lmin")] = 0,
    y: Annotated[int, typer.Option("--y", min=0, help="GROW-BW Y: top of the range below lmax")] = 0,
    z: Annotated[int, typer.Option("--z", min=0, help="GROW-BW Z: growth step minus one")] = 1,
    p: Annotated[float, typer.Option("--p", min=0.0, max=1.0, help="GROW-BW P: top mass that triggers growth")] = 0.05,
    q: Annotated[float, typer.Option("--q", min=0.0, max=1.0, help="self-transition probability of open-ended chains")] = 0.5,
    force: Annotated[bool, typer.Option(help="learn again even if the output is up to date")] = False,
    no_xy: Annotated[bool, typer.Option("--no-xy", help="ignore the map's sketch coordinates as a length guess")] = False,
    corridor_model: Annotated[str, typer.Option("--corridor-model", help="parallel (a chain per length, the paper's) or linear (states linear in the length, less exact)")] = "parallel",
    starts: Annotated[int, typer.Option("--starts", min=1, help="GROW-BW runs: the default start and hypotheses from the log's straight runs; the most likely is kept")] = 4,
    bridge_steps: Annotated[int, typer.Option("--bridge-steps", min=0, help="off-map stretches up to this many steps are bridged, not cut (0: always cut)")] = 4,
    fix_lengths: Annotated[Path | None, typer.Option("--fix-lengths", exists=True, dir_okay=False, help="CSV corridor,length_m: fix the lengths, learn only the sensor and actuator models (compare log-likelihoods)")] = None,
    topic: TopicOption = None,
    catalog: CatalogOption = DEFAULT_CATALOG,
) -> None:
    """Learn the map's lengths and the robot's models from logs or reports; write the tables into OUT."""
    from pipeline.model.topomap import load_map
    from pipeline.model.truth import load_truth
    from stages.learn import learn_inputs

    if algorithm not in ("grow-bw", "bw"):
        raise GrowbwError(f"--algorithm: {algorithm!r} is not one of grow-bw, bw")
    if not 0.0 < q < 1.0:
        raise GrowbwError(f"--q: {q} must be strictly between 0 and 1")
    if corridor_model not in ("parallel", "linear"):
        raise GrowbwError(f"--corridor-model: {corridor_model!r} is not one of parallel, linear")
    if e_step not in (None, "memory", "checkpoint", "window"):
        raise GrowbwError(f"--e-step: {e_step!r} is not one of memory, checkpoint, window")
    if max_m is not None and max_m < min_m:
        raise GrowbwError(f"--max-m {max_m} is below --min-m {min_m}")
    settings = LearnSettings(
        algorithm=algorithm,
        min_m=min_m,
        max_m=max_m,
        iterations=iterations,
        tol=tol,
        grow=GrowSettings(x=x, y=y, z=z, p=p, q=q),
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
    register(catalog, out)
    if outcome.result is None:
        typer.echo(f"{out}: up to date (run {outcome.run_id})")
    else:
        typer.echo(outcome.summary())


@app.command()
@user_errors
def simulate(
    map_path: Annotated[Path, typer.Option("--map", exists=True, dir_okay=False, help="topological map")],
    truth: Annotated[Path, typer.Option(exists=True, dir_okay=False, help="true lengths (CSV)")],
    out: Annotated[Path, typer.Option(help="the log to write (.mcap, .bag, or a ROS 2 bag directory)")],
    seed: Annotated[int, typer.Option()] = 0,
    coverage: Annotated[int, typer.Option(min=1, help="traversals of every corridor")] = 1,
    sensor: Annotated[str, typer.Option(help="laser or sonar")] = "laser",
    fmt: Annotated[str | None, typer.Option("--format", help="mcap, ros1, ros2db3 or ros2 (MCAP storage); default from LOG's name: .mcap, .bag, or a directory (ros2)")] = None,
) -> None:
    """Drive the simulated robot through the building and write a real log (true route beside it)."""
    from stages.simulate import format_for, simulate_log

    typer.echo(simulate_log(map_path, truth, out, seed, coverage, sensor, format_for(out, fmt)).line())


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
    run_dir: Annotated[Path, typer.Argument(exists=True, file_okay=False, help="a learned run's directory")],
    truth: Annotated[Path, typer.Option(exists=True, dir_okay=False, help="truth CSV corridor,length_m")],
    tolerance_m: Annotated[int, typer.Option("--tolerance-m", min=0, help="error allowed before a corridor counts as a mistake")] = 0,
    catalog: CatalogOption = DEFAULT_CATALOG,
) -> None:
    """Count mistakes against the truth (paper, Table 1); write metrics.parquet."""
    from stages.evaluate import evaluate_run

    ev = evaluate_run(run_dir, truth, tolerance_m)
    register(catalog, run_dir)
    typer.echo(f"{'corridor':<12} {'group':<20} {'learned':>7} {'true':>5} {'p':>5}")
    for s in ev.scores:
        mark = "  <- mistake" if ev.is_mistake(s) else ""
        typer.echo(f"{s.corridor:<12} {s.grp:<20} {s.learned_m:>7} {s.true_m:>5} {s.probability:>5.2f}{mark}")
    within = f" (tolerance {ev.tolerance_m} m)" if ev.tolerance_m else ""
    typer.echo(
        f"mistakes{within}: {ev.corridor_mistakes} of {len(ev.scores)} corridors, "
        f"{ev.group_mistakes} of {ev.groups} groups; largest error {ev.max_error_m} m"
    )


@app.command()
@user_errors
def sample(
    map_path: Annotated[Path, typer.Option("--map", exists=True, dir_okay=False)],
    truth: Annotated[Path, typer.Option(exists=True, dir_okay=False)],
    out: Annotated[Path, typer.Option(help="reports table to write (.parquet)")],
    seed: Annotated[int, typer.Option()] = 0,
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
    register(catalog, outcome.out_dir)
    typer.echo(outcome.summary())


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
    run_dir: Annotated[Path, typer.Argument(exists=True, file_okay=False, help="a learned run's directory")],
    truth: Annotated[Path | None, typer.Option(exists=True, dir_okay=False, help="mark mistakes against these lengths")] = None,
) -> None:
    """Draw a run: its map to the learned scale, length distributions, GROW-BW's bounds and
    belief entropy (PNG and SVG in DIR/plots/), and write DIR/report.html."""
    from stages.report import report_run

    for path in report_run(run_dir, None, truth):
        typer.echo(path)


@app.command()
@user_errors
def query(
    run_dir: Annotated[Path, typer.Argument(exists=True, help="a run's directory, a tree of runs, or a catalog file")],
    sql: Annotated[str, typer.Argument(help="SQL over views named after the tables")],
) -> None:
    """Run DuckDB SQL over the Parquet tables below a directory (or a catalog's views)."""
    from pipeline.results.catalog import query_directory

    typer.echo(query_directory(run_dir, sql))


def main() -> None:
    """Console entry point."""
    app(prog_name="growbw")


if __name__ == "__main__":
    sys.exit(main())
