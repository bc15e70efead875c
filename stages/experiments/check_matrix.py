"""`make check-matrix`: the example maps broken on purpose, one error at a time, learned and
checked: does `growbw check` find the broken place, and say what is wrong?

    python -m stages.experiments.check_matrix [--buildings ...] [--kinds ...] [--seeds 2] [--sensors laser sonar]
        [--coverage 1 2] [--jobs 2] [--fix] [--mismatch] [--json FILE]

Each run simulates a log in the true building (`growbw simulate`'s stage), breaks the map
(a kind of error at a place drawn from the seed; `correct` leaves it alone), learns the log
against the broken map (`growbw learn`'s stage, which checks at its end) and scores the
findings: the broken place among the two strongest, the right kind at rank 1, no finding
on a correct map. `--fix` then learns against the fixed map and checks again. `--mismatch`
adds logs learned against another building's map (and the real ACES log against the
hospital map, where it is at hand).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from ruamel.yaml import YAML

from pipeline.check.thresholds import needs_bits
from pipeline.errors import MapError
from pipeline.model.topomap import Heading, load_map, parse_map
from pipeline.model.truth import load_truth
from pipeline.settings import LearnSettings
from pipeline.tables import atomic_write_text, read_table

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
BROKEN_KINDS = ("missing_opening", "extra_opening", "unmapped_passage", "wrong_heading", "length_conflict")
REAL_DATA = Path(os.environ.get("GROWBW_REAL_DATA", Path(__file__).resolve().parents[3] / "shared" / "data" / "real"))
ACES = REAL_DATA / "aces" / "bag"

app = typer.Typer(add_completion=False, pretty_exceptions_show_locals=False, rich_markup_mode=None)


@dataclass(frozen=True)
class CheckRow:
    building: str
    sensor: str
    coverage: int
    seed: int
    kind: str
    place: str
    side: str
    findings: int
    top_kind: str
    top_place: str
    top_bits: float
    place_in_top2: bool
    kind_at_rank1: bool
    learn_seconds: float
    check_seconds: float
    fixed_findings: int = -1
    fixed_lengths_match: bool | None = None
    strongest_by_kind: dict[str, float] = field(default_factory=dict)
    """Per kind of edit, the strongest scored edit's evidence, above its threshold or not:
    on correct maps, the false alarms each kind's threshold must stay above."""

    @property
    def strongest_bits(self) -> float:
        return max(self.strongest_by_kind.values(), default=0.0)


def _yaml() -> YAML:
    yaml = YAML(typ="rt", pure=True)
    yaml.width = 4096
    return yaml


def break_map(text: str, kind: str, truth: dict[str, int], rng: np.random.Generator) -> tuple[str, str, str]:
    """The map's YAML with one error of `kind`: (text, the broken place, its side or '')."""
    import io

    yaml = _yaml()
    doc = yaml.load(text)
    topomap = parse_map(json.loads(json.dumps(doc)))
    nodes = list(topomap.nodes)
    choices: list[Any] = []
    if kind == "missing_opening":
        choices = [(n, h) for n in nodes for h in sorted(topomap.nodes[n].openings)]
    elif kind == "extra_opening":
        # a side beside the robot's way through a node: perpendicular to a straight pass
        for n in nodes:
            exits = topomap.exits(n)
            for h in Heading:
                if h in exits or h in topomap.nodes[n].openings:
                    continue
                if h.turned(1) in exits and h.turned(3) in exits:
                    choices.append((n, h))
    elif kind == "unmapped_passage":
        for name, c in topomap.corridors.items():
            for dead, other, leaving in ((c.end, c.start, c.heading), (c.start, c.end, c.heading.opposite)):
                if len(topomap.exits(dead)) == 1 and len(topomap.exits(other)) >= 2:
                    choices.append((name, dead, other, leaving))
    elif kind == "wrong_heading":
        for name, c in topomap.corridors.items():
            for h in (c.heading.turned(1), c.heading.turned(3)):
                trial = json.loads(json.dumps(doc))
                trial["corridors"][name]["heading"] = h.name
                try:
                    parse_map(trial)
                except MapError:
                    continue
                choices.append((name, h))
    elif kind == "length_conflict":
        choices = [(name,) for name in topomap.corridors]
    if not choices:
        raise ValueError(f"{topomap.name}: no place to break for {kind}")
    pick = choices[int(rng.integers(len(choices)))]
    if kind == "missing_opening":
        n, h = pick
        kept = [s for s in doc["nodes"][n]["openings"] if s != h.name]
        if kept:
            doc["nodes"][n]["openings"] = kept
        else:
            del doc["nodes"][n]["openings"]
        place, side = n, h.name
    elif kind == "extra_opening":
        n, h = pick
        entry = doc["nodes"][n]
        if not isinstance(entry, dict):
            doc["nodes"][n] = entry = {}
        entry["openings"] = sorted({*entry.get("openings", []), h.name}, key="NESW".index)
        place, side = n, h.name
    elif kind == "unmapped_passage":
        name, dead, other, h = pick
        del doc["corridors"][name]
        del doc["nodes"][dead]
        for group in doc.get("equal_length", []):
            if name in group:
                group.remove(name)
        if "equal_length" in doc:
            doc["equal_length"] = [g for g in doc["equal_length"] if g]
        place, side = other, str(h.name)
    elif kind == "wrong_heading":
        name, h = pick
        doc["corridors"][name]["heading"] = h.name
        place, side = str(name), ""
    else:
        (name,) = pick
        true = truth[name]
        if rng.random() < 0.5:
            doc["corridors"][name]["sketch_m"] = 2 * true + 4
        else:
            doc["corridors"][name]["max_m"] = max(2, true - 3)
            for group in doc.get("equal_length", []):  # bounds within a group must agree
                if name in group:
                    for member in group:
                        doc["corridors"][member]["max_m"] = max(2, true - 3)
        place, side = name, ""
    buf = io.StringIO()
    yaml.dump(doc, buf)
    return buf.getvalue(), place, side


