"""Pictures checked by what they contain (read back from the SVG); the exports round-trip."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from typer.testing import CliRunner

from pipeline.errors import ModelError
from pipeline.model.topomap import parse_map
from pipeline.results.export import load_model_json, model_document
from pipeline.results.plots import learned_layout
from stages.cli import app
from tests.helpers import EXAMPLES

MAP = EXAMPLES / "koenig96" / "map.yaml"
TRUTH = EXAMPLES / "koenig96" / "truth.csv"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    runner = CliRunner()
    assert runner.invoke(app, ["sample", "--map", str(MAP), "--truth", str(TRUTH), "--out", str(out / "r.parquet"), "--seed", "8"]).exit_code == 0
    r = runner.invoke(app, ["learn", str(out / "r.parquet"), "--map", str(MAP), "--out", str(out / "run")])
    assert r.exit_code == 0, r.output
    return out / "run"


def svg_elements(path):
    return {el.get("id"): el for el in ET.parse(path).iter() if el.get("id")}


def marker_xy(group):
    use = next(e for e in group.iter() if e.tag.endswith("use"))
    return float(use.get("x")), float(use.get("y"))


def test_the_map_is_drawn_to_the_learned_scale(run):
    corridors = {r["corridor"]: r for r in pq.read_table(run / "corridors.parquet").to_pylist()}
    svg = svg_elements(run / "plots" / "map.svg")
    for name, row in corridors.items():
        text = "".join(svg[f"label:{name}"].itertext()).strip()
        assert text.startswith(f"{name} {row['learned_length_m']} m ({row['probability']:.2f})")
    a1, b1, c1, a2 = (marker_xy(svg[f"node:{n}"]) for n in ("A1", "B1", "C1", "A2"))
    along = (b1[0] - a1[0]) / (c1[0] - a1[0])  # c1 over c1 + c2, in picture units
    expect = corridors["c1"]["learned_length_m"] / (corridors["c1"]["learned_length_m"] + corridors["c2"]["learned_length_m"])
    assert along == pytest.approx(expect, abs=1e-3)
    assert a2[0] == pytest.approx(a1[0]) and a2[1] < a1[1]  # north is up (SVG y grows down)


def test_mistakes_are_marked_where_a_truth_is_given(run, tmp_path):
    assert not [k for k in svg_elements(run / "plots" / "map.svg") if k.startswith("mistake:")]
    truth = tmp_path / "truth.csv"
    truth.write_text(TRUTH.read_text().replace("c2,12", "c2,13").replace("c5,12", "c5,13").replace("c9,12", "c9,13"))
    r = CliRunner().invoke(app, ["plot", str(run), "--truth", str(truth)])
    assert r.exit_code == 0, r.output
    marked = {k.split(":")[1] for k in svg_elements(run / "plots" / "map.svg") if k.startswith("mistake:")}
    from pipeline.model.truth import load_truth

    true = load_truth(truth)
    wrong = {r["corridor"] for r in pq.read_table(run / "corridors.parquet").to_pylist() if r["learned_length_m"] != true[r["corridor"]]}
    assert {"c2", "c5", "c9"} <= wrong and marked == wrong
    assert "true 13" in "".join(svg_elements(run / "plots" / "map.svg")["label:c2"].itertext())


def test_the_other_pictures_and_the_report(run):
    lengths = svg_elements(run / "plots" / "lengths.svg")
    bars = pq.read_table(run / "corridor_lengths.parquet").to_pylist()
    expected = {f"length:c2=c5=c9:{r['length_m']}" for r in bars if r["corridor"] == "c2"}
    assert {k for k in lengths if k.startswith("length:c2=c5=c9:")} == expected
    entropy = svg_elements(run / "plots" / "entropy.svg")
    assert {k for k in entropy if k.startswith("entropy:")} == {f"entropy:koenig96-s8-{i}" for i in (1, 2)}
    html = (run / "report.html").read_text()
    assert html.count("<svg") == 4 and "c16" in html and "<table>" in html


def test_least_squares_closes_a_loop_that_does_not(koenig96):
    lengths = {c: 5.0 for c in koenig96.corridors}
    xy = learned_layout(koenig96, lengths)
    assert xy["A1"] == pytest.approx((0.0, 0.0), abs=1e-9)
    exact = learned_layout(koenig96, {c: float(v) for c, v in zip(koenig96.corridors, [4, 12, 4, 3, 12, 4, 3, 3, 12, 4, 5, 7, 5, 7, 3, 11, 8, 7, 3, 8, 7])})
    assert exact["E4"] == pytest.approx((24.0, 18.0))


def test_the_model_json_round_trips(run, tmp_path):
    loaded = load_model_json(run / "model.json")
    doc = json.loads((run / "model.json").read_text())
    again = model_document(loaded.pomdp, loaded.params)
    assert json.loads(json.dumps(again)) == doc
    row_ptr, dst, p = loaded.transition_matrix("turn_left")
    assert len(row_ptr) == doc["states"]["count"] + 1
    sums = np.add.reduceat(p, row_ptr[:-1][np.diff(row_ptr) > 0])
    np.testing.assert_allclose(sums, 1.0)
    bad = dict(doc)
    bad["transitions"] = {**doc["transitions"], "forward": {**doc["transitions"]["forward"], "probability": [0.5] * len(doc["transitions"]["forward"]["dst"])}}
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(ModelError, match="forward transitions do not match"):
        load_model_json(tmp_path / "bad.json")
    del bad["map"]
    (tmp_path / "no_map.json").write_text(json.dumps(bad))
    with pytest.raises(ModelError, match=r"no_map.json: \(top level\): missing required key 'map'"):
        load_model_json(tmp_path / "no_map.json")
    (tmp_path / "other.json").write_text('{"format": "something"}')
    with pytest.raises(ModelError, match="not a growbw-pomdp document"):
        load_model_json(tmp_path / "other.json")
    assert parse_map(doc["map"]) == loaded.pomdp.topomap


def test_the_foxglove_map(run):
    with (run / "map.mcap").open("rb") as f:
        messages = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    (schema, channel, _, array), = messages
    assert channel.topic == "/growbw/map" and schema.name == "visualization_msgs/msg/MarkerArray"
    kinds = [m.ns for m in array.markers]
    assert kinds.count("corridors") == 21 and kinds.count("nodes") == 1 and kinds.count("names") == 17
    texts = {m.text.split()[0]: m.text for m in array.markers if m.ns == "lengths"}
    corridors = {r["corridor"]: r for r in pq.read_table(run / "corridors.parquet").to_pylist()}
    assert texts["c16"].startswith(f"c16 {corridors['c16']['learned_length_m']} m")


def contrast(a, b) -> float:
    """WCAG contrast ratio of two sRGB colours (components 0-1)."""
    def luminance(c):
        lin = [v / 12.92 if v <= 0.04045 else ((v + 0.055) / 1.055) ** 2.4 for v in c[:3]]
        return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]
    hi, lo = sorted((luminance(a), luminance(b)), reverse=True)
    return (hi + 0.05) / (lo + 0.05)


WHITE, FOXGLOVE_LIGHT, FOXGLOVE_DARK = (1, 1, 1), (0.957, 0.957, 0.961), (0.082, 0.082, 0.102)


def test_plot_marks_at_the_evaluation_s_tolerance_and_says_which(run, tmp_path):
    import shutil

    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    truth = tmp_path / "truth.csv"
    truth.write_text(TRUTH.read_text().replace("c2,12", "c2,13").replace("c5,12", "c5,13").replace("c9,12", "c9,13"))
    marks = lambda: {k.split(":")[1] for k in svg_elements(copy / "plots" / "map.svg") if k.startswith("mistake:")}  # noqa: E731
    from pipeline.model.truth import load_truth

    true = load_truth(truth)
    learned = {r["corridor"]: r["learned_length_m"] for r in pq.read_table(run / "corridors.parquet").to_pylist()}
    wrong = lambda tolerance: {c for c, m in learned.items() if abs(m - true[c]) > tolerance}  # noqa: E731
    assert {"c2", "c5", "c9"} <= wrong(0) - wrong(1)
    r = CliRunner().invoke(app, ["evaluate", str(copy), "--truth", str(truth), "--tolerance-m", "1"])
    assert r.exit_code == 0, r.output
    html = (copy / "report.html").read_text()
    assert marks() == wrong(1) and "at a tolerance of 1 m" in html and f"Score: {len(wrong(1))} of 21 corridors" in html
    r = CliRunner().invoke(app, ["plot", str(copy)])  # the evaluation's truth and tolerance
    assert r.exit_code == 0, r.output
    assert marks() == wrong(1) and "at a tolerance of 1 m" in (copy / "report.html").read_text()
    r = CliRunner().invoke(app, ["plot", str(copy), "--truth", str(truth), "--tolerance-m", "0"])
    assert marks() == wrong(0) and "at a tolerance of 0 m" in (copy / "report.html").read_text()


def test_the_map_has_a_colour_key_and_every_probability_shows_on_white(run):
    from pipeline.results.plots import CERTAINTY

    assert "colour-key" in svg_elements(run / "plots" / "map.svg")
    worst = min(contrast(CERTAINTY(p), WHITE) for p in np.linspace(0, 1, 101))
    assert worst >= 3.0, worst


def test_corridor_labels_cover_no_node_name_on_the_hospital():
    from pipeline.model.topomap import load_map
    from pipeline.model.truth import load_truth
    from pipeline.results.plots import map_figure

    topomap = load_map(EXAMPLES / "hospital" / "map.yaml")
    truth = load_truth(EXAMPLES / "hospital" / "truth.csv", topomap)
    rows = [{"corridor": c, "learned_length_m": truth[c], "probability": 0.87} for c in topomap.corridors]
    fig = map_figure(topomap, rows, truth={**truth, "a1": truth["a1"] + 3}, tolerance_m=1)
    renderer = fig.canvas.get_renderer()
    boxes = {t.get_gid(): t.get_window_extent(renderer) for t in fig.axes[0].texts}
    labels = [b for k, b in boxes.items() if k.startswith("label:")]
    names = [b for k, b in boxes.items() if k.startswith("nodelabel:")]
    assert len(labels) == 21 and len(names) == len(topomap.nodes)
    assert not [(a, b) for a in labels for b in names if a.overlaps(b)]
    assert sum(a.overlaps(b) for i, a in enumerate(labels) for b in labels[i + 1:]) == 0


def test_the_foxglove_labels_read_on_the_light_and_the_dark_theme(run):
    with (run / "map.mcap").open("rb") as f:
        (*_, array), = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    texts = [m for m in array.markers if m.ns in ("lengths", "names")]
    assert texts
    for m in texts:
        colour = (m.color.r, m.color.g, m.color.b)
        assert min(contrast(colour, FOXGLOVE_LIGHT), contrast(colour, FOXGLOVE_DARK)) >= 3.0, (m.ns, colour)


def readme_python(marker: str) -> str:
    from tests.helpers import ROOT

    text = (ROOT / "README.md").read_text()
    blocks = [b for b in text.split("```python\n")[1:] if marker in b.split("```")[0]]
    return blocks[0].split("```")[0]


def test_model_json_validates_offline_with_the_readme_s_two_lines(run, tmp_path, monkeypatch):
    import shutil
    import urllib.request

    import jsonschema

    from schemas import SCHEMA_DIR

    pomdp = json.loads((SCHEMA_DIR / "pomdp.schema.json").read_text())
    assert pomdp["$defs"]["topomap"] == json.loads((SCHEMA_DIR / "topomap.schema.json").read_text())  # bundled copy is current
    lines = readme_python("jsonschema.validate")
    assert len(lines.strip().splitlines()) == 2
    (tmp_path / "schemas").mkdir()
    shutil.copy(SCHEMA_DIR / "pomdp.schema.json", tmp_path / "schemas")
    target = tmp_path / "data" / "derived" / "runs" / "hospital-example"
    target.mkdir(parents=True)
    shutil.copy(run / "model.json", target)
    monkeypatch.chdir(tmp_path)

    def no_network(*args, **kwargs):
        raise AssertionError("tried the network")

    monkeypatch.setattr(urllib.request, "urlopen", no_network)
    exec(lines, {})
    doc = json.loads((target / "model.json").read_text())
    doc["map"]["corridors"]["c1"]["heading"] = "NE"  # the map's schema is applied too
    (target / "model.json").write_text(json.dumps(doc))
    with pytest.raises(jsonschema.ValidationError, match="'NE' is not one of"):
        exec(lines, {})


def test_a_fleet_version_is_a_run_reported_evaluated_and_plotted(tmp_path):
    from stages.nightly import nightly
    from stages.simulate import simulate_log

    hallway = EXAMPLES / "hallway"
    fleet = tmp_path / "F"
    simulate_log(hallway / "map.yaml", hallway / "truth.csv", fleet / "r1" / "2026-12-01" / "run.mcap", 3, 2, "laser", "mcap")
    (fleet / "map.yaml").write_text((hallway / "map.yaml").read_text())
    outcome = nightly(fleet, "hall", workspace=tmp_path / "ws", catalog=tmp_path / "cat.duckdb", distributed=False)
    (_, _, version), = outcome.versions
    assert (version / "run_id").read_text() == "hall/v1\n"
    summary = outcome.summary()
    corridors = pq.read_table(version / "corridors.parquet").to_pylist()
    assert f"h1 {corridors[0]['learned_length_m']} m" in summary and str(version / "report.html") in summary
    assert "fleet_health" in (version / "report.html").read_text() and (version / "map.mcap").exists()
    r = CliRunner().invoke(app, ["evaluate", str(version), "--truth", str(hallway / "truth.csv"), "--catalog", str(tmp_path / "cat.duckdb")])
    assert r.exit_code == 0, r.output
    assert "Score:" in (version / "report.html").read_text()
    r = CliRunner().invoke(app, ["plot", str(version)])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, ["query", str(tmp_path / "cat.duckdb"), "select run_id, corridors from metrics"])
    assert r.output.split() == ["run_id", "corridors", "hall/v1", "15"]
