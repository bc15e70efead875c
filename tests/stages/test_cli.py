"""The command line through typer's CliRunner: exit codes, one-line errors, outputs."""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import stages.learn
from pipeline.errors import GrowbwError
from pipeline.settings import Algorithm, EStepMode, GrowSettings, LearnSettings
from pipeline.tables import table_schema
from stages.cli import app, package_version
from tests.helpers import EXAMPLES, ROOT

MAP = EXAMPLES / "koenig96" / "map.yaml"
TRUTH = EXAMPLES / "koenig96" / "truth.csv"


@pytest.fixture(scope="module")
def learned(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    runner = CliRunner()
    r = runner.invoke(app, ["sample", "--map", str(MAP), "--truth", str(TRUTH), "--out", str(out / "reports.parquet"), "--seed", "3"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["learn", str(out / "reports.parquet"), "--map", str(MAP), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "grow-bw:" in r.output and "states" in r.output
    return out


def test_learn_writes_every_table_with_its_schema(learned):
    for name in ("corridors", "corridor_lengths", "sensor_model", "actuator_model", "runs", "rounds"):
        table = pq.read_table(learned / f"{name}.parquet")
        assert table.schema.equals(table_schema(name), check_metadata=False), name
    corridors = pq.read_table(learned / "corridors.parquet").to_pylist()
    assert len(corridors) == 21
    cl = pq.read_table(learned / "corridor_lengths.parquet").to_pylist()
    for c in corridors:
        rows = [r for r in cl if r["corridor"] == c["corridor"]]
        assert sum(r["probability"] for r in rows) == pytest.approx(1.0)
        assert [r["open_ended"] for r in rows].count(True) == (1 if c["open_ended"] else 0)
        assert {r["length_m"] for r in rows} == set(range(c["min_m"], c["max_m"] + 1))


def test_rerun_is_up_to_date_and_tables_are_identical(learned):
    before = {p.name: pq.read_table(p) for p in learned.glob("*.parquet") if p.name != "runs.parquet"}
    r = CliRunner().invoke(app, ["learn", str(learned / "reports.parquet"), "--map", str(MAP), "--out", str(learned)])
    assert r.exit_code == 0 and "up to date" in r.output
    forced = CliRunner().invoke(app, ["learn", str(learned / "reports.parquet"), "--map", str(MAP), "--out", str(learned), "--force"])
    assert forced.exit_code == 0
    for name, table in before.items():  # all but wall time, which no rerun repeats
        again = pq.read_table(learned / name)
        if "seconds" in table.column_names:
            table, again = table.drop_columns(["seconds"]), again.drop_columns(["seconds"])
        assert again.equals(table), name


def test_evaluate_prints_and_writes_metrics(learned):
    r = CliRunner().invoke(app, ["evaluate", str(learned), "--truth", str(TRUTH)])
    assert r.exit_code == 0, r.output
    metrics = pq.read_table(learned / "metrics.parquet").to_pylist()[0]
    assert metrics["corridors"] == 21 and metrics["groups"] == 8
    assert f"mistakes: {metrics['corridor_mistakes']} of 21 corridors" in r.output


def test_query_runs_sql_over_the_tables(learned):
    r = CliRunner().invoke(app, ["query", str(learned), "select count(*) as n from corridors where probability > 0"])
    assert r.exit_code == 0, r.output
    assert r.output.split() == ["n", "21"]
    bad = CliRunner().invoke(app, ["query", str(learned), "select * from nosuchtable"])
    assert bad.exit_code == 2 and "query failed" in bad.output


def test_bad_map_is_one_line_and_exit_2(tmp_path, learned):
    bad = tmp_path / "map.yaml"
    bad.write_text(MAP.read_text().replace("heading: E}", "heading: NE}", 1))
    r = CliRunner().invoke(app, ["learn", str(learned / "reports.parquet"), "--map", str(bad), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2
    assert r.output.strip() == f"{bad}: corridors.c1.heading: 'NE' is not one of N, E, S, W"
    assert not (tmp_path / "o").exists()


def test_bad_reports_and_truth(tmp_path, learned):
    junk = tmp_path / "junk.parquet"
    junk.write_bytes(b"not parquet at all")
    r = CliRunner().invoke(app, ["learn", str(junk), "--map", str(MAP), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "junk.parquet: not a Parquet file" in r.output
    truth = tmp_path / "truth.csv"
    truth.write_text("corridor,length_m\nc1,four\n")
    r = CliRunner().invoke(app, ["evaluate", str(learned), "--truth", str(truth)])
    assert r.exit_code == 2 and r.output.strip() == f"{truth}: line 2: length_m 'four' is not a whole number"
    r = CliRunner().invoke(app, ["learn", str(learned / "reports.parquet"), "--map", str(MAP), "--out", str(tmp_path / "o"), "--algorithm", "em"])
    assert r.exit_code == 2 and r.output.strip() == (
        "growbw learn: Invalid value for '--algorithm': Value error, 'em' is not one of 'grow-bw', 'bw'."
    )
    r = CliRunner().invoke(app, ["learn", str(learned / "reports.parquet"), "--map", str(MAP), "--out", str(tmp_path / "o"), "--min-m", "10", "--max-m", "5"])
    assert r.exit_code == 2 and "--max-m 5 is below --min-m 10" in r.output
    r = CliRunner().invoke(app, ["learn", str(learned / "reports.parquet"), "--map", str(MAP), "--out", str(truth)])
    assert r.exit_code == 2 and "is a file" in r.output
    broken = tmp_path / "broken_run"
    broken.mkdir()
    for name in ("corridors", "runs"):
        (broken / f"{name}.parquet").write_bytes(b"PAR1 garbage")
    (broken / "run_id").write_text("r\n")  # stamped, so its tables are read
    r = CliRunner().invoke(app, ["evaluate", str(broken), "--truth", str(TRUTH)])
    assert r.exit_code == 2 and "corridors.parquet: not a readable corridors table" in r.output


def test_memory_bound_is_enforced(tmp_path, learned):
    r = CliRunner().invoke(app, ["learn", str(learned / "reports.parquet"), "--map", str(MAP), "--out", str(tmp_path / "o"), "--memory-mb", "1", "--algorithm", "bw"])
    assert r.exit_code == 2 and "more than --memory-mb 1" in r.output


class Captured(GrowbwError):
    """Raised by the stand-in learner: the settings the command line built, no learning."""


def settings_from_cli(monkeypatch, *options: str) -> LearnSettings:
    seen: list[LearnSettings] = []

    def capture(inputs, map_path, out, settings, **kwargs):
        seen.append(settings)
        raise Captured("captured")

    monkeypatch.setattr(stages.learn, "learn_inputs", capture)
    r = CliRunner().invoke(app, ["learn", "r.parquet", "--map", str(MAP), "--out", "o", *options])
    assert r.exit_code == 2 and r.output.strip() == "captured", r.output
    return seen[0]


def test_learn_defaults_are_the_settings_defaults(monkeypatch):
    assert settings_from_cli(monkeypatch) == LearnSettings()


def test_grow_bw_options_by_name_and_by_the_papers_letter(monkeypatch):
    named = settings_from_cli(
        monkeypatch, "--first-range-m", "2", "--top-m", "1", "--grow-by-m", "3", "--grow-mass", "0.1",
        "--loop-probability", "0.25", "--algorithm", "bw", "--e-step", "window",
    )
    assert named.grow == GrowSettings(x=2, y=1, z=3, p=0.1, q=0.25)
    assert named.algorithm is Algorithm.BW and named.e_step is EStepMode.WINDOW
    lettered = settings_from_cli(
        monkeypatch, "--x", "2", "--y", "1", "--z", "3", "--p", "0.1", "--q", "0.25", "--algorithm", "bw", "--e-step", "window"
    )
    assert lettered == named
    help_text = " ".join(CliRunner().invoke(app, ["learn", "--help"]).output.split())
    for letter in "XYZPQ":
        assert f"GROW-BW's {letter}:" in help_text


@pytest.mark.parametrize(
    ("command", "message"),
    [
        (["learn", "--q", "1.5"], "--loop-probability (Q): 1.5 must be strictly between 0 and 1"),
        (["learn", "--loop-probability", "0"], "--loop-probability (Q): 0.0 must be strictly between 0 and 1"),
        (["learn", "--grow-mass", "2"], "--grow-mass (P): 2.0 is not a probability"),
        (["learn", "--first-range-m", "-1"], "--first-range-m (X): -1 is negative"),
        (["learn", "--seed", "-1"], "--seed: -1 is negative"),
        (["learn", "--iterations", "0"], "--iterations: 0 is below 1"),
        (["learn", "--memory-mb", "0"], "--memory-mb: 0 is below 1"),
        (["learn", "--min-m", "10", "--max-m", "5"], "--max-m 5 is below --min-m 10"),
        (["learn", "--e-step", "all"], "growbw learn: Invalid value for '--e-step'"),
        (["learn", "--corridor-model", "spiral"], "growbw learn: Invalid value for '--corridor-model'"),
        (["simulate", "--seed", "-1"], "growbw simulate: Invalid value for '--seed'"),
        (["sample", "--seed", "-1"], "growbw sample: Invalid value for '--seed'"),
        (["learn", "--no-such-option"], "growbw learn: No such option: --no-such-option"),
        (["lern"], "growbw: No such command 'lern'."),
    ],
)
def test_every_bad_option_is_one_line_and_exit_2(tmp_path, learned, command, message):
    name, *options = command
    if name == "learn":
        args = [name, str(learned / "reports.parquet"), "--map", str(MAP), "--out", str(tmp_path / "o"), *options]
    elif name in ("simulate", "sample"):
        args = [name, "--map", str(MAP), "--truth", str(TRUTH), "--out", str(tmp_path / "x.mcap"), *options]
    else:
        args = command
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2, r.output
    assert len(r.output.strip().splitlines()) == 1 and message in r.output, r.output
    assert not (tmp_path / "o").exists()


def test_version():
    r = CliRunner().invoke(app, ["--version"])
    assert r.exit_code == 0 and r.output == f"growbw {package_version()}\n"
    assert package_version()[0].isdigit()


def test_top_level_help_shows_whole_descriptions():
    r = CliRunner().invoke(app, ["--help"])
    assert r.exit_code == 0
    shown = " ".join(r.output.split("Commands:")[1].split())
    assert "..." not in shown
    for command in app.registered_commands:
        first_sentence = " ".join((command.callback.__doc__ or "").split("\n\n")[0].split())
        assert first_sentence in shown, first_sentence


def test_readme_states_evaluates_default_tolerance_where_it_quotes_aces():
    import inspect

    from stages.cli import evaluate

    default = inspect.signature(evaluate).parameters["tolerance_m"].default
    readme = " ".join((ROOT / "README.md").read_text().split())
    aces = readme[readme.index("**The real ACES log**"):]
    aces = aces[: aces.index("- **")]
    assert "growbw evaluate --tolerance-m 1" in aces and f"the default tolerance is {default} m" in aces
    assert f"(tolerance {default} m by default" in readme