def _findings(run_dir: Path) -> list[dict]:
    return read_table("map_issues", run_dir / "map_issues.parquet").to_pylist()


def _accepted(map_path: Path, kind: str, place: str) -> set[str]:
    """The places a finding may name for a break at `place`: a length is its equality
    group's, so a length_conflict may name any member (a group's bounds are all broken)."""
    if kind != "length_conflict":
        return {place}
    return set(load_map(map_path).group_of(place).corridors)


def _lengths(run_dir: Path) -> dict[str, int]:
    return {r["corridor"]: r["learned_length_m"] for r in read_table("corridors", run_dir / "corridors.parquet").to_pylist()}


def run_one(job: tuple[str, str, int, int, str, str, bool]) -> CheckRow:
    """Simulate, break, learn (with its check), score; with `fix`, fix, learn and check again."""
    from stages.learn import learn_inputs
    from stages.simulate import simulate_log

    building, sensor, coverage, seed, kind, workdir, fix = job
    base = EXAMPLES / building
    where = Path(workdir) / f"{building}-{sensor}-c{coverage}-s{seed}"
    log = where / "run.mcap"
    if not log.exists():
        simulate_log(base / "map.yaml", base / "truth.csv", log, seed, coverage, sensor, "mcap")
    truth = load_truth(base / "truth.csv", load_map(base / "map.yaml"))
    text = (base / "map.yaml").read_text()
    rng = np.random.default_rng([seed, BROKEN_KINDS.index(kind) if kind in BROKEN_KINDS else 9])
    place, side = "", ""
    if kind in BROKEN_KINDS:
        text, place, side = break_map(text, kind, dict(truth), rng)
    elif kind.startswith("other:"):
        text = (EXAMPLES / kind.split(":", 1)[1] / "map.yaml").read_text()
    map_path = where / f"{kind.replace(':', '-')}.yaml"
    atomic_write_text(map_path, text)
    out = where / kind.replace(":", "-")
    started = time.perf_counter()
    outcome = learn_inputs([log], map_path, out, LearnSettings(seed=seed), force=True)
    learn_seconds = time.perf_counter() - started - (outcome.check.seconds if outcome.check else 0.0)
    rows = _findings(out)
    top = rows[0] if rows else {}
    expected_kind = "map_mismatch" if kind.startswith("other:") else kind
    row = CheckRow(
        building, sensor, coverage, seed, kind, place, side, len(rows), top.get("kind", ""),
        top.get("place", ""), float(top.get("evidence_bits", 0.0)),
        any(r["place"] in _accepted(map_path, kind, place) for r in rows[:2]) if kind in BROKEN_KINDS else False,
        top.get("kind") == expected_kind,
        learn_seconds, outcome.check.seconds if outcome.check else 0.0,
        strongest_by_kind=_strongest_by_kind(outcome.check),
    )
    if fix and rows and kind in BROKEN_KINDS:
        from stages.check import check_run

        fixed_map = where / f"{kind}-fixed.yaml"
        check_run(out, map_path, fixed_map)
        again = where / f"{kind}-fixed"
        learn_inputs([log], fixed_map, again, LearnSettings(seed=seed), force=True)
        correct = where / "correct"
        if not (correct / "corridors.parquet").exists():
            learn_inputs([log], base / "map.yaml", correct, LearnSettings(seed=seed), force=True)
        mine, right = _lengths(again), _lengths(correct)
        same = all(mine.get(c) == n for c, n in right.items() if c in mine)
        row = CheckRow(**{**asdict(row), "fixed_findings": len(_findings(again)), "fixed_lengths_match": same})
    return row


