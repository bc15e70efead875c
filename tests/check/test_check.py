"""growbw check: each kind of map error found on a small hand-built building, a correct map
clean, bad input refused in one line."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from pipeline.check import check_map, edited_map, needs_bits, one_line
from pipeline.check.edits import (
    AddOpening,
    AddSpur,
    RemoveCorridor,
    SetHeading,
    write_fixed_map,
)
from pipeline.learn.grow_bw import learn
from pipeline.model.topomap import Heading, load_map, parse_map
from pipeline.model.traces import traces_to_table
from pipeline.settings import LearnSettings
from pipeline.sim.sampling import sample_traces
from pipeline.tables import table_schema, write_table
from stages.cli import app
from tests.helpers import SPUR_BUILDING, SPUR_TRUTH

SEED = 7
TRUTH = SPUR_TRUTH
BUILDING = SPUR_BUILDING
SETTINGS = LearnSettings(seed=SEED, workers=1, iterations=30)


def _map(spec: dict):
    return parse_map(copy.deepcopy(spec), source="test.yaml")


@pytest.fixture(scope="module")
def traces():
    print(f"seed {SEED}")
    rng = np.random.default_rng(SEED)
    return [s.trace for s in sample_traces(_map(BUILDING), TRUTH, rng, n_traces=2, coverage=8)]


def _check(spec: dict, traces):
    topomap = _map(spec)
    result = learn(topomap, traces, SETTINGS)
    return check_map(result.pomdp, result.params, traces, SETTINGS)


def _broken(change) -> dict:
    spec = copy.deepcopy(BUILDING)
    change(spec)
    return spec


def test_a_correct_map_stays_clean(traces) -> None:
    check = _check(BUILDING, traces)
    assert check.fits, [(f.kind, f.place, f.evidence_bits) for f in check.findings]
    assert one_line(check, "RUN").startswith("map check: the map fits")


def test_missing_opening(traces) -> None:
    check = _check(_broken(lambda s: s["nodes"].__setitem__("B", {})), traces)
    top = check.findings[0]
    assert (top.kind, top.place, top.heading) == ("missing_opening", "B", "N")
    assert top.evidence_bits >= needs_bits(top.kind, check.threshold_bits)
    assert isinstance(top.edit, AddOpening)


def test_extra_opening(traces) -> None:
    check = _check(_broken(lambda s: s["nodes"].__setitem__("C", {"openings": ["S"]})), traces)
    top = check.findings[0]
    assert (top.kind, top.place, top.heading) == ("extra_opening", "C", "S")


def test_unmapped_passage(traces) -> None:
    def drop_spur(spec: dict) -> None:
        del spec["corridors"]["bs"], spec["nodes"]["S"]

    check = _check(_broken(drop_spur), traces)
    top = check.findings[0]
    assert (top.kind, top.place, top.heading) == ("unmapped_passage", "B", "S")
    assert top.edit == AddSpur("B", Heading.S, "BS", "bs"), top.edit  # S is a dead end


@pytest.mark.parametrize("door", ["W", "E"])
def test_a_new_spur_gets_the_door_at_its_end(door: str) -> None:
    """The spur left off the map ends in a door (on its right, or its left): the
    suggested spur has it, so that `--fix` does not leave a dead end the next check finds
    walled. (A door ahead is found the same way where the map has another door ahead to
    learn its sensor model from, as the hallway's fire door; this building has none.)"""
    with_door = _broken(lambda s: s["nodes"].__setitem__("S", {"openings": [door]}))
    rng = np.random.default_rng(SEED)
    traces = [s.trace for s in sample_traces(_map(with_door), TRUTH, rng, n_traces=2, coverage=4)]

    def drop_spur(spec: dict) -> None:
        del spec["corridors"]["bs"], spec["nodes"]["S"]

    check = _check(_broken(drop_spur), traces)
    top = check.findings[0]
    assert top.edit == AddSpur("B", Heading.S, "BS", "bs", (Heading[door],)), top.edit
    assert f"with an opening {door} at its end" in top.suggestion
    fixed = edited_map(_map(_broken(drop_spur)), [top.edit])
    assert fixed.nodes["BS"].openings == frozenset({Heading[door]})


def test_the_shortlist_scores_a_new_spur_with_its_corridor() -> None:
    """A spur's forward score lets the robot drive into it: the 6 m spur left off the map
    is the edit shortlisted first, not the opening at its mouth (which is all a side
    class changed alone would show)."""
    from pipeline.check.budget import Work
    from pipeline.check.evidence import fit_map
    from pipeline.check.linter import CheckSettings, _shortlist, _structure_candidates
    from pipeline.check.votes import collect_votes

    def drop_spur(spec: dict) -> None:
        del spec["corridors"]["bs"], spec["nodes"]["S"]

    rng = np.random.default_rng(2)
    traces = [s.trace for s in sample_traces(_map(BUILDING), {**TRUTH, "bs": 6}, rng, n_traces=2, coverage=2)]
    settings = LearnSettings(seed=2, workers=1, iterations=30)
    result = learn(_map(_broken(drop_spur)), traces, settings)
    s = CheckSettings(max_candidates=1)
    base = fit_map(result.pomdp.topomap, result.pomdp.bounds, result.params, traces, settings, s.iterations)
    everything = _structure_candidates(base.pomdp, collect_votes(base.pomdp, base.params, traces), s, everything=True)
    assert len(everything) > 10
    shortlisted = [c.edit for c in _shortlist(everything, base, traces, settings, s, Work(None))]
    assert shortlisted == [AddSpur("B", Heading.S, "BS", "bs")], shortlisted


def test_wrong_heading(traces) -> None:
    check = _check(_broken(lambda s: s["corridors"]["cd"].__setitem__("heading", "S")), traces)
    top = check.findings[0]
    assert (top.kind, top.place) == ("wrong_heading", "cd")
    assert top.edit == SetHeading("cd", Heading.N)


def test_length_conflict_with_a_sketch(traces) -> None:
    check = _check(_broken(lambda s: s["corridors"]["bc"].__setitem__("sketch_m", 14)), traces)
    assert [(f.kind, f.place) for f in check.findings][:1] == [("length_conflict", "bc")]


def test_a_max_m_too_short_is_found_by_learning_it_afresh() -> None:
    """The dead end cd is 7 m and its max_m 3, driven once: the model learned under the
    bound explains the surplus metres by slips elsewhere and all but never drives cd, and
    dropping the bound gains too little warm. Learned afresh without it, it is found."""
    truth = {**TRUTH, "cd": 7}
    rng = np.random.default_rng(2)
    traces = [s.trace for s in sample_traces(_map(BUILDING), truth, rng, n_traces=2, coverage=1)]
    settings = LearnSettings(seed=2, workers=1, iterations=30)
    result = learn(_map(_broken(lambda s: s["corridors"]["cd"].__setitem__("max_m", 3))), traces, settings)
    check = check_map(result.pomdp, result.params, traces, settings)
    top = check.findings[0]
    assert (top.kind, top.place) == ("length_conflict", "cd"), [(f.kind, f.place) for f in check.findings]
    assert "learned afresh" in top.detail and top.evidence_bits >= needs_bits(top.kind), (top.detail, top.evidence_bits)


def test_bounds_pressed_on_are_learned_afresh_where_nothing_folded() -> None:
    """Every corridor driven: no fold's edits, but a hard bound the learned lengths press
    against is learned afresh (a warm start from the model bent to it stays at the bound);
    a bound merely held, and other edits, are not."""
    from pipeline.check.edits import RelaxBounds
    from pipeline.check.linter import _PRESSED_VOTES, _Candidate, _fold_candidates

    topomap = _map(BUILDING)

    def candidate(edit, votes: float) -> _Candidate:
        return _Candidate("length_conflict", "bc", None, edit, votes, "", frozenset({("bc", "max_m")}))

    pressed = candidate(RelaxBounds("bc", "max_m", ()), _PRESSED_VOTES + 0.6)
    held = candidate(RelaxBounds("cd", "max_m", ()), 0.2)
    opening = _Candidate("missing_opening", "C", Heading.E, AddOpening("C", Heading.E), 3.0, "", frozenset({("C", "E")}))
    driven = np.full(len(topomap.corridors), 5.0)
    assert _fold_candidates([held, opening, pressed], topomap, driven, 24) == [pressed]


def test_edits_keep_the_map_valid() -> None:
    topomap = _map(BUILDING)
    fewer = edited_map(topomap, [RemoveCorridor("bs")])
    assert "S" not in fewer.nodes and "bs" not in fewer.corridors
    more = edited_map(topomap, [AddSpur("C", Heading.E, "CE", "ce")])
    assert more.exits("C")[Heading.E] == "ce"


def test_fix_keeps_comments(tmp_path: Path) -> None:
    source = tmp_path / "map.yaml"
    source.write_text(
        "# my building\nname: test\nnodes:\n  A: {}   # west end\n  B: {}\ncorridors:\n"
        "  ab: {from: A, to: B, heading: E}   # the hall\n"
    )
    written = write_fixed_map(source, [AddOpening("B", Heading.N), AddOpening("Z", Heading.S)], tmp_path / "fixed.yaml")
    text = (tmp_path / "fixed.yaml").read_text()
    assert "# my building" in text and "# west end" in text and "# the hall" in text
    assert written.topomap.nodes["B"].openings == frozenset({Heading.N})
    ((edit, why),) = written.left_out  # a node no corridor reaches: said, not written
    assert edit == AddOpening("Z", Heading.S) and "Z" in why, written.left_out
    assert load_map(tmp_path / "fixed.yaml").nodes["B"].openings == frozenset({Heading.N})


@pytest.fixture(scope="module")
def learned_run(tmp_path_factory, traces):
    """A run learned by `growbw learn` from a reports table, against a map without B's door."""
    from stages.learn import learn_reports

    root = tmp_path_factory.mktemp("run")
    reports = root / "reports.parquet"
    write_table(traces_to_table(traces), reports)
    map_path = root / "map.yaml"
    map_path.write_text(
        "# the test building, B's door forgotten\nname: test\nnodes:\n  A: {}\n  B: {}\n  C: {}\n"
        "  D: {openings: [E]}\n  S: {}\ncorridors:\n  ab: {from: A, to: B, heading: E}\n"
        "  bc: {from: B, to: C, heading: E}\n  cd: {from: C, to: D, heading: N}\n"
        "  bs: {from: B, to: S, heading: S}\n"
    )
    outcome = learn_reports([reports], map_path, root / "out", SETTINGS)
    return root, map_path, outcome


def test_learn_checks_at_its_end(learned_run) -> None:
    root, _, outcome = learned_run
    table = pq.read_table(root / "out" / "map_issues.parquet")
    assert table.schema.equals(table_schema("map_issues"), check_metadata=False)
    rows = table.to_pylist()
    assert rows[0]["kind"] == "missing_opening" and rows[0]["place"] == "B" and rows[0]["rank"] == 1
    assert one_line(outcome.check, root / "out").startswith("map check: 1 finding (strongest: missing_opening at B N")


def test_check_command_finds_what_learn_found(learned_run) -> None:
    """`growbw check RUN` checks as `learn` did at its end: with the run's seed and the
    budget of its learning's E-step work (recorded in `runs`), so the same edits are scored."""
    from stages.check import check_run

    root, map_path, outcome = learned_run
    run = pq.read_table(root / "out" / "runs.parquet").to_pylist()[0]
    assert run["e_step_work"] > 0 and run["seed"] == SEED
    again = check_run(root / "out", map_path).result
    assert [(c.kind, c.place, c.heading, round(c.evidence_bits, 6)) for c in again.candidates] == [
        (c.kind, c.place, c.heading, round(c.evidence_bits, 6)) for c in outcome.check.candidates
    ]
    assert again.mismatch_bits == pytest.approx(outcome.check.mismatch_bits, abs=1e-6)  # the seed's samples


def test_check_command_learns_with_the_length_settings_of_the_run(learned_run, tmp_path: Path) -> None:
    """`--min-m` and `--max-m` of the learn (how short a new corridor starts, how far a
    dropped bound grows) are recorded in `runs` and given to `growbw check RUN`."""
    import pyarrow as pa

    from pipeline.results.export import load_model_json
    from stages.check import _run_settings

    root, _, _ = learned_run
    run = pq.read_table(root / "out" / "runs.parquet")
    assert run.column("min_m").to_pylist() == [SETTINGS.min_m] and run.column("max_m").to_pylist() == [None]
    pomdp = load_model_json(root / "out" / "model.json").pomdp
    for name, value in (("min_m", 3), ("max_m", 17)):
        run = run.set_column(run.schema.get_field_index(name), name, pa.array([value], pa.int64()))
    pq.write_table(run, tmp_path / "runs.parquet")
    settings, work = _run_settings(tmp_path, pomdp)
    assert (settings.min_m, settings.max_m, settings.seed, settings.grow.q) == (3, 17, SEED, pomdp.q)
    assert work == run.column("e_step_work")[0].as_py()


def test_check_command_exit_codes_and_fix(learned_run, tmp_path: Path) -> None:
    root, map_path, _ = learned_run
    catalog = str(tmp_path / "c.duckdb")
    fixed = tmp_path / "fixed.yaml"
    got = CliRunner().invoke(app, ["check", str(root / "out"), "--map", str(map_path), "--fix", str(fixed), "--catalog", catalog])
    assert got.exit_code == 1, got.output
    assert "missing_opening" in got.output
    assert "# the test building" in fixed.read_text()
    assert load_map(fixed).nodes["B"].openings == frozenset({Heading.N})


@pytest.mark.parametrize(("mapping", "dash"), [(2, 2), (4, 0), (3, 3)])
def test_fix_keeps_the_indentation_of_the_map_as_written(tmp_path: Path, mapping: int, dash: int) -> None:
    """`--fix` writes the lines it does not edit as they were: the file's own mapping
    indentation, its dashes under their key or indented, its columns aligned."""
    m, d = " " * mapping, " " * dash
    text = (
        "# a building\nname: test\nnodes:\n"
        f"{m}A: {{}}\n{m}B: {{openings: [N]}}\n{m}C: {{}}\n{m}D:\n{m}{m}openings:\n{m}{m}{d}- E\n{m}S: {{}}\n"
        f"corridors:\n{m}ab:  {{from: A, to: B, heading: E}}  # aligned, and a comment\n{m}bc:  {{from: B, to: C, heading: E}}\n"
        f"{m}cd: {{from: C, to: D, heading: N}}\n{m}bs: {{from: B, to: S, heading: S}}\n"
        f"equal_length:\n{d}- [ab, bc]\n"
    )
    source, out = tmp_path / "map.yaml", tmp_path / "fixed.yaml"
    source.write_text(text)
    fixed = write_fixed_map(source, [AddOpening("C", Heading.S)], out).topomap
    assert fixed.nodes["C"].openings == frozenset({Heading.S})
    assert out.read_text() == text.replace(f"{m}C: {{}}", f"{m}C: {{openings: [S]}}"), out.read_text()


def test_fix_without_map_keeps_the_map_as_written(learned_run, tmp_path: Path) -> None:
    """The run keeps the map it learned with as the user wrote it, so `--fix` without
    `--map` keeps its comments too."""
    root, map_path, _ = learned_run
    assert (root / "out" / "map.yaml").read_text() == map_path.read_text()
    fixed = tmp_path / "fixed.yaml"
    got = CliRunner().invoke(app, ["check", str(root / "out"), "--fix", str(fixed), "--catalog", str(tmp_path / "c.duckdb")])
    assert got.exit_code == 1, got.output
    assert fixed.read_text().startswith("# the test building")
    assert load_map(fixed).nodes["B"].openings == frozenset({Heading.N})


def test_a_copied_run_reads_each_log_once(traces, tmp_path: Path) -> None:
    """A run directory copied elsewhere keeps its `logs/` and lists the old ones in
    `reports.txt`: the same log is read once, not twice."""
    import shutil

    from pipeline.tables import make_table
    from stages.check import REPORTS_LIST, run_reports

    old, copy_ = tmp_path / "old", tmp_path / "copy"
    (old / "logs" / "L1").mkdir(parents=True)
    write_table(traces_to_table(traces[:1]), old / "logs" / "L1" / "reports.parquet")
    usage = {name: [] for name in table_schema("usage").names}
    for name, value in (("run_id", "r"), ("log_id", "L1"), ("steps", 1), ("usable_steps", 1), ("unexplained_steps", 0),
                        ("used_steps", 1), ("pieces", 1), ("used_fraction", 1.0)):
        usage[name].append(value)
    write_table(make_table("usage", usage), old / "usage.parquet")
    (old / REPORTS_LIST).write_text(f"{old / 'logs' / 'L1' / 'reports.parquet'}\n")
    shutil.copytree(old, copy_)
    assert run_reports(copy_) == [copy_ / "logs" / "L1" / "reports.parquet"]
    shutil.rmtree(copy_ / "logs")  # moved without its logs: the listed ones still count
    assert run_reports(copy_) == [old / "logs" / "L1" / "reports.parquet"]


def test_bad_input_is_one_line_and_exit_2(learned_run, tmp_path: Path) -> None:
    root, _, _ = learned_run
    catalog = str(tmp_path / "c.duckdb")
    got = CliRunner().invoke(app, ["check", str(tmp_path), "--catalog", catalog])
    assert got.exit_code == 2
    assert "not a learned run" in got.output and len(got.output.strip().splitlines()) == 1
    other = tmp_path / "other.yaml"
    other.write_text("name: x\nnodes:\n  A: {}\n  B: {}\ncorridors:\n  ab: {from: A, to: B, heading: N}\n")
    got = CliRunner().invoke(app, ["check", str(root / "out"), "--map", str(other), "--catalog", catalog])
    assert got.exit_code == 2
    assert "not the map run" in got.output and len(got.output.strip().splitlines()) == 1


def _hallway():
    from ruamel.yaml import YAML

    from pipeline.model.truth import load_truth
    from tests.helpers import EXAMPLES

    spec = YAML(typ="safe").load((EXAMPLES / "hallway" / "map.yaml").read_text())
    truth = load_truth(EXAMPLES / "hallway" / "truth.csv", load_map(EXAMPLES / "hallway" / "map.yaml"))
    return spec, truth


def test_the_fold_edge_is_where_driven_corridors_meet_undriven_ones() -> None:
    from pipeline.check.linter import _fold_edge

    spec, _ = _hallway()
    topomap = _map(spec)
    undriven = {"h1", "h2", "h3", "h4", "h5", "h6", "h7", "h8", "s1"}  # a fold onto the east half
    steps = np.array([0.0 if name in undriven else 5.0 for name in topomap.corridors])
    west = ["D7", "D6", "D5", "J1", "D4", "D3", "D2", "D1", "W0"]  # each a corridor further in
    assert _fold_edge(topomap, steps) == {**{node: k for k, node in enumerate(west)}, "S1": 4}
    assert _fold_edge(topomap, np.full(len(topomap.corridors), 5.0)) == {}
    assert _fold_edge(topomap, np.zeros(len(topomap.corridors))) == {}


def test_a_fold_is_undone_by_learning_the_edits_at_its_edge_afresh() -> None:
    """The hallway with h7 re-headed south cuts the straight hallway in two: learned against
    it, this log folds onto the east half, where no edit warm-started from that model
    explains more; learned afresh, the edit at the fold's edge does (28 bits)."""
    from pipeline.check.linter import CheckSettings

    spec, truth = _hallway()
    rng = np.random.default_rng(2)
    traces = [s.trace for s in sample_traces(_map(spec), truth, rng, n_traces=1, coverage=1)]
    spec["corridors"]["h7"]["heading"] = "S"
    settings = LearnSettings(seed=1, workers=1, iterations=30)
    result = learn(_map(spec), traces, settings)
    warm_only = check_map(result.pomdp, result.params, traces, settings, CheckSettings(fold_candidates=0))
    assert [f.kind for f in warm_only.findings] == ["map_mismatch"]
    check = check_map(result.pomdp, result.params, traces, settings)
    top = check.findings[0]
    assert (top.kind, top.place, top.edit) == ("wrong_heading", "h7", SetHeading("h7", Heading.E))
    assert top.evidence_bits >= needs_bits(top.kind, check.threshold_bits)


def test_a_fold_learns_afresh_the_passages_deep_in_the_region_never_driven() -> None:
    """The hallway's stairwell spur left off the map: the robot's trip up it is explained as
    a trip down the lifts' spur with the hallway taken the other way round, so the west half
    is never driven. The spur's edit is three corridors into that region, and is among the
    edits learned afresh."""
    from pipeline.check.linter import CheckSettings, _fold_candidates, _structure_candidates
    from pipeline.check.votes import Votes
    from pipeline.model.pomdp import compile_pomdp
    from pipeline.model.params import LengthBounds

    spec, _ = _hallway()
    del spec["corridors"]["s1"], spec["nodes"]["S1"]
    topomap = _map(spec)
    pomdp = compile_pomdp(topomap, {g.name: LengthBounds(2, 8, open_ended=True) for g in topomap.groups})
    votes = Votes.empty(len(topomap.nodes), len(topomap.corridors))
    s = CheckSettings()
    everything = _structure_candidates(pomdp, votes, s, everything=True)
    undriven = {"h1", "h2", "h3", "h4", "h5", "h6", "h7", "h8"}
    steps = np.array([0.0 if name in undriven else 5.0 for name in topomap.corridors])
    fresh = _fold_candidates(everything, topomap, steps, s.fold_candidates)
    assert AddSpur("J1", Heading.N, "J1N", "j1n") in [c.edit for c in fresh]
    near = [type(c.edit).__name__ for c in fresh[:3]]
    assert near == ["SetHeading", "SetHeading", "SetHeading"], near  # the edge's own corridors first


def test_relaxing_a_bound_frees_the_whole_equal_length_group() -> None:
    from pipeline.check.edits import RelaxBounds

    spec = {
        "name": "pair", "nodes": {"A": {}, "B": {}, "C": {}},
        "corridors": {"ab": {"from": "A", "to": "B", "heading": "E", "max_m": 2},
                      "bc": {"from": "B", "to": "C", "heading": "E", "max_m": 2}},
        "equal_length": [["ab", "bc"]],
    }
    edit = RelaxBounds("ab", "max_m", ("bc",))
    freed = edited_map(_map(spec), [edit])
    assert freed.corridors["ab"].max_m is None and freed.corridors["bc"].max_m is None
    assert edit.describe() == "remove the max_m of corridor ab and of bc, of equal length"


def test_two_errors_are_both_found_each_given_the_other(traces) -> None:
    """Every finding after the first is scored again on the map with the stronger edits
    applied: two independent errors both stay findings."""

    def both(spec: dict) -> None:
        spec["nodes"]["B"] = {}
        spec["nodes"]["C"] = {"openings": ["S"]}

    check = _check(_broken(both), traces)
    found = {(f.kind, f.place, f.heading) for f in check.findings}
    assert {("missing_opening", "B", "N"), ("extra_opening", "C", "S")} <= found, found
    second = next(f for f in check.findings[1:] if (f.kind, f.place) in {("missing_opening", "B"), ("extra_opening", "C")})
    assert "given the edits above" in second.detail
