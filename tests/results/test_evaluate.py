"""Mistakes as in the paper's Table 1: per corridor, and once per group."""

from __future__ import annotations

import pytest

from pipeline.errors import TruthError
from pipeline.model.truth import load_truth
from pipeline.results.evaluate import evaluate_corridors
from pipeline.tables import make_table


def corridors(rows):
    """A corridors table; a row is (name, grp, learned) or (name, grp, learned, length_m)."""
    cols = {k: [] for k in (
        "run_id", "corridor", "grp", "learned_length_m", "probability", "min_m", "max_m", "open_ended", "sketch_m",
        "length_m", "length_lo_m", "length_hi_m", "traversals",
    )}
    for name, grp, learned, *fine in rows:
        length = fine[0] if fine else float(learned)
        for k, v in zip(cols, ("r", name, grp, learned, 0.9, 2, 14, True, None, length, length - 0.5, length + 0.5, 1)):
            cols[k].append(v)
    return make_table("corridors", cols)


def test_lengths_finer_than_a_metre_are_scored_by_their_median_error_and_coverage():
    table = corridors([("a", "a", 5, 4.3), ("b", "b", 5, 5.1), ("c", "c", 3, 3.6)])
    ev = evaluate_corridors(table, {"a": 4, "b": 5, "c": 3}, "t.csv")
    assert round(ev.median_length_error_m, 6) == 0.3
    assert round(ev.interval_coverage, 6) == round(2 / 3, 6)  # c's [3.1, 4.1] misses 3
    row = ev.metrics_table("r").to_pylist()[0]
    assert row["length_interval_coverage"] == ev.interval_coverage


def test_group_counts_once_however_many_members_err():
    table = corridors([("a", "a=b", 5, ), ("b", "a=b", 5), ("c", "c", 3)][:2] + [("c", "c", 3)])
    ev = evaluate_corridors(table, {"a": 4, "b": 4, "c": 3}, "t.csv")
    assert (ev.corridor_mistakes, ev.group_mistakes, ev.groups, ev.max_error_m) == (2, 1, 2, 1)
    lenient = evaluate_corridors(table, {"a": 4, "b": 4, "c": 3}, "t.csv", tolerance_m=1)
    assert lenient.corridor_mistakes == 0


def test_truth_must_match_the_run():
    table = corridors([("a", "a", 5)])
    with pytest.raises(TruthError, match=r"t\.csv: corridor 'z' was not learned"):
        evaluate_corridors(table, {"a": 5, "z": 1}, "t.csv")
    with pytest.raises(TruthError, match=r"t\.csv: no length for corridor 'a'"):
        evaluate_corridors(table, {}, "t.csv")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("corridor,len\n", "line 1: expected the header 'corridor,length_m'"),
        ("corridor,length_m\nc1,4,5\n", "line 2: expected 2 fields, got 3"),
        ("corridor,length_m\nc1,0\n", "line 2: length_m 0 must be at least 1"),
        ("corridor,length_m\nc1,4\nc1,5\n", "line 3: corridor 'c1' is listed twice"),
        ("corridor,length_m\n\nc1,4\n\nc2,x\n", "line 5: length_m 'x' is not a whole number"),
        ("\ufeffcorridor,length_m\nc1,-3\n", "line 2: length_m -3 must be at least 1"),
    ],
)
def test_truth_file_errors(tmp_path, text, message):
    path = tmp_path / "t.csv"
    path.write_text(text)
    with pytest.raises(TruthError) as err:
        load_truth(path)
    assert str(err.value) == f"{path}: {message}"


def test_truth_against_the_map(tmp_path, koenig96):
    path = tmp_path / "t.csv"
    rows = {c: 4 for c in koenig96.corridors}
    rows["c3"] = 5
    path.write_text("corridor,length_m\n" + "".join(f"{c},{v}\n" for c, v in rows.items()))
    with pytest.raises(TruthError, match="equal_length group c1=c3=c6=c10 has unequal lengths"):
        load_truth(path, koenig96)