def _strongest_by_kind(check: Any) -> dict[str, float]:
    out: dict[str, float] = {}
    for c in check.candidates if check else ():
        out[c.kind] = max(out.get(c.kind, -np.inf), float(c.evidence_bits))
    return out


def _pct(hits: list[bool]) -> str:
    return f"{100 * sum(hits) / len(hits):5.1f} % ({sum(hits)}/{len(hits)})" if hits else "    -"


def format_table(rows: list[CheckRow]) -> str:
    """Per building and kind: broken place in the top two, right kind first, clean maps."""
    lines = [f"{'building':<9} {'kind':<17} {'runs':>4}  {'place in top 2':<18} {'kind at rank 1':<18} {'no finding':<18} {'check/learn s':>13}"]
    keys = sorted({(r.building, r.kind) for r in rows})
    for b, k in keys:
        rs = [r for r in rows if (r.building, r.kind) == (b, k)]
        broken = k in BROKEN_KINDS
        ratio = sum(r.check_seconds for r in rs) / max(1e-9, sum(r.learn_seconds for r in rs))
        lines.append(
            f"{b:<9} {k:<17} {len(rs):>4}  {_pct([r.place_in_top2 for r in rs]) if broken else '-':<18} "
            f"{_pct([r.kind_at_rank1 for r in rs]) if k != 'correct' else '-':<18} "
            f"{_pct([r.findings == 0 for r in rs]) if k == 'correct' else '-':<18} "
            f"{sum(r.check_seconds for r in rs) / len(rs):5.1f}/{sum(r.learn_seconds for r in rs) / len(rs):5.1f} ({ratio:.2f}x)"
        )
    all_broken = [r for r in rows if r.kind in BROKEN_KINDS]
    clean = [r for r in rows if r.kind == "correct"]
    other = [r for r in rows if r.kind.startswith("other:") or r.kind == "aces"]
    lines.append(f"all broken: place in top 2 {_pct([r.place_in_top2 for r in all_broken])} (target 90 %), "
                 f"kind at rank 1 {_pct([r.kind_at_rank1 for r in all_broken])} (target 80 %)")
    lines.append(f"correct maps: no finding {_pct([r.findings == 0 for r in clean])} (target 95 %)")
    if clean:
        null = np.sort([r.strongest_bits for r in clean])
        lines.append(f"correct maps' strongest edit (false alarms the threshold must stay above): median "
                     f"{np.median(null):.1f}, 95th percentile {np.quantile(null, 0.95):.1f}, largest {null[-1]:.1f} bits")
        for kind in sorted({k for r in clean for k in r.strongest_by_kind}):
            bits = np.sort([r.strongest_by_kind[kind] for r in clean if kind in r.strongest_by_kind])
            lines.append(f"  {kind:<17} in {len(bits)} runs: largest {bits[-1]:.1f} bits, next "
                         f"{', '.join(f'{b:.1f}' for b in bits[-2:-5:-1])} (threshold {needs_bits(kind):g})")
    if all_broken:
        lines.append(f"broken maps with no finding: {sum(r.findings == 0 for r in all_broken)} run(s), their strongest "
                     f"edit {', '.join(f'{r.strongest_bits:.1f}' for r in all_broken if r.findings == 0) or '-'} bits")
    lines.append(f"broken maps called map_mismatch (hiding the error): {_pct([r.top_kind == 'map_mismatch' for r in all_broken])}")
    if other:
        lines.append(f"another building's map: map_mismatch first {_pct([r.kind_at_rank1 for r in other])}")
    fixed = [r for r in all_broken if r.fixed_findings >= 0]
    if fixed:
        lines.append(f"--fix, learn, check again: no finding {_pct([r.fixed_findings == 0 for r in fixed])}, "
                     f"lengths as with the correct map {_pct([bool(r.fixed_lengths_match) for r in fixed])}")
    lines.append(f"cost: check / learn {sum(r.check_seconds for r in rows) / max(1e-9, sum(r.learn_seconds for r in rows)):.2f}x "
                 f"in all; worst run {max((r.check_seconds / max(1e-9, r.learn_seconds) for r in rows), default=0):.2f}x")
    return "\n".join(lines)


def aces_row(workdir: Path) -> CheckRow | None:
    """The real ACES log learned against the hospital map: map_mismatch expected."""
    from stages.learn import learn_inputs

    if not ACES.exists():
        return None
    out = workdir / "aces-hospital"
    started = time.perf_counter()
    outcome = learn_inputs([ACES], EXAMPLES / "hospital" / "map.yaml", out, LearnSettings(max_m=40), force=True)
    rows = _findings(out)
    top = rows[0] if rows else {}
    check_s = outcome.check.seconds if outcome.check else 0.0
    return CheckRow("aces", "laser", 0, 0, "aces", "", "", len(rows), top.get("kind", ""), top.get("place", ""),
                    float(top.get("evidence_bits", 0.0)), False, top.get("kind") == "map_mismatch",
                    time.perf_counter() - started - check_s, check_s, strongest_by_kind=_strongest_by_kind(outcome.check))


@app.command()
def main(
    buildings: Annotated[list[str], typer.Option(help="example buildings")] = ["hallway", "hospital", "koenig96"],  # noqa: B006
    kinds: Annotated[list[str], typer.Option(help="kinds of error, and `correct`")] = [*BROKEN_KINDS, "correct"],  # noqa: B006
    seeds: Annotated[int, typer.Option(min=1)] = 2,
    sensors: Annotated[list[str], typer.Option()] = ["laser", "sonar"],  # noqa: B006
    coverage: Annotated[list[int], typer.Option()] = [1, 2],  # noqa: B006
    jobs: Annotated[int, typer.Option(min=1)] = 2,
    fix: Annotated[bool, typer.Option(help="fix, learn and check again")] = False,
    mismatch: Annotated[bool, typer.Option(help="also logs against another building's map, and ACES")] = False,
    json_path: Annotated[Path | None, typer.Option("--json", help="also write the rows as JSON")] = None,
    workdir: Annotated[Path | None, typer.Option(help="keep the runs here (default: a temporary directory)")] = None,
) -> None:
    """Break the example maps, learn, check, and print how well the check finds the errors."""
    with tempfile.TemporaryDirectory(prefix="growbw-check-matrix-") as tmp:
        root = workdir or Path(tmp)
        jobs_list = [
            (b, s, cov, seed, k, str(root), fix)
            for b in buildings for s in sensors for cov in coverage for seed in range(1, seeds + 1) for k in kinds
        ]
        if mismatch:
            others = {"hallway": "hospital", "hospital": "koenig96", "koenig96": "hallway"}
            jobs_list += [(b, "laser", 2, 1, f"other:{others[b]}", str(root), False) for b in buildings]
        # a building's runs share its simulated log: one process per log
        by_log: dict[tuple, list] = {}
        for job in jobs_list:
            by_log.setdefault(job[:4], []).append(job)
        with ProcessPoolExecutor(jobs) as pool:
            rows = [r for batch in pool.map(_run_batch, by_log.values()) for r in batch]
        if mismatch:
            aces = aces_row(root)
            if aces is not None:
                rows.append(aces)
    for r in rows:
        typer.echo(
            f"{r.building:<9} {r.sensor:<5} c{r.coverage} s{r.seed} {r.kind:<17} {r.place:>6} {r.side:<1} -> "
            f"{r.findings} finding(s), first {r.top_kind or '-'} {r.top_place} {r.top_bits:.0f} bits"
            + (f"; fixed: {r.fixed_findings} finding(s), lengths {'same' if r.fixed_lengths_match else 'DIFFER'}" if r.fixed_findings >= 0 else "")
        )
    typer.echo(format_table(rows))
    if json_path:
        atomic_write_text(json_path, json.dumps([asdict(r) for r in rows], indent=2) + "\n")


def _run_batch(jobs: list) -> list[CheckRow]:
    return [run_one(job) for job in jobs]


if __name__ == "__main__":
    app()
